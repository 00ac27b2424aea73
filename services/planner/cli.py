"""``asv planner ...``: the local planner's offline tools.

    asv planner plan --grid GRID.npz --path PATH.json [--json] [-o plan.png]
                     [--config TOML] [--vehicle-description NAME] [--seed N]

``plan`` runs Lateral BIT* (:class:`services.planner.lateral_bitstar.LateralPlanner`) once
on files, without a bus: GRID.npz is the occupancy-grid file of DESIGN "Files" (from ``asv
map snapshot --npz``), PATH.json holds the global path, the start pose and the edge being
attempted (:mod:`services.planner.files`). The planner's settings are the planner service's
``--config`` TOML (:class:`services.planner.node.PlannerConfig`: ``vehicle_description``,
``[planner]``, ``[collision]`` and the node's own keys) with ``--seed`` over ``[planner]
seed``; the clearance is the hull half-width of the vehicle description
(``--vehicle-description``, else the config's, else ``$ASV_VEHICLE_DESCRIPTION``, else
``heron``) plus ``[collision] margin_m`` (:func:`services.planner.node.make_planner`).
The start yaw is validated and drawn; the planner does not use it.

It prints one line: with ``--json`` exactly one JSON object ``{"feasible", "points" [[x, y],
...] ENU m, "cost" (null when infeasible), "first_solution_ms" (null without a search),
"planning_ms", "trivial", "reason"}``, else a short sentence. With ``-o FILE`` it also
writes, atomically, a PNG: the grid in ENU (white free, grey unknown, black occupied; east
right, north up, metres), the global path, the window's outline, BIT*'s samples and tree,
the solution and the start pose as an arrow; an infeasible plan is drawn too (the title
says why).

Exit status: 0 when a plan was computed (feasible or not), 2 for a refused input file,
config or vehicle description (the reason on stderr, nothing written), 1 when the planner
cannot run (no OMPL) or the PNG cannot be written.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from common.cli import parse_or_usage
from common.config import ConfigError, load
from services.planner.collision import Grid
from services.planner.files import PathFile, PlanFileError, load_grid_npz, load_path_json
from services.planner.lateral_bitstar import LateralPlanner, Plan
from services.planner.node import PlannerConfig, make_planner

PROG = "asv planner plan"
USAGE = (
    "usage: asv planner plan --grid GRID.npz --path PATH.json [--json] [-o plan.png] "
    "(see asv planner plan --help)"
)
JSON_KEYS = (
    "feasible",
    "points",
    "cost",
    "first_solution_ms",
    "planning_ms",
    "trivial",
    "reason",
)


def build_planner(
    config: Path | None = None, vehicle_description: str = "", seed: int | None = None
) -> LateralPlanner:
    """The planner from the config TOML ``config`` (None: defaults), the vehicle description
    ``vehicle_description`` ("" keeps the config's) and ``seed`` (None keeps the config's);
    :class:`ConfigError` for a refused config or description."""
    overrides: dict[str, Any] = {}
    if vehicle_description:
        overrides["vehicle_description"] = vehicle_description
    if seed is not None:
        overrides["planner"] = {"seed": int(seed)}
    return make_planner(load(PlannerConfig, config, overrides))


def _num(v: float | None, nd: int) -> float | None:
    return round(float(v), nd) if v is not None and math.isfinite(v) else None


def plan_json(plan: Plan) -> dict[str, Any]:
    """The ``--json`` object of a plan (no inf or NaN: JSON has none; null instead)."""
    pts = np.asarray(plan.points, float).reshape(-1, 2)
    return {
        "feasible": bool(plan.feasible),
        "points": [[round(float(x), 4), round(float(y), 4)] for x, y in pts],
        "cost": _num(plan.cost, 4) if plan.feasible else None,
        "first_solution_ms": _num(plan.first_solution_ms, 2),
        "planning_ms": _num(plan.planning_ms, 2),
        "trivial": bool(plan.trivial),
        "reason": plan.reason,
    }


def summary(plan: Plan, out: Path | None = None) -> str:
    """The human line: feasibility, cost, points, times, trivial or searched, reason."""
    if plan.feasible:
        head = f"feasible: cost {plan.cost:.2f}, {len(plan.points)} points"
        how = "trivial (the global path, no search)" if plan.trivial else "searched"
        if plan.trivial and plan.reason:
            how += f", {plan.reason}"
    else:
        head = f"infeasible: {plan.reason or 'no path'}"
        how = "no search" if plan.search is None else "searched"
    times = []
    if plan.first_solution_ms is not None:
        times.append(f"first solution {plan.first_solution_ms:.0f} ms")
    times.append(f"planning {plan.planning_ms:.0f} ms")
    line = f"{head}, {how}, {', '.join(times)}"
    if plan.search is not None:
        line += f", {plan.improvements} improvement(s)"
    return line + (f"; wrote {out}" if out is not None else "")


def window_outline(plan: Plan, path: PathFile, n: int = 64) -> np.ndarray | None:
    """The border of the plan's (p, q) window as a closed ENU polyline (m×2), or None."""
    w = plan.window
    if w is None:
        return None
    from services.planner.curvilinear import CurvilinearFrame

    frame = plan.search.frame if plan.search is not None else CurvilinearFrame(path.points)
    ps = np.linspace(w.p_min, w.p_max, n)
    qs = np.linspace(w.q_min, w.q_max, n)
    p = np.concatenate([ps, np.full(n, w.p_max), ps[::-1], np.full(n, w.p_min)])
    q = np.concatenate([np.full(n, w.q_min), qs, np.full(n, w.q_max), qs[::-1]])
    return frame.to_enu(p, q)


def render(plan: Plan, grid: Grid, path: PathFile, out: Path, dpi: int = 100) -> Path:
    """Draw the plan to the PNG ``out``, atomically (matplotlib's Agg canvas, no pyplot
    state); returns the path, ``OSError`` when writing fails."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection
    from matplotlib.figure import Figure

    from common.fileio import atomic_target

    x0, y0 = grid.origin_x, grid.origin_y
    h, w = grid.prob.shape
    x1, y1 = x0 + w * grid.resolution, y0 + h * grid.resolution
    fig = Figure(figsize=(7.2, 7.2), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(
        grid.prob,
        cmap="gray_r",  # 0 white (free), 128 grey (unknown), 255 black (occupied)
        vmin=0,
        vmax=255,
        origin="lower",  # row 0 = south
        extent=(x0, x1, y0, y1),
        interpolation="nearest",
    )
    boxes = [np.array([[x0, y0], [x1, y1]]), path.points]
    outline = window_outline(plan, path)
    if outline is not None:
        ax.plot(outline[:, 0], outline[:, 1], "--", color="tab:purple", lw=1.0, label="window")
        boxes.append(outline)
    if plan.search is not None:
        verts, edges = plan.search.tree()
        if len(edges):
            segs = np.stack([verts[edges[:, 0]], verts[edges[:, 1]]], axis=1)
            ax.add_collection(
                LineCollection(segs, colors="tab:green", linewidths=0.4, alpha=0.45, zorder=2)
            )
        if len(verts):
            ax.plot(
                verts[:, 0],
                verts[:, 1],
                ".",
                color="tab:green",
                ms=1.5,
                alpha=0.6,
                zorder=2,
                label=f"samples/tree ({len(verts)} vertices, {len(edges)} edges)",
            )
    gp = path.points
    ax.plot(gp[:, 0], gp[:, 1], "-", color="tab:blue", lw=1.5, zorder=3, label="global path")
    if plan.feasible and len(plan.points):
        p = np.asarray(plan.points)
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:orange", lw=3.0, zorder=4, label="plan")
    x, y, yaw = path.start
    box = np.vstack(boxes)
    lo, hi = box.min(axis=0), box.max(axis=0)
    arrow = 0.06 * float(max(hi - lo))
    ax.annotate(
        "",
        xy=(x + arrow * math.cos(yaw), y + arrow * math.sin(yaw)),
        xytext=(x, y),
        arrowprops={"arrowstyle": "-|>", "color": "red", "lw": 2.0, "mutation_scale": 18},
        zorder=6,
    )
    ax.plot([x], [y], "o", color="red", ms=5, zorder=6, label="start")
    pad = 0.03 * float(max(hi - lo)) + grid.resolution
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    if plan.feasible:
        kind = "trivial (global path free)" if plan.trivial else "BIT*"
        title = f"feasible, {kind}: cost {plan.cost:.1f}, {len(plan.points)} pts"
    else:
        title = f"infeasible: {plan.reason or 'no path'}"
    ax.set_title(f"{title}\nplanning {plan.planning_ms:.0f} ms", fontsize=10)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    with atomic_target(out, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="asv planner", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser(
        "plan",
        help="one Lateral BIT* plan from a grid file and a path file",
        description="One Lateral BIT* plan from GRID.npz and PATH.json (no bus).",
    )
    sp.add_argument(
        "--grid", type=Path, required=True, metavar="GRID.npz", help="occupancy grid .npz"
    )
    sp.add_argument(
        "--path",
        type=Path,
        required=True,
        metavar="PATH.json",
        help="PATH.json (points, start, edge_id)",
    )
    sp.add_argument("--json", action="store_true", help="print the plan as one JSON line")
    sp.add_argument(
        "-o", "--out", type=Path, default=None, metavar="PNG", help="also draw the plan to this PNG"
    )
    sp.add_argument(
        "--config", type=Path, default=None, metavar="TOML", help="planner service TOML"
    )
    sp.add_argument(
        "--vehicle-description",
        default="",
        metavar="NAME",
        help="vehicle description (default: the config's, $ASV_VEHICLE_DESCRIPTION, heron)",
    )
    sp.add_argument(
        "--seed", type=int, default=None, metavar="N", help="OMPL's random seed (0: clock)"
    )
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_or_usage(_parser(), argv, USAGE)
    if args is None:
        return 2
    try:
        grid = load_grid_npz(args.grid)
        path = load_path_json(args.path)
        planner = build_planner(args.config, args.vehicle_description, args.seed)
    except (PlanFileError, ConfigError) as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2
    start = np.array(path.start[:2], dtype=np.float64)
    try:
        plan = planner.plan(grid, path.points, start, edge_id=path.edge_id)
    except (RuntimeError, ValueError) as e:  # no OMPL; a path the frame refuses
        print(f"{PROG}: planning failed: {e}", file=sys.stderr)
        return 1
    if args.out is not None:
        try:
            render(plan, grid, path, args.out)
        except OSError as e:
            print(f"{PROG}: cannot write {args.out}: {e}", file=sys.stderr)
            return 1
    if args.json:
        print(json.dumps(plan_json(plan), allow_nan=False, separators=(",", ":")))
    else:
        print(summary(plan, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
