"""``asv map snapshot``: a PNG from a live memory bus (in-process) and through a real router
(the ``asv`` command as a subprocess), and a clear error when no grid comes."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
from PIL import Image
from support.helpers import run_asv

from common import clock
from common.bus import Bus
from common.messages import GlobalPath, LocalPath, Odom, SonarObstacles
from services.mapper import cli
from services.mapper.node import MapperNode


class Live:
    """A running mapper node plus a thread publishing odometry, sonar pings and paths."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.node = MapperNode(bus)
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._feed, daemon=True)
        self.node.start()
        self._th.start()

    def _feed(self) -> None:
        path = np.array([[0.0, 0.0], [10.0, 5.0], [20.0, 5.0]])
        local = np.array([[0.0, 0.0], [4.0, 1.0], [8.0, 3.0]])
        k = 0
        while not self._stop.is_set():
            t = clock.now()
            self.bus.publish(
                "nav/odom",
                Odom(
                    lat=0, lon=0, x=1.0, y=-2.0, yaw=0.5, v=0, omega=0, fix_ok=True, hdop=1, stamp=t
                ),
            )
            self.bus.publish(
                SonarObstacles.TOPIC,
                SonarObstacles(
                    points=np.array([[6.0, 2.0]], np.float32),
                    clear_angles=np.array([-0.3], np.float32),
                    clear_range_m=15.0,
                    stamp=t,
                ),
            )
            if k % 5 == 0:
                gp = GlobalPath(
                    action_id="a1",
                    points=path,
                    speed_hint=0.8,
                    goal_tolerance_m=1.0,
                    edge_id=-1,
                    stamp=t,
                )
                self.bus.publish(GlobalPath.TOPIC, gp)
                self.bus.publish(
                    LocalPath.TOPIC, LocalPath(points=local, feasible=True, cost=9.0, stamp=t)
                )
            k += 1
            self._stop.wait(0.05)  # 20 Hz input pacing (not a synchronisation)

    def close(self) -> None:
        self._stop.set()
        self._th.join(timeout=2)
        self.node.stop()


@pytest.fixture
def live_memory(memory_bus: Bus) -> Iterator[Live]:
    lv = Live(memory_bus)
    yield lv
    lv.close()


def _check_png(path) -> np.ndarray:  # noqa: ANN001
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    assert img.shape[0] > 300 and img.shape[1] > 300
    return img


def test_snapshot_from_live_memory_bus(live_memory: Live, tmp_path) -> None:  # noqa: ANN001
    out = tmp_path / "sub" / "map.png"
    snap = cli.snapshot(live_memory.bus, out, timeout=5.0, settle=3.0)
    assert snap.odom is not None and snap.global_path is not None
    assert snap.local_path is not None
    assert (snap.grid.width, snap.grid.height) == (80, 80)
    img = _check_png(out)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert np.any((r > 200) & (g < 60) & (b < 60))  # the boat (red)
    assert np.any((r < 20) & (g < 20) & (b < 20))  # an occupied cell (black)
    text = cli.summary(snap, out)
    assert "global path 3 pts" in text and "local path 3 pts" in text


def test_snapshot_npz_loads_in_the_planner(live_memory: Live, tmp_path) -> None:  # noqa: ANN001
    from services.planner.files import load_grid_npz

    out, npz = tmp_path / "map.png", tmp_path / "grids" / "grid.npz"
    snap = cli.snapshot(live_memory.bus, out, timeout=5.0, settle=0.5, npz=npz)
    _check_png(out)
    assert [p.name for p in npz.parent.iterdir()] == ["grid.npz"]  # atomic: no temp left
    back = load_grid_npz(npz)
    g = snap.grid
    assert (back.origin_x, back.origin_y, back.resolution) == (
        g.origin_x,
        g.origin_y,
        g.resolution,
    )
    assert back.prob.dtype == np.uint8 and back.prob.shape == (g.height, g.width)
    np.testing.assert_array_equal(back.prob, g.prob)
    assert np.any(back.prob == 255) or np.any(back.prob > 128)  # it carries the obstacle
    assert cli.summary(snap, out, npz).startswith(f"wrote {out} and {npz}: ")
    assert cli._parser().parse_args(["snapshot", "--npz", str(npz)]).npz == npz


def test_collect_times_out_without_grid(memory_bus: Bus) -> None:
    t0 = time.monotonic()
    with pytest.raises(cli.NoGrid, match="no map/occupancy"):
        cli.collect(memory_bus, timeout=0.3)
    assert time.monotonic() - t0 < 2.0


def test_asv_map_snapshot_through_router(
    router: str, vehicle: str, client_bus: Bus, tmp_path
) -> None:  # noqa: ANN001, E501
    out = tmp_path / "none.png"
    res = run_asv(
        "map", "snapshot", "--connect", router, "--vehicle", vehicle, "-o", str(out),
        "--timeout", "1",
    )  # fmt: skip
    assert res.returncode == 1 and "no map/occupancy" in res.stderr and not out.exists()
    lv = Live(client_bus)
    try:
        out = tmp_path / "map.png"
        res = run_asv(
            "map", "snapshot", "--connect", router, "--vehicle", vehicle, "-o", str(out),
            "--timeout", "15", "--settle", "3",
        )  # fmt: skip
        assert res.returncode == 0, res.stderr
        assert f"wrote {out}" in res.stdout and "boat" in res.stdout
        _check_png(out)
    finally:
        lv.close()
    assert run_asv("map").returncode == 2
