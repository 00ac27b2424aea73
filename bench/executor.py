"""Executor benchmark: the onboard replan and the policy walker's step (no arguments; JSON on
stdout, logs on stderr; deterministic; a few seconds, well under 2 minutes on 2 cores).

What it measures
    Both on the example lake (``mission/examples/lake/lake.graph.json``, 8 nodes, 5 targets,
    4 stochastic edges), its policy solved once with ``mission.pcctp.solve``.

    * ``replan_ms``: a mid-mission state. The walker
      (``services.executor.walker.Walker``, default parameters) walks the policy in the
      world where every stochastic edge is open — arrivals reported at once, each sample
      confirmed after the hold — until it has started its ``MID_ACTION``-th action (3: after
      the first target and the strait's attempt) on a route leg holding a deterministic hop.
      The first deterministic edge of that leg's route is marked blocked;
      ``services.executor.replan.replan_state`` gives the state to replan from and
      ``services.executor.replan.replan`` re-solves it (the graph without the edge, AO*
      from the state, the policy validated and saved atomically next to the old one as
      ``*.replan-1.policy.json`` in a temporary folder). ``replan_ms`` is the p50 over
      ``REPLAN_RUNS`` (15) runs of that whole call's wall time (``ReplanResult.total_ms``);
      ``replan_ms_max`` the slowest; ``solve_ms_p50`` the search and policy construction
      alone. The issue's target is ``replan_ms`` < 1000.
    * ``step_us_p50``: microseconds per walker step (one ``start``, ``arrived``, ``tick`` or
      ``sample_done`` call, which return the outputs to publish) over full walks of the
      policy in every one of its 16 worlds (blocked attempts time out through ``tick``),
      repeated ``STEP_REPS`` (40) times: the p50 and p95 over all timed calls
      (``perf_counter_ns``), the number of ``steps`` timed and ``walks``.

Output keys: ``replan_ms``, ``replan_ms_p50`` (the same figure), ``replan_ms_max``,
``solve_ms_p50``, ``replan_runs``, ``replan_state`` (``at``, ``visited``, ``info``, the
blocked ``edge`` and the new policy's ``expected_cost_m``, ``nodes``, ``unreachable``),
``step_us_p50``, ``step_us_p95``, ``steps``, ``walks``, ``wall_s``, ``loadavg_1min`` (at the
start; results depend on the machine's load).
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mission.graph import MissionGraph  # noqa: E402
from mission.pcctp import solve  # noqa: E402
from mission.policy import Policy, policy_document  # noqa: E402
from services.executor.paths import known_edge  # noqa: E402
from services.executor.replan import replan, replan_state  # noqa: E402
from services.executor.walker import Walker  # noqa: E402

log = logging.getLogger("bench.executor")
LAKE = Path(__file__).resolve().parents[1] / "mission" / "examples" / "lake" / "lake.graph.json"
MID_ACTION = 3
REPLAN_RUNS = 15
STEP_REPS = 40
MAX_CALLS = 10_000


def lake_policy(path: Path = LAKE) -> Policy:
    """The example lake's policy, solved now."""
    g = MissionGraph.load(path)
    return Policy.from_dict(policy_document(g, solve(g)))


def step(w: Walker, world: tuple[bool, ...], t: float) -> tuple[str, float]:
    """The next walker call of a boat in ``world`` at clock ``t`` (s): its name and time."""
    if w.phase == "sampling":
        snap = w.snapshot(t)["sample"]
        if not snap["triggered"]:
            return "tick", t + w.params.sample_hold_s
        return "sample_done", t + 1.0
    cmd = w.current_command()
    if w.phase == "attempting" and not world[cmd.edge_id]:  # type: ignore[union-attr]
        return "tick", t + w.timer_left_s(t) + 1e-6
    return "arrived", t + 10.0


def walk(policy: Policy, world: tuple[bool, ...], timed: list[int] | None = None) -> Walker:
    """Walk ``policy`` to its end in ``world``; each call's ns appended to ``timed``."""
    w = Walker(policy)
    calls = {"tick": w.tick, "arrived": w.arrived, "sample_done": w.sample_done}
    t0 = time.perf_counter_ns()
    w.start(0.0)
    if timed is not None:
        timed.append(time.perf_counter_ns() - t0)
    t = 0.0
    for _ in range(MAX_CALLS):
        if w.phase in ("done", "aborted"):
            return w
        name, t = step(w, world, t)
        fn = calls[name]
        t0 = time.perf_counter_ns()
        fn(t)
        if timed is not None:
            timed.append(time.perf_counter_ns() - t0)
    raise RuntimeError(f"the walk in world {world} did not end within {MAX_CALLS} calls")


def mid_mission(policy: Policy, action: int = MID_ACTION) -> tuple[Walker, int]:
    """A walker that has started its ``action``-th action (every edge open) on a route leg
    with a deterministic hop, and the index of that leg's first deterministic edge."""
    g = policy.graph
    world = (True,) * g.k
    w = Walker(policy)
    w.start(0.0)
    t, actions, seen = 0.0, 1, w.node_id
    calls = {"tick": w.tick, "arrived": w.arrived, "sample_done": w.sample_done}
    for _ in range(MAX_CALLS):
        if w.phase in ("done", "aborted"):
            break
        if w.node_id != seen:
            actions, seen = actions + 1, w.node_id
        if actions >= action and w.phase in ("moving", "returning"):
            node = policy.nodes[w.node_id]  # type: ignore[index]
            route = [node["state"]["at"], *node["action"]["via"], node["action"]["to"]]
            info = node["state"]["info"]
            for a, b in zip(route[:-1], route[1:], strict=True):
                label, _ = known_edge(g, a, b, info)
                if a != b and label.startswith("edges["):
                    return w, int(label[len("edges[") : -1])
        name, t = step(w, world, t)
        calls[name](t)
    raise RuntimeError(f"no route leg with a deterministic hop from action {action} on")


def bench_replan(policy: Policy, runs: int = REPLAN_RUNS) -> dict[str, Any]:
    """``replan_ms`` and friends (module docstring) for ``policy``."""
    w, edge = mid_mission(policy)
    state = replan_state(w, edge)
    totals, solves = [], []
    with tempfile.TemporaryDirectory(prefix="bench-executor-") as tmp:
        path = Path(tmp) / "lake.policy.json"
        policy.save(path)
        res = None
        for _ in range(runs):
            res = replan(policy, state, edge, policy_path=path, k=1)
            totals.append(res.total_ms)
            solves.append(res.solve_ms)
        assert res is not None
        log.info("replan: %s (%.1f ms p50)", res.summary, statistics.median(totals))
    e = policy.graph.edges[edge]
    return {
        "replan_ms": statistics.median(totals),
        "replan_ms_p50": statistics.median(totals),
        "replan_ms_max": max(totals),
        "solve_ms_p50": statistics.median(solves),
        "replan_runs": runs,
        "replan_state": {
            "at": state.at,
            "visited": sorted(state.visited),
            "info": state.info,
            "edge": {"index": edge, "u": e.u, "v": e.v, "length_m": e.length},
            "expected_cost_m": res.expected_cost_m,
            "nodes": len(res.policy.nodes),
            "unreachable": list(res.unreachable),
        },
    }


def bench_steps(policy: Policy, reps: int = STEP_REPS) -> dict[str, Any]:
    """``step_us_p50`` and friends (module docstring) for ``policy``."""
    worlds = list(itertools.product((True, False), repeat=policy.graph.k))
    timed: list[int] = []
    walks = 0
    for _ in range(reps):
        for world in worlds:
            w = walk(policy, world, timed)
            assert w.phase == "done", (world, w.phase)
            walks += 1
    us = np.asarray(timed, dtype=np.float64) / 1e3
    log.info("walker: %d steps over %d walks, p50 %.1f µs", len(us), walks, np.median(us))
    return {
        "step_us_p50": float(np.percentile(us, 50)),
        "step_us_p95": float(np.percentile(us, 95)),
        "steps": len(us),
        "walks": walks,
    }


def run(replan_runs: int = REPLAN_RUNS, step_reps: int = STEP_REPS) -> dict[str, Any]:
    t0 = time.perf_counter()
    load = os.getloadavg()[0]
    policy = lake_policy()
    log.info(
        "example lake: policy of %d nodes, expected %.0f m", len(policy.nodes), policy.expected_cost
    )
    out = {**bench_replan(policy, replan_runs), **bench_steps(policy, step_reps)}
    out["wall_s"] = time.perf_counter() - t0
    out["loadavg_1min"] = load
    return out


def main() -> int:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(name)s: %(message)s")
    print(json.dumps(run(), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
