"""Position smoothing for tracking: GNSS position fused with dead reckoning (pure).

Why: ``nav/odom``'s position is the receiver's fix as the autopilot passes it on. Its
error wanders (first-order Gauss-Markov, sigma ~0.7 m, correlation ~30 s on the
simulated receiver, ``sim/gps.py``), and the increments of that walk are white: about
``sigma sqrt(2 / tau)`` = 0.18 m per square-root second, i.e. an apparent lateral
velocity of ~0.2 m/s from one second to the next. The MPC (``q_pos`` on x and y over a
4 s horizon) chases it: on the bundled example scenario a straight path was driven with
a commanded yaw rate of 0.56 rad/s RMS, the differential thrust took the room of the
common part (``thrust_model`` saturation keeps the turn) and the boat made 0.5–0.6 m/s of
the 0.8 m/s asked (``bench/controller_track.py``).

What: a second-order complementary filter (a steady-state Kalman filter of the
kinematic model below; the structure of an alpha-beta tracker with a known input, e.g.
Bar-Shalom, Li, Kirubarajan, "Estimation with Applications to Tracking and Navigation",
Wiley 2001, Sec. 6.5) per ENU axis::

    predicted  p' = p + (v [cos yaw, sin yaw] + b) dt
    residual   r  = z - p'                       (z: the odometry's x, y)
    corrected  p  = p' + k_p dt r                k_p = 2 zeta omega_f
               b  = b  + k_b dt r                k_b = omega_f^2

with ``v`` the odometry's forward speed (the GNSS Doppler projected on the heading)
and ``yaw`` its heading (the compass: not noisy the way position is). ``b`` (m/s) is the
ground velocity the heading does not explain: sway in a crosswind, current, a speed
bias; estimating it leaves no steady offset under a constant drift. Between fixes the
filter follows the dead reckoning; from a residual the position converges with natural
frequency ``omega_f`` = 1 / ``tau_s`` (2 s: the high-frequency part of the error is
divided by ~4 at 1 Hz and passes below ~0.1 Hz, where it is the receiver's error, which
no filter of this kind removes) and damping ``zeta`` (0.7).

It resets (takes the measurement as it is, ``b = 0``) on the first sample, after a gap
longer than ``max_gap_s`` (a GNSS outage, a restart) and on a residual larger than
``reset_m`` (a jump the filter would need many seconds to follow). Units: metres,
seconds, radians; the caller passes clock seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class PoseFilterConfig:
    """The tracking position filter (TOML section ``[pose_filter]``; module doc)."""

    enabled: bool = True
    """False: the MPC starts from the odometry's position as it is."""
    tau_s: float = 2.0
    """1 / natural frequency of the position correction (s)."""
    zeta: float = 0.7
    """Damping ratio."""
    max_gap_s: float = 1.0
    """A longer gap between odometry samples (s) restarts the filter."""
    reset_m: float = 5.0
    """A residual larger than this (m) restarts the filter at the measurement."""
    max_drift_mps: float = 1.0
    """Bound on the estimated unexplained ground velocity |b| (m/s, per axis)."""

    def __post_init__(self) -> None:
        for name in ("tau_s", "zeta", "max_gap_s", "reset_m", "max_drift_mps"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"pose_filter {name} must be a finite number > 0, got {value!r}")


class PoseFilter:
    """The filter's state: position (m), drift velocity (m/s), the last sample's stamp."""

    def __init__(self, cfg: PoseFilterConfig | None = None) -> None:
        self.cfg = cfg if cfg is not None else PoseFilterConfig()
        self.x = self.y = 0.0
        self.bx = self.by = 0.0
        self.stamp: float | None = None
        self.resets = 0

    def reset(self) -> None:
        """Forget the state: the next sample is taken as it is."""
        self.stamp = None

    def update(self, stamp: float, x: float, y: float, yaw: float, v: float) -> tuple[float, float]:
        """Fuse one odometry sample (clock s, ENU m, rad, m/s); the filtered (x, y) at
        ``stamp``. A sample not newer than the last one changes nothing."""
        c = self.cfg
        if not c.enabled:
            return x, y
        if self.stamp is not None and stamp <= self.stamp:
            return self.x, self.y
        dt = math.inf if self.stamp is None else stamp - self.stamp
        if dt > c.max_gap_s:
            return self._restart(stamp, x, y)
        px = self.x + (v * math.cos(yaw) + self.bx) * dt
        py = self.y + (v * math.sin(yaw) + self.by) * dt
        rx, ry = x - px, y - py
        if math.hypot(rx, ry) > c.reset_m:
            return self._restart(stamp, x, y)
        w = 1.0 / c.tau_s
        kp, kb = 2.0 * c.zeta * w * dt, w * w * dt
        # A gain above 1 would overshoot the measurement (dt > tau / (2 zeta)).
        kp = min(kp, 1.0)
        self.x, self.y = px + kp * rx, py + kp * ry
        lim = c.max_drift_mps
        self.bx = min(lim, max(-lim, self.bx + kb * rx))
        self.by = min(lim, max(-lim, self.by + kb * ry))
        self.stamp = stamp
        return self.x, self.y

    def _restart(self, stamp: float, x: float, y: float) -> tuple[float, float]:
        self.x, self.y, self.bx, self.by, self.stamp = x, y, 0.0, 0.0, stamp
        self.resets += 1
        return x, y
