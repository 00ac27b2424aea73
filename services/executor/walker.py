"""The policy walker: a deterministic state machine over a PCCTP policy (no bus, no clock).

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Stochastic Edge Disambiguation": the boat executes
the policy's OR-node actions one after the other; attempting a stochastic edge starts a
timer, and reaching the far end before it runs out makes the edge traversable, else
untraversable; the AND node's matching branch is then followed.

Inputs are method calls carrying the clock time ``t`` (seconds of a clock the caller
controls; ``common.clock`` on the boat, a number in tests) and return the *outputs* to
act on, in order: :class:`PublishPath` (``executor/global_path``), :class:`HoldStation`
(a one-point path with speed 0), :class:`TriggerSampler` (``vehicle/command`` servo),
:class:`Event` (``executor/events``) and :class:`Done`. Time must not go backwards.

* :meth:`Walker.start` enters the policy's root. Each OR node's action becomes one or two
  *legs* (:func:`services.executor.paths.action_legs`): ``move`` / ``home`` one route;
  ``attempt`` the approach route to the edge's near end, then the crossing.
* :meth:`Walker.arrived`: the completion detector says the current leg's end is reached
  (the walker computes no geometry for this). At the end of a leg that is a target not
  yet visited the walker samples (phase ``sampling``): it holds station on the target for
  ``sample_hold_s``, then triggers the sampler once, marks the target visited (so it is
  never sampled twice, also after a restore) and continues on :meth:`Walker.sample_done`
  (or, unconfirmed, after ``sample_confirm_timeout_s`` more).
* Crossing (phase ``attempting``): the timer limit is ``length / speed_mps *
  timer_factor + timer_margin_s`` (edge ``length`` in metres). Arrival with elapsed time
  below the limit → ``T`` (the AND node's ``traversable`` branch, after sampling the far
  end if it is a new target); the limit reached in :meth:`Walker.tick` (or an arrival
  reported after it) → ``U`` (the ``blocked`` branch, whose OR node starts at the edge's
  near end: its action takes the boat back, as the policy says).
* Wind-aware timer (:meth:`Walker.speed`, :mod:`.underway`): the odometry's forward speed
  during a crossing stretches the limit to the edge's length at the speed the boat makes
  under way (a head wind, weeds), at most ``timer_max_stretch`` (2) times the nominal
  crossing time; never shorter than the paper's limit.
* Operator commands: :meth:`Walker.pause` (hold; every timer frozen) / :meth:`Walker.resume`
  (the current path again), :meth:`Walker.abort` (home over known-open edges, see there),
  :meth:`Walker.skip` (a target is not to be sampled), :meth:`Walker.force` (decide the
  current attempt: ``U`` now, or ``T`` and carry on to the far end; the paper's
  forced-timeout trials). An illegal call returns one ``Event(kind="refused")`` naming
  the reason and changes nothing. While paused only ``resume`` and ``abort`` are accepted.
* :meth:`Walker.snapshot` / :meth:`Walker.restore`: a JSON-able state and its resumption;
  an interrupted attempt keeps its elapsed timer time.
* Lead-in (``start(t, lead_in=...)``): a replanned policy's root is a node the boat has
  passed (``replan_state``), not where it is. A first leg of one point (a return home
  from home: the replan left no target) would end the mission at once with the boat
  still out (campaign rock-garden-01019: "done" 30 m from home, in front of a rock line,
  then three contacts while holding there); the lead-in, the way back to that node
  (:func:`~services.executor.replan.way_back`), is published instead and its arrival
  ends the leg. Kept in the snapshot.

Phases are DESIGN's ``executor/state`` ones: ``idle`` (not started), ``moving`` (a move,
or the approach of an attempt), ``attempting`` (crossing a stochastic edge), ``sampling``,
``returning`` (the policy's home action, or the way home after an abort), ``done`` and
``aborted`` (home after an abort). A pause does not change the phase (DESIGN has no paused
phase): :attr:`Walker.paused` says it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np

from mission.policy import Policy
from services.executor.paths import (
    DEFAULT_ENDPOINT_TOL_M,
    DEFAULT_MAX_STEP_M,
    Leg,
    action_legs,
    as_points,
    concat,
    densify,
    known_route,
    node_xy,
    polyline_length,
    route_path,
    split_at,
)
from services.executor.underway import UnderwaySpeed, timer_speed

Phase = Literal["idle", "moving", "attempting", "sampling", "returning", "done", "aborted"]
PHASES: tuple[str, ...] = get_args(Phase)
ACTIVE = ("moving", "attempting", "sampling", "returning")
"""Phases in which the boat is on the mission (commands other than start apply)."""

SNAPSHOT_VERSION = 1


@dataclass(frozen=True)
class WalkerParams:
    """Configuration of the walker (units in the names; defaults are the field values).

    Attributes:
        speed_mps: nominal speed over ground, m/s (0.8, the Heron's cruise); the
            ``speed_hint`` of every published path and the timer's speed.
        timer_factor: slack factor on the nominal crossing time (1.5).
        timer_margin_s: fixed margin added to the timer, s (30).
        goal_tolerance_m: ``goal_tolerance_m`` of the published paths, m (3).
        sample_hold_s: station-keeping time on a target before the sampler fires, s (30).
        sample_confirm_timeout_s: after the trigger, how long to wait for
            :meth:`Walker.sample_done` before going on unconfirmed, s (60).
        sampler_channel: servo channel of the sampler (9).
        sampler_pwm: PWM of the sampler's trigger, µs (1900).
        max_step_m: largest spacing of published path points, m (2).
        endpoint_tol_m: largest gap between an edge path's end and its node, m (1).
        resume_counts_downtime: on :meth:`Walker.restore`, whether the clock time between
            the snapshot and the restore counts on a running timer (True: the boat kept
            going while the executor was down) or not (False: the elapsed time at the
            snapshot is kept as it was).
        timer_max_stretch: the wind-aware timer (:mod:`.underway`): the crossing time in
            the limit is the edge's length at the speed the boat makes under way, at most
            this many times the nominal one (2; 1 = the paper's fixed timer).
        timer_underway_mps: odometry speed from which the boat counts as under way, m/s
            (0.15: holding station or stopped does not stretch the timer).
        timer_min_underway_s: seconds under way on the crossing before the measured speed
            is used, s (20).
        timer_stretch_event_s: a stretched limit is announced (event ``timer``) when it
            has grown by this many seconds since the last announcement, s (10).
    """

    speed_mps: float = 0.8
    timer_factor: float = 1.5
    timer_margin_s: float = 30.0
    goal_tolerance_m: float = 3.0
    sample_hold_s: float = 30.0
    sample_confirm_timeout_s: float = 60.0
    sampler_channel: int = 9
    sampler_pwm: int = 1900
    max_step_m: float = DEFAULT_MAX_STEP_M
    endpoint_tol_m: float = DEFAULT_ENDPOINT_TOL_M
    resume_counts_downtime: bool = True
    timer_max_stretch: float = 2.0
    timer_underway_mps: float = 0.15
    timer_min_underway_s: float = 20.0
    timer_stretch_event_s: float = 10.0

    def __post_init__(self) -> None:
        positive = ("speed_mps", "timer_factor", "max_step_m", "timer_stretch_event_s")
        non_negative = (
            "timer_margin_s",
            "timer_underway_mps",
            "timer_min_underway_s",
            "goal_tolerance_m",
            "sample_hold_s",
            "sample_confirm_timeout_s",
            "endpoint_tol_m",
        )
        for name in positive + non_negative:
            value = getattr(self, name)
            if not isinstance(value, int | float) or isinstance(value, bool):
                raise ValueError(f"WalkerParams.{name} {value!r} is not a number")
            if not math.isfinite(value) or value < 0 or (name in positive and value == 0):
                bound = "> 0" if name in positive else ">= 0"
                raise ValueError(f"WalkerParams.{name} {value} must be finite and {bound}")
        if not (math.isfinite(self.timer_max_stretch) and self.timer_max_stretch >= 1):
            raise ValueError(
                f"WalkerParams.timer_max_stretch {self.timer_max_stretch} must be finite and >= 1"
            )
        if not 1 <= self.sampler_channel <= 32:
            raise ValueError(f"WalkerParams.sampler_channel {self.sampler_channel} not in 1..32")
        if not 800 <= self.sampler_pwm <= 2200:
            raise ValueError(f"WalkerParams.sampler_pwm {self.sampler_pwm} not in 800..2200 µs")

    def timer_limit_s(self, length_m: float, speed_mps: float | None = None) -> float:
        """Time allowed to cross a stochastic edge of ``length_m`` metres at ``speed_mps``
        (m/s; default the nominal ``speed_mps``), seconds."""
        v = self.speed_mps if speed_mps is None else speed_mps
        return length_m / v * self.timer_factor + self.timer_margin_s


# --------------------------------------------------------------------------- outputs


@dataclass(frozen=True)
class PublishPath:
    """Publish on ``executor/global_path``: points ``(n, 2)`` ENU m, speed_hint m/s,
    goal_tolerance_m m, edge_id the stochastic edge being crossed or -1."""

    action_id: str
    points: np.ndarray
    speed_hint: float
    goal_tolerance_m: float
    edge_id: int = -1


@dataclass(frozen=True)
class HoldStation:
    """Hold station at ``point`` (ENU m): a one-point path with ``speed_hint`` 0.

    ``point`` None means where the boat is now (the node uses its latest fix).
    """

    action_id: str
    point: np.ndarray | None


@dataclass(frozen=True)
class TriggerSampler:
    """Fire the water sampler at ``target_id``: ``vehicle/command`` servo channel/PWM (µs)."""

    channel: int
    pwm: int
    target_id: int


@dataclass(frozen=True)
class Event:
    """An ``executor/events`` record: kind, human text, msgpack-able data."""

    kind: str
    text: str
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Done:
    """The mission ended: ``completed`` (policy home reached) or not (``reason``).

    visited: targets sampled or skipped, in order; sampled / skipped: each on its own;
    edges: one letter A/T/U per stochastic edge id.
    """

    completed: bool
    reason: str
    visited: tuple[int, ...]
    sampled: tuple[int, ...]
    skipped: tuple[int, ...]
    edges: str


Output = PublishPath | HoldStation | TriggerSampler | Event | Done


# --------------------------------------------------------------------------- the walker


class Walker:
    """The policy-walking state machine (see the module docstring).

    Attributes (read-only for callers):
        policy: the policy walked.
        params: the configuration.
        phase: one of :data:`PHASES`.
        node_id: the current OR node id (None before start).
        leg: index of the current leg in the node's legs (0, or 1 for a crossing).
        paused: an operator pause is in force.
        edges: one letter A/T/U per stochastic edge id (what the boat has learnt).
        visited: targets sampled or skipped, in order.
        sampled: targets the sampler fired at, in order.
        skipped: targets the operator skipped, in order.
        last_event: text of the last event.
        revision: count of accepted calls that changed the state (for the state file).
    """

    def __init__(self, policy: Policy, params: WalkerParams | None = None) -> None:
        """Build every OR node's legs now, so geometry errors show at load (ValueError)."""
        self.policy = policy
        self.params = params or WalkerParams()
        g = policy.graph
        self._targets = frozenset(g.targets)
        self._legs: dict[int, list[Leg]] = {
            nid: action_legs(g, node, self.params.max_step_m, self.params.endpoint_tol_m)
            for nid, node in policy.nodes.items()
            if node["kind"] == "or"
        }
        self.phase: Phase = "idle"
        self.node_id: int | None = None
        self.leg = 0
        self.paused = False
        self.edges: list[str] = list(policy.nodes[policy.root]["state"]["info"])
        self.visited: list[int] = []
        self.sampled: list[int] = []
        self.skipped: list[int] = []
        self.last_event = ""
        self.revision = 0
        self._last_t: float | None = None
        # The current timed step (crossing or sampling): clock start, paused seconds.
        self._step_t0: float | None = None
        self._paused_s = 0.0
        self._pause_t: float | None = None
        self._pause_point: np.ndarray | None = None
        self._limit_s = 0.0
        self._announced_s = 0.0
        self._underway: UnderwaySpeed | None = None
        self._outcome: str | None = None
        self._sample_target: int | None = None
        self._triggered = False
        self._confirmed = False
        self._aborting = False
        self._abort_path: np.ndarray | None = None
        # A replan's way from where the boat is to the root node (start(lead_in=...)),
        # published in place of a one-point first leg (module doc, "Lead-in").
        self._lead_in: np.ndarray | None = None

    # ----------------------------------------------------------------- helpers

    def _node(self, nid: int | None = None) -> dict[str, Any]:
        return self.policy.nodes[self.node_id if nid is None else nid]

    def _cur_leg(self) -> Leg:
        assert self.node_id is not None
        return self._legs[self.node_id][self.leg]

    def _name(self, node: int) -> str:
        nodes = self.policy.graph.nodes
        if nodes is not None and 0 <= node < len(nodes) and nodes[node].get("name"):
            return f"{nodes[node]['name']} (node {node})"
        return f"node {node}"

    def _elapsed(self, t: float) -> float:
        """Seconds on the current step's timer at ``t`` (pauses excluded)."""
        if self._step_t0 is None:
            return 0.0
        now = self._pause_t if self.paused and self._pause_t is not None else t
        return max(0.0, now - self._step_t0 - self._paused_s)

    def _start_step(self, t: float) -> None:
        self._step_t0, self._paused_s = t, 0.0

    def _event(self, out: list[Output], kind: str, text: str, **data: Any) -> None:
        self.last_event = text
        out.append(Event(kind, text, data))

    def _refused(self, command: str, reason: str) -> list[Output]:
        text = f"{command} refused: {reason}"
        return [Event("refused", text, {"command": command, "reason": reason, "phase": self.phase})]

    def _check_time(self, command: str, t: float) -> list[Output] | None:
        """A refusal when ``t`` is not finite or earlier than the last accepted call."""
        if not isinstance(t, int | float) or not math.isfinite(t):
            return self._refused(command, f"time {t!r} is not a finite number of seconds")
        if self._last_t is not None and t < self._last_t:
            return self._refused(
                command, f"time {t} s is before the last accepted call's {self._last_t} s"
            )
        return None

    def _accept(self, t: float, out: list[Output]) -> list[Output]:
        self._last_t = float(t)
        if out:
            self.revision += 1
        return out

    def _path_id(self) -> str:
        nid, leg = self.node_id, self._cur_leg()
        if leg.kind == "crossing":
            return f"{nid}/cross-{leg.edge_id}"
        if self._node()["action"]["kind"] == "attempt":
            return f"{nid}/approach"
        return f"{nid}"

    def _leg_points(self) -> np.ndarray:
        """The current leg's path: its points, or the lead-in for a one-point leg."""
        leg = self._cur_leg()
        if len(leg.points) == 1 and self._lead_in is not None:
            return self._lead_in
        return leg.points

    def _publish_leg(self) -> PublishPath:
        leg, p = self._cur_leg(), self.params
        pts = self._leg_points().copy()
        return PublishPath(self._path_id(), pts, p.speed_mps, p.goal_tolerance_m, leg.edge_id)

    def _hold_target(self) -> HoldStation:
        assert self._sample_target is not None
        return HoldStation(
            f"{self.node_id}/sample-{self._sample_target}",
            node_xy(self.policy.graph, self._sample_target),
        )

    def _done(self, completed: bool, reason: str) -> Done:
        return Done(
            completed,
            reason,
            tuple(self.visited),
            tuple(self.sampled),
            tuple(self.skipped),
            "".join(self.edges),
        )

    # ----------------------------------------------------------------- transitions

    def _enter(self, nid: int, t: float, out: list[Output]) -> None:
        """Enter OR node ``nid``: adopt what its state knows, start its first leg."""
        node = self._node(nid)
        if node["kind"] != "or":  # pragma: no cover - Policy.check guarantees it
            raise ValueError(f"policy node {nid} is an {node['kind']} node, not OR")
        self.node_id, self.leg = nid, 0
        for i, c in enumerate(node["state"]["info"]):
            if self.edges[i] == "A" and c != "A":
                self.edges[i] = c
        act = node["action"]
        if act["kind"] == "attempt":
            e = self.policy.graph.stochastic_edges[act["edge_id"]]
            what = (
                f"attempt edge {act['edge_id']} ({e.kind} {e.u}–{e.v}) from {self._name(act['to'])}"
            )
        elif act["kind"] == "move":
            what = f"go to {self._name(act['to'])}"
        else:
            what = "return home"
        self._event(out, "action", f"node {nid}: {what}", node=nid, action=act["kind"])
        self._start_leg(t, out)

    def _start_leg(self, t: float, out: list[Output]) -> None:
        leg = self._cur_leg()
        self._step_t0, self._outcome = None, None
        if leg.kind == "crossing":
            e = self.policy.graph.stochastic_edges[leg.edge_id]
            self.phase = "attempting"
            self._limit_s = self.params.timer_limit_s(e.length)
            self._announced_s = self._limit_s
            self._underway = UnderwaySpeed(self.params.timer_underway_mps)
            self._start_step(t)
            self._event(
                out,
                "attempt",
                f"attempting edge {leg.edge_id} to {self._name(leg.end)}: "
                f"timer {self._limit_s:.0f} s for {e.length:.0f} m",
                edge_id=leg.edge_id,
                limit_s=self._limit_s,
                length_m=e.length,
            )
            out.append(self._publish_leg())
            return
        self.phase = "returning" if self._node()["action"]["kind"] == "home" else "moving"
        if len(self._leg_points()) == 1:  # already at the leg's end
            self._leg_done(t, out)
            return
        out.append(self._publish_leg())

    def _leg_done(self, t: float, out: list[Output]) -> None:
        """The current leg's end is reached: finish, sample, or go on."""
        leg = self._cur_leg()
        self._lead_in = None  # the boat is at the node now
        if self._node()["action"]["kind"] == "home":
            self.phase = "done"
            self._step_t0 = None
            self._event(
                out,
                "done",
                f"mission done: home with {len(self.sampled)} target(s) sampled",
                sampled=list(self.sampled),
                skipped=list(self.skipped),
                edges="".join(self.edges),
            )
            out.append(self._done(True, "done"))
            return
        if leg.end in self._targets and leg.end not in self.visited:
            self._start_sampling(t, leg.end, out)
            return
        self._advance(t, out)

    def _advance(self, t: float, out: list[Output]) -> None:
        """Go on after the current leg (and any sampling at its end)."""
        node = self._node()
        kind = node["action"]["kind"]
        if kind == "attempt" and self.leg == 0:
            self.leg = 1
            self._start_leg(t, out)
        elif kind == "attempt":
            self._enter(self._node(node["next"])["traversable"], t, out)
        else:
            self._enter(node["next"], t, out)

    def _decide(self, t: float, letter: str, how: str, out: list[Output]) -> None:
        """Outcome ``letter`` (T or U) of the current crossing, by ``how``."""
        leg = self._cur_leg()
        eid = leg.edge_id
        elapsed = self._elapsed(t)
        self.edges[eid] = letter
        self._outcome = letter
        data = {"edge_id": eid, "how": how, "elapsed_s": elapsed, "limit_s": self._limit_s}
        if letter == "T":
            tail = "" if how == "arrival" else "; continuing to the far end"
            self._event(
                out,
                "edge_open",
                f"edge {eid} traversable ({how}, {elapsed:.0f} s of {self._limit_s:.0f} s){tail}",
                **data,
            )
            self._step_t0 = None
            return
        self._event(
            out,
            "edge_blocked",
            f"edge {eid} untraversable ({how}, {elapsed:.0f} s of {self._limit_s:.0f} s): "
            f"back to {self._name(leg.start)}",
            **data,
        )
        self._step_t0 = None
        and_node = self._node(self._node()["next"])
        self._enter(and_node["blocked"], t, out)

    def _start_sampling(self, t: float, target: int, out: list[Output]) -> None:
        self.phase = "sampling"
        self._sample_target, self._triggered, self._confirmed = target, False, False
        self._start_step(t)
        self._event(
            out,
            "sampling",
            f"holding at {self._name(target)} for {self.params.sample_hold_s:.0f} s",
            target_id=target,
        )
        out.append(self._hold_target())
        self._sampling_timers(t, out)

    def _sampling_timers(self, t: float, out: list[Output]) -> None:
        p, target = self.params, self._sample_target
        assert target is not None
        elapsed = self._elapsed(t)
        if not self._triggered and elapsed >= p.sample_hold_s:
            self._triggered = True
            self.sampled.append(target)
            self.visited.append(target)
            out.append(TriggerSampler(p.sampler_channel, p.sampler_pwm, target))
            self._event(
                out, "sampler", f"sampler triggered at {self._name(target)}", target_id=target
            )
        if (
            self._triggered
            and not self._confirmed
            and elapsed >= p.sample_hold_s + p.sample_confirm_timeout_s
        ):
            self._event(
                out,
                "sample_unconfirmed",
                f"no sample confirmation from {self._name(target)} after "
                f"{p.sample_confirm_timeout_s:.0f} s: going on",
                target_id=target,
            )
            self._finish_sampling(t, out)

    def _finish_sampling(self, t: float, out: list[Output]) -> None:
        self._sample_target, self._triggered, self._confirmed = None, False, False
        self._step_t0 = None
        self._advance(t, out)

    def _timers(self, t: float, out: list[Output]) -> None:
        if self.paused:
            return
        if self.phase == "attempting" and self._outcome is None:
            if self._elapsed(t) >= self._limit_s:
                self._decide(t, "U", "timer", out)
        elif self.phase == "sampling":
            self._sampling_timers(t, out)

    # ----------------------------------------------------------------- inputs

    def start(self, t: float, lead_in: Any = None) -> list[Output]:
        """Start the mission at the policy's root (only from ``idle``).

        ``lead_in`` (n x 2 ENU m, n >= 2, ending at the root's node): the way from where the
        boat is to that node, for a replanned policy whose root the boat is not at
        (:func:`~services.executor.replan.handover`); published instead of a first leg of
        one point (a return home from home, the mission otherwise done at once)."""
        if r := self._check_time("start", t):
            return r
        if self.phase != "idle":
            return self._refused("start", f"already started (phase {self.phase})")
        if lead_in is not None:
            pts = as_points(lead_in, "lead_in")
            self._lead_in = pts if len(pts) >= 2 else None
        out: list[Output] = []
        self._event(out, "start", f"mission started ({len(self.policy.nodes)} policy nodes)")
        self._enter(self.policy.root, t, out)
        return self._accept(t, out)

    def tick(self, t: float) -> list[Output]:
        """Run the timers at ``t``: the attempt's limit, the sampling hold and confirmation.

        Nothing happens while paused or outside the timed phases (an empty list).
        """
        if r := self._check_time("tick", t):
            return r
        out: list[Output] = []
        self._timers(t, out)
        return self._accept(t, out)

    def speed(self, t: float, v_mps: float) -> list[Output]:
        """An odometry sample: forward speed over ground ``v_mps`` (m/s) at ``t``.

        While crossing (not paused, not decided) it feeds the under way speed
        (:mod:`.underway`) and the limit becomes the longer of the nominal one and the
        edge's length at the speed the boat makes (at most ``timer_max_stretch`` times the
        nominal crossing time); an event ``timer`` announces a limit grown by
        ``timer_stretch_event_s``. Otherwise nothing happens (an empty list).
        """
        if r := self._check_time("speed", t):
            return r
        out: list[Output] = []
        u = self._underway
        if self.phase == "attempting" and self._outcome is None and not self.paused and u:
            u.add(float(t), float(v_mps))
            p = self.params
            v = timer_speed(p.speed_mps, u.mean_mps(p.timer_min_underway_s), p.timer_max_stretch)
            leg = self._cur_leg()
            length = self.policy.graph.stochastic_edges[leg.edge_id].length
            self._limit_s = max(self._limit_s, p.timer_limit_s(length, v))
            if self._limit_s >= self._announced_s + p.timer_stretch_event_s:
                self._announced_s = self._limit_s
                self._event(
                    out,
                    "timer",
                    f"edge {leg.edge_id}: timer {self._limit_s:.0f} s for {length:.0f} m "
                    f"(the boat makes {v:.2f} m/s under way, nominal {p.speed_mps:g})",
                    edge_id=leg.edge_id,
                    limit_s=self._limit_s,
                    speed_mps=v,
                )
        return self._accept(t, out)

    def arrived(self, t: float) -> list[Output]:
        """The current leg's end is reached (from the completion detector)."""
        if r := self._check_time("arrived", t):
            return r
        if self.paused:
            return self._refused("arrived", "paused (the detector reports again after resume)")
        if self.phase not in ("moving", "attempting", "returning"):
            return self._refused("arrived", f"no path is being followed (phase {self.phase})")
        out: list[Output] = []
        if self._aborting:
            self.phase = "aborted"
            self._aborting = False
            self._event(out, "aborted", "home after the abort", edges="".join(self.edges))
            out.append(self._done(False, "aborted"))
            return self._accept(t, out)
        leg = self._cur_leg()
        self._event(out, "arrived", f"at {self._name(leg.end)}", node=leg.end)
        if self.phase == "attempting" and self._outcome is None:
            if self._elapsed(t) >= self._limit_s:
                self._event(
                    out,
                    "late_arrival",
                    f"arrival after the timer ran out ({self._elapsed(t):.0f} s of "
                    f"{self._limit_s:.0f} s): edge {leg.edge_id} counts as untraversable",
                    edge_id=leg.edge_id,
                )
                self._decide(t, "U", "timer", out)
                return self._accept(t, out)
            self._decide(t, "T", "arrival", out)
        self._leg_done(t, out)
        return self._accept(t, out)

    def sample_done(self, t: float) -> list[Output]:
        """The sample at the current target is taken and logged: go on."""
        if r := self._check_time("sample_done", t):
            return r
        if self.phase != "sampling" or not self._triggered or self._confirmed:
            why = (
                "the sampler has not been triggered"
                if self.phase == "sampling" and not self._triggered
                else f"no sample is pending (phase {self.phase})"
            )
            return self._refused("sample_done", why)
        out: list[Output] = []
        target = self._sample_target
        assert target is not None
        self._confirmed = True
        self._event(out, "sampled", f"sample taken at {self._name(target)}", target_id=target)
        if not self.paused:
            self._finish_sampling(t, out)
        return self._accept(t, out)

    def pause(self, t: float, position: Any = None) -> list[Output]:
        """Operator pause: hold station (at the target while sampling, else at ``position``
        ENU m, or where the boat is when None); every timer stops."""
        if r := self._check_time("pause", t):
            return r
        if self.paused:
            return self._refused("pause", "already paused")
        if self.phase not in ACTIVE:
            return self._refused("pause", f"nothing to pause (phase {self.phase})")
        out: list[Output] = []
        self.paused, self._pause_t = True, float(t)
        if self.phase == "sampling":
            assert self._sample_target is not None
            self._pause_point = node_xy(self.policy.graph, self._sample_target)
        elif position is not None:
            self._pause_point = as_points(np.reshape(np.asarray(position, float), (1, 2)))[0]
        else:
            self._pause_point = None
        self._event(out, "pause", f"paused in phase {self.phase}", phase=self.phase)
        out.append(self._pause_hold())
        return self._accept(t, out)

    def _pause_hold(self) -> HoldStation:
        pt = None if self._pause_point is None else self._pause_point.copy()
        return HoldStation(f"{self.node_id}/pause", pt)

    def resume(self, t: float) -> list[Output]:
        """End an operator pause: the timers run again and the current path is re-issued."""
        if r := self._check_time("resume", t):
            return r
        if not self.paused:
            return self._refused("resume", "not paused")
        out: list[Output] = []
        assert self._pause_t is not None
        self._paused_s += t - self._pause_t
        self.paused, self._pause_t, self._pause_point = False, None, None
        self._event(out, "resume", f"resumed in phase {self.phase}", phase=self.phase)
        cmd = self.current_command()
        if cmd is not None:
            out.append(cmd)
        if self.phase == "sampling" and self._confirmed:
            self._finish_sampling(t, out)
        else:
            self._timers(t, out)
        return self._accept(t, out)

    def abort(self, t: float, position: Any = None) -> list[Output]:
        """Abandon the mission and go home over known-open edges.

        Known open: the deterministic edges and the stochastic edges found (or known) ``T``;
        an ``A`` edge is never used (it may be blocked), nor a ``U`` one. The way home
        starts where the boat is: at the target while sampling; otherwise, with
        ``position`` (ENU m), from it back along the current leg to the leg's start node
        or — when the leg is known open (a route, or a crossing decided ``T``) — on to its
        end node, whichever gives the shorter way home; without ``position``, from the
        current leg's start node (the last node reached). An attempt in progress stays
        ``A``; a sample not yet taken is not taken. The path (one point when the way home
        is empty) is followed like any other: its arrival → phase ``aborted`` and
        ``Done(completed=False)``. No known-open way home (not possible when the boat got
        where it is over known-open edges) → ``aborted`` at once, holding station.
        """
        if r := self._check_time("abort", t):
            return r
        if self.phase not in ACTIVE:
            return self._refused("abort", f"no mission in progress (phase {self.phase})")
        if self._aborting:
            return self._refused("abort", "already returning home after an abort")
        if self.phase == "returning":
            return self._refused(
                "abort", f"already returning home (policy node {self.node_id}'s home action)"
            )
        try:
            path = self._abort_route(position)
        except ValueError as exc:
            return self._refused("abort", str(exc))
        out: list[Output] = []
        self.paused, self._pause_t, self._pause_point = False, None, None
        self._step_t0, self._outcome = None, None
        self._sample_target, self._triggered, self._confirmed = None, False, False
        if path is None:
            self.phase = "aborted"
            self._event(out, "abort", "abort: no known-open way home; holding", stranded=True)
            out.append(HoldStation("abort", None))
            out.append(self._done(False, "stranded"))
            return self._accept(t, out)
        length = polyline_length(path)
        self._event(
            out,
            "abort",
            f"abort: going home over known-open edges ({length:.0f} m)",
            length_m=length,
        )
        self.phase, self._aborting, self._abort_path = "returning", True, path
        out.append(self.current_command())  # type: ignore[arg-type]
        return self._accept(t, out)

    def _abort_route(self, position: Any) -> np.ndarray | None:
        """The densified way home (ENU m) for :meth:`abort`; None when there is none."""
        g, p = self.policy.graph, self.params
        info = "".join(c if c == "T" else "A" for c in self.edges)

        def home_from(node: int) -> np.ndarray | None:
            try:
                return route_path(
                    g, known_route(g, node, g.start, info), info, p.max_step_m, p.endpoint_tol_m
                )
            except ValueError:
                return None

        if self.phase == "sampling":
            assert self._sample_target is not None
            return home_from(self._sample_target)
        leg = self._cur_leg()
        if position is None:
            return home_from(leg.start)
        pos = as_points(np.reshape(np.asarray(position, float), (1, 2)), "position")
        before, after = split_at(leg.points, pos[0])
        options: list[np.ndarray] = []
        back = home_from(leg.start)
        if back is not None:
            options.append(concat([pos, before[::-1], back]))
        if leg.kind == "route" or self._outcome == "T":
            ahead = home_from(leg.end)
            if ahead is not None:
                options.append(concat([pos, after, ahead]))
        if not options:
            return None
        best = min(options, key=polyline_length)  # first (back) on ties
        return densify(best, p.max_step_m)

    def skip(self, t: float, target_id: int) -> list[Output]:
        """Operator skip: ``target_id`` is not to be sampled (it counts as visited).

        The route is not changed (the policy's later legs start at the target's node;
        replanning is another part of the executor): a target ahead is passed without
        sampling; the target being held for sampling (not yet triggered) is left at once.
        """
        if r := self._check_time("skip", t):
            return r
        if self.phase in ("done", "aborted"):
            return self._refused("skip", f"the mission is over (phase {self.phase})")
        if self.paused:
            return self._refused("skip", "paused (resume first)")
        if isinstance(target_id, bool) or not isinstance(target_id, int | np.integer):
            return self._refused("skip", f"target id {target_id!r} is not an int")
        target = int(target_id)
        if target not in self._targets:
            return self._refused("skip", f"node {target} is not a target")
        if target in self.sampled:
            return self._refused("skip", f"target {target} is already sampled")
        if target in self.skipped:
            return self._refused("skip", f"target {target} is already skipped")
        out: list[Output] = []
        self.skipped.append(target)
        self.visited.append(target)
        self._event(out, "skip", f"skipping {self._name(target)}", target_id=target)
        if self.phase == "sampling" and self._sample_target == target:
            self._finish_sampling(t, out)
        return self._accept(t, out)

    def force(self, t: float, outcome: str) -> list[Output]:
        """Operator decision of the current attempt: ``"U"`` (the blocked branch now) or
        ``"T"`` (traversable: the timer stops, the boat carries on to the far end)."""
        if r := self._check_time("force", t):
            return r
        if outcome not in ("T", "U"):
            return self._refused("force", f"outcome {outcome!r} is not 'T' or 'U'")
        if self.paused:
            return self._refused("force", "paused (resume first)")
        if self.phase != "attempting":
            return self._refused("force", f"no attempt in progress (phase {self.phase})")
        if self._outcome is not None:
            return self._refused(
                "force", f"edge {self._cur_leg().edge_id} is already decided {self._outcome}"
            )
        out: list[Output] = []
        self._decide(t, outcome, "forced", out)
        return self._accept(t, out)

    # ----------------------------------------------------------------- views

    def current_command(self) -> PublishPath | HoldStation | None:
        """What the boat should be doing now (to re-publish at 1 Hz, after a restore or a
        resume): the current path, a station hold, or None (idle, done, aborted)."""
        if self.phase not in ACTIVE:
            return None
        if self.paused:
            return self._pause_hold()
        if self.phase == "sampling":
            return self._hold_target()
        if self._aborting:
            assert self._abort_path is not None
            p = self.params
            return PublishPath(
                "abort", self._abort_path.copy(), p.speed_mps, p.goal_tolerance_m, -1
            )
        return self._publish_leg()

    def timer_left_s(self, t: float) -> float:
        """Seconds left on the current attempt's timer at ``t`` (0 when none runs)."""
        if self.phase != "attempting" or self._outcome is not None or self._step_t0 is None:
            return 0.0
        return max(0.0, self._limit_s - self._elapsed(t))

    def state_view(self, t: float) -> dict[str, Any]:
        """The fields of DESIGN's ``executor/state`` (besides v and stamp) at ``t``."""
        return {
            "policy_node": "" if self.node_id is None else str(self.node_id),
            "phase": self.phase,
            "visited": list(self.visited),
            "edges": list(self.edges),
            "timer_left_s": self.timer_left_s(t),
            "last_event": self.last_event,
            "paused": self.paused,
        }

    # ----------------------------------------------------------------- persistence

    def snapshot(self, t: float | None = None) -> dict[str, Any]:
        """A JSON-able state at ``t`` (default: the last accepted call's time).

        The running timer is stored as its clock start ``start_t`` (s), the seconds
        spent paused and its ``elapsed_s`` at ``t``.
        """
        ts = self._last_t if t is None else float(t)
        timer = None
        if self._step_t0 is not None:
            timer = {
                "start_t": self._step_t0,
                "paused_s": self._paused_s,
                "elapsed_s": self._elapsed(ts if ts is not None else self._step_t0),
                "limit_s": self._limit_s,
            }
        return {
            "version": SNAPSHOT_VERSION,
            "t": ts,
            "phase": self.phase,
            "node": self.node_id,
            "leg": self.leg,
            "paused": self.paused,
            "pause_point": None if self._pause_point is None else self._pause_point.tolist(),
            "edges": "".join(self.edges),
            "visited": list(self.visited),
            "sampled": list(self.sampled),
            "skipped": list(self.skipped),
            "timer": timer,
            "limit_s": self._limit_s,
            "announced_s": self._announced_s,
            "underway": None if self._underway is None else self._underway.to_dict(),
            "outcome": self._outcome,
            "sample": None
            if self._sample_target is None
            else {
                "target": self._sample_target,
                "triggered": self._triggered,
                "confirmed": self._confirmed,
            },
            "abort_path": None if self._abort_path is None else self._abort_path.tolist(),
            "lead_in": None if self._lead_in is None else self._lead_in.tolist(),
            "aborting": self._aborting,
            "last_event": self.last_event,
            "revision": self.revision,
        }

    @classmethod
    def restore(
        cls,
        policy: Policy,
        snapshot: Mapping[str, Any],
        t: float,
        params: WalkerParams | None = None,
    ) -> Walker:
        """A walker resumed at clock time ``t`` from :meth:`snapshot` (ValueError when the
        snapshot does not fit the policy, naming the field).

        A running timer keeps its elapsed time: the snapshot's ``elapsed_s``, plus the
        clock time since the snapshot when ``params.resume_counts_downtime`` (and the
        clock has not gone back); frozen while paused. The caller re-publishes
        :meth:`current_command` and keeps ticking (a timer already out fires on the next
        :meth:`tick`).
        """
        w = cls(policy, params)
        try:
            w._load(snapshot, float(t))
        except (KeyError, TypeError, IndexError) as exc:
            raise ValueError(f"snapshot: malformed ({exc!r})") from exc
        return w

    def _load(self, s: Mapping[str, Any], t: float) -> None:
        g = self.policy.graph
        if s["version"] != SNAPSHOT_VERSION:
            raise ValueError(f"snapshot: version {s['version']!r}, expected {SNAPSHOT_VERSION}")
        if s["phase"] not in PHASES:
            raise ValueError(f"snapshot: phase {s['phase']!r} is not one of {PHASES}")
        edges = str(s["edges"])
        if len(edges) != g.k or not set(edges) <= set("ATU"):
            raise ValueError(f"snapshot: edges {edges!r} must be {g.k} letters A/T/U")
        for key in ("visited", "sampled", "skipped"):
            stray = [x for x in s[key] if x not in self._targets]
            if stray:
                raise ValueError(f"snapshot: {key} holds non-target(s) {stray}")
        if set(s["visited"]) != set(s["sampled"]) | set(s["skipped"]):
            raise ValueError("snapshot: visited is not sampled plus skipped")
        node, leg, phase = s["node"], int(s["leg"]), s["phase"]
        if phase != "idle" or node is not None:
            if node not in self._legs:
                raise ValueError(f"snapshot: node {node!r} is not an OR node of the policy")
            if not 0 <= leg < len(self._legs[node]):
                raise ValueError(f"snapshot: node {node} has no leg {leg}")
        crossing = node is not None and self._legs[node][leg].kind == "crossing"
        if phase == "attempting" and not crossing:
            raise ValueError(f"snapshot: phase attempting but node {node} leg {leg} is no crossing")
        if phase == "sampling" and not s["sample"]:
            raise ValueError("snapshot: phase sampling without a sample")
        if s["aborting"] and (phase != "returning" or s["abort_path"] is None):
            raise ValueError("snapshot: aborting needs phase returning and an abort_path")
        self.phase, self.node_id, self.leg = phase, node, leg
        self.edges = list(edges)
        self.visited = [int(x) for x in s["visited"]]
        self.sampled = [int(x) for x in s["sampled"]]
        self.skipped = [int(x) for x in s["skipped"]]
        self.paused = bool(s["paused"])
        pp = s["pause_point"]
        self._pause_point = None if pp is None else as_points([pp], "pause_point")[0]
        self._limit_s = float(s["limit_s"])
        # Snapshots written before the wind-aware timer have neither key.
        self._announced_s = float(s.get("announced_s", self._limit_s))
        uw = s.get("underway")
        try:
            self._underway = (
                None if uw is None else UnderwaySpeed.from_dict(uw, self.params.timer_underway_mps)
            )
        except ValueError as exc:
            raise ValueError(f"snapshot: {exc}") from exc
        self._outcome = s["outcome"]
        if self._outcome not in (None, "T", "U"):
            raise ValueError(f"snapshot: outcome {self._outcome!r} is not T, U or null")
        sample = s["sample"]
        if sample:
            if sample["target"] not in self._targets:
                raise ValueError(f"snapshot: sample target {sample['target']} is not a target")
            self._sample_target = int(sample["target"])
            self._triggered = bool(sample["triggered"])
            self._confirmed = bool(sample["confirmed"])
        self._aborting = bool(s["aborting"])
        ap = s["abort_path"]
        self._abort_path = None if ap is None else as_points(ap, "abort_path")
        li = s.get("lead_in")  # snapshots before the lead-in have no key
        self._lead_in = None if li is None else as_points(li, "lead_in")
        self.last_event = str(s["last_event"])
        self.revision = int(s["revision"])
        timer = s["timer"]
        if timer is not None:
            elapsed = float(timer["elapsed_s"])
            snap_t = s["t"]
            if (
                not self.paused
                and self.params.resume_counts_downtime
                and snap_t is not None
                and t >= snap_t
            ):
                elapsed += t - float(snap_t)
            self._step_t0, self._paused_s = t - elapsed, 0.0
        if self.paused:
            self._pause_t = t
        self._last_t = t
