"""The vehicles the dashboard knows and, per vehicle, its store and policy (issue 20).

No Zenoh, no web framework: the webui node calls :meth:`Fleet.update` with every decoded
sample of every vehicle (``asv/<vehicle>/<suffix>``) and the receive time (``common.clock``
s); the routes and the WebSocket read through :meth:`Fleet.read`, which holds the lock so
that a snapshot is consistent. Thread-safe (one lock for the whole fleet: updates are a few
microseconds each).

A vehicle is *listed* once a ``health/<service>`` of it arrives (DESIGN: several boats share
one Zenoh network by id; vehicles are found from ``asv/*/health/*``) and the webui's own
vehicle is always listed. Messages of a vehicle not listed yet are kept too, so its page is
complete when it appears.

Policy per vehicle: the file given to the webui (its own vehicle), replaced by the path of
an ``executor/events`` ``load`` or ``replan`` event (``data.path``) when that file can be
read on this machine (the webui runs beside the executor on the Atom). A path that cannot
be read is counted (``policy_errors``) and the shown policy stays. ``policy_revision``
increases on every change (0 = none yet).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from common.messages import ExecutorEvent
from mission.policy import Policy, PolicyError
from services.webui.store import DashboardStore, StoreConfig

POLICY_EVENTS = ("load", "replan")
"""``executor/events`` kinds whose ``data.path`` names the policy now walked."""


@dataclass
class VehicleView:
    """One vehicle: its store, shown policy and when it was last heard from (clock s)."""

    id: str
    store: DashboardStore
    listed: bool = False
    last_seen: float | None = None
    policy: Policy | None = None
    policy_path: str | None = None
    policy_revision: int = 0
    policy_error: str | None = None
    counters: dict[str, int] = field(default_factory=lambda: {"policy_errors": 0})

    def set_policy(self, policy: Policy, path: str) -> None:
        self.policy, self.policy_path, self.policy_error = policy, path, None
        self.policy_revision += 1


class Fleet:
    """Per-vehicle stores (see the module docstring)."""

    def __init__(
        self,
        own: str,
        config: StoreConfig | None = None,
        load_policy: Callable[[str], Policy] = Policy.load,
    ) -> None:
        self.own = own
        self.config = config if config is not None else StoreConfig()
        self._load_policy = load_policy
        self._lock = threading.RLock()
        self._views: dict[str, VehicleView] = {}
        self.vehicles_revision = 0
        """Increases when the listed set of vehicles changes."""
        self._view(own).listed = True
        self._listeners: list[Callable[[str], None]] = []

    def _view(self, vehicle: str) -> VehicleView:
        v = self._views.get(vehicle)
        if v is None:
            v = self._views[vehicle] = VehicleView(vehicle, DashboardStore(self.config))
        return v

    def on_change(self, fn: Callable[[str], None]) -> None:
        """Call ``fn(vehicle)`` after every update that changed that vehicle's picture
        (from the updating thread; ``fn`` must be quick)."""
        self._listeners.append(fn)

    def update(self, vehicle: str, suffix: str, msg: Any, now: float) -> None:
        """One decoded sample of ``vehicle`` on key suffix ``suffix`` received at ``now``."""
        with self._lock:
            v = self._view(vehicle)
            v.last_seen = now
            if suffix.startswith("health/") and not v.listed:
                v.listed = True
                self.vehicles_revision += 1
            before = (v.store.revision, v.policy_revision)
            v.store.update(suffix, msg, now)
            if isinstance(msg, ExecutorEvent) and msg.kind in POLICY_EVENTS:
                self._follow_policy(v, msg)
            changed = (v.store.revision, v.policy_revision) != before
        if changed:
            for fn in self._listeners:
                fn(vehicle)

    def _follow_policy(self, v: VehicleView, msg: ExecutorEvent) -> None:
        path = msg.data.get("path") if isinstance(msg.data, dict) else None
        if not isinstance(path, str) or not path or path == v.policy_path:
            return
        try:
            policy = self._load_policy(path)
        except (PolicyError, OSError, ValueError) as e:
            v.counters["policy_errors"] += 1
            v.policy_error = f"cannot read the policy {path} of the {msg.kind} event: {e}"
            return
        v.set_policy(policy, path)

    def set_policy(self, vehicle: str, policy: Policy, path: str) -> None:
        """Show ``policy`` (read from ``path``) for ``vehicle``."""
        with self._lock:
            self._view(vehicle).set_policy(policy, str(path))
        for fn in self._listeners:
            fn(vehicle)

    def tick(self, now: float) -> list[str]:
        """Re-evaluate staleness of every vehicle's health; the vehicles that changed."""
        with self._lock:
            changed = [vid for vid, v in self._views.items() if v.store.tick(now)]
        for vid in changed:
            for fn in self._listeners:
                fn(vid)
        return changed

    @contextmanager
    def read(self, vehicle: str) -> Iterator[VehicleView | None]:
        """The view of ``vehicle`` (None when unknown), under the lock while in the block."""
        with self._lock:
            yield self._views.get(vehicle)

    def vehicles(self, now: float) -> list[dict[str, Any]]:
        """The listed vehicles, sorted by id: ``{id, services, last_seen_age_s}`` (services:
        how many ``health/*`` it has sent; age None before its first message)."""
        with self._lock:
            out = []
            for vid in sorted(self._views):
                v = self._views[vid]
                if not v.listed:
                    continue
                age = None if v.last_seen is None else max(0.0, now - v.last_seen)
                out.append(
                    {"id": vid, "services": len(v.store.health(now)), "last_seen_age_s": age}
                )
            return out

    def known(self) -> list[str]:
        """Every listed vehicle id, sorted."""
        with self._lock:
            return sorted(vid for vid, v in self._views.items() if v.listed)
