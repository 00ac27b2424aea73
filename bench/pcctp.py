"""PCCTP solver benchmark on the published instances (no arguments; JSON on stdout).

Solves every instance of ``../shared/bench/pcctp-dev.jsonl`` (or the files given
as arguments) one after the other in this process, nothing cached across
instances, and prints one JSON object: the ``asv mission bench`` summary
(n, solved, median_s, p90_s, p99_s, max_s) plus the comparison with the
lines' ``optimal`` (independent exhaustive solver) and ``reference`` (the
published PCCTP-AO* implementation) values, which the solver never reads:
``optimal_n``, ``optimal_matched`` (1e-6 relative), ``above_reference``,
``beats_reference`` (cheaper by more than 1e-6 relative), and the median
per-instance ``speedup_median`` = reference seconds / our seconds (the
reference's 20 s timeouts count as 20 s). Per-instance rows go to stderr.
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.cli import bench_instance, summary  # noqa: E402
from mission.graph import load_instances  # noqa: E402

DEFAULT = ROOT.parent / "shared" / "bench" / "pcctp-dev.jsonl"
TIME_LIMIT_S = 20.0


def run(path: Path, time_limit_s: float = TIME_LIMIT_S) -> dict:
    rows, n_opt, matched, above, beats, speedups = [], 0, 0, 0, 0, []
    for graph in load_instances(path):
        row = bench_instance(graph, time_limit_s)
        rows.append(row)
        cost = row["expected_cost"]
        opt = graph.extra.get("optimal", {}).get("expected_cost")
        ref = graph.extra.get("reference", {})
        if opt is not None:
            n_opt += 1
            matched += cost is not None and abs(cost - opt) <= 1e-6 * abs(opt)
        if ref.get("expected_cost") is not None and cost is not None:
            above += cost > ref["expected_cost"] * (1 + 1e-9)
            beats += cost < ref["expected_cost"] * (1 - 1e-6)
        if ref.get("seconds") is not None and row["seconds"] > 0:
            speedups.append(ref["seconds"] / row["seconds"])
        print(json.dumps(row), file=sys.stderr, flush=True)
    out = {
        "instances": str(path),
        **summary(rows),
        "optimal_n": n_opt,
        "optimal_matched": matched,
        "above_reference": above,
        "beats_reference": beats,
        "speedup_median": statistics.median(speedups) if speedups else None,
        "expansions_max": max((r["expansions"] for r in rows), default=0),
    }
    return out


def main(default: Path = DEFAULT, time_limit_s: float = TIME_LIMIT_S) -> int:
    paths = [Path(a) for a in sys.argv[1:]] or [default]
    missing = [str(p) for p in paths if not p.exists()]
    if missing:
        print(
            f"bench/pcctp.py: instance file(s) not found: {missing} "
            "(they live in ../shared beside a development checkout)",
            file=sys.stderr,
        )
        print(json.dumps({"skipped": f"missing {missing}"}))
        return 0
    print(
        json.dumps(
            [run(p, time_limit_s) for p in paths] if len(paths) > 1 else run(paths[0], time_limit_s)
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
