"""The dashboard's state store: the latest picture of one vehicle, built from bus messages.

Pure: no Zenoh, no web framework, no threads, no clock. The webui node decodes each sample
(:mod:`common.messages`) and calls :meth:`DashboardStore.update` with the key suffix under
``asv/<vehicle>/`` (DESIGN "Bus"), the message and the receive time ``now``; the REST routes
and the WebSocket read :meth:`DashboardStore.snapshot`, :meth:`DashboardStore.events_since`
and :meth:`DashboardStore.changes_since`. One store per vehicle.

Units: positions ENU metres about the mission origin, yaw radians (ENU, 0 = east, CCW),
speeds m/s, times ``common.clock`` seconds (``stamp`` = when the data was made, ``now`` /
``received`` = when the store got it), ages seconds (``now - received``), depth metres,
battery volts and percent. Everything :meth:`~DashboardStore.snapshot` returns is plain
JSON (dicts, lists, str, int, finite floats; non-finite numbers become ``None``).

``revision`` increases by one on every accepted change (a message that changes what the
store shows, or a health entry turning stale in :meth:`DashboardStore.tick`); dropped
messages are counted (``counters``) but do not change the revision, so a flood of bad
input does not cause pushes. Messages on a topic of the wrong type and unknown topics are
counted and ignored, never raised.

:func:`policy_view` is the policy overlay (graph, stochastic edges coloured by the
executor's A/T/U letters, targets with sampled flags, the current node);
:class:`Throttle` limits the WebSocket push rate.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.messages import (
    CameraImage,
    ControlCmd,
    ExecutorEvent,
    ExecutorState,
    GlobalPath,
    Health,
    LocalPath,
    Message,
    MissionOrigin,
    OccupancyGrid,
    Odom,
    SimTruth,
    SonarDepth,
    SonarObstacles,
    Thrust,
    VehicleStatus,
    Waterline,
    type_for_topic,
)
from mission.policy import Policy

EDGE_COLOURS: dict[str, str] = {"T": "#00a651", "U": "#e00000", "A": "#ffc800"}
"""Colour of a stochastic edge by its executor letter, as in the paper's figures: green
traversable, red untraversable, yellow ambiguous (not yet known). Saturated for sunlight."""

IGNORED_TOPICS: frozenset[str] = frozenset(
    {"camera/right", "camera/depth", "sonar/scan", "vehicle/command", "executor/command"}
    | {"planner/replan"}
)
"""DESIGN topics the dashboard does not show: counted in ``counters.ignored``, not unknown."""


REPUBLISHED: frozenset[str] = frozenset({"global_path", "local_path", "executor"})
"""Sections whose publishers repeat an unchanged message with a fresh stamp (the
executor's path at 1 Hz, the planner's local path at its replan rate, the executor state
at 2 Hz): a repeat does not bump the revision, so it is not pushed (the section keeps the
first one's stamp; its age is of the latest)."""


def _same_content(a: Message, b: Message) -> bool:
    """``a`` and ``b`` carry the same fields but for ``stamp`` (arrays compared exactly)."""
    if type(a) is not type(b):
        return False
    for f in dataclasses.fields(a):
        if f.name == "stamp":
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not (isinstance(x, np.ndarray) and isinstance(y, np.ndarray)):
                return False
            if x.shape != y.shape or not np.array_equal(x, y, equal_nan=True):
                return False
        elif x != y:
            return False
    return True


@dataclass(frozen=True)
class StoreConfig:
    """Limits of the dashboard store.

    Attributes:
        track_len: points kept in the boat's track (oldest dropped first).
        track_min_move_m: metres the boat must move from the last track point for a new one...
        track_min_interval_s: ...or seconds (receive time) since the last track point.
        stale_s: seconds without a message after which a health entry (and the pose and the
            vehicle status) is flagged ``stale``.
        event_log_len: mission events kept (oldest dropped first).
        snapshot_events: the newest events included in :meth:`DashboardStore.snapshot`.
    """

    track_len: int = 2000
    track_min_move_m: float = 0.5
    track_min_interval_s: float = 1.0
    stale_s: float = 3.0
    event_log_len: int = 1000
    snapshot_events: int = 50

    def __post_init__(self) -> None:
        for name in ("track_len", "event_log_len"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("track_min_move_m", "track_min_interval_s", "stale_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        if self.snapshot_events < 0:
            raise ValueError(f"snapshot_events must be >= 0, got {self.snapshot_events}")


def plain(x: Any) -> Any:
    """``x`` as plain JSON: numpy scalars/arrays to Python, tuples to lists, dict keys to
    str, non-finite floats to None, bytes to their length (never sent as JSON)."""
    if isinstance(x, Mapping):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, list | tuple):
        return [plain(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, bytes | bytearray | memoryview):
        return len(x)
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _points(a: np.ndarray) -> list[list[float | None]]:
    """An n×2 array as ``[[x, y], ...]`` floats (non-finite → None)."""
    arr = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    if np.isfinite(arr).all():
        return arr.tolist()  # the common case, ~70x faster than plain()'s recursion
    return plain(arr)


@dataclass
class _Latest:
    """The latest message on a topic and when it arrived (receive time, s)."""

    msg: Any
    received: float


class DashboardStore:
    """The latest state of one vehicle for the dashboard (see the module docstring).

    Big messages (occupancy grid, camera frame, waterline) are kept by reference, never
    copied; the snapshot carries only their metadata and the revision at which they
    changed, and :meth:`latest_grid` / :meth:`latest_frame` hand them to the image routes.
    """

    def __init__(self, config: StoreConfig | None = None) -> None:
        self.config = config if config is not None else StoreConfig()
        self.revision = 0
        self.counters: dict[str, int] = {
            "received": 0,
            "accepted": 0,
            "dropped_unknown": 0,
            "dropped_wrong_type": 0,
            "ignored": 0,
        }
        self.dropped_topics: dict[str, int] = {}
        self._latest: dict[str, _Latest] = {}
        self._health: dict[str, _Latest] = {}
        self._stale: frozenset[str] = frozenset()
        # track points (x, y, received, revision)
        self._track: deque[tuple[float, float, float, int]] = deque(maxlen=self.config.track_len)
        self._track_reset_rev = 0
        self._events: deque[dict[str, Any]] = deque(maxlen=self.config.event_log_len)
        self._event_rev: deque[int] = deque(maxlen=self.config.event_log_len)
        self._evicted_event_rev = 0
        self._next_seq = 1
        self._section_rev: dict[str, int] = {}
        self._section_cache: dict[str, tuple[int, dict[str, Any]]] = {}
        self._handlers: dict[str, tuple[type[Message], Callable[[Any, float], bool]]] = {
            "mission/origin": (MissionOrigin, self._on_origin),
            "nav/odom": (Odom, self._on_odom),
            "vehicle/status": (VehicleStatus, self._latest_as("vehicle")),
            "executor/state": (ExecutorState, self._latest_as("executor")),
            "executor/events": (ExecutorEvent, self._on_event),
            "executor/global_path": (GlobalPath, self._latest_as("global_path")),
            "planner/local_path": (LocalPath, self._latest_as("local_path")),
            "sonar/depth": (SonarDepth, self._latest_as("depth")),
            "sonar/obstacles": (SonarObstacles, self._latest_as("obstacles")),
            "map/occupancy": (OccupancyGrid, self._latest_as("map")),
            "camera/left": (CameraImage, self._latest_as("camera")),
            "perception/waterline": (Waterline, self._latest_as("waterline")),
            "control/cmd": (ControlCmd, self._latest_as("control")),
            "control/thrust": (Thrust, self._latest_as("thrust")),
            "sim/truth": (SimTruth, self._latest_as("truth")),
        }

    def topics(self) -> dict[str, type[Message]]:
        """The key suffixes the store shows → their message types (``health/*`` besides)."""
        return {t: cls for t, (cls, _handler) in self._handlers.items()}

    # ----------------------------------------------------------------- input

    def update(self, topic: str, msg: Any, now: float) -> None:
        """Take one decoded message on key suffix ``topic`` (e.g. ``"nav/odom"``,
        ``"health/planner"``) received at ``now`` (s). Never raises for bad input: an
        unknown topic or a message of the wrong type for its topic is counted and ignored."""
        self.counters["received"] += 1
        if topic in self._handlers:
            cls, handler = self._handlers[topic]
        elif topic.startswith("health/") and type_for_topic(topic) is Health:
            cls, handler = Health, lambda m, t: self._on_health(topic[len("health/") :], m, t)
        elif topic in IGNORED_TOPICS:
            self.counters["ignored"] += 1
            return
        else:
            self._drop("dropped_unknown", topic)
            return
        if not isinstance(msg, cls):
            self._drop("dropped_wrong_type", topic)
            return
        if not (isinstance(now, int | float) and math.isfinite(now)):
            raise ValueError(f"now must be a finite number of seconds, got {now!r}")
        self.counters["accepted"] += 1
        handler(msg, float(now))

    def tick(self, now: float) -> bool:
        """Re-evaluate health staleness at ``now``; bumps the revision (returns True) when
        the set of stale services changed, so that a push reports it."""
        stale = frozenset(s for s, h in self._health.items() if now - h.received > self.stale_s)
        if stale == self._stale:
            return False
        self._stale = stale
        self._touch("health")
        return True

    @property
    def stale_s(self) -> float:
        """Age (s) after which an entry is stale (``config.stale_s``)."""
        return self.config.stale_s

    def _drop(self, counter: str, topic: str) -> None:
        self.counters[counter] += 1
        self.dropped_topics[topic] = self.dropped_topics.get(topic, 0) + 1

    def _touch(self, *sections: str) -> int:
        self.revision += 1
        for s in sections:
            self._section_rev[s] = self.revision
        return self.revision

    def _latest_as(self, section: str) -> Callable[[Any, float], bool]:
        def handler(msg: Any, now: float) -> bool:
            old = self._latest.get(section)
            self._latest[section] = _Latest(msg, now)
            if section in REPUBLISHED and old is not None and _same_content(old.msg, msg):
                return False  # a periodic republish with a fresh stamp: nothing to show
            self._touch(section)
            return True

        return handler

    def _on_origin(self, msg: MissionOrigin, now: float) -> bool:
        old = self._latest.get("origin")
        key = (msg.lat0, msg.lon0, msg.alt0)
        self._latest["origin"] = _Latest(msg, now)
        if old is not None and (old.msg.lat0, old.msg.lon0, old.msg.alt0) == key:
            return False  # the latched 1 Hz republish: nothing changed
        sections = ["origin"]
        if old is not None and self._track:  # a new frame: the old track means nothing in it
            self._track.clear()
            sections.append("track")
        rev = self._touch(*sections)
        if len(sections) > 1:
            self._track_reset_rev = rev
        return True

    def _on_odom(self, msg: Odom, now: float) -> bool:
        self._latest["pose"] = _Latest(msg, now)
        sections = ["pose"]
        x, y = float(msg.x), float(msg.y)
        if self._track:
            lx, ly, lt, _ = self._track[-1]
            moved = math.hypot(x - lx, y - ly) >= self.config.track_min_move_m
            waited = now - lt >= self.config.track_min_interval_s
            add = moved or waited
        else:
            add = True
        if add and math.isfinite(x) and math.isfinite(y):
            sections.append("track")
        rev = self._touch(*sections)
        if len(sections) > 1:
            self._track.append((x, y, now, rev))
        return True

    def _on_event(self, msg: ExecutorEvent, now: float) -> bool:
        if len(self._events) == self._events.maxlen:
            self._evicted_event_rev = self._event_rev[0]
        rev = self._touch("events")
        self._events.append(
            {
                "seq": self._next_seq,
                "stamp": plain(float(msg.stamp)),
                "received": now,
                "kind": msg.kind,
                "text": msg.text,
                "data": plain(msg.data),
            }
        )
        self._event_rev.append(rev)
        self._next_seq += 1
        return True

    def _on_health(self, service: str, msg: Health, now: float) -> bool:
        self._health[service] = _Latest(msg, now)
        self._stale = self._stale - {service}
        self._touch("health")
        return True

    # ----------------------------------------------------------------- output

    @property
    def last_seq(self) -> int:
        """Sequence number of the newest event (0 before the first)."""
        return self._next_seq - 1

    def events_since(self, seq: int) -> list[dict[str, Any]]:
        """The retained events with a sequence number > ``seq``, oldest first (copies).

        Each is ``{seq, stamp, received, kind, text, data}``; ``seq`` starts at 1 and
        increases by one per event, so a gap at the front means events were evicted."""
        if not self._events:
            return []
        first = self._events[0]["seq"]
        start = max(0, seq + 1 - first)
        return [dict(e) for e in list(self._events)[start:]]

    def section_revision(self, name: str) -> int:
        """The revision at which section ``name`` (e.g. "map", "camera") last changed; 0 =
        never."""
        return self._section_rev.get(name, 0)

    def latest_grid(self) -> OccupancyGrid | None:
        """The latest occupancy grid (by reference: do not modify), or None."""
        got = self._latest.get("map")
        return None if got is None else got.msg

    def latest_frame(self) -> tuple[CameraImage | None, Waterline | None]:
        """The latest left camera frame and waterline (by reference), either may be None."""
        cam, wl = self._latest.get("camera"), self._latest.get("waterline")
        return (None if cam is None else cam.msg), (None if wl is None else wl.msg)

    def latest_state(self) -> ExecutorState | None:
        """The latest executor state, or None."""
        got = self._latest.get("executor")
        return None if got is None else got.msg

    def health(self, now: float) -> dict[str, dict[str, Any]]:
        """Per service: status, message, loop_hz, counters, latency_ms, stamp, age_s (now −
        received, s) and stale (age_s > ``stale_s``); sorted by service name."""
        out: dict[str, dict[str, Any]] = {}
        for name in sorted(self._health):
            h = self._health[name]
            m: Health = h.msg
            age = now - h.received
            out[name] = plain(
                {
                    "status": m.status,
                    "message": m.message,
                    "loop_hz": m.loop_hz,
                    "counters": m.counters,
                    "latency_ms": m.latency_ms,
                    "stamp": m.stamp,
                    "age_s": age,
                    "stale": age > self.stale_s,
                }
            )
        return out

    def _section(self, name: str, now: float) -> dict[str, Any] | None:
        """Section ``name`` at ``now``: its plain JSON (converted once per message and
        shared by every client and push) plus ``age_s`` and, for pose and vehicle,
        ``stale``."""
        got = self._latest.get(name)
        if got is None:
            return None
        rev = self._section_rev.get(name, 0)
        cached = self._section_cache.get(name)
        if cached is None or cached[0] != rev:
            cached = (rev, self._section_static(name, got.msg, rev))
            self._section_cache[name] = cached
        d = dict(cached[1])
        age = now - got.received
        d["age_s"] = plain(float(age))
        if name in ("pose", "vehicle"):
            d["stale"] = age > self.stale_s
        return d

    def _section_static(self, name: str, m: Any, rev: int) -> dict[str, Any]:
        """The part of a section that changes only with its message (no ages)."""
        base: dict[str, Any] = {"stamp": m.stamp}
        if name == "origin":
            d = {"lat0": m.lat0, "lon0": m.lon0, "alt0": m.alt0}
        elif name == "pose":
            d = {
                "x": m.x, "y": m.y, "yaw": m.yaw, "speed": m.v, "omega": m.omega,
                "lat": m.lat, "lon": m.lon, "fix_ok": m.fix_ok, "hdop": m.hdop,
                **base,
            }  # fmt: skip
        elif name == "vehicle":
            d = {
                "armed": m.armed, "mode": m.mode, "battery_v": m.battery_v,
                "battery_pct": m.battery_pct, "link_ok": m.link_ok,
                **base,
            }  # fmt: skip
        elif name == "executor":
            d = {
                "policy_node": m.policy_node, "phase": m.phase, "visited": list(m.visited),
                "edges": list(m.edges), "timer_left_s": m.timer_left_s,
                "last_event": m.last_event, "paused": m.paused, **base,
            }  # fmt: skip
        elif name == "global_path":
            d = {
                "action_id": m.action_id, "points": _points(m.points),
                "speed_hint": m.speed_hint, "goal_tolerance_m": m.goal_tolerance_m,
                "edge_id": m.edge_id, **base,
            }  # fmt: skip
        elif name == "local_path":
            d = {"points": _points(m.points), "feasible": m.feasible, "cost": m.cost, **base}
        elif name == "depth":
            d = {"depth_m": m.depth_m, "confidence": m.confidence, **base}
        elif name == "obstacles":
            d = {"n_points": int(len(m.points)), "clear_range_m": m.clear_range_m, **base}
        elif name == "map":
            d = {
                "origin_x": m.origin_x, "origin_y": m.origin_y, "resolution": m.resolution,
                "width": m.width, "height": m.height, **base,
            }  # fmt: skip
        elif name == "camera":
            d = {"width": m.width, "height": m.height, "jpeg_bytes": len(m.jpeg), **base}
        elif name == "waterline":
            d = {
                "columns": int(m.state.shape[0]),
                "hit": int(np.count_nonzero(m.state == Waterline.HIT)),
                **base,
            }
        elif name == "control":
            d = {"speed": m.v, "omega": m.omega, **base}
        elif name == "thrust":
            d = {"left": m.left, "right": m.right, **base}
        else:  # truth
            d = {
                "x": m.x, "y": m.y, "yaw": m.yaw, "speed": m.v,
                "collisions": m.collisions, "in_contact": m.in_contact, **base,
            }  # fmt: skip
        d["revision"] = rev
        return plain(d)

    _SECTIONS = (
        "origin", "pose", "vehicle", "executor", "global_path", "local_path", "depth",
        "obstacles", "map", "camera", "waterline", "control", "thrust", "truth",
    )  # fmt: skip

    def track(self, since_revision: int = 0) -> list[list[float]]:
        """Track points ``[x, y]`` (ENU m), oldest first, appended after ``since_revision``."""
        return [[x, y] for x, y, _, rev in self._track if rev > since_revision]

    def snapshot(self, now: float) -> dict[str, Any]:
        """The whole state as plain JSON for ``/api/state`` (ages and stale flags at ``now``).

        Keys: revision, now, one entry per section (None until its first message: origin,
        pose, vehicle, executor, global_path, local_path, depth, obstacles, map, camera,
        waterline, control, thrust, truth; each with stamp, age_s and the revision at which
        it changed), track ``[[x, y], ...]``, health (see :meth:`health`), events (the
        newest ``snapshot_events``), last_seq, counters and dropped_topics.
        """
        out: dict[str, Any] = {"revision": self.revision, "now": plain(float(now))}
        for name in self._SECTIONS:
            out[name] = self._section(name, now)
        out["track"] = self.track()
        out["health"] = self.health(now)
        n = self.config.snapshot_events
        out["events"] = [dict(e) for e in list(self._events)[-n:]] if n else []
        out["last_seq"] = self.last_seq
        out["counters"] = dict(self.counters)
        out["dropped_topics"] = dict(self.dropped_topics)
        return out

    def changes_since(self, revision: int, now: float) -> dict[str, Any] | None:
        """What changed after ``revision`` (a client's last seen), for the WebSocket push.

        None when nothing changed. Otherwise ``{revision, now, full: False, changed
        sections..., "track_append": [[x, y], ...] (new points) or "track" (the whole
        track after a reset), "events": new events, "health" when it changed}``; a full
        :meth:`snapshot` with ``full: True`` when ``revision`` is 0 or older than what the
        store can describe (events evicted since then, or a revision from the future).
        """
        if revision == self.revision:
            return None
        if revision <= 0 or revision > self.revision or self._evicted_event_rev > revision:
            return {**self.snapshot(now), "full": True}
        out: dict[str, Any] = {"revision": self.revision, "now": plain(float(now)), "full": False}
        for name in self._SECTIONS:
            if self._section_rev.get(name, 0) > revision:
                out[name] = self._section(name, now)
        if self._section_rev.get("track", 0) > revision:
            if self._track_reset_rev > revision:
                out["track"] = self.track()
            else:
                out["track_append"] = self.track(revision)
        if self._section_rev.get("health", 0) > revision:
            out["health"] = self.health(now)
        if self._section_rev.get("events", 0) > revision:
            out["events"] = [
                dict(e)
                for e, rev in zip(self._events, self._event_rev, strict=True)
                if rev > revision
            ]
            out["last_seq"] = self.last_seq
        return out


class Throttle:
    """At most ``max_hz`` ready() == True per second of the passed-in clock (pure).

    ``ready(now)`` is True (and starts a new period) when at least ``1 / max_hz`` s have
    passed since the last True (less 1 ns, so that float rounding of evenly spaced calls
    never costs a whole period), or on the first call, or when the clock went backwards.

    ``aligned=True``: the pushes keep to a grid shared by every throttle on the same clock
    (the multiples of ``1 / max_hz``): after a push, the next may go out at the first grid
    time at least half a period later, so there is at most one push per grid slot and
    throttles of clients that follow the same vehicle push at the same instants (so the
    webui encodes one change set for all of them).
    """

    def __init__(self, max_hz: float, aligned: bool = False) -> None:
        if not (math.isfinite(max_hz) and max_hz > 0):
            raise ValueError(f"max_hz must be a finite number > 0, got {max_hz}")
        self.max_hz = float(max_hz)
        self.period_s = 1.0 / max_hz
        self.aligned = aligned
        self._last: float | None = None

    def _next(self) -> float:
        assert self._last is not None
        if not self.aligned:
            return self._last + self.period_s - 1e-9
        earliest = self._last + 0.5 * self.period_s
        return math.ceil(earliest * self.max_hz - 1e-9) / self.max_hz - 1e-9

    def wait_s(self, now: float) -> float:
        """Seconds from ``now`` until :meth:`ready` would be True (0 when it is now)."""
        if self._last is None or now < self._last:
            return 0.0
        return max(0.0, self._next() - now)

    def ready(self, now: float) -> bool:
        """True when a push may go out at ``now`` (s); then the period restarts."""
        if self._last is None or now < self._last or now >= self._next():
            self._last = now
            return True
        return False


# --------------------------------------------------------------------------- policy view


def _xy(policy: Policy, i: int) -> list[float] | None:
    xy = policy.graph.xy
    return None if xy is None else plain(np.asarray(xy[i], dtype=np.float64))


def _edge_points(policy: Policy, u: int, v: int, path: Any) -> list[list[float]]:
    if path is not None:
        return _points(np.asarray(path, dtype=np.float64))
    a, b = _xy(policy, u), _xy(policy, v)
    return [] if a is None or b is None else [a, b]


def policy_view(policy: Policy, state: ExecutorState | None) -> dict[str, Any]:
    """The policy overlay as plain JSON for ``/api/policy``.

    Keys: ``nodes`` (per graph node: id, x, y ENU m or None, kind, name, target, start,
    sampled), ``edges`` (deterministic: u, v, length m, points ``[[x, y], ...]``),
    ``stochastic_edges`` (id, u, v, kind, p_block, length, blocked_cost (m, an attempt
    that finds it blocked), points, status A/T/U from
    ``state.edges`` ("A" when no state or no letter), colour from :data:`EDGE_COLOURS`),
    ``targets`` (id, x, y, name, sampled = in ``state.visited``), ``policy_node`` (the
    executor's current node id, str, or None), ``current`` (that node's action ``{kind,
    to, via, edge_id, cost}`` when it is an OR node of this policy, else None),
    ``tree`` (per policy node: id, kind, children ids, and the action or the AND node's
    edge_id), ``expected_cost`` (m) and ``origin`` (the graph's ``{lat0, lon0}`` or None).
    """
    g = policy.graph
    letters = list(state.edges) if state is not None else []
    visited = set(state.visited) if state is not None else set()
    targets = set(g.targets)
    names = g.nodes or []

    def meta(i: int, key: str) -> Any:
        return names[i].get(key) if i < len(names) and isinstance(names[i], Mapping) else None

    nodes = []
    for i in range(g.n_nodes):
        xy = _xy(policy, i)
        kind = meta(i, "kind") or ("start" if i == g.start else "target" if i in targets else "")
        nodes.append(
            {
                "id": i,
                "x": None if xy is None else xy[0],
                "y": None if xy is None else xy[1],
                "kind": kind,
                "name": meta(i, "name") or f"node {i}",
                "start": i == g.start,
                "target": i in targets,
                "sampled": i in visited,
            }
        )
    edges = [
        {"u": e.u, "v": e.v, "length": e.length, "points": _edge_points(policy, e.u, e.v, e.path)}
        for e in g.edges
    ]
    stochastic = []
    for eid, e in enumerate(g.stochastic_edges):
        status = letters[eid] if eid < len(letters) and letters[eid] in EDGE_COLOURS else "A"
        stochastic.append(
            {
                "id": eid,
                "u": e.u,
                "v": e.v,
                "kind": e.kind,
                "p_block": e.p_block,
                "length": e.length,
                "blocked_cost": e.blocked_cost,
                "points": _edge_points(policy, e.u, e.v, e.path),
                "status": status,
                "colour": EDGE_COLOURS[status],
            }
        )
    tree = []
    for nid, node in policy.nodes.items():
        entry: dict[str, Any] = {
            "id": nid,
            "kind": node["kind"],
            "children": policy.successors(nid),
        }
        if node["kind"] == "or":
            entry["action"] = dict(node["action"])
        else:
            entry["edge_id"] = node["edge_id"]
        tree.append(entry)
    current = None
    pnode = state.policy_node if state is not None else None
    if pnode is not None:
        try:
            node = policy.nodes.get(int(pnode))
        except ValueError:
            node = None
        if node is not None and node["kind"] == "or":
            current = dict(node["action"])
    return plain(
        {
            "nodes": nodes,
            "edges": edges,
            "stochastic_edges": stochastic,
            "targets": [n for n in nodes if n["target"]],
            "policy_node": pnode,
            "current": current,
            "tree": tree,
            "expected_cost": policy.expected_cost,
            "origin": dict(g.origin) if g.origin else None,
        }
    )
