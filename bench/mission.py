"""Mission benchmark: the whole onboard stack's CPU on the example lake's quick mission, so
the Atom/Jetson budget can be judged (no arguments; JSON on stdout, logs on stderr; under
2 minutes by default).

What it measures
    The demo's mission (``asv demo``: the quick lake, start → T4 → start, 590 m, under the
    bundled ``example`` scenario: rocks, wind, tree cover at the launch) run by the whole
    stack as ``asv mission run`` starts it (:func:`sim.mission.mission_stack`: router,
    simulator with its stereo camera, vehicle, controller, perception, sonar, mapper,
    planner, executor, webui, on free loopback ports) at ``ASV_BENCH_SCALE`` (default 2,
    the demo's) clock s per wall s. Once every process reports health, the boat is armed,
    put in MANUAL and started; from then on, for ``ASV_BENCH_WINDOW_S`` wall s (default
    75) or to the mission's end with ``ASV_BENCH_FULL=1``, each process's CPU time is
    read from ``/proc/<pid>/stat`` (utime + stime, its threads included; a process the
    supervisor restarted meanwhile counts from its new start).

Output keys
    ``wall_s`` (the measured window), ``clock_s`` (mission clock time in it),
    ``time_scale`` (set), ``time_scale_achieved`` (clock seconds per wall second that the
    simulator's 10 clock-Hz ``sim/truth`` timer actually delivered: below ``time_scale``
    when the machine does not keep up), ``cpu_cores`` (CPU s per wall s of every process of
    the stack), ``cpu_fraction`` (``cpu_cores`` over this machine's cores),
    ``cpu_cores_at_1x`` (``cpu_cores / time_scale``: what the boat's real-time run would
    take, roughly, rendering included), ``per_service`` (name → ``cores``, ``cores_at_1x``,
    ``loop_hz`` from its last health, ``restarts``), ``onboard_cores_at_1x`` (without the
    simulator and router: the Atom + Jetson processes), ``completed`` (the executor done in
    the window), ``phase``, ``targets_sampled``, ``distance_m``, ``cpu_count``,
    ``loadavg_1min`` (at the start).
"""

from __future__ import annotations

import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common.bustools import wait_for_health  # noqa: E402
from common.messages import SimTruth  # noqa: E402
from mission.demo import quick_policy  # noqa: E402
from sim.mission import SERVICES, MissionWatch, mission_stack, wait_until  # noqa: E402

log = logging.getLogger("bench.mission")
SCALE = float(os.environ.get("ASV_BENCH_SCALE", "2"))
WINDOW_S = float(os.environ.get("ASV_BENCH_WINDOW_S", "75"))
FULL = os.environ.get("ASV_BENCH_FULL", "") == "1"
TICK = os.sysconf("SC_CLK_TCK")
TRUTH_HZ = 10.0  # sim/node.py SimConfig.truth_hz


def cpu_seconds(pid: int | None) -> float:
    """utime + stime of ``pid`` (s); 0 when it is gone."""
    if pid is None:
        return 0.0
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICK  # fields 14, 15 of stat(5)


class CpuMeter:
    """CPU seconds per supervised process over a window, across restarts (a process's
    last reading before it died counts; a new one counts from 0)."""

    def __init__(self, children: list[Any]) -> None:
        self.children = children
        # name -> [pid, CPU s at the window's start (or 0 for a restart), latest reading]
        self.proc = {c.spec.name: [c.pid, cpu_seconds(c.pid), 0.0] for c in children}
        for v in self.proc.values():
            v[2] = v[1]
        self.done = dict.fromkeys(self.proc, 0.0)

    def sample(self) -> None:
        for c in self.children:
            v = self.proc[c.spec.name]
            if c.pid != v[0]:
                self.done[c.spec.name] += v[2] - v[1]
                v[:] = [c.pid, 0.0, cpu_seconds(c.pid)]
            else:
                v[2] = max(v[2], cpu_seconds(c.pid))

    def totals(self) -> dict[str, float]:
        self.sample()
        return {k: self.done[k] + v[2] - v[1] for k, v in self.proc.items()}


def main() -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
    load1 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-mission-") as tmp:
        policy = quick_policy(tmp)
        state = Path(tmp) / "state"
        log.info("starting the stack at %gx (logs: the supervisor's, on stderr)", SCALE)
        with mission_stack(policy, state, "example", SCALE, SERVICES) as st:
            bus = st.client()
            watch = MissionWatch(bus, SERVICES)
            silent = wait_for_health(bus, ("sim", *SERVICES), 120.0)
            if silent:
                raise SystemExit(f"bench/mission.py: no health from {sorted(silent)}")
            watch.arm(wait_until)
            watch.start(wait_until)
            truths = _Counter(bus)
            meter = CpuMeter(st.supervisor.children)
            t0, n0 = time.monotonic(), truths.n
            limit = 3600.0 if FULL else WINDOW_S
            while not watch.ended.wait(5.0):
                log.info("%s", watch.progress(1, (time.monotonic() - t0) * SCALE))
                meter.sample()
                if time.monotonic() - t0 >= limit:
                    break
            wall = time.monotonic() - t0
            cpu = meter.totals()
            n_truth = truths.n - n0
            health = dict(watch.health)
            restarts = {c.spec.name: c.restarts for c in st.supervisor.children}
            s = watch.state()
    total = sum(cpu.values())
    onboard = sum(v for k, v in cpu.items() if k not in ("sim", "router"))
    dist = health["executor"].counters.get("distance_m") if "executor" in health else None
    out = {
        "wall_s": round(wall, 1),
        "clock_s": round(wall * SCALE, 1),
        "time_scale": SCALE,
        "time_scale_achieved": round(n_truth / TRUTH_HZ / wall, 3),
        "cpu_cores": round(total / wall, 3),
        "cpu_fraction": round(total / wall / (os.cpu_count() or 1), 3),
        "cpu_cores_at_1x": round(total / wall / SCALE, 3),
        "onboard_cores_at_1x": round(onboard / wall / SCALE, 3),
        "per_service": {
            k: {
                "cores": round(v / wall, 3),
                "cores_at_1x": round(v / wall / SCALE, 3),
                "loop_hz": round(health[k].loop_hz, 2) if k in health else None,
                "restarts": restarts.get(k, 0),
            }
            for k, v in sorted(cpu.items(), key=lambda kv: -kv[1])
        },
        "completed": bool(s is not None and s.phase == "done"),
        "phase": s.phase if s is not None else None,
        "targets_sampled": list(s.visited) if s is not None else [],
        "distance_m": dist,
        "window": "to the end" if FULL else f"{WINDOW_S:g} wall s",
        "cpu_count": os.cpu_count(),
        "loadavg_1min": round(load1, 2),
    }
    print(json.dumps(out, indent=1))
    return 0


class _Counter:
    """Counts ``sim/truth`` arrivals."""

    def __init__(self, bus: Any) -> None:
        self.n = 0
        bus.subscribe(SimTruth.TOPIC, self._on, latest_only=False)

    def _on(self, _m: SimTruth) -> None:
        self.n += 1


if __name__ == "__main__":
    raise SystemExit(main())
