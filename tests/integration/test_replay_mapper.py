"""Record the sensing stack, replay it into a fresh mapper, get the same map (issue 23).

Recording: real processes on a real router at time scale 2 (:data:`REC_SCALE`): the
simulator (no camera), the vehicle bridge, the sonar and the mapper on scenario ``sonar``
(the boat still at ENU (150, 400) facing north, a submerged rock 8 m ahead, only the sonar
sees it), plus the recorder (``asv run recorder -o DIR``, default settings, under the same
supervisor). The run lasts until the rock is on the live map and
:data:`AFTER_ROCK_S` clock seconds more; stopping the stack finishes the recorder's file.

Replay: a fresh router and a fresh mapper under another vehicle id, at time scale
:data:`REPLAY_SCALE` (the replay's clock runs that fast: the log's spacing is kept in clock
seconds, so the mapper sees what it saw, 2x faster in wall time); ``python -m
services.recorder.replay FILE --topics nav/odom sonar/** perception/**`` (not map/*, no
health) as a real client. The fresh mapper's grid at the recorded mapper's last grid time
(its stamp minus the replay's stamp shift, from the replay's summary line) is compared with
that last recorded grid.

Perception is left out: its segmentation costs more than a core at 2x on the 2-core test
machine; the mapper's camera input (``perception/waterline``) would be replayed the same
way (it is in ``--topics``; in this scenario nothing publishes it).

Tolerance (decay timing): the two mappers step at 10 clock-Hz with unrelated phases, and
every step decays the grid to its own ``now`` (0.1/s on the sonar layer); a ping lands in
one step or the next. The recorded step's counterpart is thus one of the fresh steps within
a step period (0.1 clock s) of it, and the better matching of them is compared. A cell near
the occupied threshold can still flip, so the occupied cells (13 here: the rock, dilated)
must overlap with IoU >= :data:`MIN_IOU` (two flipped cells pass; measured 1.0 in every
run so far, on a machine loaded 4-8 by a mission test beside), the rock's cells be
occupied in both, and the three classes (free / unknown / occupied) agree on >= 97 % of
the shared cells (measured 100 %).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np
from support.helpers import ROOT, free_port, wait_for

from common.bustools import wait_for_health
from common.messages import Health, OccupancyGrid
from common.supervisor import ProcessSpec, RunningStack, Stack, StackSection, stack_env
from services.recorder.mcapfile import info, iter_records
from sim.stack import SimStack

REC_SCALE = 2.0
REPLAY_SCALE = 2.0
AFTER_ROCK_S = 4.0  # clock s recorded after the rock reached the live map
ROCK = np.array([152.907, 408.587])
ROCK_R = 0.5
OCCUPIED = 166  # p >= 0.65: the mapper's obstacle level (as tests/integration/test_sensing_stack)
FREE = 96
MIN_IOU = 0.8
SERVICES = ("vehicle", "sonar", "mapper", "recorder")
REPLAYED = ("nav/odom", "sonar/**", "perception/**")


def cell_index(g: OccupancyGrid, x: float, y: float) -> tuple[int, int]:
    return int((y - g.origin_y) // g.resolution), int((x - g.origin_x) // g.resolution)


def value_near(g: OccupancyGrid, x: float, y: float, r_cells: int = 1) -> int:
    row, col = cell_index(g, x, y)
    return int(g.prob[row - r_cells : row + r_cells + 1, col - r_cells : col + r_cells + 1].max())


def rock_on(g: OccupancyGrid) -> bool:
    return value_near(g, *(ROCK - [0, ROCK_R])) >= OCCUPIED


def world_cells(g: OccupancyGrid, mask: np.ndarray) -> set[tuple[int, int]]:
    """(east, north) cell indices on the world lattice of the cells where ``mask`` holds
    (grid origins are whole cells: the grid rolls by cells)."""
    e0, n0 = round(g.origin_x / g.resolution), round(g.origin_y / g.resolution)
    rows, cols = np.nonzero(mask)
    return {(int(c) + e0, int(r) + n0) for r, c in zip(rows, cols, strict=True)}


def classes(g: OccupancyGrid) -> dict[tuple[int, int], int]:
    """World cell → 0 free, 1 unknown, 2 occupied."""
    cls = np.where(g.prob >= OCCUPIED, 2, np.where(g.prob < FREE, 0, 1))
    e0, n0 = round(g.origin_x / g.resolution), round(g.origin_y / g.resolution)
    return {(c + e0, r + n0): int(cls[r, c]) for r in range(g.height) for c in range(g.width)}


def record(out_dir: Path) -> tuple[Path, float]:
    """Run the recorded stack; the finished log and the wall seconds it took."""
    t0 = time.monotonic()
    args = {"recorder": ["-o", str(out_dir)]}
    with SimStack("sonar", services=SERVICES, time_scale=REC_SCALE, args=args) as st:
        bus = st.client()
        grids: list[OccupancyGrid] = []
        health: dict[str, Health] = {}
        bus.subscribe(OccupancyGrid.TOPIC, grids.append)
        bus.subscribe("health/*", lambda t, m: health.__setitem__(t, m), msg_type=Health)
        assert not wait_for_health(bus, ("sim", *SERVICES), 60.0), health
        assert wait_for(lambda: grids and rock_on(grids[-1]), 60.0), (
            f"rock not on the live map ({len(grids)} grids; health "
            f"{ {k: (v.status, v.message) for k, v in health.items()} })"
        )
        t_rock = grids[-1].stamp
        assert wait_for(lambda: grids[-1].stamp >= t_rock + AFTER_ROCK_S, 30.0)
        rec = health.get("health/recorder")
        assert rec is not None and rec.counters.get("written", 0) > 0, rec
    files = sorted(out_dir.glob("*.mcap"))
    assert len(files) == 1 and not list(out_dir.glob("*.part")), sorted(out_dir.iterdir())
    assert info(files[0]).finished
    return files[0], time.monotonic() - t0


def replay_into_fresh_mapper(log: Path, base: Path) -> tuple[list[OccupancyGrid], float, str]:
    """Replay ``log`` into a fresh mapper; its grids, the replay's stamp shift (s) and the
    replay's stderr."""
    fresh = Stack(
        stack=StackSection(
            vehicle="r" + uuid.uuid4().hex[:9],
            description="heron-sim",
            router=f"tcp/127.0.0.1:{free_port()}",
            time_scale=REPLAY_SCALE,
            backoff_s=0.3,
            stable_s=5.0,
        ),
        env={"OMP_NUM_THREADS": "1"},
        process=[ProcessSpec(name="mapper", run="mapper")],
        base=base,
    )
    with RunningStack(fresh) as rs:
        bus = rs.client()
        grids: list[OccupancyGrid] = []
        lock = threading.Lock()

        def on_grid(g: OccupancyGrid) -> None:
            with lock:
                grids.append(g)

        bus.subscribe(OccupancyGrid.TOPIC, on_grid, latest_only=False)
        assert not wait_for_health(bus, ("mapper",), 60.0), "the fresh mapper is silent"
        env = {k: v for k, v in os.environ.items() if not k.startswith("ASV_")}
        env.update(stack_env(fresh, rs.epoch), PYTHONPATH=str(ROOT))
        cmd = [sys.executable, "-m", "services.recorder.replay", str(log), "--topics",
               *REPLAYED, "--connect", rs.router, "--vehicle", rs.vehicle]  # fmt: skip
        r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, (r.returncode, r.stderr)
        m = re.search(r"stamps ([+-][0-9.]+) s", r.stderr)
        assert m, r.stderr
        shift = float(m.group(1))
        n = len(grids)
        assert wait_for(lambda: len(grids) >= n + 3, 10.0), "the fresh mapper stopped"
        with lock:
            return list(grids), shift, r.stderr


def test_a_replayed_recording_rebuilds_the_same_map_in_a_fresh_mapper() -> None:
    t_start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="asv-replay-") as tmp:
        log, rec_wall = record(Path(tmp) / "logs")
        fi = info(log)
        suffixes = {c.suffix for c in fi.channels.values()}
        assert {"nav/odom", "sonar/obstacles", "map/occupancy", "health/recorder"} <= suffixes
        recorded = [
            OccupancyGrid.decode(r.payload) for r in iter_records(log, keys=["asv/*/map/occupancy"])
        ]
        last = recorded[-1]
        assert rock_on(last)
        grids, shift, stderr = replay_into_fresh_mapper(log, Path(tmp))
    target = last.stamp + shift
    # The fresh mapper's steps have their own phase: the recorded step's counterpart is one
    # of the fresh steps within a step period (0.1 clock s) of it; the best one is compared.
    near = [g for g in grids if abs(g.stamp - target) <= 0.1]
    assert near, (target, [round(g.stamp - target, 3) for g in grids])
    a = world_cells(last, last.prob >= OCCUPIED)

    def iou(g: OccupancyGrid) -> float:
        b = world_cells(g, g.prob >= OCCUPIED)
        return len(a & b) / len(a | b) if a | b else 1.0

    fresh = max(near, key=iou)
    b = world_cells(fresh, fresh.prob >= OCCUPIED)
    ca, cb = classes(last), classes(fresh)
    shared = ca.keys() & cb.keys()
    agree = sum(ca[k] == cb[k] for k in shared) / len(shared)
    print(
        f"replay: recorded {rec_wall:.1f} s wall, {fi.messages} msgs, "
        f"{(fi.end_ns - fi.start_ns) / 1e9:.1f} clock s; {len(recorded)} recorded grids, "
        f"{len(grids)} fresh; fresh grids within 0.1 s: "
        f"{[(round(g.stamp - target, 3), round(iou(g), 3)) for g in near]} (offset, IoU); "
        f"occupied {len(a)} vs {len(b)}, IoU {iou(fresh):.3f}; classes agree {agree:.4f}; "
        f"test {time.monotonic() - t_start:.1f} s wall\n{stderr.strip()}"
    )
    assert rock_on(fresh), "the replayed mapper did not map the rock"
    assert len(a) > 0 and iou(fresh) >= MIN_IOU, (len(a), len(b), iou(fresh))
    assert agree >= 0.97, agree
