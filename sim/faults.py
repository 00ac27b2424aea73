"""Timed faults of a scenario: which are active at simulator time ``t`` (seconds since start).

Kinds (``sim.scenario.FAULT_KINDS``): ``link_loss`` (the MAVLink autopilot neither sends
nor hears), ``sonar_dropout`` (the Ping360 emulator stops answering), ``echo_dropout``
(the Ping1D emulator stops answering), ``gps_outage`` (no GPS fix), ``sonar_spikes``
(saturated random samples in Ping360 profiles). A fault is active on
``[at_s, at_s + duration_s)``. A fault may also be switched on while the simulation runs
(:meth:`FaultTimeline.add`, the simulator's ``sim/fault`` queryable), for fault drills timed
on what the stack is doing rather than on the clock.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from sim.scenario import FAULT_KINDS, FaultSpec


@dataclass(frozen=True)
class FaultEvent:
    """A fault switching on (``active``) or off at time ``t`` (s)."""

    t: float
    kind: str
    active: bool


class FaultTimeline:
    """Active faults over time; :meth:`advance` reports the switches since the last call."""

    def __init__(self, specs: Sequence[FaultSpec]) -> None:
        self.specs = list(specs)
        self._state = dict.fromkeys(FAULT_KINDS, False)

    def add(self, spec: FaultSpec) -> None:
        """Add a fault (from another thread too: the list is replaced, never mutated, so a
        concurrent :meth:`advance` sees the old or the new one whole)."""
        self.specs = [*self.specs, spec]

    def active_at(self, t: float) -> set[str]:
        """Kinds active at time ``t``."""
        return {f.kind for f in self.specs if f.at_s <= t < f.at_s + f.duration_s}

    def advance(self, t: float) -> list[FaultEvent]:
        """Move to time ``t``; the kinds that switched on or off, in kind order."""
        now = self.active_at(t)
        out = []
        for kind in FAULT_KINDS:
            on = kind in now
            if on != self._state[kind]:
                self._state[kind] = on
                out.append(FaultEvent(t, kind, on))
        return out

    def is_active(self, kind: str) -> bool:
        """Whether ``kind`` was active at the last :meth:`advance`."""
        return self._state[kind]
