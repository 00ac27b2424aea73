"""Record a few seconds of a simulated mission's bus traffic as a test fixture.

    .venv/bin/python tests/support/record_bus.py -o tests/support/data/mission-recording.msgpack

Runs the ``mission-open`` scenario (sim, vehicle, controller, planner, executor, sonar,
mapper, without the camera) on free loopback ports, arms, starts the example lake's
policy and records every sample under ``asv/<vehicle>/`` for ``--seconds`` wall seconds
(after the start), undecoded, the big topics thinned (:data:`THIN`): a msgpack map
``{vehicle, seconds, samples: [[t, suffix, payload], ...]}`` with ``t`` the receive time
(s since the recording began). The
dashboard store's replay test (tests/services/webui/test_store_replay.py) feeds it back.
This is how the committed fixture was made; nothing runs it in the suite.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import msgpack

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from common.bustools import wait_for_health  # noqa: E402
from common.fileio import atomic_write_bytes, atomic_write_json  # noqa: E402
from common.messages import ExecutorCommand, VehicleCommand  # noqa: E402
from mission.graph import MissionGraph  # noqa: E402
from mission.pcctp import solve  # noqa: E402
from mission.policy import policy_document  # noqa: E402
from sim.stack import SimStack  # noqa: E402

SERVICES = ("vehicle", "controller", "planner", "executor", "sonar", "mapper")


def until(pred, timeout: float) -> bool:  # noqa: ANN001
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.5)
    return False


THIN = {"sonar/scan": (5, 0), "map/occupancy": (0, 15), "planner/local_path": (0, 15)}
"""Big topics thinned to keep the fixture small: (keep the first N, then every K-th)."""


def thin(samples: list[list]) -> list[list]:
    """The samples without most of the big ones (see :data:`THIN`), order kept."""
    seen: dict[str, int] = {}
    out = []
    for s in samples:
        rule = THIN.get(s[1])
        n = seen[s[1]] = seen.get(s[1], 0) + 1
        if rule is None or n <= rule[0] or (rule[1] and n % rule[1] == 1):
            out.append(s)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", type=Path, required=True)
    ap.add_argument("--seconds", type=float, default=20.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        g = MissionGraph.load(ROOT / "mission/examples/lake/lake.graph.json")
        policy = Path(d) / "lake.policy.json"
        atomic_write_json(policy, policy_document(g, solve(g)))
        st_args = {"executor": ["--policy", str(policy), "--state-dir", f"{d}/state"]}
        with SimStack("mission-open", services=SERVICES, args=st_args) as st:
            bus = st.client()
            silent = wait_for_health(bus, ("sim", *SERVICES), 60.0)
            assert not silent, silent
            assert until(lambda: bus.query("vehicle/command", VehicleCommand(op="arm")).ok, 60)
            manual = lambda: VehicleCommand(op="mode", mode="MANUAL")  # noqa: E731 (fresh stamps)
            assert until(lambda: bus.query("vehicle/command", manual()).ok, 20)
            samples: list[list] = []
            lock = threading.Lock()
            t0 = time.monotonic()

            def on(suffix: str, payload: bytes) -> None:
                with lock:
                    samples.append([round(time.monotonic() - t0, 4), suffix, payload])

            bus.subscribe_raw("**", on)
            assert until(lambda: bus.query("executor/command", ExecutorCommand(op="start")).ok, 60)
            time.sleep(args.seconds)
            with lock:
                kept = thin(samples)
                data = {"vehicle": st.vehicle, "seconds": args.seconds, "samples": kept}
    atomic_write_bytes(args.out, msgpack.packb(data, use_bin_type=True))
    print(f"{len(data['samples'])} samples, {args.out.stat().st_size} bytes -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
