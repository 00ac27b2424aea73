"""The autonomy campaign's results store: one JSON line per finished mission.

``DIR/results.jsonl`` holds one :class:`MissionRecord` per line (a JSON object with every
field of the record, ``v`` the schema version), appended and fsynced as each mission ends
(:func:`common.fileio.append_line`), so a campaign killed at any moment loses at most the
line being written. One process appends (the campaign runner, as its workers' results come
back); the lines are small and each is written by one ``write`` loop on an ``O_APPEND``
descriptor.

Units: distances metres (``distance_m`` the boat's track, ``expected_cost_m`` the policy's
expected cost, ``optimum_m`` the clairvoyant cost of the drawn world), times seconds
(``planner_infeasible_s`` of mission clock, ``wall_s`` of wall clock). ``report_dir`` and
``track_png`` are paths relative to ``DIR`` (the mission's report folder and its track
picture, ``report.png``).

Reading (:meth:`ResultsLog.records`) never fails on a bad line: a torn line (the last one
cut by a kill), a line that is not JSON, not an object, lacks a field, has a field of the
wrong type or an unknown schema version is skipped and listed in ``ResultsLog.skipped`` as
``(line number, reason)``. A later record of the same ``mission_id`` replaces an earlier
one (a retried mission's new outcome wins). :meth:`ResultsLog.append` first ends a torn
last line with a newline, so the new record starts on a line of its own.

Resume rule (:meth:`ResultsLog.finished_ids`): a rerun skips the missions whose latest
record has status ``finished`` and retries every other one; an ``error`` record is never
final (a crashed stack, a port clash or a killed worker may not happen again; a mission
that errors deterministically is retried once per rerun, and the report lists its error).

Edge decisions (:func:`score_edges`): the executor decides each stochastic edge it attempts
``T`` (traversable) or ``U`` (untraversable) with its timer; a decision is correct when it
equals the drawn truth; an edge left ``A`` (never attempted) counts neither way.

Source: issue 25 (the autonomy campaign: per mission completed, targets sampled /
reachable, collisions, interventions, distance vs the expected cost and the optimum, planner
infeasible time, edge outcomes decided right or wrong; a rerun skips finished missions);
Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using Satellite
Images", ICRA 2023, the section on its field results (2 interventions in 7 field runs; the
local planner through the rock garden 7 times of 10).
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path, PurePath
from typing import Any, Literal

from common.fileio import append_line

log = logging.getLogger("asv.campaign")

RESULTS_FILE = "results.jsonl"
SCHEMA_VERSION = 1
STATUSES = ("finished", "error")
DECIDED = ("A", "T", "U")
"""An edge's state as the executor left it: A never attempted, T traversable, U not."""
TRUTH = ("T", "U")

Status = Literal["finished", "error"]


class RecordError(ValueError):
    """A record (or a line of ``results.jsonl``) that is not a valid :class:`MissionRecord`;
    the message says which field and why."""


@dataclass
class MissionRecord:
    """One mission's outcome (module docstring: units, paths relative to the campaign
    folder). ``status`` ``"error"`` (the mission could not be run or its stack failed) needs
    an ``error`` message; a ``"finished"`` one has ``error`` None. ``success``: the scenario
    set's own success rule. ``edges``: stochastic edge id (str) -> ``A``/``T``/``U`` as the
    executor decided; ``edges_truth``: id -> ``T``/``U`` as drawn. ``stopped``: why the run
    was ended before the mission's end (a stall, the wall-clock cap, or a hard case's
    ``"verdict: ..."``, ``sim.campaign.hardcases``), None when it ended by itself; optional
    in a line (older records lack it), as are ``time_scale`` (clock s per wall s the mission
    ran at) and ``loop_overruns`` (service -> the fraction of its main loop's iterations that
    overran their period, from its last health: whether the machine kept up)."""

    mission_id: str
    seed: int
    scenario_set: str
    status: Status
    error: str | None
    completed: bool
    targets_sampled: int
    targets_reachable: int
    collisions: int
    interventions: int
    intervention_reasons: list[str]
    distance_m: float
    expected_cost_m: float
    optimum_m: float
    planner_infeasible_s: float
    edges: dict[str, str]
    edges_truth: dict[str, str]
    edge_decisions_correct: int
    edge_decisions_wrong: int
    success: bool
    wall_s: float
    report_dir: str
    track_png: str | None
    stopped: str | None = None
    time_scale: float | None = None
    loop_overruns: dict[str, float] | None = None
    v: int = field(default=SCHEMA_VERSION)

    def to_dict(self) -> dict[str, Any]:
        """The record as its JSON object (validated: RecordError on a bad field)."""
        d = asdict(self)
        validate(d)
        return d

    @classmethod
    def from_dict(cls, d: Any) -> MissionRecord:
        """The record of a JSON object; RecordError naming the first bad field."""
        return cls(**validate(d))


FIELDS = tuple(f.name for f in fields(MissionRecord))
OPTIONAL = {"v": SCHEMA_VERSION, "stopped": None, "time_scale": None, "loop_overruns": None}
"""Fields a line may leave out, and their values then."""
_COUNTS = (
    "targets_sampled",
    "targets_reachable",
    "collisions",
    "interventions",
    "edge_decisions_correct",
    "edge_decisions_wrong",
)
_FLOATS = ("distance_m", "expected_cost_m", "optimum_m", "planner_infeasible_s", "wall_s")


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _relative(name: str, x: Any, optional: bool) -> None:
    if x is None and optional:
        return
    if not isinstance(x, str):
        raise RecordError(f"{name}: expected a path string{' or null' if optional else ''}")
    if PurePath(x).is_absolute():
        raise RecordError(f"{name}: {x!r} is absolute (expected a path relative to the folder)")


def _letters(name: str, x: Any, allowed: tuple[str, ...]) -> dict[str, str]:
    if not isinstance(x, Mapping):
        raise RecordError(f"{name}: expected an object of edge id -> letter")
    out = {}
    for k, val in x.items():
        if val not in allowed:
            raise RecordError(f"{name}[{k!r}]: {val!r} is not one of {'/'.join(allowed)}")
        out[str(k)] = val
    return out


def validate(d: Any) -> dict[str, Any]:
    """Check a record's JSON object field by field; returns the keyword arguments of
    :class:`MissionRecord` (floats as float, edge ids as str). RecordError on the first
    problem: not an object, an unknown schema version, a missing or unexpected field, or a
    field of the wrong type or value."""
    if not isinstance(d, Mapping):
        raise RecordError("expected a JSON object")
    v = d.get("v", SCHEMA_VERSION)
    if v != SCHEMA_VERSION:
        raise RecordError(f"schema version {v!r} (this reader knows v {SCHEMA_VERSION})")
    missing = [k for k in FIELDS if k not in d and k not in OPTIONAL]
    if missing:
        raise RecordError(f"missing field(s) {', '.join(missing)}")
    extra = sorted(set(d) - set(FIELDS))
    if extra:
        raise RecordError(f"unexpected field(s) {', '.join(map(str, extra))}")
    out = {**OPTIONAL, **d}
    out["v"] = v
    if out["stopped"] is not None and not isinstance(out["stopped"], str):
        raise RecordError("stopped: expected a string or null")
    scale = out["time_scale"]
    if scale is not None:
        if not _is_number(scale) or not scale > 0:
            raise RecordError("time_scale: expected a finite number > 0 or null")
        out["time_scale"] = float(scale)
    overruns = out["loop_overruns"]
    if overruns is not None:
        if not isinstance(overruns, Mapping) or not all(
            isinstance(k, str) and _is_number(x) and 0 <= x <= 1 for k, x in overruns.items()
        ):
            raise RecordError("loop_overruns: expected an object of service -> 0..1 or null")
        out["loop_overruns"] = {k: float(x) for k, x in overruns.items()}
    for k in ("mission_id", "scenario_set"):
        if not isinstance(d[k], str) or not d[k]:
            raise RecordError(f"{k}: expected a non-empty string")
    if not _is_int(d["seed"]):
        raise RecordError("seed: expected an integer")
    if d["status"] not in STATUSES:
        raise RecordError(f"status: {d['status']!r} is not one of {', '.join(STATUSES)}")
    if d["status"] == "error":
        if not isinstance(d["error"], str) or not d["error"]:
            raise RecordError("error: a record of status error needs its message")
    elif d["error"] is not None:
        raise RecordError("error: must be null for status finished")
    for k in ("completed", "success"):
        if not isinstance(d[k], bool):
            raise RecordError(f"{k}: expected true or false")
    for k in _COUNTS:
        if not _is_int(d[k]) or d[k] < 0:
            raise RecordError(f"{k}: expected a non-negative integer")
    for k in _FLOATS:
        x = d[k]
        if not _is_number(x):
            raise RecordError(f"{k}: expected a finite number")
        out[k] = float(x)
    reasons = d["intervention_reasons"]
    if not isinstance(reasons, list) or not all(isinstance(r, str) for r in reasons):
        raise RecordError("intervention_reasons: expected a list of strings")
    out["intervention_reasons"] = list(reasons)
    out["edges"] = _letters("edges", d["edges"], DECIDED)
    out["edges_truth"] = _letters("edges_truth", d["edges_truth"], TRUTH)
    _relative("report_dir", d["report_dir"], optional=False)
    _relative("track_png", d["track_png"], optional=True)
    return out


def score_edges(decided: Mapping[Any, str], truth: Mapping[Any, str]) -> tuple[int, int]:
    """``(correct, wrong)`` edge decisions: every edge ``decided`` ``T`` or ``U`` is correct
    when it equals ``truth`` of the same id, else wrong; ``A`` (never attempted) counts
    neither, nor does a truth no decision mentions. Ids are compared as strings (``0`` and
    ``"0"`` are one edge). ValueError for a letter other than A/T/U (T/U in ``truth``) or a
    decided edge the truth lacks."""
    t = _letters("truth", truth, TRUTH)
    correct = wrong = 0
    for k, c in _letters("decided", decided, DECIDED).items():
        if c == "A":
            continue
        if k not in t:
            raise ValueError(f"edge {k!r} was decided {c} but has no truth")
        if c == t[k]:
            correct += 1
        else:
            wrong += 1
    return correct, wrong


class ResultsLog:
    """The results of the campaign folder ``dir`` (``dir/results.jsonl``).

    ``skipped``: the ``(line number, reason)`` of every line the last :meth:`records` (or
    :meth:`finished_ids`) call left out."""

    def __init__(self, dir: str | Path) -> None:
        self.dir = Path(dir)
        self.path = self.dir / RESULTS_FILE
        self.skipped: list[tuple[int, str]] = []

    def append(self, record: MissionRecord) -> None:
        """Append ``record`` as one line and fsync it (the folder is created when needed).
        RecordError (nothing written) for a record that does not validate. A torn last line
        left by a kill is first ended, so the new record gets a line of its own."""
        line = json.dumps(record.to_dict(), allow_nan=False, separators=(",", ":"))
        prefix = "\n" if self._ends_torn() else ""
        append_line(self.path, prefix + line)

    def _ends_torn(self) -> bool:
        try:
            with self.path.open("rb") as f:
                f.seek(0, os.SEEK_END)
                if f.tell() == 0:
                    return False
                f.seek(-1, os.SEEK_END)
                return f.read(1) != b"\n"
        except FileNotFoundError:
            return False

    def records(self) -> list[MissionRecord]:
        """The valid records, one per ``mission_id`` (the latest line of each wins), in the
        order their ids first appear; [] without a results file. Bad lines are skipped into
        :attr:`skipped` (and logged once per call); blank lines are ignored."""
        self.skipped = []
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            return []
        by_id: dict[str, MissionRecord] = {}
        lines = data.split(b"\n")
        for i, raw in enumerate(lines, start=1):
            if not raw.strip():
                continue
            torn = i == len(lines)  # no newline after it: cut while written
            try:
                rec = MissionRecord.from_dict(json.loads(raw.decode("utf-8")))
            except (UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError, RecordError
                why = f"{'torn last line (no newline): ' if torn else ''}{exc}"
                self.skipped.append((i, why))
                continue
            by_id[rec.mission_id] = rec
        if self.skipped:
            first = self.skipped[0]
            log.warning(
                "%s: skipped %d bad line(s) (line %d: %s)",
                self.path,
                len(self.skipped),
                first[0],
                first[1],
            )
        return list(by_id.values())

    def finished_ids(self) -> set[str]:
        """The ids a rerun skips: those whose latest record has status ``finished``
        (errored missions are retried; module docstring)."""
        return {r.mission_id for r in self.records() if r.status == "finished"}
