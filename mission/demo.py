"""The offline half of ``asv demo``: the bundled example lake from probability to policy.

    raster (mission/examples/lake/prob.tif) → graph (asv mission build)
        → policy (asv mission solve, exact PCCTP-AO*) → pictures (asv mission show)
        → a short summary on stdout

The example lake's files are what the pipeline produced from the procedural
Sentinel-2 stack ``asv mission synth --seed 0`` (12 dates, 300 x 300 cells of
10 m) followed by ``asv mission water`` (see ``mission/examples/lake/README.md``).
Every file is written atomically under ``out``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from common.fileio import atomic_write_json
from mission.anytime import anytime_policy
from mission.graph import MissionGraph
from mission.lakegraph import LakeGraphConfig, build_graph, read_targets
from mission.pcctp import SolverConfig, solve
from mission.policy import policy_document
from mission.raster import ProbRaster
from mission.show import render

EXAMPLE = Path(__file__).resolve().parent / "examples" / "lake"
"""The bundled example lake: ``prob.tif``, ``targets.geojson``, ``start.json``."""


@dataclass
class DemoResult:
    """Files written and headline figures of one offline run."""

    graph: Path
    policy: Path
    pictures: list[Path]
    summary: dict


def read_start(path: Path) -> tuple[float, float]:
    """``{"lat": .., "lon": ..}`` → (lat, lon) degrees."""
    d = json.loads(Path(path).read_text(encoding="utf-8"))
    return float(d["lat"]), float(d["lon"])


def run_offline(
    out: str | Path,
    lake: Path = EXAMPLE,
    time_limit_s: float = 60.0,
    config: LakeGraphConfig | None = None,
) -> DemoResult:
    """Build, solve and draw ``lake``; returns the files and a summary dict."""
    out = Path(out)
    t0 = time.perf_counter()
    raster = ProbRaster.read(lake / "prob.tif")
    graph, report = build_graph(
        raster,
        read_targets(lake / "targets.geojson"),
        read_start(lake / "start.json"),
        config,
        name="example-lake",
    )
    graph_path = out / "example-lake.graph.json"
    graph.save(graph_path)
    t_build = time.perf_counter() - t0

    sol = solve(graph, config=SolverConfig(time_limit_s=time_limit_s))
    ap = anytime_policy(graph, sol)
    policy_path = out / "example-lake.policy.json"
    atomic_write_json(policy_path, policy_document(graph, sol, ap.policy))

    pictures = [
        render(graph_path, out / "example-lake.graph.png", raster=lake / "prob.tif"),
        render(policy_path, out / "example-lake.policy.png", raster=lake / "prob.tif"),
    ]
    reach = MissionGraph.load(graph_path).reachability()
    c = report.counts
    summary = {
        "lake": str(lake),
        "raster_cells": list(raster.prob.shape),
        "cell_m": raster.res_m,
        "nodes": c["nodes"],
        "targets": len(graph.targets),
        "deterministic_edges": c["edges"],
        "pinch_edges": c["pinch_edges"],
        "windy_edges": c["windy_edges"],
        "targets_always_reachable": len(reach.always),
        "targets_possibly_reachable": len(reach.possibly),
        "build_s": round(t_build, 2),
        "build_stages_s": report.stages,
        "solver_status": sol.status,
        "expected_cost_m": round(ap.upper_bound, 1),
        "lower_bound_m": round(ap.lower_bound, 1),
        "solve_s": round(sol.seconds, 3),
        "warnings": report.warnings,
    }
    return DemoResult(graph_path, policy_path, pictures, summary)


def print_summary(res: DemoResult, file: TextIO | None = None) -> None:
    """The human summary of :func:`run_offline`."""
    s = res.summary
    exact = "exact" if s["solver_status"] == "ok" else "upper bound, time limit hit"
    lines = [
        f"   lake       {s['raster_cells'][1]} x {s['raster_cells'][0]} cells of {s['cell_m']:g} m",
        f"   graph      {s['nodes']} nodes ({s['targets']} targets), "
        f"{s['deterministic_edges']} deterministic edges, {s['pinch_edges']} pinch + "
        f"{s['windy_edges']} windy stochastic edges, built in {s['build_s']:.1f} s",
        f"   reach      {s['targets_always_reachable']} targets always, "
        f"{s['targets_possibly_reachable']} only if a stochastic edge is open",
        f"   policy     expected distance {s['expected_cost_m']:.0f} m ({exact}), "
        f"solved in {s['solve_s']:.2f} s",
        f"   files      {res.graph}, {res.policy}",
        f"   pictures   {', '.join(str(p) for p in res.pictures)}",
    ]
    lines += [f"   warning    {w}" for w in s["warnings"]]
    print("\n".join(lines), file=file or sys.stdout, flush=True)


QUICK = EXAMPLE / "quick.graph.json"
"""The quick lake: the example lake's start and T4 (295 m apart) only, for a short demo."""


def quick_policy(out: str | Path) -> Path:
    """Solve the quick lake into ``out/example-lake-quick.policy.json``; its path."""
    g = MissionGraph.load(QUICK)
    path = Path(out) / "example-lake-quick.policy.json"
    atomic_write_json(path, policy_document(g, solve(g)))
    return path
