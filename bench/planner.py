"""Local planner benchmark: Lateral BIT* against a grid Dijkstra on 200 seeded windows (no
arguments; JSON on stdout, logs on stderr; fixed seeds; under 2 minutes on 2 cores).

What it measures
    ``services/planner/lateral_bitstar.LateralPlanner.plan`` (defaults; OMPL's RNG seeded
    once through ``PlannerParams(seed=...)``) on 200 windows, each an 80 × 80 occupancy grid
    at 0.5 m (ENU [0, 40]² m, cells 0 free or 255 occupied: no unknown cell inside the grid;
    the window of a curved path can reach past the grid's edge, where cells are unknown —
    passable at the ``unknown_cost`` penalty, for both solvers alike) and a global path
    across it (straight with a small slope, or a gentle half-sine bend of 2–4 m, ~38 m long),
    the boat 1–3 m along it and up to 0.5 m off it. Obstacles, in one of four kinds:
    ``rocks`` (2–6 discs of radius 0.8–3 m, the first on the path), ``shore`` (1–2 thick
    segments jutting across the path from one side, 1–3 m thick, and 0–2 convex polygons
    near it), ``gap`` (a 0.8–1.5 m thick wall across the whole grid, tilted up to 25°, with
    one or two openings 1.5–5 m wide anywhere within 12 m of the path: an opening narrower
    than about twice the clearance makes the window unsolvable) and ``mixed`` (a gap plus
    1–3 rocks). Obstacles stay ≥ 10 m along the path so the boat's first 5 m are clear.

    Per window:

    * ``first_solution_ms``: ``plan``'s ``first_solution_ms`` (wall ms from the call: clearance
      field, trivial check, connectivity raster, OMPL set-up and the search up to its first
      solution), run with ``improve_s = 0`` — the first solution does not depend on it.
    * ``replan_ms``: the boat 2 m further along the path (same lateral offset), ``plan``
      again on the same path and grid, its ``first_solution_ms``. With OMPL 2.0.1's Python
      bindings BITstar cannot keep its tree across a moved goal (see lateral_bitstar's
      docstring), so ``replan_ms`` is a new search on the same frame and field, not a tree
      repair.
    * the cost after ~1 s: on the first ``cost_ratio_windows`` (30) windows that needed a
      search and found a path the Dijkstra also found, the same search keeps improving
      (``Search.improve``, as ``plan``'s own loop) until 1 s of wall time from the ``plan``
      call; ``cost_ratio`` is that cost over the Dijkstra's (both to the same root, else
      counted in ``cost_root_mismatch``). The subset keeps the run under 2 minutes on the
      shared 2-core machine (each cost window costs the full second).
    * the reference: ``services/planner/lattice.lattice_plan`` (16-connected grid Dijkstra
      on the same metric, window and relaxed field at 0.25 m); its costs are ≥ the continuous
      optimum by up to ~1–3 %, so a converged BIT* can score a ratio slightly below 1.

    *Trivial* windows (the global path in the window is free: ``plan`` publishes it, no
    search) are counted and excluded from the timing percentiles and from ``success_rate``.

Output keys: ``first_solution_ms_p50``/``_p95``, ``replan_ms_p50`` (over non-trivial windows
with a first solution), ``success_rate`` (found / solvable over non-trivial windows, solvable
as decided by the Dijkstra, its path checked densely), ``cost_ratio_p50``; counts:
``windows``, ``trivial``, ``searched``, ``solvable``, ``found``, ``infeasible_agree`` (both
say no path), ``false_infeasible`` (Dijkstra solves it, the planner gave up or timed out; of them
``false_infeasible_timeout`` ran out of the 1 s first-solution budget, the rest were refused
by the planner's connectivity raster — which can also be a lattice path through a corridor
open only between the 0.25 m motion-check points), ``replan_success_rate`` (replans found /
replans solvable, a replan that found a path counted solvable without a Dijkstra),
``found_unsolvable`` (the planner found a path the 0.25 m lattice cannot resolve),
``reference_clipped`` (windows whose Dijkstra path, checked every 0.05 m against the exact
occupied squares, comes nearer one than the clearance between its motions' 0.25 m check
points: counted unsolvable, the reference has not shown them solvable), ``found_clipped``
(planner paths failing the same check) and ``found_clearance_min_m`` (the smallest exact
clearance of any planner path),
``planning_errors``; the time budgets in ``budgets``; per-kind counts; ``wall_s``. Results
depend on the machine's load: BIT* runs against wall-clock budgets.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from common import vehicle  # noqa: E402
from services.planner.collision import CollisionParams, Grid  # noqa: E402
from services.planner.curvilinear import CurvilinearFrame  # noqa: E402
from services.planner.lateral_bitstar import (  # noqa: E402
    LateralPlanner,
    PlannerParams,
    clearance_of_hull,
)
from services.planner.lattice import lattice_plan  # noqa: E402

log = logging.getLogger("bench.planner")
N_WINDOWS = 200
SIZE, RES = 80, 0.5
SEED = 20260
OMPL_SEED = 4242
COST_WINDOWS = 30
COST_TOTAL_S = 1.0
REPLAN_ADVANCE_M = 2.0
DENSE_M = 0.05
KINDS = ("rocks", "shore", "gap", "mixed")

_yy, _xx = np.mgrid[0:SIZE, 0:SIZE]
CX, CY = (_xx + 0.5) * RES, (_yy + 0.5) * RES  # cell centres (ENU m); row = y, col = x


def make_path(rng: np.random.Generator) -> tuple[np.ndarray, str]:
    x = np.linspace(1.0, 39.0, 20)
    y0 = rng.uniform(17.0, 23.0)
    if rng.random() < 0.5:
        return np.column_stack([x, y0 + rng.uniform(-0.1, 0.1) * (x - 20.0)]), "straight"
    bend = rng.uniform(2.0, 4.0) * rng.choice([-1.0, 1.0])
    return np.column_stack([x, y0 + bend * (np.sin(np.pi * (x - 1.0) / 38.0) - 0.5)]), "curved"


def _disc(c: np.ndarray, r: float) -> np.ndarray:
    return np.hypot(CX - c[0], CY - c[1]) <= r


def _segment(a: np.ndarray, b: np.ndarray, half: float) -> np.ndarray:
    d = b - a
    t = np.clip(((CX - a[0]) * d[0] + (CY - a[1]) * d[1]) / max(float(d @ d), 1e-12), 0, 1)
    return np.hypot(CX - a[0] - t * d[0], CY - a[1] - t * d[1]) <= half


def _convex(v: np.ndarray) -> np.ndarray:
    """Cells inside the convex polygon ``v`` (k×2, counter-clockwise)."""
    inside = np.ones(CX.shape, dtype=bool)
    for a, b in zip(v, np.roll(v, -1, axis=0), strict=True):
        inside &= (b[0] - a[0]) * (CY - a[1]) - (b[1] - a[1]) * (CX - a[0]) >= 0
    return inside


def _rocks(rng: np.random.Generator, fr: CurvilinearFrame, n: int) -> np.ndarray:
    occ = np.zeros(CX.shape, dtype=bool)
    for k in range(n):
        q = rng.uniform(-1.0, 1.0) if k == 0 else rng.normal(0.0, 4.0)
        c = fr.to_enu(rng.uniform(10.0, 34.0), q)
        occ |= _disc(c, rng.uniform(0.8, 3.0))
    return occ


def _shore(rng: np.random.Generator, fr: CurvilinearFrame) -> np.ndarray:
    occ = np.zeros(CX.shape, dtype=bool)
    for _ in range(rng.integers(1, 3)):
        s = rng.choice([-1.0, 1.0])
        p1 = rng.uniform(12.0, 32.0)
        p2 = max(10.0, p1 + rng.uniform(-6.0, 6.0))
        a, b = fr.to_enu(p1, s * rng.uniform(10.0, 18.0)), fr.to_enu(p2, -s * rng.uniform(0, 4))
        occ |= _segment(a, b, 0.5 * rng.uniform(1.0, 3.0))
    for _ in range(rng.integers(0, 3)):
        c = fr.to_enu(rng.uniform(14.0, 32.0), rng.normal(0.0, 5.0))
        ang = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(4, 7)))
        rad = rng.uniform(1.5, 4.0) * rng.uniform(0.6, 1.0, len(ang))
        occ |= _convex(c + np.column_stack([rad * np.cos(ang), rad * np.sin(ang)]))
    return occ


def _gap(rng: np.random.Generator, fr: CurvilinearFrame) -> np.ndarray:
    pw = rng.uniform(12.0, 30.0)
    c = fr.to_enu(pw, 0.0)
    t = fr.tangent_at(pw)
    th = np.radians(rng.uniform(-25.0, 25.0))
    n = np.array([-t[1], t[0]])
    d = np.cos(th) * n + np.sin(th) * t  # along the wall
    along = (CX - c[0]) * d[0] + (CY - c[1]) * d[1]
    across = (CX - c[0]) * -d[1] + (CY - c[1]) * d[0]
    wall = np.abs(across) <= 0.5 * rng.uniform(0.8, 1.5)
    centres = rng.uniform(-12.0, 12.0, rng.integers(1, 3))
    for s in centres:
        wall &= np.abs(along - s) > 0.5 * rng.uniform(1.5, 5.0)
    return wall


def make_window(rng: np.random.Generator, kind: str) -> tuple[Grid, np.ndarray, np.ndarray]:
    path, _ = make_path(rng)
    fr = CurvilinearFrame(path)
    if kind == "rocks":
        occ = _rocks(rng, fr, int(rng.integers(2, 7)))
    elif kind == "shore":
        occ = _shore(rng, fr)
    elif kind == "gap":
        occ = _gap(rng, fr)
    else:
        occ = _gap(rng, fr) | _rocks(rng, fr, int(rng.integers(1, 4)))
    prob = np.where(occ, 255, 0).astype(np.uint8)
    boat = fr.to_enu(rng.uniform(1.0, 3.0), rng.uniform(-0.5, 0.5))
    return Grid(0.0, 0.0, RES, prob), path, boat


def clearance_along(grid: Grid, frame: CurvilinearFrame, pq: np.ndarray, reach: float) -> float:
    """The smallest exact distance (m) from the (p, q) polyline ``pq`` (straight (p, q)
    motions, sampled ≤ ``DENSE_M`` apart in ENU) to an occupied cell's square — geometry,
    not the planner's distance transform; ``reach`` when no square is nearer."""
    parts = []
    for (p1, q1), (p2, q2) in zip(pq[:-1], pq[1:], strict=True):
        bound = frame.enu_length_bound(p2 - p1, q2 - q1, max(abs(q1), abs(q2)))
        t = np.linspace(0.0, 1.0, max(2, int(np.ceil(bound / DENSE_M)) + 1))
        parts.append(frame.to_enu(p1 + t * (p2 - p1), q1 + t * (q2 - q1)))
    rows, cols = np.nonzero(grid.prob >= CollisionParams().occupied_level)
    if not parts or rows.size == 0:
        return reach
    xy = np.vstack(parts)
    half = 0.5 * grid.resolution
    centres = np.column_stack(
        [
            grid.origin_x + (cols + 0.5) * grid.resolution,
            grid.origin_y + (rows + 0.5) * grid.resolution,
        ]
    )
    best = reach
    for k, near in enumerate(cKDTree(centres).query_ball_point(xy, reach + half * np.sqrt(2))):
        if near:
            d = np.maximum(np.abs(centres[near] - xy[k]) - half, 0.0)
            best = min(best, float(np.hypot(d[:, 0], d[:, 1]).min()))
    return best


def pct(xs: list[float], q: float) -> float | None:
    return round(float(np.percentile(xs, q)), 2) if xs else None


def run() -> dict:
    t_start = time.perf_counter()
    load_start = os.getloadavg()[0]
    rng = np.random.default_rng(SEED)
    boat_desc = vehicle.load()
    collision = CollisionParams()
    params = PlannerParams(seed=OMPL_SEED)
    clearance = clearance_of_hull(boat_desc.hull.width_m, collision.margin_m)
    planner = LateralPlanner(params, collision, clearance)
    first_ms, replan_ms, ratios, dij_ms = [], [], [], []
    n = Counter()
    kinds: Counter[str] = Counter()
    reasons: Counter[str] = Counter()
    replan_found = replan_solvable = 0
    false_windows: list[int] = []
    clear_min = clearance
    for k in range(N_WINDOWS):
        kind = KINDS[k % len(KINDS)]
        kinds[kind] += 1
        grid, path, boat = make_window(rng, kind)
        frame = CurvilinearFrame(path)
        t0 = time.perf_counter()
        solvable, ref_cost, ref_pq = lattice_plan(planner, grid, frame, boat)
        dij_ms.append((time.perf_counter() - t0) * 1e3)
        if solvable and clearance_along(grid, frame, ref_pq, clearance) < clearance - 1e-6:
            # the lattice's path threads its motions' 0.25 m check points but comes nearer
            # an occupied square than the clearance between them: not shown solvable
            solvable = False
            n["reference_clipped"] += 1
            log.info("window %d (%s): the Dijkstra's path fails the dense check", k, kind)
        try:
            t0 = time.perf_counter()
            plan = planner.plan(grid, frame, boat, improve_s=0.0)
        except Exception as e:  # a crash in the planner is a result here, not the end
            log.warning("window %d (%s): planning error %r", k, kind, e)
            n["planning_errors"] += 1
            continue
        n["solvable"] += solvable
        if plan.trivial:
            n["trivial"] += 1
            continue
        n["searched"] += 1
        n["searched_solvable"] += solvable
        if plan.feasible:
            n["found"] += 1
            first_ms.append(plan.first_solution_ms)
            gap = clearance_along(grid, frame, plan.search.solution_pq(), clearance)
            clear_min = min(clear_min, gap)
            n["found_clipped"] += gap < clearance - 1e-6
            n["found_unsolvable"] += not solvable
            n["found_solvable"] += solvable
        else:
            reasons[plan.reason] += 1
            n["infeasible_agree"] += not solvable
            if solvable:
                n["false_infeasible"] += 1
                n["false_infeasible_timeout"] += plan.reason.startswith("no path found")
                false_windows.append(k)
                log.info(
                    "window %d (%s): planner %r, Dijkstra cost %.2f", k, kind, plan.reason, ref_cost
                )
        if plan.feasible and solvable and len(ratios) < COST_WINDOWS:
            search = plan.search
            end = t0 + COST_TOTAL_S
            while (left := end - time.perf_counter()) > 0:
                search.improve(left)
            same_root = np.hypot(*(np.asarray(plan.window.root) - ref_pq[-1])) < 0.3
            if same_root:
                ratios.append(search.best_cost / ref_cost)
            else:
                n["cost_root_mismatch"] += 1
                log.info("window %d: roots differ %s vs %s", k, plan.window.root, ref_pq[-1])
        # replan: the boat 2 m further along the path, a new search on the same frame/field
        pb, qb = frame.from_enu(boat)
        p2 = float(pb) + REPLAN_ADVANCE_M
        boat2 = frame.to_enu(p2, float(qb))
        try:
            re = planner.plan(grid, frame, boat2, p_hint=p2, improve_s=0.0)
        except Exception as e:
            log.warning("window %d (%s): replanning error %r", k, kind, e)
            n["planning_errors"] += 1
            continue
        if not re.trivial:  # the Dijkstra only when the replan found nothing (time)
            ok2 = re.feasible or lattice_plan(planner, grid, frame, boat2, p_hint=p2)[0]
            replan_solvable += ok2
            replan_found += ok2 and re.feasible
            if re.feasible:
                replan_ms.append(re.first_solution_ms)
        if (k + 1) % 20 == 0:
            log.info(
                "%d windows, %.0f s: first p50 %s ms, found %d / searched %d",
                k + 1,
                time.perf_counter() - t_start,
                pct(first_ms, 50),
                n["found"],
                n["searched"],
            )
    return {
        "first_solution_ms_p50": pct(first_ms, 50),
        "first_solution_ms_p95": pct(first_ms, 95),
        "replan_ms_p50": pct(replan_ms, 50),
        "success_rate": (
            round(n["found_solvable"] / n["searched_solvable"], 4)
            if n["searched_solvable"]
            else None
        ),
        "cost_ratio_p50": round(float(np.median(ratios)), 4) if ratios else None,
        "first_solution_ms_max": pct(first_ms, 100),
        "replan_ms_p95": pct(replan_ms, 95),
        "replan_success_rate": round(replan_found / replan_solvable, 4)
        if replan_solvable
        else None,
        "cost_ratio_p05": round(float(np.percentile(ratios, 5)), 4) if ratios else None,
        "cost_ratio_p95": round(float(np.percentile(ratios, 95)), 4) if ratios else None,
        "cost_ratio_min": round(min(ratios), 4) if ratios else None,
        "cost_ratio_max": round(max(ratios), 4) if ratios else None,
        "cost_ratio_windows": len(ratios),
        "cost_root_mismatch": n["cost_root_mismatch"],
        "dijkstra_ms_p50": pct(dij_ms, 50),
        "windows": N_WINDOWS,
        "trivial": n["trivial"],
        "searched": n["searched"],
        "solvable": n["solvable"],
        "searched_solvable": n["searched_solvable"],
        "found": n["found"],
        "infeasible_agree": n["infeasible_agree"],
        "false_infeasible": n["false_infeasible"],
        "false_infeasible_timeout": n["false_infeasible_timeout"],
        "false_infeasible_windows": false_windows,
        "found_unsolvable": n["found_unsolvable"],
        "found_clipped": n["found_clipped"],
        "found_clearance_min_m": round(clear_min, 4),
        "reference_clipped": n["reference_clipped"],
        "planning_errors": n["planning_errors"],
        "infeasible_reasons": dict(reasons),
        "timing_excludes_trivial": True,
        "success_rate_over": "non-trivial windows the Dijkstra solves",
        "budgets": {
            "first_solution_s": params.first_solution_s,
            "improve_s_timing_runs": 0.0,
            "cost_total_s": COST_TOTAL_S,
        },
        "kinds": dict(kinds),
        "grid": f"{SIZE}x{SIZE} @ {RES} m, no unknown cells inside",
        "clearance_m": clearance,
        "seeds": {"windows": SEED, "ompl": OMPL_SEED},
        "wall_s": round(time.perf_counter() - t_start, 1),
        "load_avg_1m": [round(load_start, 2), round(os.getloadavg()[0], 2)],
        "machine": platform.machine(),
        "python": platform.python_version(),
    }


def main() -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s: %(message)s")
    print(json.dumps(run(), indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
