"""Anytime mode on the k = 15 instances with a 1 s limit (no arguments; JSON on stdout).

Per instance: status of the cut-short search, proven ``lower_bound``, the
completed policy's exact expected cost ``upper_bound`` (DAG recursion), ``gap``
(metres and fraction), policy size and wall seconds. Runs in ~15 s; the
check that every such policy executes in all 2^15 worlds
(``mission.evaluate.expected_cost``) takes minutes and is left to a manual
run; tests/mission/test_anytime.py does it on small graphs against the oracle.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.anytime import anytime_policy  # noqa: E402
from mission.graph import load_instances  # noqa: E402
from mission.pcctp import SolverConfig, solve  # noqa: E402

DEFAULT = ROOT.parent / "shared" / "bench" / "pcctp-k15.jsonl"
LIMIT_S = 1.0


def main() -> int:
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT
    if not path.exists():
        print(f"bench/anytime.py: {path} not found (../shared beside a checkout)", file=sys.stderr)
        print(json.dumps({"skipped": f"missing {path}"}))
        return 0
    rows = []
    for g in load_instances(path):
        t0 = time.perf_counter()
        sol = solve(g, config=SolverConfig(time_limit_s=LIMIT_S))
        ap = anytime_policy(g, sol)
        row = {
            "name": g.name,
            "status": sol.status,
            "lower_bound": ap.lower_bound,
            "upper_bound": ap.upper_bound,
            "gap": ap.gap,
            "gap_fraction": ap.gap / ap.upper_bound if ap.upper_bound else 0.0,
            "policy_nodes": len(ap.policy["nodes"]),
            "seconds": time.perf_counter() - t0,
        }
        print(json.dumps(row), file=sys.stderr, flush=True)
        rows.append(row)
    print(json.dumps({"limit_s": LIMIT_S, "instances": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
