"""Input gating of the control step (services/controller/gating.py): stamps and flags in,
track / hold / stop out."""

from __future__ import annotations

import pytest

from services.controller.gating import Gate, gate, is_stale

NOW = 100.0


def test_fresh_inputs_track() -> None:
    assert gate(NOW, 1.0, NOW - 0.5, NOW - 1.0, True, 2) == Gate("track")


@pytest.mark.parametrize(
    ("odom", "path", "feasible", "points", "want"),
    [
        (None, NOW, True, 5, Gate("stop", "no odometry")),
        (NOW - 1.01, NOW, True, 5, Gate("stop", "odometry stale (> 1 s)")),
        (NOW + 1.01, NOW, True, 5, Gate("stop", "odometry stale (> 1 s)")),  # future stamp
        (NOW, None, True, 5, Gate("hold", "no local path")),
        (NOW, NOW - 1.01, True, 5, Gate("hold", "local path stale (> 1 s)")),
        (NOW, NOW, False, 5, Gate("hold", "local path infeasible")),
        (NOW, NOW, True, 0, Gate("hold", "local path empty")),
        (NOW, NOW, True, 1, Gate("hold", "hold point")),  # the explicit hold
        (NOW, NOW, False, 1, Gate("hold", "local path infeasible")),
        (NOW, NOW - 1.01, True, 1, Gate("hold", "local path stale (> 1 s)")),
        (NOW - 1.01, NOW, True, 1, Gate("stop", "odometry stale (> 1 s)")),
        (None, None, False, 0, Gate("stop", "no odometry")),  # odometry decides first
    ],
)
def test_what_is_missing_decides(odom, path, feasible, points, want) -> None:  # noqa: ANN001
    assert gate(NOW, 1.0, odom, path, feasible, points) == want


def test_staleness_edge_and_counter_names() -> None:
    assert not is_stale(NOW - 1.0, NOW, 1.0) and is_stale(NOW - 1.0001, NOW, 1.0)
    assert Gate("hold", "local path stale (> 1 s)").counter == "hold_local_path_stale"
    assert Gate("stop", "no odometry").counter == "stop_no_odometry"
    assert Gate("track").counter == ""
    assert Gate("hold", "hold point").counter == "hold_hold_point"
