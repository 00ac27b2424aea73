"""How much of the true rocks the onboard map held during a recorded mission, and what a
change to the sonar filter or the mapper would have made of the same inputs (pure but for
reading the log; ``asv campaign mapcheck``).

Input: a campaign mission folder run with ``--record`` (its ``scenario.toml`` and the MCAP
under ``run/log/``). The recorded ``nav/odom``, ``perception/waterline``,
``sonar/obstacles`` and ``sonar/depth`` are handed to a fresh mapper node
(:class:`services.mapper.node.MapperNode`, through :meth:`~.MapperNode.feed`, never the
bus) whose :meth:`~.MapperNode.step` runs at the recorded grids' stamps, so it sees what the
recorded one saw; the planner's obstacle memory (:class:`services.planner.memory.
ObstacleMemory`) is laid over each grid, as the planner does. With ``rescan``, the
``sonar/obstacles`` are made again from the recorded raw pings (``sonar/scan``) by the
sonar's own filter (:class:`services.sonar.pipeline.Scanner`, motion-compensated with the
sonar's dead reckoning from ``nav/odom``) under the given sonar settings.

Figures (each grid with the boat's true pose known; the true rocks are put into the
boat's own odometry frame — the truth moved by the odometry's error at that step — since
the map is built in that frame):

- ``submerged_surface_mapped``: of the points (5 cm apart) of the submerged rocks' true
  outlines within ``near_m`` (4 m) of the boat, the fraction in occupied cells;
- ``unmapped_close_steps``: grids in which such an unmapped point lay within ``close_m``
  (1 m; the Heron's hull corner is 0.81 m from its centre) of the boat;
- ``openings_passable``: for every pair of rocks whose surfaces are ``opening_min_m`` (2 m:
  twice the hull's corner, so the boat fits) to ``opening_m`` (6 m) apart, with the
  opening's middle within ``opening_near_m`` (10 m) of the boat, the widest free half-width
  along the line between the surfaces (the distance from occupied cells); the fraction of
  (grid, opening) pairs where it reaches ``passable_m`` (1.18 m: the Heron's 1.0 m
  clearance plus the planner's 0.18 m conservatism), and its median
  (``opening_half_width_m``).

Source: this project's campaign (issue 25): the rock-garden failures were rocks the map
did not hold, or openings the map closed; docs/architecture.md, "Autonomy campaign".
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import distance_transform_edt

from common import messages as M
from common.bus import Bus
from common.config import ConfigError
from common.geo import body_to_enu, enu_to_body
from common.schema import Message
from services.mapper.node import MapperConfig, MapperNode
from services.planner.collision import Grid
from services.planner.memory import ObstacleMemory
from services.sonar.angles import boat_rad_to_grad
from services.sonar.motion import DeadReckoning
from services.sonar.node import SonarConfig
from services.sonar.pipeline import Scanner

TOPICS: dict[str, type[Message]] = {
    M.Odom.TOPIC: M.Odom,
    M.Waterline.TOPIC: M.Waterline,
    M.SonarObstacles.TOPIC: M.SonarObstacles,
    M.SonarScan.TOPIC: M.SonarScan,
    M.SonarDepth.TOPIC: M.SonarDepth,
    M.OccupancyGrid.TOPIC: M.OccupancyGrid,
    M.SimTruth.TOPIC: M.SimTruth,
}
"""What is read from the log."""

Record = tuple[float, str, Any]
"""(log time s, topic suffix, decoded message)."""


class MapcheckError(ValueError):
    """A mission folder that cannot be checked (the message says why)."""


@dataclass(frozen=True)
class Rock:
    """A true rock: centre ENU (m), radius (m), top (m, < 0 under water)."""

    x: float
    y: float
    radius_m: float
    top_m: float


@dataclass
class CheckParams:
    """What counts (module docstring; lengths m, memory s, level 0-255)."""

    near_m: float = 4.0
    close_m: float = 1.0
    opening_min_m: float = 2.0
    opening_m: float = 6.0
    opening_near_m: float = 10.0
    passable_m: float = 1.18
    memory_s: float = 30.0
    occupied_level: int = 166
    outline_step_m: float = 0.05


def read_log(mcap: str | Path) -> list[Record]:
    """The log's records of :data:`TOPICS`, decoded, in log-time order (a record that does
    not decode is skipped)."""
    from services.recorder.mcapfile import iter_records

    out: list[Record] = []
    for r in iter_records(mcap, keys=[f"**/{t}" for t in TOPICS]):
        cls = TOPICS.get(r.suffix)
        if cls is None:
            continue
        try:
            out.append((r.log_time_ns / 1e9, r.suffix, cls.decode(r.payload)))
        except Exception:  # noqa: BLE001 - a bad record is skipped, as the services drop it
            continue
    out.sort(key=lambda x: x[0])
    return out


def rescan(
    records: Iterable[Record], sonar: SonarConfig, mount: tuple[float, float]
) -> list[Record]:
    """The records with every ``sonar/obstacles`` made again from the ``sonar/scan`` pings
    by the sonar's filter under ``sonar`` (its ``persistence`` and ``detect``); ``mount``:
    the Ping360's boat FLU (forward, left) m."""
    scanner = Scanner([0], sonar.range_m, mount, sonar.persistence, sonar.detect)
    motion = DeadReckoning(sonar.odom_max_age_s)
    out: list[Record] = []
    for t, topic, m in records:
        if topic == M.SonarObstacles.TOPIC:
            continue
        out.append((t, topic, m))
        if topic == M.Odom.TOPIC:
            motion.update(m.stamp, m.yaw, m.v, m.omega)
        elif topic == M.SonarScan.TOPIC:
            scanner.range_m = float(m.range_m)
            angle = int(round(float(boat_rad_to_grad(m.angle)))) % 400
            res = scanner.process(
                np.asarray(m.intensities), angle, m.stamp, motion.pose_at(m.stamp)
            )
            out.append((t, M.SonarObstacles.TOPIC, res.obstacles))
    return out


@dataclass
class Step:
    """One replayed grid: its clock stamp, the grid with the planner's memory over it, the
    boat's odometry pose (x, y, yaw) and true pose (None before any truth)."""

    stamp: float
    grid: Grid
    odom: tuple[float, float, float]
    truth: tuple[float, float, float] | None


def replay(
    records: Sequence[Record], mapper: MapperConfig, memory_s: float, level: int
) -> Iterator[Step]:
    """Feed a fresh mapper node the records' inputs and step it at every recorded grid's
    stamp (module docstring)."""
    node = MapperNode(Bus.memory(f"mapcheck-{uuid.uuid4().hex[:8]}"), mapper)  # isolated
    memory = ObstacleMemory(memory_s, level)
    truth: tuple[float, float, float] | None = None
    odom: tuple[float, float, float] | None = None
    try:
        for _, topic, m in records:
            if topic == M.SimTruth.TOPIC:
                truth = (m.x, m.y, m.yaw)
            elif topic == M.OccupancyGrid.TOPIC:
                g = node.step(m.stamp)
                if g is None or odom is None:
                    continue
                grid = Grid.from_message(g)
                memory.update(grid, m.stamp)
                yield Step(m.stamp, memory.overlay(grid), odom, truth)
            elif topic in node.inputs:
                if topic == M.Odom.TOPIC:
                    odom = (m.x, m.y, m.yaw)
                node.feed(topic, m)
    finally:
        node.stop()
        node.bus.close()


def to_odom_frame(
    xy: np.ndarray, truth: tuple[float, float, float], odom: tuple[float, float, float]
) -> np.ndarray:
    """True ENU points (n×2 m) where the boat's odometry frame puts them: in the boat frame
    of the true pose, then out of the boat frame of the odometry pose."""
    return body_to_enu(enu_to_body(xy, *truth), *odom)


def _cells(g: Grid, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    h, w = g.prob.shape
    c = np.floor((xy[:, 0] - g.origin_x) / g.resolution).astype(np.int64)
    r = np.floor((xy[:, 1] - g.origin_y) / g.resolution).astype(np.int64)
    inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    return np.clip(r, 0, h - 1), np.clip(c, 0, w - 1), inside


def outline(rocks: Sequence[Rock], step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points (n×2 ENU m) of the rocks' true outlines ``step_m`` apart, and which of them
    belong to submerged rocks."""
    pts, sub = [], []
    for r in rocks:
        n = max(8, int(math.ceil(2 * math.pi * r.radius_m / step_m)))
        a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        pts.append(np.column_stack((r.x + r.radius_m * np.cos(a), r.y + r.radius_m * np.sin(a))))
        sub.append(np.full(n, r.top_m < 0))
    if not pts:
        return np.zeros((0, 2)), np.zeros(0, bool)
    return np.vstack(pts), np.concatenate(sub)


def openings(
    rocks: Sequence[Rock], min_gap_m: float, max_gap_m: float
) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (start, end) ENU points of the line between the surfaces of every pair of rocks
    ``min_gap_m`` to ``max_gap_m`` apart (surface to surface, along the line of centres)."""
    out = []
    for i, a in enumerate(rocks):
        for b in rocks[i + 1 :]:
            d = math.hypot(b.x - a.x, b.y - a.y)
            gap = d - a.radius_m - b.radius_m
            if d <= 0 or not min_gap_m <= gap <= max_gap_m:
                continue
            u = np.array([b.x - a.x, b.y - a.y]) / d
            out.append(
                (np.array([a.x, a.y]) + a.radius_m * u, np.array([b.x, b.y]) - b.radius_m * u)
            )
    return out


def check(
    steps: Iterable[Step], rocks: Sequence[Rock], p: CheckParams | None = None
) -> dict[str, Any]:
    """The module docstring's figures over the replayed grids."""
    p = p or CheckParams()
    pts, sub = outline(rocks, p.outline_step_m)
    gaps = openings(rocks, p.opening_min_m, p.opening_m)
    n_steps = seen = mapped = close = 0
    widths: list[float] = []
    for st in steps:
        if st.truth is None:
            continue
        n_steps += 1
        occ = st.grid.prob >= p.occupied_level
        bx, by = st.truth[0], st.truth[1]
        near = sub & (np.hypot(pts[:, 0] - bx, pts[:, 1] - by) < p.near_m)
        if near.any():
            q = to_odom_frame(pts[near], st.truth, st.odom)
            r, c, inside = _cells(st.grid, q)
            hit = inside & occ[r, c]
            seen += int(near.sum())
            mapped += int(hit.sum())
            d = np.hypot(q[:, 0] - st.odom[0], q[:, 1] - st.odom[1])
            close += int(bool(np.any(~hit & (d < p.close_m))))
        live = [
            (a, b)
            for a, b in gaps
            if math.hypot((a[0] + b[0]) / 2 - bx, (a[1] + b[1]) / 2 - by) < p.opening_near_m
        ]
        if live:
            free = distance_transform_edt(~occ) * st.grid.resolution
            for a, b in live:
                s = np.linspace(0.0, 1.0, 40)[:, None]
                q = to_odom_frame(a + s * (b - a), st.truth, st.odom)
                r, c, inside = _cells(st.grid, q)
                widths.append(float(np.max(np.where(inside, free[r, c], 0.0))))
    w = np.asarray(widths)
    return {
        "steps": n_steps,
        "submerged_surface_mapped": round(mapped / seen, 3) if seen else None,
        "unmapped_close_steps": close,
        "openings_checked": int(w.size),
        "openings_passable": round(float(np.mean(w >= p.passable_m)), 3) if w.size else None,
        "opening_half_width_m": round(float(np.median(w)), 2) if w.size else None,
    }


def mission_log(mission_dir: str | Path) -> tuple[Path, list[Rock]]:
    """The mission folder's MCAP and true rocks (its scenario read by
    :func:`sim.scenario.load_scenario`); :class:`MapcheckError` naming what is missing or
    wrong."""
    from sim.scenario import load_scenario

    d = Path(mission_dir)
    sc = d / "scenario.toml"
    if not sc.is_file():
        raise MapcheckError(f"{d}: no scenario.toml (not a campaign mission folder)")
    logs = sorted((d / "run" / "log").glob("*.mcap"))
    if not logs:
        raise MapcheckError(f"{d}: no run/log/*.mcap (run the campaign with --record)")
    try:
        obstacles = load_scenario(sc).obstacle
    except ConfigError as e:
        raise MapcheckError(str(e)) from e
    rocks = [Rock(o.x, o.y, o.radius_m, o.top_m) for o in obstacles if o.kind == "rock"]
    return logs[0], rocks
