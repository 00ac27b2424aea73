"""``asv mission ...``: the offline mission planner's commands.

    asv mission solve GRAPH -o POLICY [--time-limit S]
    asv mission bench INSTANCES.jsonl [--json] [--time-limit S] [--limit N]
    asv mission eval GRAPH|INSTANCES.jsonl [--methods pcctp,tsp,greedy,cr] [--json]
    asv mission show GRAPH|POLICY [--raster prob.tif] -o out.png
    asv mission water SCENES... [--from DATE --to DATE] -o prob.tif
    asv mission synth --seed S -o DIR
    asv mission build prob.tif --targets T.geojson --start LAT,LON -o lake.graph.json

``solve`` writes a policy file (the expected cost and the action DAG); a
malformed graph, an output path that cannot be written or a time limit that is not a
number of seconds > 0 (``inf``: none) is refused with the reason (one line, exit 2)
and nothing is written; so is a ``bench`` or ``eval`` file without instances. ``bench``
solves each instance of a JSON-lines file in this process, one after the
other with nothing cached across instances, and reports per instance
``name``, ``status``, ``expected_cost``, ``seconds`` (from the parsed
instance to the cost, preprocessing included) and ``expansions``, then a
``summary`` line. Keys such as ``reference`` or ``optimal`` on the input
lines are carried along for comparison but never read by the solver.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from common.fileio import atomic_write_json
from mission.graph import GraphError, MissionGraph, load_instances
from mission.inputs import InputError, check_count, check_output_file, check_seconds
from mission.pcctp import SolverConfig, SolverError, solve
from mission.policy import policy_document

SUBTOOLS = {
    "show": "mission.show",
    "water": "mission.satellite",
    "synth": "mission.synth",
    "build": "mission.lakegraph",
}


def refused(cmd: str, error: Exception) -> int:
    """Print ``asv mission CMD: refused: ERROR`` (one line) to stderr; the exit code 2."""
    print(f"asv mission {cmd}: refused: {error}", file=sys.stderr)
    return 2


def no_instances(path: Path) -> InputError:
    """The refusal of a benchmark file without a single instance."""
    return InputError(f"no instances in {path}")


def cmd_solve(args: argparse.Namespace) -> int:
    from mission.anytime import anytime_policy

    out = args.output or Path(
        str(args.graph).removesuffix(".json").removesuffix(".graph") + ".policy.json"
    )
    try:
        args.time_limit = check_seconds(args.time_limit, "--time-limit")
        check_output_file(out, "-o" if args.output else "policy file")
        graph = MissionGraph.load(args.graph)
    except (InputError, GraphError) as e:
        return refused("solve", e)
    try:
        sol = solve(graph, config=SolverConfig(time_limit_s=args.time_limit))
        ap = anytime_policy(graph, sol)
    except SolverError as e:
        print(f"asv mission solve: {e}", file=sys.stderr)
        return 2
    doc = policy_document(graph, sol, ap.policy)
    try:
        atomic_write_json(out, doc)
    except OSError as e:  # the write itself failed (disk full, a race on the target)
        print(f"asv mission solve: cannot write {out}: {e}", file=sys.stderr)
        return 2
    if sol.status == "ok":
        print(
            f"expected cost {ap.upper_bound:.3f} m (exact), {len(doc['nodes'])} policy nodes, "
            f"{sol.expansions} expansions, {sol.seconds * 1e3:.1f} ms -> {out}",
            file=sys.stderr,
        )
    else:
        print(
            f"time limit {args.time_limit:g} s: policy completed by the optimistic-TSP "
            f"baseline; expected cost {ap.upper_bound:.3f} m (upper bound), proven lower "
            f"bound {ap.lower_bound:.3f} m, gap {ap.gap:.3f} m "
            f"({100 * ap.gap / max(ap.upper_bound, 1e-9):.2f} %) -> {out}",
            file=sys.stderr,
        )
    return 0


def bench_instance(graph: MissionGraph, time_limit: float | None) -> dict[str, Any]:
    """Solve one instance; the result line of ``asv mission bench``."""
    sol = solve(graph, config=SolverConfig(time_limit_s=time_limit))
    return {
        "name": graph.name,
        "status": sol.status,
        "expected_cost": sol.expected_cost,
        "seconds": sol.seconds,
        "expansions": sol.expansions,
    }


def percentile(values: list[float], q: float) -> float:
    """Linear-interpolation percentile (q in [0, 100]) of a non-empty list."""
    xs = sorted(values)
    if len(xs) == 1:
        return xs[0]
    pos = (len(xs) - 1) * q / 100.0
    lo = int(pos)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (pos - lo)


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    secs = [r["seconds"] for r in rows]
    solved = sum(r["status"] == "ok" for r in rows)
    if not secs:
        return {"n": 0, "solved": 0, "median_s": None, "p90_s": None, "p99_s": None, "max_s": None}
    return {
        "n": len(rows),
        "solved": solved,
        "median_s": statistics.median(secs),
        "p90_s": percentile(secs, 90),
        "p99_s": percentile(secs, 99),
        "max_s": max(secs),
    }


def run_bench(
    instances: Iterable[MissionGraph],
    time_limit: float | None,
    limit: int | None = None,
    emit: Any = None,
) -> list[dict[str, Any]]:
    """Solve every instance (the first ``limit``); ``emit(row, extra)`` is called after each."""
    rows = []
    for i, graph in enumerate(instances):
        if limit is not None and i >= limit:
            break
        row = bench_instance(graph, time_limit)
        rows.append(row)
        if emit is not None:
            emit(row, graph.extra)
    return rows


def cmd_bench(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    try:  # the options and the first line are checked before the progress bar shows
        args.time_limit = check_seconds(args.time_limit, "--time-limit")
        check_count(args.limit, "--limit", minimum=1)
        instances = load_instances(args.instances)
        first = next(instances, None)
        if first is None:
            raise no_instances(args.instances)
    except (InputError, GraphError) as e:
        return refused("bench", e)
    bar = tqdm(desc="pcctp", unit="inst", file=sys.stderr, disable=args.quiet)

    def emit(row: dict[str, Any], extra: dict[str, Any]) -> None:
        bar.update(1)
        if args.json:
            print(json.dumps(row), flush=True)
        else:
            ref = extra.get("reference", {}).get("expected_cost")
            cost = "-" if row["expected_cost"] is None else f"{row['expected_cost']:.3f}"
            bar.write(
                f"{row['name']:32s} {row['status']:8s} {cost:>14s} "
                f"{row['seconds']:9.4f} s {row['expansions']:8d} exp"
                + (f"  (reference {ref:.3f})" if ref is not None else "")
            )

    try:
        rows = run_bench(itertools.chain([first], instances), args.time_limit, args.limit, emit)
    except GraphError as e:
        bar.close()
        return refused("bench", e)
    bar.close()
    summ = summary(rows)
    print(
        json.dumps({"summary": summ})
        if args.json
        else "summary: " + ", ".join(f"{k}={v}" for k, v in summ.items()),
        flush=True,
    )
    return 0


def evaluate_methods(
    graph: MissionGraph, methods: list[str], time_limit: float | None = None
) -> dict[str, Any]:
    """Exact expectation over all worlds of each method's distance and its regret against
    the privileged planner (exact tour with every edge state known): per method
    {expected_cost, expected_regret, max_regret} in metres."""
    from mission import baselines, evaluate

    worlds = list(evaluate.worlds(graph))
    privileged = [evaluate.privileged_cost(graph, w) for w, _ in worlds]
    out: dict[str, Any] = {}
    for m in methods:
        if m == "pcctp":
            sol = solve(graph, config=SolverConfig(time_limit_s=time_limit))
            if sol.status != "ok":
                out[m] = {"error": f"not solved within {time_limit} s"}
                continue
            pol = sol.policy()
            runs = [evaluate.run_policy(graph, pol["nodes"], pol["root"], w) for w, _ in worlds]
        elif m in baselines.STRATEGIES:
            strat = baselines.STRATEGIES[m]()
            runs = [evaluate.run_strategy(graph, strat, w) for w, _ in worlds]
        else:
            raise ValueError(
                f"unknown method {m!r}; known: pcctp, " + ", ".join(baselines.STRATEGIES)
            )
        bad = [r.error for r in runs if not r.ok]
        if bad:
            out[m] = {"error": f"{len(bad)} worlds failed: {bad[0]}"}
            continue
        regrets = [r.distance - c for r, c in zip(runs, privileged, strict=True)]
        out[m] = {
            "expected_cost": sum(p * r.distance for (_, p), r in zip(worlds, runs, strict=True)),
            "expected_regret": sum(p * g for (_, p), g in zip(worlds, regrets, strict=True)),
            "max_regret": max(regrets),
        }
    return out


def cmd_eval(args: argparse.Namespace) -> int:
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    try:
        args.time_limit = check_seconds(args.time_limit, "--time-limit")
        if str(args.graph).endswith(".jsonl"):
            per: dict[str, list[dict[str, float]]] = {m: [] for m in methods}
            n = 0
            for graph in load_instances(args.graph):
                n += 1
                res = evaluate_methods(graph, methods, args.time_limit)
                print(json.dumps({"name": graph.name, **res}), flush=True)
                for m in methods:
                    if "error" not in res[m]:
                        per[m].append(res[m])
            if n == 0:
                raise no_instances(args.graph)
            agg = {
                m: {
                    k: {
                        "mean": statistics.fmean(r[k] for r in rows),
                        "max": max(r[k] for r in rows),
                    }
                    for k in ("expected_cost", "expected_regret", "max_regret")
                }
                for m, rows in per.items()
                if rows
            }
            print(json.dumps({"summary": agg}))
            return 0
        graph = MissionGraph.load(args.graph)
        print(
            json.dumps(
                evaluate_methods(graph, methods, args.time_limit), indent=None if args.json else 1
            )
        )
        return 0
    except (GraphError, ValueError) as e:
        print(f"asv mission eval: {e}", file=sys.stderr)
        return 2


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="asv mission",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("solve", help="solve a mission graph exactly; write the policy")
    s.add_argument("graph", type=Path)
    s.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        help="policy file (default: GRAPH with .policy.json)",
    )
    s.add_argument("--time-limit", type=float, default=None, help="seconds (default: none)")
    s.set_defaults(fn=cmd_solve)
    b = sub.add_parser("bench", help="solve every instance of a JSON-lines file")
    b.add_argument("instances", type=Path)
    b.add_argument("--json", action="store_true", help="one JSON line per instance + summary")
    b.add_argument("--time-limit", type=float, default=20.0, help="seconds per instance")
    b.add_argument("--limit", type=int, default=None, help="only the first N instances")
    b.add_argument("--quiet", action="store_true", help="no progress bar")
    b.set_defaults(fn=cmd_bench)
    e = sub.add_parser("eval", help="exact expected cost and regret of methods over all worlds")
    e.add_argument("graph", type=Path, help="a *.graph.json, or a *.jsonl of instances")
    e.add_argument(
        "--methods",
        default="pcctp,tsp,greedy,cr",
        help="comma-separated: pcctp, tsp, greedy, cr (default all)",
    )
    e.add_argument("--json", action="store_true", help="compact JSON")
    e.add_argument("--time-limit", type=float, default=60.0, help="solver seconds")
    e.set_defaults(fn=cmd_eval)
    sub.add_parser(
        "build", help="water probability GeoTIFF → stochastic mission graph (asv mission build -h)"
    )
    sub.add_parser("show", help="plot a graph or a policy (asv mission show -h)")
    sub.add_parser("water", help="Sentinel-2 scenes → water probability GeoTIFF (-h)")
    sub.add_parser("synth", help="a synthetic Sentinel-2 L2A stack of a lake, with truth (-h)")
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in SUBTOOLS:  # commands with their own parser in their module
        import importlib

        return int(importlib.import_module(SUBTOOLS[argv[0]]).main(argv[1:]) or 0)
    args = build_parser().parse_args(argv)
    return int(args.fn(args))


if __name__ == "__main__":
    sys.exit(main())
