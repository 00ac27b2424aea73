"""The evasive manoeuvre's state machine, with a fake clock."""

from __future__ import annotations

import pytest

from services.controller.evasive import EvasiveConfig, EvasiveManoeuvre


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def tick(self, dt: float = 0.1) -> float:
        self.t += dt
        return self.t


def run(ev: EvasiveManoeuvre, clk: FakeClock, seconds: float, **kw):
    out = None
    for _ in range(round(seconds / 0.1)):
        out = ev.update(clk.tick(), **kw)
    return out


def test_stuck_backs_off_then_replans_then_tracks() -> None:
    ev, clk = EvasiveManoeuvre(), FakeClock()
    out = run(ev, clk, 2.9, v_cmd=0.8, v_meas=0.0, x=5.0, y=5.0)
    assert out.mode == "TRACKING" and not out.override
    out = run(ev, clk, 0.3, v_cmd=0.8, v_meas=0.0, x=5.0, y=5.0)
    assert out.mode == "BACKING" and out.override and (out.v, out.omega) == (-0.3, 0.0)
    # Backing 1.9 m: still backing; at 2 m: REPLAN.
    x = 5.0
    for _ in range(19):
        x -= 0.1
        out = ev.update(clk.tick(), v_cmd=-0.3, v_meas=-0.3, x=x, y=5.0)
    assert out.mode == "BACKING"
    out = ev.update(clk.tick(), v_cmd=-0.3, v_meas=-0.3, x=x - 0.11, y=5.0)
    assert out.mode == "REPLAN" and out.override and (out.v, out.omega) == (0.0, 0.0)
    assert ev.replan_due(clk.t)
    ev.replan_sent(clk.t)
    assert not ev.replan_due(clk.tick())
    assert ev.replan_due(clk.tick(5.0))  # no path yet: ask again after replan_retry_s
    ev.path_received(clk.tick())
    out = ev.update(clk.tick(), v_cmd=0.0, v_meas=0.0, x=x, y=5.0)
    assert out.mode == "TRACKING" and not out.override
    assert ev.backups == 1 and ev.replans == 1


def test_backing_time_limit() -> None:
    ev, clk = EvasiveManoeuvre(EvasiveConfig(stuck_s=1.0, backup_s=8.0)), FakeClock()
    run(ev, clk, 1.2, v_cmd=0.5, v_meas=0.01, x=0.0, y=0.0)
    assert ev.mode == "BACKING"
    out = run(ev, clk, 7.9, v_cmd=-0.3, v_meas=0.0, x=0.0, y=0.0)  # cannot move either
    assert out.mode == "BACKING"
    out = run(ev, clk, 0.2, v_cmd=-0.3, v_meas=0.0, x=0.0, y=0.0)
    assert out.mode == "REPLAN"


@pytest.mark.parametrize(
    "kw",
    [
        {"v_cmd": 0.15, "v_meas": 0.0},  # not commanded forward enough
        {"v_cmd": 0.8, "v_meas": 0.3},  # moving
    ],
)
def test_no_trigger_when_not_stuck(kw) -> None:
    ev, clk = EvasiveManoeuvre(), FakeClock()
    out = run(ev, clk, 10.0, x=0.0, y=0.0, **kw)
    assert out.mode == "TRACKING"


def test_progress_resets_the_timer() -> None:
    ev, clk = EvasiveManoeuvre(), FakeClock()
    x = 0.0
    for _ in range(100):  # slow creep: below v_stuck but 0.3 m per second of progress
        x += 0.03
        out = ev.update(clk.tick(), v_cmd=0.8, v_meas=0.03, x=x, y=0.0)
    assert out.mode == "TRACKING"
    # An interruption of the condition resets the timer too.
    run(ev, clk, 2.5, v_cmd=0.8, v_meas=0.0, x=x, y=0.0)
    run(ev, clk, 0.1, v_cmd=0.0, v_meas=0.0, x=x, y=0.0)
    out = run(ev, clk, 2.5, v_cmd=0.8, v_meas=0.0, x=x, y=0.0)
    assert out.mode == "TRACKING"


def test_path_during_backing_does_not_abort_it_and_disabled() -> None:
    ev, clk = EvasiveManoeuvre(EvasiveConfig(stuck_s=0.5)), FakeClock()
    run(ev, clk, 0.7, v_cmd=0.8, v_meas=0.0, x=0.0, y=0.0)
    assert ev.mode == "BACKING"
    ev.path_received(clk.tick())
    assert ev.mode == "BACKING"
    off = EvasiveManoeuvre(EvasiveConfig(enabled=False))
    assert run(off, clk, 10.0, v_cmd=0.8, v_meas=0.0, x=0.0, y=0.0).mode == "TRACKING"
