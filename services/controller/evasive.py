"""The evasive manoeuvre of the paper's lessons learned (pure; time is passed in).

When the boat is commanded forward but does not move -- pushed against a log, stuck
in weed, grounded on a shoal the map does not show -- tracking alone keeps pushing.
The state machine:

* TRACKING: normal MPC tracking. When the commanded speed exceeds ``v_cmd_min``
  (0.2 m/s), the measured speed is below ``v_stuck`` (0.05 m/s) and the boat has not
  moved more than ``progress_m`` (0.2 m) from where that began, continuously for
  ``stuck_s`` (3 s) → BACKING.
* BACKING: command ``v = backup_v`` (-0.3 m/s), ``omega = 0`` until the boat is
  ``backup_m`` (2 m) from where backing began or ``backup_s`` (8 s) have passed → REPLAN.
* REPLAN: command a stop and ask the planner to replan (``planner/replan``, reason
  "stuck"): :attr:`EvasiveManoeuvre.replan_due` is true once on entry (and again every
  ``replan_retry_s`` without an answer); the node sends the request and calls
  :meth:`replan_sent`. A new path arriving in REPLAN (:meth:`path_received`) → TRACKING.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Mode = Literal["TRACKING", "BACKING", "REPLAN"]


@dataclass
class EvasiveConfig:
    """Thresholds of the evasive manoeuvre (TOML section ``[evasive]``)."""

    enabled: bool = True
    v_cmd_min: float = 0.2
    """Commanded speed (m/s) above which the boat is expected to move."""
    v_stuck: float = 0.05
    """Measured speed (m/s) below which it is not moving."""
    progress_m: float = 0.2
    """Displacement (m) that counts as progress."""
    stuck_s: float = 3.0
    """Seconds without progress before backing off."""
    backup_v: float = -0.3
    """Backing speed (m/s)."""
    backup_m: float = 2.0
    """Backing distance (m)."""
    backup_s: float = 8.0
    """Longest backing (s)."""
    replan_retry_s: float = 5.0
    """Re-ask for a replan after this long without a new path (s)."""


@dataclass(frozen=True)
class EvasiveCommand:
    """What the node must do now: ``override`` true → send (v, omega) instead of the MPC's."""

    mode: Mode
    override: bool
    v: float = 0.0
    omega: float = 0.0


class EvasiveManoeuvre:
    """The TRACKING → BACKING → REPLAN → TRACKING state machine (module doc)."""

    def __init__(self, cfg: EvasiveConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else EvasiveConfig()
        self.mode: Mode = "TRACKING"
        self.since = 0.0
        self._stuck_t: float | None = None
        self._stuck_xy = (0.0, 0.0)
        self._back_xy = (0.0, 0.0)
        self._replan_t: float | None = None
        self.replans = 0
        self.backups = 0

    def reset(self) -> None:
        """Back to TRACKING, forgetting any stuck timer."""
        self.mode = "TRACKING"
        self._stuck_t = None
        self._replan_t = None

    def _enter(self, mode: Mode, now: float) -> None:
        self.mode = mode
        self.since = now

    def update(self, now: float, v_cmd: float, v_meas: float, x: float, y: float) -> EvasiveCommand:
        """Advance with the last commanded speed ``v_cmd``, the measured speed ``v_meas``
        and position (x, y) at time ``now``; returns the command to apply."""
        c = self.cfg
        if not c.enabled:
            return EvasiveCommand("TRACKING", False)
        if self.mode == "TRACKING":
            trying = v_cmd > c.v_cmd_min and abs(v_meas) < c.v_stuck
            if not trying:
                self._stuck_t = None
            elif self._stuck_t is None:
                self._stuck_t, self._stuck_xy = now, (x, y)
            elif math.dist((x, y), self._stuck_xy) > c.progress_m:
                self._stuck_t, self._stuck_xy = now, (x, y)
            elif now - self._stuck_t >= c.stuck_s:
                self._enter("BACKING", now)
                self._back_xy = (x, y)
                self._stuck_t = None
                self.backups += 1
        if self.mode == "BACKING":
            if math.dist((x, y), self._back_xy) >= c.backup_m or now - self.since >= c.backup_s:
                self._enter("REPLAN", now)
                self._replan_t = None
            else:
                return EvasiveCommand("BACKING", True, c.backup_v, 0.0)
        if self.mode == "REPLAN":
            return EvasiveCommand("REPLAN", True, 0.0, 0.0)
        return EvasiveCommand("TRACKING", False)

    def replan_due(self, now: float) -> bool:
        """True when the node should send a ``planner/replan`` request now."""
        if self.mode != "REPLAN":
            return False
        return self._replan_t is None or now - self._replan_t >= self.cfg.replan_retry_s

    def replan_sent(self, now: float) -> None:
        """The node has sent the replan request at ``now``."""
        self._replan_t = now
        self.replans += 1

    def path_received(self, now: float) -> None:
        """A new local path arrived: in REPLAN, resume tracking."""
        if self.mode == "REPLAN":
            self._enter("TRACKING", now)
            self._stuck_t = None
            self._replan_t = None
