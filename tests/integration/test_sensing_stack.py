"""The sensing chain as real processes on a real router: simulator (camera, Ping360,
Ping1D, MAVLink) → vehicle bridge (nav/odom), perception (waterline), sonar (obstacles,
depth) → mapper → map/occupancy.

Scenario ``sonar``: the boat still at ENU (150, 400) facing north in open water, a
submerged rock (radius 0.5 m) centred at (152.907, 408.587), 8 m from the Ping360 head.
The camera cannot see it (its top is 0.3 m under water), so only the sonar can put it on
the map; the water ahead is seen free by both sensors.

Scenario ``shore``: the boat still about 17 m from the shore and facing it; only the
camera (rendered frames → the learnt segmentation → waterline → projection) sees it. The
map is compared with the simulator's true land mask.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt
from support.helpers import ROOT, wait_for

from common.messages import Health, OccupancyGrid, Waterline
from sim.scenario import load_scenario
from sim.stack import SimStack
from sim.world import build_world

ROCK = np.array([152.907, 408.587])
ROCK_R = 0.5
OCCUPIED = 166  # p >= 0.65 (DESIGN: 0 free .. 255 occupied), the mapper's obstacle level
FREE = 96  # p < 0.375: seen free (the camera alone, at its clamp, gives p = 0.27)


def _cell(g: OccupancyGrid, x: float, y: float) -> tuple[int, int]:
    return int((y - g.origin_y) // g.resolution), int((x - g.origin_x) // g.resolution)


def _value_near(g: OccupancyGrid, x: float, y: float, r_cells: int = 1) -> int:
    """Largest cell value within r_cells of the cell holding (x, y)."""
    row, col = _cell(g, x, y)
    return int(g.prob[row - r_cells : row + r_cells + 1, col - r_cells : col + r_cells + 1].max())


def test_submerged_rock_reaches_the_map_through_sonar_and_open_water_is_free() -> None:
    services = ("vehicle", "perception", "sonar", "mapper")
    with SimStack("sonar", services=services, time_scale=1.0, camera=True) as st:
        bus = st.client()
        grids: list[OccupancyGrid] = []
        health: dict[str, Health] = {}
        bus.subscribe(OccupancyGrid.TOPIC, grids.append)
        for s in services:
            bus.subscribe(f"health/{s}", lambda m, s=s: health.__setitem__(s, m), msg_type=Health)

        def rock_on_map() -> bool:
            return bool(grids) and _value_near(grids[-1], *(ROCK - [0, ROCK_R])) >= OCCUPIED

        assert wait_for(rock_on_map, 90.0), (
            f"rock not on the map ({len(grids)} grids; health "
            f"{ {k: (v.status, v.message) for k, v in health.items()} })"
        )
        assert wait_for(lambda: health.get("perception") and health["perception"].counters, 20.0)
        g = grids[-1]
    # Grid geometry: 40 m at 0.5 m, around the boat.
    assert (g.width, g.height, g.resolution) == (80, 80, 0.5)
    assert g.origin_x <= 150.0 <= g.origin_x + 40.0 and g.origin_y <= 400.0 <= g.origin_y + 40.0
    # Ahead of the bow, clear of the rock, inside both sensors' view: free.
    for x, y in ((150.0, 406.0), (149.0, 412.0), (147.0, 408.0)):
        row, col = _cell(g, x, y)
        assert g.prob[row, col] < FREE, ((x, y), int(g.prob[row, col]))
    # Behind the boat neither sensor looks: unknown.
    row, col = _cell(g, 150.0, 388.0)
    assert g.prob[row, col] == OccupancyGrid.UNKNOWN
    # Occupied cells are only around the rock (within the dilation radius, <= 2 m).
    rows, cols = np.nonzero(g.prob >= OCCUPIED)
    xs = g.origin_x + (cols + 0.5) * g.resolution
    ys = g.origin_y + (rows + 0.5) * g.resolution
    assert len(xs) > 0
    assert np.hypot(xs - ROCK[0], ys - ROCK[1]).max() < ROCK_R + 2.0 + 2 * g.resolution


def _cell_centres(g: OccupancyGrid) -> tuple[np.ndarray, np.ndarray]:
    return np.meshgrid(
        g.origin_x + (np.arange(g.width) + 0.5) * g.resolution,
        g.origin_y + (np.arange(g.height) + 0.5) * g.resolution,
    )


def test_the_shore_seen_by_the_camera_lands_on_the_true_shore() -> None:
    scenario = ROOT / "sim" / "scenarios" / "shore.toml"
    world = build_world(load_scenario(scenario))
    with SimStack("shore", services=("vehicle", "perception", "mapper"), camera=True) as st:
        bus = st.client()
        grids: list[OccupancyGrid] = []
        lines: list[Waterline] = []
        bus.subscribe(OccupancyGrid.TOPIC, grids.append)
        bus.subscribe(Waterline.TOPIC, lines.append, latest_only=False)

        def shore_mapped() -> bool:
            return bool(grids) and int((grids[-1].prob >= OCCUPIED).sum()) >= 150

        assert wait_for(shore_mapped, 60.0), f"{len(grids)} grids, too few occupied cells"
        n = len(lines)  # a few more frames (waterlines) into the grid
        assert wait_for(lambda: len(lines) >= n + 20, 60.0), "perception stopped publishing"
        m = len(grids)
        assert wait_for(lambda: len(grids) >= m + 2, 30.0), "the mapper stopped publishing"
        g = grids[-1]
    x, y = _cell_centres(g)
    water = world.is_water(x.ravel(), y.ravel()).reshape(x.shape)
    to_land = distance_transform_edt(water) * g.resolution  # m from each cell to true land
    occupied, free = g.prob >= OCCUPIED, g.prob < FREE
    d = to_land[occupied]
    print(
        f"shore: {occupied.sum()} occupied cells, distance to land p50 "
        f"{np.percentile(d, 50):.2f} p90 {np.percentile(d, 90):.2f} m; {free.sum()} free"
    )
    # Obstacle cells hug the true shore: stereo depth at 17 m has sigma ~1 m, plus the
    # 3x3 hit block and the 0.5 m dilation.
    assert np.percentile(d, 50) <= 1.0 and np.percentile(d, 90) <= 3.0
    # Nothing the camera called free is land, and there is free water in front.
    assert free.sum() > 300 and not np.any(free & ~water)


def test_the_camera_service_from_a_recording_puts_the_shore_on_the_true_shore(
    tmp_path,  # noqa: ANN001
) -> None:
    # The same still boat as above, but the frames come from a side-by-side video
    # rendered at its pose, through the camera service (SGBM depth, not the renderer's):
    # camera → perception → mapper, with the vehicle bridge's odometry from the simulator.
    # The recording bobs as a moored boat does (+-5 cm, +-0.5 deg about the pose the
    # simulator holds still): identical frames would freeze SGBM's errors into every
    # frame, which no real camera does.
    from sim.camera import StereoCamera
    from sim.stereo_video import write_stereo

    scenario = load_scenario(ROOT / "sim" / "scenarios" / "shore.toml")
    world = build_world(scenario)
    b = scenario.boat
    pose = (b.x, b.y, np.radians(b.yaw_deg))
    video = tmp_path / "shore.mkv"
    rng = np.random.default_rng(4)
    jitter = rng.uniform(-1, 1, (20, 3)) * [0.05, 0.05, np.radians(0.5)]
    write_stereo(StereoCamera(world), [tuple(pose + j) for j in jitter], video, progress=False)
    services = ("vehicle", "camera", "perception", "mapper")
    args = {"camera": ["--source", str(video), "--loop"]}
    with SimStack("shore", services=services, camera=False, args=args) as st:
        bus = st.client()
        grids: list[OccupancyGrid] = []
        lines: list[Waterline] = []
        health: dict[str, Health] = {}
        bus.subscribe(OccupancyGrid.TOPIC, grids.append)
        bus.subscribe(Waterline.TOPIC, lines.append, latest_only=False)
        bus.subscribe("health/camera", lambda m: health.__setitem__("camera", m), msg_type=Health)

        def shore_mapped() -> bool:
            return bool(grids) and int((grids[-1].prob >= OCCUPIED).sum()) >= 150

        assert wait_for(shore_mapped, 90.0), (
            f"{len(grids)} grids, too few occupied cells; camera health "
            f"{health.get('camera') and (health['camera'].status, health['camera'].message)}"
        )
        n = len(lines)
        assert wait_for(lambda: len(lines) >= n + 20, 60.0), "perception stopped publishing"
        m = len(grids)
        assert wait_for(lambda: len(grids) >= m + 2, 30.0), "the mapper stopped publishing"
        g = grids[-1]
        cam = health.get("camera")
    assert cam is not None and cam.counters.get("frames", 0) > 20
    x, y = _cell_centres(g)
    water = world.is_water(x.ravel(), y.ravel()).reshape(x.shape)
    to_land = distance_transform_edt(water) * g.resolution
    occupied, free = g.prob >= OCCUPIED, g.prob < FREE
    d = to_land[occupied]
    print(
        f"shore via the camera service: {occupied.sum()} occupied cells, distance to land p50 "
        f"{np.percentile(d, 50):.2f} p90 {np.percentile(d, 90):.2f} m; {free.sum()} free; "
        f"camera {cam.counters.get('frames')} frames, depth {cam.counters.get('depth_ms')} ms"
    )
    # The figure: p50 <= 1 m (measured 0.5). SGBM's errors are spatially
    # correlated, so its tail is longer than the renderer's per-pixel depth noise gives
    # (p90 3.2 m against 1.8 m above): the p90 bound guards that tail from growing.
    assert np.percentile(d, 50) <= 1.0 and np.percentile(d, 90) <= 4.5
    assert free.sum() > 300 and not np.any(free & ~water)
