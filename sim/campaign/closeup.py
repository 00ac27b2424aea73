"""The close-up of a failed mission: the true world round where it failed, and the track.

The mission report's picture (``run/report.png``) shows the whole lake and the graph: a
rock garden's 4 m opening is a pixel there. A person explaining a failure wants to see
the rocks, which of them are under water, the shore and the way the boat went at the
place it failed; :func:`closeup_figure` draws that, :func:`write_closeup` makes it from a
campaign mission's folder (the scenario it ran, the track and events of its run).

* **Where** (:func:`failure_point`): the first collision of the run (the events'
  ``collision`` x, y: ENU m); else the place an intervention names ("stalled 180 s
  within 3 m of (x, y)"); else the track's last point.
* **What**: a square window ``2 half_m`` (40 m) across centred there, ENU metres; the true
  water (the simulator's world grid, :func:`sim.world.build_world`: the lake raster
  with a blocked strait's shoal); rocks as their true circles, filled dark where the top
  breaks the surface and outlined over water where it is submerged (its top's depth
  written beside it when it is within the hull's reach, above ``-draft``), logs as
  their segments, weed and lily patches as green discs; the track coloured by time
  (seconds before the failure); the hull's rectangle at each collision (heading from the
  track's direction there).
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from common.plotting import pyplot, save_png
from sim.boat import BoatConfig
from sim.scenario import load_scenario
from sim.world import World, build_world

log = logging.getLogger(__name__)

HALF_M = 20.0
"""Half the window's side (m)."""
DPI = 110
LAND, WATER = "#d9d2bf", "#bfdcf0"
SCENARIO, RUN, TRACK, EVENTS = "scenario.toml", "run", "track.csv", "events.jsonl"
_AT = re.compile(r"\((-?\d+(?:\.\d+)?), (-?\d+(?:\.\d+)?)\)")


def collisions_of(events: Sequence[dict[str, Any]]) -> list[tuple[float, float, float]]:
    """``(stamp, x, y)`` of every ``collision`` event that carries a position (ENU m)."""
    out = []
    for e in events:
        d = e.get("data") or {}
        if e.get("kind") == "collision" and isinstance(d.get("x"), (int, float)):
            out.append((float(e.get("stamp", math.nan)), float(d["x"]), float(d["y"])))
    return out


def failure_point(
    collisions: Sequence[tuple[float, float, float]],
    reasons: Sequence[str],
    track: np.ndarray | None,
) -> tuple[float, float] | None:
    """Where the mission failed (ENU m; module doc): the first collision, else the first
    position an intervention reason names, else the track's last point; None if none."""
    if collisions:
        return collisions[0][1], collisions[0][2]
    for why in reasons:
        m = _AT.search(why)
        if m:
            return float(m.group(1)), float(m.group(2))
    if track is not None and len(track):
        return float(track[-1, 1]), float(track[-1, 2])
    return None


def heading_at(track: np.ndarray, x: float, y: float) -> float:
    """The track's direction (rad, ENU from east) at its point nearest (x, y), from the
    points 1 m or more before and after it; 0 for a track shorter than two points."""
    if track is None or len(track) < 2:
        return 0.0
    xy = track[:, 1:3]
    i = int(np.argmin(np.hypot(xy[:, 0] - x, xy[:, 1] - y)))
    d = np.hypot(*(xy - xy[i]).T)
    before = np.nonzero((np.arange(len(xy)) < i) & (d >= 1.0))[0]
    after = np.nonzero((np.arange(len(xy)) > i) & (d >= 1.0))[0]
    a = xy[before[-1]] if len(before) else xy[max(i - 1, 0)]
    b = xy[after[0]] if len(after) else xy[min(i + 1, len(xy) - 1)]
    return float(math.atan2(b[1] - a[1], b[0] - a[0]))


def hull_corners(x: float, y: float, yaw: float, length: float, width: float) -> np.ndarray:
    """(4, 2) ENU corners of the hull rectangle at (x, y) heading ``yaw`` (rad)."""
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [0.5 * length, 0.5 * width]
    return local @ np.array([[c, s], [-s, c]]) + [x, y]


def closeup_figure(
    world: World,
    track: np.ndarray | None,
    collisions: Sequence[tuple[float, float, float]],
    centre: tuple[float, float],
    title: str,
    half_m: float = HALF_M,
) -> Any:
    """The close-up's matplotlib figure (module doc); ``track`` (n, 3) stamp, x, y."""
    plt = pyplot()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Circle, Polygon, Rectangle

    cx, cy = centre
    boat = BoatConfig()
    fig, ax = plt.subplots(figsize=(6.4, 6.0), dpi=DPI, layout="constrained")
    g = world.grid
    r0 = max(int((cy - half_m - g.y0) / g.res) - 1, 0)
    r1 = min(int((cy + half_m - g.y0) / g.res) + 2, g.water.shape[0])
    c0 = max(int((cx - half_m - g.x0) / g.res) - 1, 0)
    c1 = min(int((cx + half_m - g.x0) / g.res) + 2, g.water.shape[1])
    if r1 > r0 and c1 > c0:
        ax.imshow(
            g.water[r0:r1, c0:c1],
            origin="lower",
            cmap=ListedColormap([LAND, WATER]),
            vmin=0,
            vmax=1,
            interpolation="nearest",
            extent=(g.x0 + c0 * g.res, g.x0 + c1 * g.res, g.y0 + r0 * g.res, g.y0 + r1 * g.res),
        )
    for rk in world.rocks:
        if abs(rk.x - cx) > half_m + rk.radius or abs(rk.y - cy) > half_m + rk.radius:
            continue
        if rk.top > 0:
            ax.add_patch(Circle((rk.x, rk.y), rk.radius, fc="0.35", ec="0.1", lw=0.8))
        else:
            ax.add_patch(
                Circle(
                    (rk.x, rk.y), rk.radius, fc="#c9a26b", ec="#6b4a1b", lw=0.8, ls="--", alpha=0.75
                )
            )
            if rk.top > -boat.draft_m:
                ax.annotate(
                    f"{rk.top:+.2f}",
                    (rk.x, rk.y),
                    ha="center",
                    va="center",
                    fontsize=6.5,
                    color="#3b2a10",
                )
    for lg in world.logs:
        ax.plot(
            [lg.x0, lg.x1],
            [lg.y0, lg.y1],
            color="#5b3a1a",
            lw=max(2.0, 20 * lg.radius),
            solid_capstyle="round",
        )
    for p in world.patches:
        ax.add_patch(Circle((p.x, p.y), p.radius, fc="#4caf50", alpha=0.3, ec="none"))
    t_fail = collisions[0][0] if collisions else None
    if track is not None and len(track):
        t_end = t_fail if t_fail is not None and math.isfinite(t_fail) else track[-1, 0]
        lim = 1.5 * half_m
        near = (np.abs(track[:, 1] - cx) <= lim) & (np.abs(track[:, 2] - cy) <= lim)
        if near.any():
            pts = track[near]
            ax.plot(pts[:, 1], pts[:, 2], color="0.3", lw=0.6, zorder=3)
            sc = ax.scatter(
                pts[:, 1], pts[:, 2], c=pts[:, 0] - t_end, cmap="viridis", s=7, zorder=4
            )
            fig.colorbar(sc, ax=ax, shrink=0.8, label="clock s from the failure")
    for _, x, y in collisions:
        yaw = heading_at(track, x, y) if track is not None else 0.0
        ax.add_patch(
            Polygon(
                hull_corners(x, y, yaw, boat.length_m, boat.width_m),
                closed=True,
                fc="none",
                ec="#d62728",
                lw=1.4,
                zorder=5,
            )
        )
        ax.plot(x, y, "x", color="#d62728", ms=7, mew=1.6, zorder=6)
    ax.set_xlim(cx - half_m, cx + half_m)
    ax.set_ylim(cy - half_m, cy + half_m)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.25)
    from matplotlib.lines import Line2D

    ax.legend(
        handles=[
            Circle((0, 0), 1, fc="0.35", ec="0.1", label="rock (breaks the surface)"),
            Circle((0, 0), 1, fc="#c9a26b", ec="#6b4a1b", ls="--", label="rock (submerged; top m)"),
            Line2D([], [], color="#d62728", marker="x", ls="none", label="collision (hull)"),
            Rectangle((0, 0), 1, 1, fc=LAND, ec="0.5", label="land"),
            *(
                [Circle((0, 0), 1, fc="#4caf50", alpha=0.3, label="weeds / lily pads")]
                if world.patches
                else []
            ),
        ],
        loc="upper left",
        fontsize=7,
        framealpha=0.8,
    )
    return fig


def write_closeup(
    mission_dir: str | Path, reasons: Sequence[str], out: str | Path, title: str
) -> Path | None:
    """Draw the close-up of the mission in ``mission_dir`` (its ``scenario.toml`` and the
    ``run/`` folder's ``track.csv`` and ``events.jsonl``) to ``out``; None (logged why)
    when the folder lacks the scenario or the run, or its world cannot be built."""
    from services.executor.report import load_events, load_track

    d = Path(mission_dir)
    if not (d / SCENARIO).is_file():
        log.info("no close-up for %s: no %s", d, SCENARIO)
        return None
    try:
        world = build_world(load_scenario(d / SCENARIO))
        track = load_track(d / RUN / TRACK)
        events = load_events(d / RUN / EVENTS) if (d / RUN / EVENTS).is_file() else []
    except Exception as e:  # a broken folder: the report goes on without the picture
        log.warning("no close-up for %s: %s", d, e)
        return None
    hits = collisions_of(events)
    centre = failure_point(hits, reasons, track)
    if centre is None:
        log.info("no close-up for %s: no collision, position or track", d)
        return None
    return save_png(closeup_figure(world, track, hits, centre, title), out, DPI)
