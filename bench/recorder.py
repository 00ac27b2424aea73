"""Recorder benchmark: how big the logs of a simulated mission are and what recording them
costs (issue 23; no arguments; JSON on stdout, logs on stderr; under 2 minutes).

What it runs
    The demo's mission (the quick lake under the bundled ``example`` scenario) by the whole
    stack as ``asv mission run`` starts it (:func:`sim.mission.mission_stack`: router,
    simulator with its stereo camera, vehicle, controller, perception, sonar, mapper,
    planner, executor, webui on free loopback ports) at ``ASV_BENCH_SCALE`` (default 2)
    clock s per wall s, plus the recorder with its default settings (everything under
    ``asv/<vehicle>/``, whole camera frames at 1 clock-Hz per camera, depth as metadata) as
    ``asv mission run --record`` adds it (``mission_stack(record_dir=...)``: ``asv run
    recorder -o DIR``, one more child of the same supervisor). Once every process
    reports health the boat is armed and started; the mission then runs for
    ``ASV_BENCH_CLOCK_S`` (default 120) clock seconds, or to its end, or until the bench's
    own wall budget (``ASV_BENCH_BUDGET_S``, 105 s from the bench's start, so that the
    whole run stays under 2 minutes) runs out. Then the stack stops (the recorder finishes
    its file on SIGTERM) and the finished files are read.

Output keys
    ``mb_per_min``: MB (1e6 bytes) of finished ``.mcap`` per minute of clock time the files
    cover (first to last log time; the recording starts with the stack, so the start-up
    is in it); ``mb_per_min_target`` (20: the issue's target with camera frames at 1 Hz;
    the paper's raw logs ~1000); ``recorder_cpu_fraction``: the recorder process's CPU s
    (``/proc``, threads included) per wall s over the mission window, a fraction of one
    core (target < 0.1), and ``recorder_cpu_fraction_lifetime`` over its whole life;
    ``dropped``: the recorder's ``dropped`` health counter (queue full) at its last health
    before the stop; ``recorder_counters``: its last health's counters (``received`` =
    samples it saw, ``written`` = messages written, metadata records included,
    ``throttled``, ``lost``, ``bytes``, ...); ``messages``: messages in the finished files;
    ``files``, ``unfinished`` (``.part`` files left: 0), ``topics`` (channels),
    ``file_bytes``, ``payload_bytes`` (uncompressed) and ``compression`` (their ratio),
    ``per_topic`` (top 10 keys by payload bytes: ``bytes``, ``messages``, ``share``),
    ``wall_s`` / ``clock_s`` (the mission window), ``log_clock_s`` (what the files cover),
    ``time_scale``, ``time_scale_achieved`` (clock s per wall s that the simulator's
    10 clock-Hz ``sim/truth`` timer delivered in the window: below ``time_scale`` when the
    machine does not keep up, as in :mod:`bench.mission`), ``cpu_cores`` (every process of
    the stack, per wall s, for context),
    ``completed``, ``phase``, ``cpu_count``, ``loadavg_1min`` (at the start).
"""

from __future__ import annotations

import collections
import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.mission import CpuMeter, cpu_seconds  # noqa: E402
from common.bustools import wait_for_health  # noqa: E402
from mission.demo import quick_policy  # noqa: E402
from services.recorder.mcapfile import info, iter_records  # noqa: E402
from sim.mission import SERVICES, MissionWatch, mission_stack, wait_until  # noqa: E402

log = logging.getLogger("bench.recorder")
SCALE = float(os.environ.get("ASV_BENCH_SCALE", "2"))
CLOCK_S = float(os.environ.get("ASV_BENCH_CLOCK_S", "120"))
BUDGET_S = float(os.environ.get("ASV_BENCH_BUDGET_S", "105"))
TARGET_MB_PER_MIN = 20.0
TRUTH_HZ = 10.0  # sim/node.py SimConfig.truth_hz


def read_logs(files: list[Path]) -> dict[str, Any]:
    """Messages, channels, clock span and payload bytes per key of finished log files."""
    nbytes: collections.Counter[str] = collections.Counter()
    count: collections.Counter[str] = collections.Counter()
    start, end, channels = None, None, set()
    for f in files:
        fi = info(f)
        channels |= set(fi.channels)
        if fi.start_ns is not None:
            start = fi.start_ns if start is None else min(start, fi.start_ns)
            end = fi.end_ns if end is None else max(end, fi.end_ns)
        for r in iter_records(f):
            nbytes[r.suffix] += len(r.payload)
            count[r.suffix] += 1
    span = (end - start) / 1e9 if start is not None and end is not None else 0.0
    return {"bytes": nbytes, "count": count, "channels": channels, "span_s": span}


def main() -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(message)s")
    t_bench = time.monotonic()
    load1 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="bench-recorder-") as tmp:
        policy = quick_policy(tmp)
        logs = Path(tmp) / "logs"
        st = mission_stack(policy, Path(tmp) / "state", "example", SCALE, record_dir=logs)
        log.info("starting the stack and the recorder at %gx", SCALE)
        names = (*SERVICES, "recorder")
        with st:
            bus = st.client()
            watch = MissionWatch(bus, names)
            silent = wait_for_health(bus, ("sim", *names), 90.0)
            if silent:
                raise SystemExit(f"bench/recorder.py: no health from {sorted(silent)}")
            watch.arm(wait_until)
            watch.start(wait_until)
            children = st.supervisor.children
            rec = next(c for c in children if c.spec.name == "recorder")
            meter = CpuMeter(children)
            n_truth0 = len(watch.truth)
            t0 = time.monotonic()
            t_end = min(t0 + CLOCK_S / SCALE, t_bench + BUDGET_S)
            while not watch.ended.wait(min(5.0, max(0.1, t_end - time.monotonic()))):
                log.info("%s", watch.progress(1, (time.monotonic() - t0) * SCALE))
                meter.sample()
                if time.monotonic() >= t_end:
                    break
            wall = time.monotonic() - t0
            n_truth = len(watch.truth) - n_truth0
            cpu = meter.totals()
            life_cpu = cpu_seconds(rec.pid)
            life_wall = time.monotonic() - rec.started_at
            h = watch.health.get("recorder")
            counters = dict(h.counters) if h is not None else {}
            s = watch.state()
            log.info("stopping the stack (the recorder finishes its file)")
        files = sorted(logs.glob("*.mcap"))
        parts = sorted(logs.glob("*.part"))
        file_bytes = sum(f.stat().st_size for f in files)
        got = read_logs(files)
    payload = sum(got["bytes"].values())
    span_min = got["span_s"] / 60.0
    top = got["bytes"].most_common(10)
    out = {
        "mb_per_min": round(file_bytes / 1e6 / span_min, 3) if span_min else None,
        "mb_per_min_target": TARGET_MB_PER_MIN,
        "recorder_cpu_fraction": round(cpu.get("recorder", 0.0) / wall, 4),
        "recorder_cpu_fraction_lifetime": round(life_cpu / life_wall, 4),
        "dropped": counters.get("dropped"),
        "recorder_counters": counters,
        "messages": sum(got["count"].values()),
        "files": len(files),
        "unfinished": len(parts),
        "topics": len(got["channels"]),
        "file_bytes": file_bytes,
        "payload_bytes": payload,
        "compression": round(payload / file_bytes, 2) if file_bytes else None,
        "per_topic": {
            k: {
                "bytes": n,
                "messages": got["count"][k],
                "share": round(n / payload, 3),
            }
            for k, n in top
        },
        "wall_s": round(wall, 1),
        "clock_s": round(wall * SCALE, 1),
        "log_clock_s": round(got["span_s"], 1),
        "time_scale": SCALE,
        "time_scale_achieved": round(n_truth / TRUTH_HZ / wall, 3),
        "cpu_cores": round(sum(cpu.values()) / wall, 3),
        "completed": bool(s is not None and s.phase == "done"),
        "phase": s.phase if s is not None else None,
        "bench_wall_s": round(time.monotonic() - t_bench, 1),
        "cpu_count": os.cpu_count(),
        "loadavg_1min": round(load1, 2),
    }
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
