"""The mission report of an executor state folder: ``report.json``, ``report.md``, ``report.png``.

DESIGN "Files" (mission report): ``completed``, ``targets_reachable``, ``targets_sampled``,
``collisions``, ``interventions``, ``distance_m``, ``expected_cost_m``, ``edges`` (id →
A/T/U), ``wall_s``, ``time_scale``, plus the events. ``asv executor report STATE_DIR``
(:mod:`services.executor.cli`) renders it again from the folder at any time, also while a
mission runs.

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Simulations" and the field trials: a mission's distance
is compared with the policy's expected cost and with the privileged (clairvoyant) planner
that knows every edge's state (``mission.evaluate.privileged_cost``), here for the one world
the mission found.

The state folder (``--state-dir`` of ``asv run executor``) holds:

``state.json`` (required)
    :mod:`services.executor.statefile`'s file ``{"version": 1, "policy_sha256", "state"}``,
    as ``services/executor/node.py`` writes it. Its ``state`` object holds ``walker``:
    :meth:`Walker.snapshot` of the walker, and ``policy_path`` (or ``policy``): the path of
    the policy file that walker walks (relative paths are taken from the state folder, then
    from the working directory; after a replan it is the ``*.replan-<k>.policy.json``),
    whose SHA-256 must be ``policy_sha256``. Optional: ``sample_log`` (the sample log's file
    name in the folder, default ``samples.jsonl``), ``distance_m`` (the executor's odometer,
    m), ``saved_t`` (clock s of the save), ``policy_original`` (the mission's first policy
    file, before any replan; default the current one), ``time_scale`` (``ASV_TIME_SCALE``,
    default 1). A state without ``walker`` whose own keys are a walker snapshot is read as
    one.
``samples.jsonl``
    the sample log (:mod:`services.executor.samplelog`).
``events.jsonl`` (optional)
    the mission events, one JSON object per line, appended and fsynced by the executor
    (:func:`append_event`)::

        {"stamp": 1234.5, "kind": "edge_blocked", "text": "edge 0 untraversable ...",
         "data": {"edge_id": 0, "how": "timer", "elapsed_s": 180.0, "limit_s": 180.0}}

    ``stamp``: clock seconds (``common.clock``, the mission's possibly scaled time);
    ``kind``, ``text``, ``data``: the ``executor/events`` message's fields (the walker's
    :class:`~services.executor.walker.Event`; non-finite numbers in ``data`` are written as
    null). The report reads the walker's kinds (``start``, ``action``, ``attempt``,
    ``edge_open`` / ``edge_blocked`` with ``how`` timer|arrival|forced, ``sampling``,
    ``sampler``, ``pause``, ``resume``, ``abort``, ``aborted``, ``skip``, ``done``) and
    three the node adds: ``command`` (one per operator command on ``executor/command``:
    ``data {op, ok, error}`` plus the command's arguments), ``replan``
    (:meth:`services.executor.replan.ReplanResult.event`) and ``collision`` (one per new
    contact seen on ``sim/truth``: ``data {collisions}`` the simulator's running count). A
    corrupt line is refused naming its line; a truncated last line (a crash mid-write) is
    dropped with a warning.
``track.csv`` (optional)
    the boat's track, header ``stamp,x,y`` (clock s, ENU m), one fix per line.

Figures (all distances metres):

* ``distance_m``: the length of the track polyline when ``track.csv`` exists (GPS noise
  lengthens it), else the state's ``distance_m``, else None (``distance_source`` says which).
* ``expected_cost_m``: the first policy's expected cost; ``branch_cost_m``: the cost the
  policy states for the branch taken in the world as it turned out (its action costs plus
  each attempted edge's length or blocked cost; an edge still ``A`` counts as open, listed in
  ``branch_assumes_open``); None after a replan (the branch then spans several policies).
* ``optimum_m``: the clairvoyant cost of the world as it turned out
  (``mission.evaluate.privileged_cost``: the shortest closed walk from the start through
  every reachable target) on the final graph (without the edges replans removed), the edges
  still ``A`` taken as blocked (only what was proven open); ``optimum_if_unknown_open_m``
  with them open.
* ``targets_reachable``: targets reachable from the start over the final graph's
  deterministic edges and the stochastic edges not found blocked; ``targets_sampled``: the
  sample log's.
* ``interventions``: operator commands (``command`` events other than ``load`` and
  ``start``; without any ``command`` event, the walker's ``pause``, ``resume``, ``abort``,
  ``skip`` events and forced edge decisions); ``collisions``: from ``collision`` events
  (null without an events log).
* ``durations_s``: clock seconds per phase (moving, attempting, sampling, returning,
  paused) from the events, ``mission_s`` from the first ``start`` to ``done`` / ``aborted``
  (while the mission runs: to the latest of the last event, the snapshot's ``t`` and the
  track's last stamp), ``wall_s`` = ``mission_s`` / ``time_scale``.

Every input that cannot be read is refused with a :class:`ReportError` naming the file (and
line) and the reason; nothing is written then.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from common.fileio import atomic_write_json, atomic_write_text, read_if_exists
from common.mbtiles import MBTiles
from common.plotting import pyplot, save_png
from common.tilemap import TileMapError, draw_base_map
from mission.evaluate import initial_info, privileged_cost
from mission.graph import MissionGraph
from mission.policy import Policy, PolicyError
from mission.show import (
    DPI,
    EDGE_GREY,
    KIND_COLOURS,
    TARGET_COLOUR,
    edge_polyline,
    node_positions,
    point_along,
)
from services.executor import samplelog, statefile
from services.executor.eventlog import (  # noqa: F401 - re-exported for the report's readers
    EVENTS_FILE,
    TRACK_FILE,
    append_event,
    event_record,
)
from services.executor.replan import reachable, removed_edges
from services.executor.walker import Walker

log = logging.getLogger("asv.executor")

STATE_FILE = "state.json"
SAMPLES_FILE = "samples.jsonl"
REPORT_JSON, REPORT_MD, REPORT_PNG = "report.json", "report.md", "report.png"

REPORT_VERSION = 1
OPERATOR_KINDS = ("pause", "resume", "abort", "skip")
"""Walker event kinds that are operator commands (used without ``command`` events)."""
NOT_INTERVENTIONS = ("load", "start")
"""``command`` ops that set a mission up rather than intervene in it."""
REPLAN_KEYS = ("k", "path", "edge", "at", "unreachable", "lost", "expected_cost_m", "total_ms")
"""The fields of a ``replan`` event's data copied into the report."""


class ReportError(ValueError):
    """A state folder that cannot be reported; the message names the file and the reason."""


# --------------------------------------------------------------------------- events log


def _event_line(path: Path, i: int, raw: bytes) -> dict[str, Any]:
    try:
        d = json.loads(raw.decode("utf-8"))
        if not isinstance(d, dict) or set(d) != {"stamp", "kind", "text", "data"}:
            raise ValueError("expected an object with the keys stamp, kind, text, data")
        if not isinstance(d["data"], dict):
            raise ValueError("data is not an object")
        return event_record(d["stamp"], d["kind"], d["text"], d["data"])
    except (UnicodeDecodeError, ValueError, TypeError) as exc:
        raise ReportError(f"{path}:{i}: corrupt event record: {exc}") from exc


def load_events(path: str | Path) -> list[dict[str, Any]]:
    """The records of the events log at ``path`` in file order ([] when it does not exist);
    ReportError naming the line of a corrupt record."""
    p = Path(path)
    try:
        data = read_if_exists(p)
    except OSError as exc:
        raise ReportError(f"cannot read the events log {p}: {exc}") from exc
    if data is None:
        return []
    lines = data.split(b"\n")
    tail = lines.pop()  # b"" when the file ends with a newline
    out = [_event_line(p, i, raw) for i, raw in enumerate(lines, start=1)]
    if tail:
        try:
            out.append(_event_line(p, len(lines) + 1, tail))
        except ReportError as exc:
            log.warning("%s: dropping a truncated last line: %s", p, exc)
    return out


# --------------------------------------------------------------------------- track


def load_track(path: str | Path) -> np.ndarray | None:
    """``(n, 3)`` float64 ``stamp, x, y`` (clock s, ENU m) of ``track.csv``; None when the
    file does not exist. ReportError naming the line of a bad row; a truncated last line
    (no newline) is dropped with a warning."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"cannot read the track {p}: {exc}") from exc
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        raise ReportError(f"{p}: empty (expected the header stamp,x,y)")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in ("stamp", "x", "y") if c not in header]
    if missing:
        raise ReportError(f"{p}:1: header {header} lacks {missing} (expected stamp,x,y)")
    cols = [header.index(c) for c in ("stamp", "x", "y")]
    out = []
    last = len(rows)
    for i, row in enumerate(rows[1:], start=2):
        try:
            vals = [float(row[c]) for c in cols]
            if not all(math.isfinite(v) for v in vals):
                raise ValueError("non-finite value")
        except (IndexError, ValueError) as exc:
            if i == last and not text.endswith("\n"):
                log.warning("%s: dropping a truncated last line %d", p, i)
                break
            raise ReportError(f"{p}:{i}: bad track row {row!r}: {exc}") from exc
        out.append(vals)
    return np.asarray(out, dtype=np.float64).reshape(-1, 3)


def track_length_m(track: np.ndarray) -> float:
    """Length of the track polyline (the ``x, y`` columns), metres."""
    if len(track) < 2:
        return 0.0
    return float(np.hypot(*np.diff(track[:, 1:3], axis=0).T).sum())


# --------------------------------------------------------------------------- inputs


@dataclass
class MissionRecord:
    """Everything read (and checked) from a state folder."""

    state_dir: Path
    policy_path: Path
    policy: Policy
    original: Policy
    snapshot: dict[str, Any]
    state: dict[str, Any]
    samples: list[samplelog.SampleRecord]
    events: list[dict[str, Any]]
    track: np.ndarray | None
    warnings: list[str] = field(default_factory=list)


def _resolve(state_dir: Path, value: Any, key: str, where: Path) -> Path:
    if not isinstance(value, str) or not value:
        raise ReportError(f"{where}: state.{key} {value!r} is not a policy file path")
    p = Path(value)
    if p.is_absolute():
        return p
    for base in (state_dir, Path.cwd()):
        if (base / p).is_file():
            return base / p
    return state_dir / p


def load_record(state_dir: str | Path, policy: str | Path | None = None) -> MissionRecord:
    """Read and check a state folder (module docstring); ``policy`` overrides the state's
    ``policy`` path. ReportError names the file and the reason for anything refused: no or
    corrupt ``state.json``, a policy that cannot be loaded or whose SHA-256 is not the
    state's, a walker snapshot that does not fit the policy, a corrupt sample log, events log
    or track."""
    d = Path(state_dir)
    if not d.is_dir():
        raise ReportError(f"{d}: not a folder")
    sp = d / STATE_FILE
    try:
        raw = json.loads(sp.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ReportError(f"{d}: no {STATE_FILE} (not an executor state folder)") from exc
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ReportError(f"corrupt executor state file {sp}: {exc}") from exc
    inner = raw.get("state") if isinstance(raw, dict) else None
    if not isinstance(inner, dict):
        raise ReportError(f"corrupt executor state file {sp}: no state object")
    key = "policy_path" if "policy_path" in inner else "policy"
    pp = Path(policy) if policy is not None else _resolve(d, inner.get(key), key, sp)
    if policy is not None and inner.get("policy_original") not in (None, inner.get(key)):
        # The mission's own policy file names the mission; after a replan the walker
        # walks the state's current (replan) policy.
        op = _resolve(d, inner["policy_original"], "policy_original", sp)
        if op.resolve() == pp.resolve():
            pp = _resolve(d, inner.get(key), key, sp)
    try:
        pol = Policy.load(pp)
        state = statefile.load(sp, statefile.policy_hash(pp))
    except (PolicyError, statefile.StateFileError) as exc:
        raise ReportError(str(exc)) from exc
    original = pol
    if state.get("policy_original") not in (None, state.get(key)):
        op = _resolve(d, state["policy_original"], "policy_original", sp)
        try:
            original = Policy.load(op)
        except PolicyError as exc:
            raise ReportError(str(exc)) from exc
    snap = state.get("walker")
    if snap is None and {"phase", "node", "edges"} <= set(state):
        snap = state
    if not isinstance(snap, dict):
        raise ReportError(f"{sp}: state.walker (the walker snapshot) is missing")
    try:
        t = snap.get("t")
        Walker.restore(pol, snap, 0.0 if t is None else float(t))
    except (ValueError, TypeError) as exc:
        raise ReportError(f"{sp}: the walker snapshot does not fit {pp}: {exc}") from exc
    try:
        name = state.get("sample_log") or SAMPLES_FILE
        if not isinstance(name, str) or Path(name).name != name:
            raise ReportError(f"{sp}: state.sample_log {name!r} is not a file name")
        samples = samplelog.load(d / name)
    except samplelog.SampleLogError as exc:
        raise ReportError(str(exc)) from exc
    rec = MissionRecord(
        state_dir=d,
        policy_path=pp,
        policy=pol,
        original=original,
        snapshot=snap,
        state=state,
        samples=samples,
        events=load_events(d / EVENTS_FILE),
        track=load_track(d / TRACK_FILE),
    )
    logged = {s.target_id for s in samples}
    if logged != set(snap["sampled"]):
        rec.warnings.append(
            f"the sample log holds targets {sorted(logged)} but the walker sampled "
            f"{sorted(snap['sampled'])}"
        )
    return rec


# --------------------------------------------------------------------------- figures


def _name(graph: MissionGraph, node: int) -> str:
    nodes = graph.nodes
    if nodes is not None and 0 <= node < len(nodes) and nodes[node].get("name"):
        return str(nodes[node]["name"])
    return f"node {node}"


def branch_cost(policy: Policy, info: str) -> tuple[float, list[int]]:
    """The cost (m) the policy states for its branch under the edge letters ``info``
    (action costs plus, per attempt, the edge's length when ``T`` or ``A``, its blocked
    cost when ``U``) and the ids of the attempted edges still ``A`` (assumed open)."""
    g = policy.graph
    cost, assumed = 0.0, []
    nid: int | None = policy.root
    for _ in range(len(policy.nodes) + 1):
        if nid is None:
            break
        node = policy.nodes[nid]
        act = node["action"]
        cost += float(act["cost"])
        if act["kind"] == "home":
            break
        if act["kind"] == "move":
            nid = node["next"]
            continue
        e = act["edge_id"]
        and_node = policy.nodes[node["next"]]
        if info[e] == "U":
            cost += g.stochastic_edges[e].blocked_cost
            nid = and_node["blocked"]
        else:
            if info[e] == "A":
                assumed.append(e)
            cost += g.stochastic_edges[e].length
            nid = and_node["traversable"]
    return cost, assumed


def _known(graph: MissionGraph, info: str) -> str:
    """``info`` with an ``A`` on a sure edge (p_block 0 or 1) replaced by its known state."""
    sure = initial_info(graph)
    return "".join(s if c == "A" and s != "A" else c for c, s in zip(info, sure, strict=True))


def _durations(events: Sequence[dict[str, Any]], snap_t: float | None) -> dict[str, Any]:
    """Clock seconds per phase and of the mission, from the events (module docstring)."""
    per = dict.fromkeys(("moving", "attempting", "sampling", "returning", "paused"), 0.0)
    start = end = None
    phase: str | None = None
    before_pause: str | None = None
    last_t: float | None = None
    for ev in events:
        t, kind = ev["stamp"], ev["kind"]
        if start is None and kind != "start":
            continue
        if start is None:
            start = t
        if phase is not None and last_t is not None and end is None:
            per[phase] += max(0.0, t - last_t)
        last_t = t
        if end is not None:
            continue
        if kind == "pause":
            before_pause, phase = phase, "paused"
        elif kind == "resume":
            phase = before_pause
        elif kind in ("start", "action"):
            phase = "returning" if ev["data"].get("action") == "home" else "moving"
        elif kind == "attempt":
            phase = "attempting"
        elif kind == "sampling":
            phase = "sampling"
        elif kind == "abort":
            phase = "returning"
        elif kind in ("done", "aborted"):
            end, phase = t, None
    if start is None:
        return {"mission_s": None, "per_phase_s": per, "started": None, "ended": None}
    stop = end if end is not None else max(last_t or start, snap_t or start)
    if end is None and phase is not None and last_t is not None and stop > last_t:
        per[phase] += stop - last_t
    return {"mission_s": stop - start, "per_phase_s": per, "started": start, "ended": end}


def summarise(rec: MissionRecord) -> dict[str, Any]:
    """The ``report.json`` object of a checked state folder."""
    pol, g, snap, events = rec.policy, rec.policy.graph, rec.snapshot, rec.events
    letters = str(snap["edges"])
    info = _known(g, letters)
    phase = snap["phase"]
    completed = phase == "done"
    status = {"done": "completed", "aborted": "aborted", "idle": "not started"}.get(
        phase, f"in progress (phase {phase})"
    )
    # targets
    reach = reachable(g, g.start, info)
    reachable_t = [t for t in g.targets if t in reach]
    sampled = [s.target_id for s in rec.samples]
    skipped = [int(t) for t in snap["skipped"]]
    pending = [t for t in reachable_t if t not in sampled and t not in skipped]
    # distance
    if rec.track is not None:
        distance, source = track_length_m(rec.track), "track"
    elif isinstance(rec.state.get("distance_m"), int | float):
        distance, source = float(rec.state["distance_m"]), "state"
    else:
        distance, source = None, None
    # policy figures
    replan_events = [e for e in events if e["kind"] == "replan"]
    removed = removed_edges(g)
    replanned = bool(removed) or bool(replan_events) or rec.original is not pol
    branch, assumed = (None, []) if replanned else branch_cost(pol, info)
    world_blocked = tuple(c == "T" for c in info)
    world_open = tuple(c != "U" for c in info)
    optimum = privileged_cost(g, world_blocked)
    optimum_open = privileged_cost(g, world_open)
    expected = float(rec.original.expected_cost)
    # edges
    decided: dict[int, dict[str, Any]] = {}
    for e in events:
        if e["kind"] in ("edge_open", "edge_blocked") and isinstance(e["data"].get("edge_id"), int):
            decided[e["data"]["edge_id"]] = {
                "how": e["data"].get("how"),
                "elapsed_s": e["data"].get("elapsed_s"),
                "limit_s": e["data"].get("limit_s"),
                "stamp": e["stamp"],
            }
    edges = {str(i): c for i, c in enumerate(letters)}
    edge_rows = [
        {
            "id": i,
            "u": se.u,
            "v": se.v,
            "kind": se.kind,
            "p_block": se.p_block,
            "length_m": se.length,
            "outcome": letters[i],
            **decided.get(i, {}),
        }
        for i, se in enumerate(g.stochastic_edges)
    ]
    # operator commands, collisions
    commands = [e for e in events if e["kind"] == "command"]
    if commands:
        ops = [
            {
                "stamp": e["stamp"],
                "op": e["data"].get("op"),
                "ok": e["data"].get("ok"),
                "text": e["text"],
            }
            for e in commands
        ]
        interventions = sum(
            1 for o in ops if o["op"] not in NOT_INTERVENTIONS and o["ok"] is not False
        )
    else:
        ops = [
            {"stamp": e["stamp"], "op": e["kind"], "ok": True, "text": e["text"]}
            for e in events
            if e["kind"] in OPERATOR_KINDS
            or (e["kind"] in ("edge_open", "edge_blocked") and e["data"].get("how") == "forced")
        ]
        for o in ops:
            if o["op"] in ("edge_open", "edge_blocked"):
                o["op"] = "force"
        interventions = len(ops)
    hits = [e for e in events if e["kind"] == "collision"]
    counts = [e["data"]["collisions"] for e in hits if isinstance(e["data"].get("collisions"), int)]
    if (rec.state_dir / EVENTS_FILE).exists():
        collisions: int | None = max(counts) if counts else len(hits)
    else:
        collisions = None
    # durations
    latest = [
        x
        for x in (snap.get("t"), rec.state.get("saved_t"))
        if isinstance(x, int | float) and not isinstance(x, bool)
    ]
    if rec.track is not None and len(rec.track):
        latest.append(float(rec.track[-1, 0]))
    dur = _durations(events, max(latest, default=None))
    scale = rec.state.get("time_scale", 1.0)
    if isinstance(scale, bool) or not isinstance(scale, int | float) or not scale > 0:
        rec.warnings.append(f"time_scale {scale!r} is not a number > 0: 1 assumed")
        scale = 1.0
    wall = None if dur["mission_s"] is None else dur["mission_s"] / float(scale)

    def ratio(a: float | None, b: float | None) -> float | None:
        return None if a is None or b is None or b <= 0 else a / b

    return {
        "version": REPORT_VERSION,
        "mission": g.name,
        "policy": str(rec.policy_path),
        "status": status,
        "completed": completed,
        "phase": phase,
        "targets": {str(t): _name(g, t) for t in g.targets},
        "targets_reachable": reachable_t,
        "targets_unreachable": [t for t in g.targets if t not in reach],
        "targets_sampled": sampled,
        "targets_skipped": skipped,
        "targets_pending": pending,
        "samples": [s.to_dict() for s in rec.samples],
        "distance_m": distance,
        "distance_source": source,
        "expected_cost_m": expected,
        "branch_cost_m": branch,
        "branch_assumes_open": assumed,
        "optimum_m": optimum,
        "optimum_if_unknown_open_m": optimum_open,
        "distance_over_expected": ratio(distance, expected),
        "distance_over_branch": ratio(distance, branch),
        "distance_over_optimum": ratio(distance, optimum),
        "edges": edges,
        "edge_outcomes": edge_rows,
        "removed_edges": removed,
        "replans": [
            {"stamp": e["stamp"], "text": e["text"], **{k: e["data"].get(k) for k in REPLAN_KEYS}}
            for e in replan_events
        ],
        "interventions": interventions,
        "operator_commands": ops,
        "collisions": collisions,
        "durations_s": {**dur["per_phase_s"], "mission_s": dur["mission_s"]},
        "started_stamp": dur["started"],
        "ended_stamp": dur["ended"],
        "wall_s": wall,
        "time_scale": float(scale),
        "track_points": None if rec.track is None else len(rec.track),
        "warnings": list(rec.warnings),
        "events": list(events),
    }


# --------------------------------------------------------------------------- rendering


def _m(x: float | None, unit: str = " m") -> str:
    return "–" if x is None else f"{x:,.0f}{unit}"


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100.0 * x:.0f} %"


def markdown(report: Mapping[str, Any]) -> str:
    """``report.md``: the report for people (tables of targets, distance, edges, times)."""
    r = report
    names = r["targets"]

    def tl(ids: Sequence[int]) -> str:
        return ", ".join(f"{names.get(str(t), t)} ({t})" for t in ids) or "none"

    dur = r["durations_s"]
    lines = [
        f"# Mission report: {r['mission'] or 'mission'}",
        "",
        f"**{r['status']}** — {len(r['targets_sampled'])} of {len(r['targets_reachable'])} "
        f"reachable targets sampled, {_m(r['distance_m'])} travelled "
        f"(expected {_m(r['expected_cost_m'])}), {r['interventions']} intervention(s), "
        f"collisions {'unknown' if r['collisions'] is None else r['collisions']}.",
        "",
        f"Policy: `{r['policy']}`",
        "",
        "## Targets",
        "",
        f"- sampled: {tl(r['targets_sampled'])}",
        f"- skipped: {tl(r['targets_skipped'])}",
        f"- reachable, not yet sampled: {tl(r['targets_pending'])}",
        f"- unreachable (given up): {tl(r['targets_unreachable'])}",
        "",
    ]
    if r["samples"]:
        lines += [
            "| target | stamp (s) | lat | lon | off target (m) | depth (m) |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for s in r["samples"]:
            depth = "–" if s["depth_m"] is None else f"{s['depth_m']:.2f}"
            lines.append(
                f"| {s['name']} ({s['target_id']}) | {s['stamp']:.1f} | {s['lat']:.6f} | "
                f"{s['lon']:.6f} | {s['distance_m']:.1f} | {depth} |"
            )
        lines.append("")
    lines += [
        "## Distance",
        "",
        "| figure | metres | travelled / figure |",
        "|---|---:|---:|",
        f"| travelled ({r['distance_source'] or 'unknown'}) | {_m(r['distance_m'], '')} | |",
        f"| policy's expected cost | {_m(r['expected_cost_m'], '')} | "
        f"{_pct(r['distance_over_expected'])} |",
        f"| policy's cost of the branch taken | {_m(r['branch_cost_m'], '')} | "
        f"{_pct(r['distance_over_branch'])} |",
        f"| optimum for the world as it turned out | {_m(r['optimum_m'], '')} | "
        f"{_pct(r['distance_over_optimum'])} |",
        f"| optimum if the untried edges were open | {_m(r['optimum_if_unknown_open_m'], '')} | |",
        "",
    ]
    if r["branch_assumes_open"]:
        lines += [f"Branch cost assumes untried edge(s) {r['branch_assumes_open']} open.", ""]
    lines += [
        "## Stochastic edges",
        "",
        "| id | nodes | kind | p_block | outcome | decided by | elapsed / limit (s) |",
        "|---:|---|---|---:|:---:|---|---|",
    ]
    for e in r["edge_outcomes"]:
        el = (
            f"{e['elapsed_s']:.0f} / {e['limit_s']:.0f}"
            if isinstance(e.get("elapsed_s"), int | float)
            and isinstance(e.get("limit_s"), int | float)
            else "–"
        )
        lines.append(
            f"| {e['id']} | {e['u']}–{e['v']} | {e['kind']} | {e['p_block']:.2f} | "
            f"{e['outcome']} | {e.get('how') or '–'} | {el} |"
        )
    lines.append("")
    if r["removed_edges"] or r["replans"]:
        lines += ["## Replans", ""]
        for p in r["replans"]:
            lines.append(f"- {p['stamp']:.1f} s: {p['text']}")
        for e in r["removed_edges"]:
            lines.append(f"- removed edge {e['u']}–{e['v']} ({e['length_m']:.0f} m)")
        lines.append("")
    lines += [
        "## Durations",
        "",
        "| phase | clock s |",
        "|---|---:|",
        *(
            f"| {k} | {dur[k]:.0f} |"
            for k in ("moving", "attempting", "sampling", "returning", "paused")
        ),
        f"| mission | {_m(dur['mission_s'], '')} |",
        "",
        f"Wall time {_m(r['wall_s'], ' s')} at time scale {r['time_scale']:g}.",
        "",
        "## Operator commands",
        "",
    ]
    if r["operator_commands"]:
        lines += [f"- {o['stamp']:.1f} s: {o['op']} — {o['text']}" for o in r["operator_commands"]]
    else:
        lines.append("none")
    lines.append("")
    if r["warnings"]:
        lines += ["## Warnings", "", *(f"- {w}" for w in r["warnings"]), ""]
    lines += [f"![track over the graph]({REPORT_PNG})", ""]
    return "\n".join(lines)


TARGET_RED, OPEN_GREEN, BLOCKED_RED, TRACK_BLUE = TARGET_COLOUR, "#2ca02c", "#d62728", "#1f3fbf"


def _base_map(ax: Any, g: MissionGraph, tiles: str | Path | MBTiles, box: list[float]) -> None:
    """Draw the tiles' mosaic of ``box`` (ENU m) under everything, with the attribution in
    the lower right corner; a warning (and no base map) when the tiles cannot be used."""
    if g.xy is None or g.origin is None:
        log.warning("report.png without the base map: the graph has no xy or no origin")
        return
    o = g.origin
    try:
        draw_base_map(ax, tiles, (o["lat0"], o["lon0"], o.get("alt0", 0.0)), box)
    except TileMapError as e:
        log.warning("report.png without the base map: %s", e)


def figure(
    rec: MissionRecord, report: Mapping[str, Any], tiles: str | Path | MBTiles | None = None
) -> Any:
    """``report.png``'s matplotlib figure: the mission's first graph on ENU metres
    (deterministic edges grey, stochastic ones by kind with their id, targets red, the start a
    star; ``mission.show``'s colours and geometry), the edges replans removed dashed red, the
    stochastic edges found open / blocked marked, the sampled targets ringed green and the
    track (when recorded) in blue. With ``tiles`` (an MBTiles file, path or open) and a graph
    with xy and an ``origin``, the base map of the figure's box is drawn underneath
    (:func:`common.tilemap.tile_mosaic`); tiles that cannot be used are logged and left out."""
    plt = pyplot()
    from matplotlib.lines import Line2D

    g = rec.original.graph
    xy = node_positions(g)
    has_xy = g.xy is not None
    track = rec.track if rec.track is not None and len(rec.track) else None
    allp = np.vstack([xy] if track is None else [xy, track[:, 1:3]])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    pad = 0.08 * float(max(hi - lo)) or 1.0
    box = [lo[0] - pad, lo[1] - pad, hi[0] + pad, hi[1] + pad]
    fig, ax = plt.subplots(figsize=(8.5, 8.5), dpi=DPI, layout="constrained")
    if tiles is not None:
        _base_map(ax, g, tiles, box)
    for e in g.edges:
        line = edge_polyline(e, xy, has_xy)
        ax.plot(line[:, 0], line[:, 1], color=EDGE_GREY, lw=0.8, alpha=0.6, zorder=1)
    for e in report["removed_edges"]:
        line = np.asarray(e["path"]) if e.get("path") and has_xy else xy[[e["u"], e["v"]]]
        ax.plot(line[:, 0], line[:, 1], "--", color=BLOCKED_RED, lw=2.5, zorder=4)
    letters = list(report["edges"].values())
    for i, se in enumerate(g.stochastic_edges):
        line = edge_polyline(se, xy, has_xy)
        colour = KIND_COLOURS.get(se.kind, KIND_COLOURS["pinch"])
        ax.plot(
            line[:, 0],
            line[:, 1],
            color=colour,
            lw=2.0 + 5.0 * se.p_block,
            zorder=3,
            solid_capstyle="butt",
        )
        mid = point_along(line, 0.5)
        c = letters[i] if i < len(letters) else "A"
        if c in "TU":
            ax.scatter(
                [mid[0]],
                [mid[1]],
                marker="o" if c == "T" else "X",
                s=120,
                zorder=10,
                c=OPEN_GREEN if c == "T" else BLOCKED_RED,
                edgecolors="black",
                linewidths=0.6,
            )
        ax.annotate(
            f"e{i} {c}",
            mid,
            xytext=(8, 8),
            textcoords="offset points",
            fontsize=8,
            zorder=9,
            bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": colour, "alpha": 0.85},
        )
    targets = list(g.targets)
    if targets:
        ax.scatter(
            xy[targets, 0],
            xy[targets, 1],
            s=70,
            c=TARGET_RED,
            edgecolors="black",
            linewidths=0.6,
            zorder=7,
        )
    sampled = report["targets_sampled"]
    if sampled:
        ax.scatter(
            xy[sampled, 0],
            xy[sampled, 1],
            s=260,
            facecolors="none",
            edgecolors=OPEN_GREEN,
            linewidths=2.5,
            zorder=8,
        )
    ax.scatter([xy[g.start, 0]], [xy[g.start, 1]], marker="*", s=260, c="black", zorder=9)
    for i in range(g.n_nodes):
        ax.annotate(
            _name(g, i),
            xy[i],
            xytext=(6, -14),
            textcoords="offset points",
            fontsize=9,
            color=TARGET_RED if i in targets else "#333333",
            fontweight="bold" if i in targets or i == g.start else "normal",
            zorder=9,
        )
    if track is not None:
        from matplotlib import patheffects

        halo = [patheffects.withStroke(linewidth=3.2, foreground="white", alpha=0.8)]
        ax.plot(track[:, 1], track[:, 2], color=TRACK_BLUE, lw=1.4, alpha=0.9, zorder=6,
                path_effects=halo)  # fmt: skip  # a white halo: visible over blue water
        ax.scatter([track[-1, 1]], [track[-1, 2]], marker="^", s=70, c=TRACK_BLUE, zorder=11)
    ax.set_xlim(box[0], box[2])
    ax.set_ylim(box[1], box[3])
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlabel("east (m)" if has_xy else "(the graph has no xy)")
    ax.set_ylabel("north (m)" if has_xy else "")
    handles = [
        Line2D([], [], color=EDGE_GREY, lw=1, label="edge"),
        Line2D([], [], color=KIND_COLOURS["pinch"], lw=4, label="pinch (width ~ p_block)"),
        Line2D([], [], color=KIND_COLOURS["windy"], lw=4, label="windy (width ~ p_block)"),
        Line2D([], [], ls="--", color=BLOCKED_RED, lw=2.5, label="found blocked (replan)"),
        Line2D([], [], marker="o", ls="", mfc=OPEN_GREEN, mec="black", ms=9, label="edge open"),
        Line2D([], [], marker="X", ls="", mfc=BLOCKED_RED, mec="black", ms=9, label="edge blocked"),
        Line2D([], [], marker="o", ls="", mfc=TARGET_RED, mec="black", ms=8, label="target"),
        Line2D(
            [], [], marker="o", ls="", mfc="none", mec=OPEN_GREEN, mew=2.5, ms=13, label="sampled"
        ),
        Line2D([], [], marker="*", ls="", color="black", ms=13, label="start"),
        Line2D([], [], color=TRACK_BLUE, lw=1.4, label="track"),
    ]
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.08),
        ncol=4,
        fontsize=8,
        frameon=False,
    )
    dist = report["distance_m"]
    ax.set_title(
        f"{report['mission'] or 'mission'}: {report['status']}, "
        f"{len(sampled)}/{len(report['targets_reachable'])} sampled, "
        f"{'distance unknown' if dist is None else _m(dist)}"
        f" (expected {_m(report['expected_cost_m'])})",
        fontsize=11,
    )
    return fig


def write_report(
    state_dir: str | Path,
    policy: str | Path | None = None,
    png: bool = True,
    tiles: str | Path | MBTiles | None = None,
) -> dict[str, Path]:
    """Read the state folder and write ``report.json``, ``report.md`` and (``png``)
    ``report.png`` into it, each atomically; returns their paths by name (json, md, png).
    ``tiles``: an MBTiles base map to draw under ``report.png`` (see :func:`figure`).
    ReportError (nothing written) when the folder is refused."""
    rec = load_record(state_dir, policy)
    report = summarise(rec)
    d = rec.state_dir
    out = {"json": d / REPORT_JSON, "md": d / REPORT_MD}
    atomic_write_json(out["json"], report)
    atomic_write_text(out["md"], markdown(report))
    if png:
        out["png"] = save_png(figure(rec, report, tiles), d / REPORT_PNG, DPI)
    return out
