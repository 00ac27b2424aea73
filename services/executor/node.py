"""``asv run executor --policy FILE [--state-dir DIR]``: walks a PCCTP policy on the boat
(DESIGN "executor", issue 19); the wiring only, every decision is a pure module's.

* :mod:`.walker` (``Walker``) is the policy state machine: each call takes the clock time
  and returns the outputs this node acts on, in order — ``PublishPath`` →
  ``executor/global_path`` (and a :class:`~.completion.CompletionDetector` ``reset`` on that
  path: its ``goal_tolerance_m``, ``attempt`` = ``edge_id >= 0``), ``HoldStation`` → a
  one-point ``executor/global_path`` with ``speed_hint`` 0 (at the boat's latest position
  when the walker gives none), ``TriggerSampler`` → the ``vehicle/command`` servo query,
  ``Event`` → ``executor/events``, ``Done`` → the mission's end (the boat holds at the last
  path's end).
* ``nav/odom`` feeds the completion detector: every sample ``on_odom`` (forward speed m/s,
  yaw rad), a sample with ``fix_ok`` also ``on_fix`` (ENU x, y m, its ``hdop``); DESIGN has
  no separate fix topic — the vehicle publishes one ``nav/odom`` per GNSS position. After
  each sample, and on every ``tick``, the detector's ``status(t)`` is asked and a completed
  path is reported with ``walker.arrived(t)``.
* While crossing, each ``nav/odom``'s forward speed also goes to ``walker.speed`` (the
  wind-aware timer, :mod:`.underway`: the limit stretched to the speed the boat makes).
* ``tick`` (``tick_hz``, 5 clock-Hz; :meth:`ExecutorNode.step` takes the time so tests drive
  it) runs the walker's timers (crossing limit, sampling hold, sample confirmation).
* Sampling: on ``TriggerSampler`` a background thread queries ``vehicle/command`` (op
  ``servo``, the walker's channel and PWM; up to ``sampler_attempts`` tries of
  ``sampler_timeout_s``); on ``ok`` one :class:`~.samplelog.SampleRecord` is appended to
  ``<state-dir>/samples.jsonl`` (lat/lon of the latest ``nav/odom``, its distance to the
  target in m, the ``sonar/depth`` at most ``depth_max_age_s`` old, else null) and
  ``walker.sample_done`` is called. A target already in the sample log is never fired at
  again (also after a restart without its state file); after a restart in the middle of a
  sample whose record is not in the log, the servo is not fired again either (it may have
  fired): the walker goes on unconfirmed after its confirmation timeout.
* Persistence: after every walker call that changed its ``revision`` the state
  ``{policy_path, policy_original, walker: Walker.snapshot(t), sample_log, distance_m,
  saved_t, time_scale}`` (``ASV_TIME_SCALE``: the report's wall durations) is written
  atomically to ``<state-dir>/state.json`` (:mod:`.statefile`, with the policy file's
  SHA-256). A node started on a state dir holding a state for the same policy resumes it
  (``Walker.restore``; an interrupted attempt keeps its elapsed time) and re-publishes the
  current command; a state written for another policy, a corrupt state, sample log or
  policy are refused: ``main`` exits 2 with the reason before opening the bus, a node
  constructed on a bus (tests) reports health ``failed`` with it and sends nothing.
  Without ``--policy`` the policy the state file names is resumed, else the node waits for
  an ``executor/command`` ``load``. ``distance_m``: odometry speed integrated while a
  mission is in progress (m). After an onboard replan ``policy_path`` is the replanned
  policy and ``policy_original`` the mission's first one: a node started again with the
  first one (the same ``--policy``) resumes the replanned policy, its SHA-256 checked
  against the state's.
* Events log: every event published on ``executor/events`` is also appended to
  ``<state-dir>/events.jsonl`` (:func:`services.executor.eventlog.append_event`: one JSON
  line ``{stamp, kind, text, data}``, fsynced; clock s). Each operator command is a
  ``command`` event, ``data {op, ok, error}`` plus its ``path`` / ``target_id`` /
  ``outcome``, after the walker's own events of that command.
* Track: while a mission is in progress (an active phase, paused too) each ``nav/odom``
  with ``fix_ok`` at least ``TRACK_PERIOD_S`` (1 clock s) after the last row is appended
  to ``<state-dir>/track.csv`` as ``stamp,x,y`` (clock s, ENU m; a header line when the
  file is created; flushed per row, fsynced at stop). A truncated last line of either log
  (a crash mid-write) is cut at start, so that appending does not corrupt it.
* ``sim/truth`` (optional, a simulator's): a rise of its ``collisions`` count is a
  ``collision`` event ``data {collisions, new, x, y}`` (the first message is the baseline).
* Onboard replan (:mod:`.replan`): on a route leg (phase ``moving`` or ``returning``, not
  paused, not the way home of an abort, a fix within ``fix_timeout_s``) the boat's
  progress (:mod:`.progress`, m) must grow by more than ``replan_no_progress_m`` (2 m)
  within every ``replan_after_s`` (120 clock s; the watch restarts with each new path,
  resume and fix outage). Progress is measured on the planner's way while a fresh
  ``planner/local_path`` (optional input: feasible, two or more points, stamped within
  ``replan_local_path_max_age_s``, 3 clock s) is known: how much closer the boat came along
  that path (unchanged since the previous tick; a new path alone is no progress), so a
  detour round a line of rocks counts (rock-garden-01007); else on the current global path
  (the arc length of its projection minus its distance off the path: coming back to a
  leg's start from a blocked attempt counts). Backstop: the remaining distance on the
  global path must also shrink by more than 2 m within every ``replan_detour_max_s`` (600
  clock s; a planner changing its mind back and forth). Else the deterministic edge of the
  leg's route hop the boat is on is taken as blocked: ``replan_state`` → ``replan`` (the new
  policy saved beside the current one as ``<stem>.replan-<k>.policy.json``) →
  ``handover``; the node switches to the new walker, saves the state (new policy path and
  hash), publishes the ``replan`` event (:meth:`~.replan.ReplanResult.event`) and the new
  walker's command. A refusal (a stochastic hop found open, a state the replanner refuses,
  no way home without the edge) is a ``replan_refused`` event ``data {action_id,
  stalled_s, progress_m, reason}``; the current command stays and the replan is tried
  again after another ``replan_after_s``. The watch is not persisted: after a restart it
  starts again.
* ``mission/origin``: the policy graph's ``origin`` (lat0, lon0; alt0 0 unless given) is
  published latched at ``origin_hz`` (1). Another publisher's origin (a simulator) farther
  than ``origin_tolerance_m`` (horizontal ENU distance) from it is refused: health
  ``failed`` naming both origins and the distance, no path, servo or origin is sent any
  more and every command is answered with the reason (a mission in progress is first
  paused: the boat holds where it is).
* ``executor/command`` (:class:`ExecutorCommand`) → one walker call each, answered with
  DESIGN's ``Reply {ok, error}``: ``load`` (a policy path; only while no mission has started
  in this state dir), ``start``, ``pause`` / ``abort`` (at the boat's latest position),
  ``resume``, ``skip`` (``target_id``), ``force`` (``outcome`` T or U). A refused call's
  ``error`` is the walker's refusal text (published as a ``refused`` event too); a request
  that does not decode is answered ``ok = false`` by the bus and counted there
  (``executor/command.dropped_bad`` in health).
* ``executor/state`` at ``state_hz`` (2) from ``walker.state_view(t)``; the current path or
  hold is re-published at ``path_hz`` (1) with a fresh stamp.

Health: ``failed`` with the refusal; degraded while no policy is loaded, when no GNSS fix
came for ``fix_timeout_s`` (5 s), or a state file cannot be written; else ok with the phase.
Counters: ``commands_ok``, ``commands_refused``, ``arrivals``, ``samples_logged``,
``sampler_failed``, ``sampler_already_logged``, ``state_saves``, ``state_save_errors``,
``fixes``, ``fixes_rejected`` (by the detector: HDOP out of range, out of order),
``internal_refused`` (walker refusals of the node's own calls), ``origin_mismatch``,
``distance_m``, ``events_log_errors``, ``track_rows``, ``track_errors``, ``collisions``,
``replans``, ``replans_refused``. Events of the node's own besides the walker's: ``load``,
``resumed``, ``sample_logged``, ``sample_already_logged``, ``sampler_failed``,
``command``, ``collision``, ``replan``, ``replan_refused``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

from common import clock
from common.config import ConfigError, load, require_positive
from common.fileio import state_dir
from common.freshness import stale_command
from common.geo import Origin, geodetic_to_enu
from common.messages import (
    ExecutorCommand,
    ExecutorEvent,
    ExecutorState,
    GlobalPath,
    Health,
    LocalPath,
    MissionOrigin,
    Odom,
    Reply,
    SimTruth,
    SonarDepth,
    VehicleCommand,
    VehicleStatus,
)
from common.service import Service, ServiceConfig, run_service, service_argparser
from mission.policy import Policy, PolicyError
from services.executor import statefile
from services.executor.completion import CompletionDetector, CompletionParams
from services.executor.eventlog import EVENTS_FILE, TRACK_FILE, append_event, plain
from services.executor.modewatch import ModeWatch
from services.executor.paths import edge_points, known_edge, node_xy, polyline_length, project
from services.executor.progress import ProgressParams, ProgressWatch, Stall, planner_way
from services.executor.replan import ReplanError, handover, replan, replan_state
from services.executor.samplelog import SampleLog, SampleLogError, SampleRecord
from services.executor.walker import (
    ACTIVE,
    Done,
    Event,
    HoldStation,
    Output,
    PublishPath,
    TriggerSampler,
    Walker,
    WalkerParams,
)

STATE_FILE = "state.json"
SAMPLE_LOG = "samples.jsonl"
MIN_TOLERANCE_M = 0.1
"""Goal tolerance (m) given to the completion detector when the walker's is smaller."""
TRACK_HEADER = "stamp,x,y"
"""``track.csv``'s header (:func:`services.executor.report.load_track`'s columns)."""
TRACK_PERIOD_S = 1.0
"""Least clock time (s) between two ``track.csv`` rows."""


def default_state_dir() -> Path:
    """``$XDG_STATE_HOME/asv-nav/executor`` (``~/.local/state/asv-nav/executor``)."""
    return state_dir("executor")


@dataclass
class ExecutorConfig(ServiceConfig):
    """The executor's settings (TOML-overridable; the walker's in [walker], the completion
    detector's in [completion])."""

    policy: str = ""
    """Policy file (``*.policy.json``); "" = the one the state file names, else none until
    an ``executor/command`` ``load``."""
    state_dir: str = ""
    """Folder of ``state.json``, ``samples.jsonl``, ``events.jsonl`` and ``track.csv``;
    "" = :func:`default_state_dir`."""
    tick_hz: float = 5.0
    """Walker timers and completion checks per clock second."""
    state_hz: float = 2.0
    """``executor/state`` rate (clock-Hz)."""
    path_hz: float = 1.0
    """Re-publication rate of the current path or hold (clock-Hz)."""
    origin_hz: float = 1.0
    """``mission/origin`` rate (clock-Hz, latched)."""
    origin_tolerance_m: float = 1.0
    """Largest horizontal distance (m) between another publisher's ``mission/origin`` and
    the policy graph's before the executor refuses."""
    fix_timeout_s: float = 5.0
    """No GNSS fix for this long (clock s) → health degraded."""
    depth_max_age_s: float = 5.0
    """A ``sonar/depth`` older than this (clock s) is not put in a sample record."""
    sampler_timeout_s: float = 3.0
    """Timeout of one ``vehicle/command`` servo query (s)."""
    sampler_attempts: int = 3
    """Servo queries before the sampler counts as failed."""
    max_command_age_s: float = 10.0
    """``executor/command`` stamped further than this (clock s) from the executor's clock is
    refused: a replay (``common.freshness``)."""
    status_timeout_s: float = 3.0
    """No ``vehicle/status`` for this long (clock s) counts as an autopilot link outage, after
    which a HOLD the autopilot's failsafe left is undone (services/executor/modewatch.py)."""
    replan_after_s: float = 120.0
    """Onboard replan: clock seconds (default 120) without along-route progress (on a route
    leg, not paused) before the deterministic edge the boat is on counts as blocked."""
    replan_no_progress_m: float = 2.0
    """Onboard replan: along-route progress (m, default 2) within ``replan_after_s`` up to
    which the boat counts as stalled."""
    replan_local_path_max_age_s: float = 3.0
    """Onboard replan: a ``planner/local_path`` stamped within this many clock s (default 3;
    the planner republishes at 5 Hz) is the planner's way, on which the progress is
    measured (:mod:`.progress`); older, or none, the global path's."""
    replan_detour_max_s: float = 600.0
    """Onboard replan: the backstop (clock s, default 600) of a detour the planner leads
    the boat on: the remaining distance on the global path itself must shrink by more than
    ``replan_no_progress_m`` within this long too (a planner changing its mind back and
    forth)."""
    walker: WalkerParams = field(default_factory=WalkerParams)
    completion: CompletionParams = field(default_factory=CompletionParams)

    def __post_init__(self) -> None:
        require_positive(
            self,
            (
                "tick_hz",
                "state_hz",
                "path_hz",
                "origin_hz",
                "origin_tolerance_m",
                "fix_timeout_s",
                "depth_max_age_s",
                "sampler_timeout_s",
                "sampler_attempts",
                "status_timeout_s",
                "max_command_age_s",
                "replan_after_s",
                "replan_no_progress_m",
                "replan_local_path_max_age_s",
                "replan_detour_max_s",
            ),
        )

    def state_path(self) -> Path:
        """The folder of the state file and the sample log."""
        return Path(self.state_dir).expanduser() if self.state_dir else default_state_dir()


@dataclass
class Mission:
    """A loaded policy with its walker (fresh or resumed), sample log and state paths.

    ``policy_path`` is the policy walked now (after an onboard replan its
    ``*.replan-<k>.policy.json``), ``original_path`` the mission's first policy (None: the
    same file)."""

    policy_path: Path
    policy: Policy
    sha256: str
    walker: Walker
    samples: SampleLog
    state_file: Path
    resumed: bool
    distance_m: float = 0.0
    original_path: Path | None = None

    @property
    def original(self) -> Path:
        """The mission's first policy file (before any replan)."""
        return self.original_path or self.policy_path


def _policy_in_state(state_file: Path) -> str:
    """The ``policy_path`` a state file names ("" when there is no file); ConfigError when
    it cannot be read."""
    if not state_file.exists():
        return ""
    try:
        doc = json.loads(state_file.read_text(encoding="utf-8"))
        return str(doc["state"]["policy_path"])
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"executor state file {state_file} names no policy: {e!r}") from e


def _state_policies(state_file: Path) -> tuple[Path | None, Path | None]:
    """The resolved ``policy_path`` and ``policy_original`` a state file names (None for
    what it does not name, or when it cannot be read: :func:`statefile.load` says why)."""
    try:
        st = json.loads(state_file.read_text(encoding="utf-8"))["state"]
        cur, first = st.get("policy_path"), st.get("policy_original")
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None, None

    def res(x: Any) -> Path | None:
        return Path(x).expanduser().resolve() if isinstance(x, str) and x else None

    return res(cur), res(first)


def open_mission(cfg: ExecutorConfig, policy_path: str | Path, t: float) -> Mission:
    """Load ``policy_path`` and the state dir of ``cfg`` at clock ``t`` (s): a resumed walker
    when the state file is this policy's, else a fresh one (nothing is written). Raises
    ConfigError with the reason for an unreadable or invalid policy, a state of another
    policy (both hashes named), a corrupt state or sample log, or a state dir that cannot
    be created.

    After an onboard replan the state names the replanned policy (``policy_path``) and the
    mission's first one (``policy_original``): given the first one (the ``--policy`` the
    process was started with), the replanned policy is resumed; its SHA-256 is checked
    against the state's like any other."""
    folder = cfg.state_path()
    path = Path(policy_path).expanduser().resolve()
    state_file = folder / STATE_FILE
    original: Path | None = None
    current, first = _state_policies(state_file)
    if current is not None and first is not None and first != current:
        if path == first:  # the mission was replanned: go on with the replan
            original, path = first, current
        elif path == current:
            original = first
    try:
        policy = Policy.load(path)
        sha = statefile.policy_hash(path)
        walker = Walker(policy, cfg.walker)
    except (PolicyError, statefile.StateFileError, ValueError) as e:
        raise ConfigError(f"policy: {e}") from e
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"state dir {folder} cannot be created: {e}") from e
    resumed, distance = False, 0.0
    if state_file.exists():
        try:
            state = statefile.load(state_file, sha)
            walker = Walker.restore(policy, state["walker"], t, cfg.walker)
            distance = float(state.get("distance_m", 0.0))
        except statefile.StateFileError as e:
            raise ConfigError(str(e)) from e
        except (KeyError, TypeError, ValueError) as e:
            raise ConfigError(f"executor state file {state_file} cannot be resumed: {e}") from e
        resumed = True
    try:
        samples = SampleLog(folder / SAMPLE_LOG)
    except SampleLogError as e:
        raise ConfigError(str(e)) from e
    return Mission(path, policy, sha, walker, samples, state_file, resumed, distance, original)


def drop_partial_line(path: Path) -> bool:
    """Cut a log file (``events.jsonl``, ``track.csv``) back to its last complete line, so
    that what is appended after a crash mid-write does not extend a truncated line (the
    report refuses a corrupt line in the middle). True when something was cut."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return False
    if not data or data.endswith(b"\n"):
        return False
    with path.open("rb+") as f:
        f.truncate(data.rfind(b"\n") + 1)
    return True


def graph_origin(policy: Policy) -> Origin | None:
    """The ENU origin of the policy's graph (``origin`` {lat0, lon0[, alt0]}), or None."""
    o = policy.graph.origin
    if not o:
        return None
    return Origin(float(o["lat0"]), float(o["lon0"]), float(o.get("alt0", 0.0)))


class ExecutorNode(Service):
    """Policy executor: nav/odom + sonar/depth + sim/truth (optional) + planner/local_path
    (optional) + executor/command →
    executor/global_path, executor/state, executor/events, mission/origin, vehicle/command
    (sampler); events.jsonl, track.csv and state.json in the state dir."""

    name = "executor"
    Config = ExecutorConfig
    inputs = {
        Odom.TOPIC: Odom,
        SonarDepth.TOPIC: SonarDepth,
        MissionOrigin.TOPIC: MissionOrigin,
        SimTruth.TOPIC: SimTruth,  # optional: a simulator's, for the collision count
        VehicleStatus.TOPIC: VehicleStatus,  # mode recovery after a link outage
        LocalPath.TOPIC: LocalPath,  # optional: the planner's way, for the replan watch
    }
    outputs = {
        GlobalPath.TOPIC: GlobalPath,
        ExecutorState.TOPIC: ExecutorState,
        ExecutorEvent.TOPIC: ExecutorEvent,
        MissionOrigin.TOPIC: MissionOrigin,
    }
    serves = {ExecutorCommand.TOPIC: ExecutorCommand}
    calls = {VehicleCommand.TOPIC: VehicleCommand}

    def __init__(
        self,
        bus: Any,
        config: ExecutorConfig | None = None,
        now: Callable[[], float] = clock.now,
    ) -> None:
        """``now``: the clock (s) commands and the walker run on (tests pass their own)."""
        self._now_fn = now
        super().__init__(bus, config)

    # -- setup ---------------------------------------------------------------------------
    def setup(self) -> None:
        cfg: ExecutorConfig = self.config  # type: ignore[assignment]
        self.cfg = cfg
        self._lock = threading.RLock()
        self._t = -math.inf
        self.detector = CompletionDetector(cfg.completion)
        self.mission: Mission | None = None
        self.origin: Origin | None = None
        self.refusal = ""
        self._save_error = ""
        self._saved_revision = -1
        self._current: GlobalPath | None = None
        self._tracking = False
        self._odom: Odom | None = None
        self._last_fix_t: float | None = None
        self._odom_t: float | None = None
        self._depth: SonarDepth | None = None
        self._heard_origin: MissionOrigin | None = None
        self._distance = 0.0
        self._started_t = self._time()
        self.sampler_thread: threading.Thread | None = None
        folder = cfg.state_path()
        self.events_path = folder / EVENTS_FILE
        self.track_path = folder / TRACK_FILE
        self._track_file: IO[str] | None = None
        self._track_last: float | None = None
        self._collisions: int | None = None
        # Progress watch of the current route leg (onboard replan, progress.py) and the
        # planner's latest local path (its way round obstacles).
        self._watch = ProgressWatch(
            ProgressParams(
                after_s=cfg.replan_after_s,
                min_progress_m=cfg.replan_no_progress_m,
                detour_max_s=cfg.replan_detour_max_s,
            )
        )
        self._local: LocalPath | None = None
        for k in ("commands_ok", "commands_refused", "arrivals", "samples_logged", "fixes"):
            self.counters[k] = 0
        for f in (self.events_path, self.track_path):
            try:
                if drop_partial_line(f):
                    self.log.warning("%s: dropped a truncated last line", f)
            except OSError as e:
                self.log.error("%s cannot be checked: %s", f, e)
        self.subscribe(Odom.TOPIC, self._on_odom)
        self.subscribe(SonarDepth.TOPIC, self._on_depth)
        self.subscribe(MissionOrigin.TOPIC, self._on_origin)
        self.subscribe(SimTruth.TOPIC, self._on_truth)
        self.subscribe(VehicleStatus.TOPIC, self._on_vehicle_status)
        self.subscribe(LocalPath.TOPIC, self._on_local_path)
        self.modewatch = ModeWatch(cfg.status_timeout_s)
        self.mode_thread: threading.Thread | None = None
        self.serve(ExecutorCommand.TOPIC, self._on_command, request_type=ExecutorCommand)
        self.timer(cfg.tick_hz, self._tick, name="tick", main=True)
        self.timer(cfg.state_hz, self.publish_state, name="state")
        self.timer(cfg.path_hz, self.republish, name="path")
        self.timer(cfg.origin_hz, self.publish_origin, name="origin")
        try:
            path = cfg.policy or _policy_in_state(cfg.state_path() / STATE_FILE)
            if path:
                self._adopt(open_mission(cfg, path, self._time()))
        except ConfigError as e:
            self._refuse(str(e))
        self._refresh(self._time())

    # -- time ----------------------------------------------------------------------------
    def _time(self, t: float | None = None) -> float:
        """Clock time (s) for the walker: ``t`` or ``now()``, never before an earlier one."""
        now = self._now_fn() if t is None else float(t)
        self._t = max(self._t, now)
        return self._t

    # -- the mission ---------------------------------------------------------------------
    def _adopt(self, m: Mission) -> None:
        """Make ``m`` the mission: origin, detector, re-publication of a resumed command."""
        self.mission = m
        self.origin = graph_origin(m.policy)
        self._distance = m.distance_m
        self._current, self._tracking = None, False
        self._watch.reset()
        w = m.walker
        t = self._time()
        self.log.info(
            "policy %s (sha256 %s…): %d nodes, expected cost %.0f m%s",
            m.policy_path,
            m.sha256[:12],
            len(m.policy.nodes),
            m.policy.expected_cost,
            f"; resumed in phase {w.phase} at node {w.node_id}" if m.resumed else "",
        )
        if self.origin is None:
            self.log.warning("the policy's graph has no origin: mission/origin from elsewhere")
        if m.resumed:
            self._saved_revision = w.revision
            self._event(
                "resumed",
                f"resumed from {m.state_file.name} in phase {w.phase}"
                + ("" if w.node_id is None else f" at policy node {w.node_id}"),
                {"phase": w.phase, "node": w.node_id, "timer_left_s": w.timer_left_s(t)},
                t,
            )
            cmd = w.current_command()
            if cmd is not None:
                self._run([cmd], t)
            sample = w.snapshot(t).get("sample")
            if sample and sample["triggered"] and not sample["confirmed"]:
                if sample["target"] in m.samples:
                    self._event("sample_already_logged", "sample found in the log", sample, t)
                    self._run(w.sample_done(t), t, internal=True)
                else:
                    self.log.warning(
                        "resumed after triggering the sampler at target %d with no record "
                        "in %s: not firing again",
                        sample["target"],
                        m.samples.path,
                    )
        else:
            self._save(t, force=True)

    def _refuse(self, reason: str) -> None:
        """Refuse to run the mission from now on (health failed, nothing sent)."""
        if not self.refusal:
            self.log.error("refusing to run: %s", reason)
        self.refusal = reason
        self._current, self._tracking = None, False
        self.set_status("failed", reason)

    def _save(self, t: float, force: bool = False) -> None:
        """Write the state file when the walker changed (or ``force``)."""
        m = self.mission
        if m is None or (not force and m.walker.revision == self._saved_revision):
            return
        state = {
            "policy_path": str(m.policy_path),
            "policy_original": str(m.original),
            "walker": m.walker.snapshot(t),
            "sample_log": m.samples.path.name,
            "distance_m": self._distance,
            "saved_t": t,
            "time_scale": clock.scale(),
        }
        try:
            statefile.save(m.state_file, state, m.sha256)
        except (statefile.StateFileError, OSError) as e:
            self.count("state_save_errors")
            self._save_error = f"cannot write the state file {m.state_file}: {e}"
            self.log.error("%s", self._save_error)
            return
        self._save_error = ""
        self._saved_revision = m.walker.revision
        self.count("state_saves")

    # -- walker outputs --------------------------------------------------------------------
    def _run(self, outputs: list[Output], t: float, internal: bool = False) -> None:
        """Act on the walker's ``outputs`` at ``t`` (s) in order, then save the state.

        ``internal``: the call was the node's own (its refusals are counted, not published)."""
        assert self.mission is not None
        triggers: list[TriggerSampler] = []
        for o in outputs:
            if isinstance(o, PublishPath):
                msg = GlobalPath(
                    action_id=o.action_id,
                    points=np.asarray(o.points, float),
                    speed_hint=float(o.speed_hint),
                    goal_tolerance_m=float(o.goal_tolerance_m),
                    edge_id=int(o.edge_id),
                    stamp=t,
                )
                self._send_path(msg)
                self.detector.reset(
                    msg.points, max(msg.goal_tolerance_m, MIN_TOLERANCE_M), msg.edge_id >= 0
                )
                self._tracking = True
            elif isinstance(o, HoldStation):
                self._tracking = False
                self._hold(o.action_id, o.point, t)
            elif isinstance(o, TriggerSampler):
                triggers.append(o)
            elif isinstance(o, Event):
                if internal and o.kind == "refused":
                    self.count("internal_refused")
                    self.log.debug("%s", o.text)
                    continue
                self._event(o.kind, o.text, o.data, t)
            elif isinstance(o, Done):
                self._tracking = False
                self.log.info(
                    "mission %s: sampled %s, skipped %s, edges %s",
                    "completed" if o.completed else f"ended ({o.reason})",
                    list(o.sampled),
                    list(o.skipped),
                    o.edges,
                )
                cur = self._current
                if cur is not None and len(cur.points) and cur.speed_hint > 0:
                    self._hold(o.reason, cur.points[-1], t)
        self._save(t)
        for trig in triggers:
            self._trigger(trig, t)

    def _send_path(self, msg: GlobalPath) -> None:
        self._current = msg
        if not self.refusal:
            self.publish(GlobalPath.TOPIC, msg)

    def _hold(self, action_id: str, point: np.ndarray | None, t: float) -> None:
        """A one-point path, speed 0, at ``point`` (ENU m) or the boat's latest position."""
        if point is None and self._odom is not None:
            point = np.array([self._odom.x, self._odom.y])
        if point is None:
            self.count("hold_without_position")
            self.log.warning("hold %s: no position known yet; nothing published", action_id)
            self._current = None
            return
        pts = np.asarray(point, float).reshape(1, 2)
        self._send_path(
            GlobalPath(
                action_id=action_id,
                points=pts,
                speed_hint=0.0,
                goal_tolerance_m=float(self.cfg.walker.goal_tolerance_m),
                edge_id=-1,
                stamp=t,
            )
        )

    def _event(self, kind: str, text: str, data: dict[str, Any], t: float) -> None:
        """Publish an ``executor/events`` record at clock ``t`` (s) and append it to
        ``events.jsonl`` (nothing while refusing)."""
        self.log.info("event %s: %s", kind, text)
        if self.refusal:
            return
        data = plain(dict(data))
        self.publish(ExecutorEvent.TOPIC, ExecutorEvent(kind=kind, text=text, data=data, stamp=t))
        try:
            append_event(self.events_path, t, kind, text, data)
        except (OSError, ValueError) as e:
            self.count("events_log_errors")
            self.log.error("cannot append to the events log %s: %s", self.events_path, e)

    # -- track ---------------------------------------------------------------------------
    def _track_row(self, msg: Odom) -> None:
        """Append ``stamp,x,y`` of a fix to ``track.csv`` (at most one per clock second)."""
        if self._track_last is not None and msg.stamp - self._track_last < TRACK_PERIOD_S:
            return
        try:
            if self._track_file is None:
                p = self.track_path
                new = not p.exists() or p.stat().st_size == 0
                p.parent.mkdir(parents=True, exist_ok=True)
                self._track_file = p.open("a", encoding="utf-8")
                if new:
                    self._track_file.write(TRACK_HEADER + "\n")
            f = self._track_file
            f.write(f"{float(msg.stamp):.3f},{float(msg.x):.3f},{float(msg.y):.3f}\n")
            f.flush()
        except OSError as e:
            self.count("track_errors")
            self.log.error("cannot append to the track %s: %s", self.track_path, e)
            return
        self._track_last = msg.stamp
        self.count("track_rows")

    def _close_track(self) -> None:
        """Flush, fsync and close ``track.csv``."""
        f, self._track_file = self._track_file, None
        if f is None:
            return
        try:
            f.flush()
            os.fsync(f.fileno())
        except OSError as e:
            self.log.error("cannot sync the track %s: %s", self.track_path, e)
        finally:
            f.close()

    # -- sampling ------------------------------------------------------------------------
    def _trigger(self, trig: TriggerSampler, t: float) -> None:
        """Fire the sampler at ``trig.target_id`` (once per target, ever)."""
        m = self.mission
        assert m is not None
        if self.refusal:
            return
        if trig.target_id in m.samples:
            self.count("sampler_already_logged")
            self._event(
                "sample_already_logged",
                f"target {trig.target_id} is already in {m.samples.path.name}: not sampled again",
                {"target_id": trig.target_id},
                t,
            )
            self._run(m.walker.sample_done(self._time()), self._t, internal=True)
            return
        self.sampler_thread = threading.Thread(
            target=self._fire_sampler, args=(trig, t, m), name="executor:sampler", daemon=True
        )
        self.sampler_thread.start()

    def _fire_sampler(self, trig: TriggerSampler, t_trigger: float, m: Mission) -> None:
        """The servo query (on its own thread), then the record and ``sample_done``."""
        cfg = self.cfg
        error = ""
        for attempt in range(1, cfg.sampler_attempts + 1):
            # A new message per try: each stamped now (a stale stamp is refused as a replay).
            req = VehicleCommand(op="servo", channel=trig.channel, pwm=trig.pwm)
            reply = self.query(VehicleCommand.TOPIC, req, timeout=cfg.sampler_timeout_s)
            if reply.ok:
                error = ""
                break
            error = reply.error or "no reason given"
            self.log.warning("sampler servo, try %d: %s", attempt, error)
        with self._lock:
            if self.mission is not m or self._stopped.is_set():
                return
            t = self._time()
            if error:
                self.count("sampler_failed")
                self._event(
                    "sampler_failed",
                    f"sampler at target {trig.target_id} failed after "
                    f"{cfg.sampler_attempts} tries: {error}",
                    {"target_id": trig.target_id, "error": error},
                    t,
                )
                return
            self._log_sample(trig.target_id, t_trigger, t)
            self._run(m.walker.sample_done(t), t, internal=True)
            self._refresh(t)

    def _log_sample(self, target: int, t_trigger: float, t: float) -> None:
        m = self.mission
        assert m is not None
        odom = self._odom
        if odom is None:
            self.count("samples_unlogged")
            self._event(
                "sample_unlogged",
                f"sample at target {target} taken with no position known: not logged",
                {"target_id": target},
                t,
            )
            return
        txy = node_xy(m.policy.graph, target)
        depth = self._depth
        depth_m = None
        if depth is not None and t - depth.stamp <= self.cfg.depth_max_age_s:
            depth_m = float(depth.depth_m)
        nodes = m.policy.graph.nodes
        name = ""
        if nodes is not None and 0 <= target < len(nodes):
            name = str(nodes[target].get("name") or "")
        rec = SampleRecord(
            target_id=int(target),
            name=name or f"target {target}",
            stamp=float(t_trigger),
            lat=float(odom.lat),
            lon=float(odom.lon),
            distance_m=float(math.hypot(odom.x - txy[0], odom.y - txy[1])),
            depth_m=depth_m,
        )
        try:
            m.samples.append(rec)
        except SampleLogError as e:
            self.count("sample_log_errors")
            self._event("sample_log_error", str(e), {"target_id": target}, t)
            return
        self.count("samples_logged")
        self._event(
            "sample_logged",
            f"sample of {rec.name} logged ({rec.distance_m:.1f} m from it, depth "
            f"{'unknown' if depth_m is None else f'{depth_m:.2f} m'})",
            rec.to_dict(),
            t,
        )

    # -- inputs --------------------------------------------------------------------------
    def _on_odom(self, msg: Odom) -> None:
        with self._lock:
            prev = self._odom_t
            if prev is not None and msg.stamp <= prev:
                self.count("odom_out_of_order")
                return
            m = self.mission
            if m is not None and prev is not None and m.walker.phase in ACTIVE:
                dt = min(msg.stamp - prev, self.cfg.completion.odom_max_age_s)
                self._distance += abs(float(msg.v)) * dt
            self._odom, self._odom_t = msg, msg.stamp
            self.detector.on_odom(msg.stamp, float(msg.v), float(msg.yaw))
            if msg.fix_ok:
                self.count("fixes")
                self.detector.on_fix(msg.stamp, float(msg.x), float(msg.y), float(msg.hdop))
                self._last_fix_t = msg.stamp
                self.counters["fixes_rejected"] = self.detector.rejected_fixes
                if m is not None and m.walker.phase in ACTIVE and not self.refusal:
                    self._track_row(msg)
            if m is not None and not self.refusal:
                t = self._time()
                if m.walker.phase == "attempting":
                    self._run(m.walker.speed(t, float(msg.v)), t, internal=True)
                self._check_arrival(t)
                self._refresh(t)

    def _on_depth(self, msg: SonarDepth) -> None:
        with self._lock:
            self._depth = msg

    def _on_local_path(self, msg: LocalPath) -> None:
        """The planner's latest path (the replan watch measures progress on it)."""
        with self._lock:
            self._local = msg

    def _on_truth(self, msg: SimTruth) -> None:
        """A simulator's ground truth: a rise of its collision count is a ``collision``
        event (the first message sets the baseline; a count that drops, a restarted
        simulator, is the new baseline)."""
        with self._lock:
            n, prev = int(msg.collisions), self._collisions
            self._collisions = n
            if prev is None or n <= prev:
                return
            self.counters["collisions"] = n
            self._event(
                "collision",
                f"collision: {n - prev} new contact(s) on {SimTruth.TOPIC} ({n} since the "
                "simulator started)",
                {"collisions": n, "new": n - prev, "x": float(msg.x), "y": float(msg.y)},
                self._time(),
            )

    def _on_origin(self, msg: MissionOrigin) -> None:
        with self._lock:
            self._heard_origin = msg
            self._check_origin(msg)

    def _check_origin(self, msg: MissionOrigin) -> None:
        """Refuse when ``msg`` is farther than the tolerance from the policy's origin."""
        mine = self.origin
        if mine is None or self.refusal:
            return
        e, n, _ = geodetic_to_enu(msg.lat0, msg.lon0, msg.alt0, mine)
        d = float(math.hypot(float(e), float(n)))
        if d <= self.cfg.origin_tolerance_m:
            return
        self.count("origin_mismatch")
        reason = (
            f"mission/origin ({msg.lat0:.7f}, {msg.lon0:.7f}) from another publisher is "
            f"{d:.1f} m from the policy graph's origin ({mine.lat0:.7f}, {mine.lon0:.7f}) "
            f"(tolerance {self.cfg.origin_tolerance_m:g} m): refusing to run the mission"
        )
        m = self.mission
        if m is not None and m.walker.phase in ACTIVE and not m.walker.paused:
            t = self._time()
            self._run(m.walker.pause(t, self._position()), t, internal=True)
        self._refuse(reason)

    def _position(self) -> np.ndarray | None:
        """The boat's latest ENU position (m), None before any odometry."""
        o = self._odom
        return None if o is None else np.array([o.x, o.y])

    # -- commands ------------------------------------------------------------------------
    def _on_command(self, req: ExecutorCommand) -> Reply:
        with self._lock:
            t = self._time()
            reply = self._command(req, t)
            self._command_event(req, reply, t)
            self.count("commands_ok" if reply.ok else "commands_refused")
            if reply.ok:
                self.log.info("command %s: ok", req.op)
            else:
                self.log.warning("command %s refused: %s", req.op, reply.error)
            self._refresh(t)
            return reply

    def _command_event(self, req: ExecutorCommand, reply: Reply, t: float) -> None:
        """The ``command`` event of an operator command: ``data {op, ok, error}`` plus the
        command's arguments (``path``, ``target_id``, ``outcome``) when given."""
        data: dict[str, Any] = {"op": req.op, "ok": bool(reply.ok), "error": reply.error}
        for k in ("path", "target_id", "outcome"):
            v = getattr(req, k)
            if v is not None:
                data[k] = v
        text = f"operator command {req.op}" + (": ok" if reply.ok else f" refused: {reply.error}")
        self._event("command", text, data, t)

    def _command(self, req: ExecutorCommand, t: float) -> Reply:
        stale = stale_command(req.stamp, t, self.cfg.max_command_age_s)
        if stale is not None:
            return Reply(ok=False, error=stale)
        if self.refusal:
            return Reply(ok=False, error=f"the executor refused to run: {self.refusal}")
        if req.op == "load":
            return self._load(str(req.path), t)
        m = self.mission
        if m is None:
            return Reply(ok=False, error="no policy loaded (send op load with a policy path)")
        w = m.walker
        if req.op == "start":
            out = w.start(t)
        elif req.op == "pause":
            out = w.pause(t, self._position())
        elif req.op == "resume":
            out = w.resume(t)
        elif req.op == "abort":
            out = w.abort(t, self._position())
        elif req.op == "skip":
            out = w.skip(t, int(req.target_id))  # type: ignore[arg-type]
        else:
            out = w.force(t, str(req.outcome))
        refused = [o for o in out if isinstance(o, Event) and o.kind == "refused"]
        self._run(out, t)
        if refused:
            return Reply(ok=False, error=refused[0].text)
        self._check_arrival(t)
        return Reply(ok=True)

    def _load(self, path: str, t: float) -> Reply:
        m = self.mission
        if m is not None and m.walker.phase != "idle":
            return Reply(
                ok=False,
                error=f"load refused: the mission of {m.policy_path.name} is in phase "
                f"{m.walker.phase}; a new mission needs a new state dir",
            )
        if not path:
            return Reply(ok=False, error="load refused: empty policy path")
        # Another publisher's origin heard before any policy: checked against the new one
        # (once a policy was loaded, what was heard may be this node's own).
        heard = self._heard_origin if m is None else None
        if m is not None and m.state_file.exists():
            m.state_file.unlink()  # an idle mission's state: nothing to keep
        try:
            new = open_mission(self.cfg, path, t)
        except ConfigError as e:
            if m is not None:
                self._save(t, force=True)  # the idle mission stays
            return Reply(ok=False, error=f"load refused: {e}")
        self._adopt(new)
        self._event(
            "load",
            f"policy {new.policy_path.name} loaded ({len(new.policy.nodes)} nodes)",
            {"path": str(new.policy_path), "sha256": new.sha256, "resumed": new.resumed},
            t,
        )
        if heard is not None:
            self._check_origin(heard)
        if self.refusal:
            return Reply(ok=False, error=self.refusal)
        return Reply(ok=True)

    # -- timers --------------------------------------------------------------------------
    def _tick(self) -> None:
        self.step(self._now_fn())

    def step(self, now: float) -> None:
        """One tick at clock ``now`` (s): the walker's timers, then the completion check."""
        with self._lock:
            t = self._time(now)
            m = self.mission
            if m is not None and not self.refusal:
                self._run(m.walker.tick(t), t, internal=True)
                self._check_arrival(t)
                self._watch_progress(t)
                self._watch_mode(t)
            self._refresh(t)

    # -- mode recovery (modewatch.py) --------------------------------------------------------
    def _on_vehicle_status(self, msg: VehicleStatus) -> None:
        with self._lock:
            t = self._time()
            how = self.modewatch.on_status(t, msg.armed, msg.mode, msg.link_ok)
            if how is not None:
                text = {
                    "restored": "the autopilot is in MANUAL again after the link outage",
                    "cancelled": f"no MANUAL to restore after the link outage (mode {msg.mode}, "
                    f"{'armed' if msg.armed else 'disarmed'})",
                    "gave_up": "",
                }[how]
                self._event(f"mode_{how}", text, {"mode": msg.mode, "armed": msg.armed}, t)

    def _watch_mode(self, t: float) -> None:
        """After a link outage that left the armed autopilot in HOLD (its GCS failsafe)
        while the mission runs: request MANUAL (a background query), see modewatch.py."""
        m = self.mission
        if m is None or m.walker.phase not in ACTIVE:
            return
        if self.modewatch.gave_up(t):
            self.count("mode_restore_failed")
            self._event(
                "mode_restore_failed",
                f"the autopilot stayed in HOLD for {self.modewatch.give_up_s:.0f} s after the "
                "link outage: the operator must set MANUAL",
                {},
                t,
            )
            return
        busy = self.mode_thread is not None and self.mode_thread.is_alive()
        if busy or not self.modewatch.due(t):
            return
        self.count("mode_requests")
        self.log.warning("autopilot in HOLD after a link outage: requesting MANUAL")
        self.mode_thread = threading.Thread(
            target=self._request_manual, name="executor:mode", daemon=True
        )
        self.mode_thread.start()

    def _request_manual(self) -> None:
        req = VehicleCommand(op="mode", mode="MANUAL")
        reply = self.query(VehicleCommand.TOPIC, req, timeout=self.cfg.sampler_timeout_s)
        if not reply.ok:
            self.log.warning("MANUAL after the link outage: %s (will retry)", reply.error)

    # -- onboard replan --------------------------------------------------------------------
    def _watch_progress(self, t: float) -> None:
        """The onboard replan's trigger at clock ``t`` (s): on a route leg (phase moving or
        returning, not paused, not aborting, a fix within ``fix_timeout_s``) the boat's
        progress (:class:`~.progress.ProgressWatch`: on the planner's fresh local path when
        there is one, else on the global path) must grow by more than
        ``replan_no_progress_m`` every ``replan_after_s``, else :meth:`_replan_stalled`."""
        m, cfg, cur, pos = self.mission, self.cfg, self._current, self._position()
        if m is None or cur is None or pos is None:
            self._watch.reset()
            return
        w = m.walker
        fresh = self._last_fix_t is not None and t - self._last_fix_t <= cfg.fix_timeout_s
        if (
            w.phase not in ("moving", "returning")
            or w.paused
            or not self._tracking
            or cur.speed_hint <= 0
            or cur.action_id == "abort"
            or not fresh
        ):
            self._watch.reset()  # the watch starts again once it applies
            return
        lp = self._local
        local = (
            None
            if lp is None
            else planner_way(lp.points, lp.feasible, lp.stamp, t, cfg.replan_local_path_max_age_s)
        )
        key = (m.policy_path, w.node_id, w.leg, cur.action_id)
        stall = self._watch.update(key, t, cur.points, pos, local)
        if stall is not None:
            _, _, s = project(cur.points, pos)
            self._replan_stalled(t, s, stall)

    def _stalled_edge(self, w: Walker, s: float) -> int:
        """Index into ``graph.edges`` of the deterministic edge the boat is on: the hop of
        the current leg's route ``at → via… → to`` that holds arc length ``s`` (m).
        ReplanError when that hop is a stochastic edge (known open)."""
        g = w.policy.graph
        node = w.policy.nodes[w.node_id]  # type: ignore[index]
        st, act = node["state"], node["action"]
        route = [int(st["at"]), *(int(x) for x in act.get("via", [])), int(act["to"])]
        hops = [(a, b) for a, b in zip(route[:-1], route[1:], strict=True) if a != b]
        if not hops:
            raise ReplanError(f"policy node {w.node_id}'s leg has no edge")
        arc, ref = 0.0, None
        for a, b in hops:
            ref = known_edge(g, a, b, str(st["info"]))
            arc += polyline_length(edge_points(g, ref, a, w.params.endpoint_tol_m))
            if s < arc:
                break
        assert ref is not None
        label, edge = ref
        for i, e in enumerate(g.edges):
            if e is edge:
                return i
        raise ReplanError(
            f"the boat is on {label} ({edge.u}–{edge.v}), found open: a replan removes "
            "deterministic edges only"
        )

    def _replan_stalled(self, t: float, s: float, stall: Stall) -> None:
        """Replan without the deterministic edge the stalled boat is on (clock ``t`` s, at
        arc length ``s`` m of the current leg): save the new policy beside the old, switch
        to its walker, save the state, publish the ``replan`` event and the new command. A
        refusal is a ``replan_refused`` event; the current command is kept."""
        m = self.mission
        assert m is not None and self._current is not None
        w, pos, action = m.walker, self._position(), self._current.action_id
        stalled_s = stall.stalled_s
        self.log.warning(
            "no progress on %s for %.0f s (%.1f m along%s): replanning",
            action,
            stalled_s,
            s,
            ", on the global path: the planner's detour is too long" if stall.detour else "",
        )
        try:
            blocked = self._stalled_edge(w, s)
            res = replan(
                m.policy, replan_state(w, blocked, pos), blocked, policy_path=m.policy_path
            )
            assert res.path is not None
            sha = statefile.policy_hash(res.path)
            walker, outs = handover(w, res.policy, t, pos)
        except (ValueError, statefile.StateFileError) as e:  # ReplanError is a ValueError
            self.count("replans_refused")
            self._event(
                "replan_refused",
                f"no progress on {action} for {stalled_s:.0f} s: replan refused: {e}",
                {"action_id": action, "stalled_s": stalled_s, "progress_m": s, "reason": str(e)},
                t,
            )
            return
        self.mission = Mission(
            res.path,
            res.policy,
            sha,
            walker,
            m.samples,
            m.state_file,
            False,
            self._distance,
            m.original,
        )
        self._current, self._tracking = None, False
        self._watch.reset()
        self.count("replans")
        self._run([res.event(), *outs], t, internal=True)
        self._save(t, force=True)
        self._check_arrival(t)

    def _check_arrival(self, t: float) -> None:
        """Report the end of the current path to the walker once the detector says so."""
        m = self.mission
        if m is None or not self._tracking or self.refusal:
            return
        w = m.walker
        if w.paused or w.phase not in ("moving", "attempting", "returning"):
            return
        st = self.detector.status(t)
        if not st.done:
            return
        self._tracking = False
        self.count("arrivals")
        cur = self._current
        self.log.info(
            "arrived (%s%s) at the end of %s",
            st.reason,
            ", dead reckoning" if st.done_on_dead_reckoning else "",
            cur.action_id if cur is not None else "?",
        )
        self._run(w.arrived(t), t, internal=True)

    def publish_state(self) -> None:
        """``executor/state`` now (the ``state`` timer)."""
        with self._lock:
            m = self.mission
            if m is None:
                return
            t = self._time()
            self.publish(ExecutorState.TOPIC, ExecutorState(**m.walker.state_view(t), stamp=t))

    def republish(self) -> None:
        """The current path or hold again with a fresh stamp (the ``path`` timer)."""
        with self._lock:
            cur = self._current
            if cur is None or self.refusal:
                return
            t = self._time()
            self._current = GlobalPath(
                action_id=cur.action_id,
                points=cur.points,
                speed_hint=cur.speed_hint,
                goal_tolerance_m=cur.goal_tolerance_m,
                edge_id=cur.edge_id,
                stamp=t,
            )
            self.publish(GlobalPath.TOPIC, self._current)

    def publish_origin(self) -> None:
        """``mission/origin`` from the policy's graph (the ``origin`` timer; latched)."""
        with self._lock:
            o = self.origin
            if o is None or self.refusal:
                return
            t = self._time()
            self.publish(
                MissionOrigin.TOPIC, MissionOrigin(lat0=o.lat0, lon0=o.lon0, alt0=o.alt0, stamp=t)
            )

    # -- health --------------------------------------------------------------------------
    def _refresh(self, t: float) -> None:
        """Health status and message from the mission's state at ``t`` (s)."""
        if self.refusal:
            self.set_status("failed", self.refusal)
            return
        m = self.mission
        if m is None:
            self.set_status("degraded", "no policy loaded: waiting for executor/command load")
            return
        w = m.walker
        what = f"phase {w.phase}" + (" (paused)" if w.paused else "")
        if w.node_id is not None:
            what += f", policy node {w.node_id}"
        since = self._last_fix_t if self._last_fix_t is not None else self._started_t
        problems = []
        if self._save_error:
            problems.append(self._save_error)
        if t - since > self.cfg.fix_timeout_s:
            problems.append(
                f"no GNSS fix for over {self.cfg.fix_timeout_s:g} s"
                if self._last_fix_t is not None
                else "no GNSS fix yet"
            )
        if problems:  # a message that changes only with the state (each change is logged)
            self.set_status("degraded", f"{'; '.join(problems)} ({what})")
            return
        if w.phase == "attempting":
            what += f", timer {w.timer_left_s(t):.0f} s left"
        self.set_status("ok", what)

    def health(self) -> Health:
        """The runtime's heartbeat plus the command queryable's bad requests."""
        h = super().health()
        st = self.bus.stats().get(ExecutorCommand.TOPIC)
        if st is not None:
            h.counters[f"{ExecutorCommand.TOPIC}.received"] = int(st.received)
            h.counters[f"{ExecutorCommand.TOPIC}.dropped_bad"] = int(st.dropped_bad)
        m = self.mission
        if m is not None:
            h.counters["distance_m"] = int(round(self._distance))
        return h

    def teardown(self) -> None:
        with self._lock:
            if self.mission is not None and not self.refusal:
                self._save(self._time(), force=True)
            self._close_track()


def _overrides(args: argparse.Namespace) -> dict[str, Any]:
    ov: dict[str, Any] = {}
    if args.policy:
        ov["policy"] = args.policy
    if args.state_dir:
        ov["state_dir"] = args.state_dir
    return ov


def main(argv: list[str] | None = None) -> int:
    ap = service_argparser("executor", "the policy executor (executor/*, mission/origin)")
    ap.add_argument("--policy", default=None, help="policy file (*.policy.json)")
    ap.add_argument(
        "--state-dir",
        default=None,
        help="folder of state.json and samples.jsonl (default $XDG_STATE_HOME/asv-nav/executor)",
    )
    # Refuse a bad config, policy or state before any network is opened (exit 2, the reason).
    args, _ = ap.parse_known_args(argv)
    try:
        clock.configure()
        cfg = load(ExecutorConfig, args.config, _overrides(args))
        path = cfg.policy or _policy_in_state(cfg.state_path() / STATE_FILE)
        if path:
            open_mission(cfg, path, clock.now())
    except (clock.ClockError, ConfigError) as e:
        print(f"asv run executor: {e}", file=sys.stderr)
        return 2
    return run_service(ExecutorNode, argv, ap, _overrides)


if __name__ == "__main__":
    raise SystemExit(main())
