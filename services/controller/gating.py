"""Which inputs the control step may use now (pure: stamps and flags in, a decision out).

Source: DESIGN "Frames, units, time" (services drop stale inputs rather than queue
them; every message carries its ``stamp``) and the paper's lessons learned ("stop and
stabilise": without a usable path the boat holds where it is rather than drift). The
decision, in order:

* no odometry, or odometry older than ``stale_s`` (or stamped more than ``stale_s`` in
  the future: a clock fault) → ``stop``: zero thrust (without a position there is
  nothing to hold);
* no local path, a stale one (the planner republishes at >= 1 Hz), an infeasible one or
  one without a point → ``hold``: station keeping at the latched position
  (:mod:`.station`);
* a fresh, feasible path of exactly one point → ``hold`` with the reason
  :data:`HOLD_POINT`: the explicit hold (the executor's one-point global path, passed on
  by the planner), station keeping at *that* point, not where the boat happens to be;
* otherwise → ``track``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Action = Literal["track", "hold", "stop"]

HOLD_POINT = "hold point"
"""The reason of an explicit hold: the local path is the one point to hold station at."""


@dataclass(frozen=True)
class Gate:
    """The decision: ``action`` and, unless tracking, the ``reason`` (health message)."""

    action: Action
    reason: str = ""

    @property
    def counter(self) -> str:
        """Health counter name of a non-tracking decision, e.g. ``hold_local_path_stale``."""
        slug = self.reason.split(" (")[0].replace(" ", "_")
        return f"{self.action}_{slug}" if self.reason else ""


def is_stale(stamp: float, now: float, stale_s: float) -> bool:
    """True when a message stamped ``stamp`` (clock s) is more than ``stale_s`` (s) old at
    ``now`` (clock s), or stamped more than ``stale_s`` in the future."""
    return abs(now - stamp) > stale_s


def gate(
    now: float,
    stale_s: float,
    odom_stamp: float | None,
    path_stamp: float | None,
    path_feasible: bool = True,
    path_points: int = 0,
) -> Gate:
    """The control step's decision at clock time ``now`` (s) (module doc). ``odom_stamp``
    and ``path_stamp`` are the latest messages' stamps (None: none received yet);
    ``path_feasible`` and ``path_points`` describe the latest local path."""
    if odom_stamp is None:
        return Gate("stop", "no odometry")
    if is_stale(odom_stamp, now, stale_s):
        return Gate("stop", f"odometry stale (> {stale_s:g} s)")
    if path_stamp is None:
        return Gate("hold", "no local path")
    if is_stale(path_stamp, now, stale_s):
        return Gate("hold", f"local path stale (> {stale_s:g} s)")
    if not path_feasible:
        return Gate("hold", "local path infeasible")
    if path_points == 1:
        return Gate("hold", HOLD_POINT)
    if path_points < 2:
        return Gate("hold", "local path empty")
    return Gate("track")
