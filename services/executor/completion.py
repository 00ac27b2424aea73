"""GPS-robust completion of an executor action (pure: fixes, odometry and clock time in).

Source: Huang, Dugmag, Barfoot, Shkurti, "Stochastic Planning for ASV Navigation Using
Satellite Images" (ICRA 2023), Sec. "Stochastic Edge Disambiguation" and its field lessons
(GPS noise at an edge's end hid the arrival and needed a manual restart); the inverse-
variance weighted mean of Bar-Shalom, Li, Kirubarajan, "Estimation with Applications to
Tracking and Navigation" (2001), Sec. 2.4, with HDOP standing in for the fix's sigma.

The executor tells a :class:`CompletionDetector` the path of the current action
(:meth:`~CompletionDetector.reset`: ENU metres, n×2, the goal tolerance and whether the
action attempts a stochastic edge), feeds it every GNSS fix (:meth:`~CompletionDetector.on_fix`:
ENU x, y in m and HDOP, only fixes the vehicle flags ``fix_ok``) and every ``nav/odom``
sample (:meth:`~CompletionDetector.on_odom`: forward speed in m/s, yaw in rad, ENU, 0 = east,
counter-clockwise positive, DESIGN "Frames"), and asks :meth:`~CompletionDetector.status`
at its own rate. Time is clock seconds passed in; nothing here reads a clock.

Filtered position
-----------------
The odometry is integrated into a dead-reckoned track ``D(t)`` (velocity ``speed *
(cos yaw, sin yaw)``, held for at most ``odom_max_age_s`` after a sample). Each fix ``z_i``
at ``t_i`` is stored as its offset ``z_i - D(t_i)``; the filtered position at ``t`` is
``D(t)`` plus the weighted mean of the offsets of the recent fixes, i.e. every fix is
propagated to the query time by the odometry before averaging. Weights are ``1 / HDOP^2``
(HDOP floored at ``min_hdop``; fixes above ``max_hdop`` are refused). The window holds the
fixes of the last ``window_s`` (4 s) before the newest fix, extended back to the newest
``min_fixes`` (5) within ``max_window_s`` (10 s); it never spans a gap between fixes longer
than ``fix_max_age_s`` (2.5 s), so after an outage the filter starts again from fresh
fixes only. With fewer than ``min_fixes`` fixes the position is not known from fixes.
Without any odometry the fixes are averaged unpropagated (a lag of about speed × window/2).
Fixes and odometry must arrive in stamp order per stream; older ones are dropped.

Completion rules (each evaluated at every fix on the filtered position)
-----------------------------------------------------------------------
(a) ``"within tolerance"``: the filtered position is within ``tolerance_m`` of the end.
(b) ``"end gate"``: the filtered position is beyond the gate, the line through the end
    point perpendicular to the last segment, within ``gate_half_width_m`` (10 m) of the end
    along the gate, after the track's progress had come within ``gate_approach_m`` (15 m)
    of the end (so a path that winds back behind its own end does not count early).
(c) ``"along-track"``: the progress (arc length of the filtered position's projection onto
    the path, the last segment extended beyond the end) is at least ``L - tolerance_m``
    with a cross-track error of at most ``cross_track_max_m`` (6 m).

A rule fires when its condition held at ``confirm_fixes`` (3) consecutive fixes, so neither
one noisy fix nor one unlucky window completes an action; the first rule to fire is the
reason, and completion is latched until the next reset. The progress is searched on the
segments from ``lookback_m`` behind to ``lookahead_m`` (+ ``max_speed_mps`` × the time since
the last search) ahead of the furthest progress seen, globally on the first search.

Fix outage and dead reckoning
-----------------------------
When the newest fix is older than ``fix_max_age_s`` (or fresh fixes are still fewer than
``min_fixes``) the position is dead-reckoned: ``D(t)`` plus the offset of the last valid
window, for at most ``dr_max_distance_m`` (20 m) travelled since that window's newest fix,
and only while odometry keeps arriving without gaps. Beyond the bound the position is
unknown. Choice: a **move** may complete on dead reckoning within the bound, with the
conditions evaluated conservatively (the position is taken as uncertain by
``dr_error_fraction`` × the distance dead-reckoned: distances to the end and cross-track
errors are inflated, progress and gate crossing deflated by it) and at :meth:`status`
queries; moving on to the next action along known-open edges costs little if early. An
**attempt** is never completed on dead reckoning: its completion decides the stochastic
edge (traversable) irrevocably, so it waits for fixes to confirm the arrival.
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from dataclasses import dataclass

import numpy as np

from common.config import ConfigError, require_positive

WITHIN_TOLERANCE = "within tolerance"
END_GATE = "end gate"
ALONG_TRACK = "along-track"
REASONS = (WITHIN_TOLERANCE, END_GATE, ALONG_TRACK)
"""The completion reasons, in the order the rules are checked."""


@dataclass
class CompletionParams:
    """Completion detector settings (module doc); times in s, distances in m."""

    window_s: float = 4.0
    """Fixes at most this much older than the newest fix are averaged (s)."""
    min_fixes: int = 5
    """At least this many fixes make a filtered position (the window extends back for them)."""
    max_window_s: float = 10.0
    """The window never reaches further back than this before the newest fix (s)."""
    confirm_fixes: int = 3
    """A rule fires when its condition held at this many consecutive fixes."""
    fix_max_age_s: float = 2.5
    """No fix for longer than this is an outage (s); a longer gap also restarts the window."""
    min_hdop: float = 0.5
    """HDOP is floored at this for the weight ``1 / HDOP^2`` (no fix dominates)."""
    max_hdop: float = 5.0
    """Fixes with a larger HDOP are refused."""
    odom_max_age_s: float = 1.0
    """An odometry sample's velocity is held for at most this long (s)."""
    dr_max_distance_m: float = 20.0
    """Dead reckoning is trusted for at most this distance travelled since the last fix (m)."""
    dr_error_fraction: float = 0.05
    """Assumed dead-reckoning error per metre dead-reckoned: the margin of a move's rules."""
    gate_half_width_m: float = 10.0
    """The end gate extends this far either side of the end point (m)."""
    gate_approach_m: float = 15.0
    """The gate counts once the progress has come within this distance of the end (m)."""
    cross_track_max_m: float = 6.0
    """Cross-track bound of the along-track rule (m)."""
    lookback_m: float = 10.0
    """Progress search: segments this far behind the furthest progress seen (m)."""
    lookahead_m: float = 10.0
    """Progress search: segments this far ahead of the furthest progress seen (m)..."""
    max_speed_mps: float = 3.0
    """... plus this speed times the time since the last search (m/s)."""

    def __post_init__(self) -> None:
        require_positive(
            self,
            (
                "window_s",
                "max_window_s",
                "fix_max_age_s",
                "min_hdop",
                "max_hdop",
                "odom_max_age_s",
                "gate_half_width_m",
                "cross_track_max_m",
                "max_speed_mps",
            ),
            "completion.",
        )
        if self.min_fixes < 1 or self.confirm_fixes < 1:
            raise ConfigError("completion.min_fixes and confirm_fixes must be >= 1")
        if self.max_window_s < self.window_s:
            raise ConfigError(
                f"completion.max_window_s ({self.max_window_s}) must be >= window_s "
                f"({self.window_s})"
            )
        if self.max_hdop < self.min_hdop:
            raise ConfigError("completion.max_hdop must be >= min_hdop")
        for k in ("dr_max_distance_m", "dr_error_fraction", "gate_approach_m"):
            if not getattr(self, k) >= 0:
                raise ConfigError(f"completion.{k} must be >= 0, got {getattr(self, k)}")
        for k in ("lookback_m", "lookahead_m"):
            if not getattr(self, k) >= 0:
                raise ConfigError(f"completion.{k} must be >= 0, got {getattr(self, k)}")


@dataclass(frozen=True)
class Completion:
    """The detector's answer at one time.

    done: the action is complete (latched until the next reset); reason: the rule that
    completed it (one of :data:`REASONS`), "" while not done; t_done: clock s of the
    completion (None while not done); done_on_dead_reckoning: it was decided on dead
    reckoning (moves only). progress_m: arc length (m) along the path of the position's
    projection (beyond the path length past the end; 0 for a one-point path);
    cross_track_m: signed distance (m) from the path, positive left of it (for a one-point
    path the distance to the point); distance_to_end_m: m to the path's end point. These
    three are NaN and position is None when the position is unknown. dead_reckoning: the
    position is dead-reckoned (fix outage); dr_distance_m: m travelled since the fix it is
    reckoned from (0 when not dead reckoning); fix_age_s: s since the newest fix (inf
    without any); n_fixes: fixes in the current filter window.
    """

    done: bool
    reason: str
    progress_m: float
    cross_track_m: float
    dead_reckoning: bool
    fix_age_s: float
    position: tuple[float, float] | None = None
    distance_to_end_m: float = math.nan
    dr_distance_m: float = 0.0
    n_fixes: int = 0
    t_done: float | None = None
    done_on_dead_reckoning: bool = False


class CompletionDetector:
    """Decides when the current action's path is done (module doc). One per executor; the
    fix and odometry history is kept across :meth:`reset` (it is about the boat, not the
    action)."""

    def __init__(self, params: CompletionParams | None = None) -> None:
        self.params = params if params is not None else CompletionParams()
        p = self.params
        self._trim_s = p.max_window_s + p.odom_max_age_s + 5.0
        # odometry: sample times, dead-reckoned position and distance at them, velocity
        self._ot: list[float] = []
        self._ox: list[float] = []
        self._oy: list[float] = []
        self._od: list[float] = []
        self._ovx: list[float] = []
        self._ovy: list[float] = []
        self._ospeed: list[float] = []
        self._odom_gap_t = -math.inf  # stamp of the sample that ended the latest odometry gap
        # fixes of the current run (no gap > fix_max_age_s): time, offset from D, weight
        self._ft: list[float] = []
        self._fox: list[float] = []
        self._foy: list[float] = []
        self._fw: list[float] = []
        self._last_fix_t = -math.inf
        self._win: tuple[float, float] | None = None  # offset of the current valid window
        self._win_n = 0
        # the last valid window (what dead reckoning starts from)
        self._valid_off: tuple[float, float] | None = None
        self._valid_t = -math.inf
        self._valid_dist = 0.0
        self.rejected_fixes = 0
        """Fixes refused (non-finite, HDOP out of range, out of order)."""
        # the action
        self._has_path = False
        self._attempt = False
        self._tol = 0.0
        self._end = (0.0, 0.0)
        self._length = 0.0
        self._sx: list[float] = []  # segment starts, unit directions, lengths, arc at start/end
        self._sy: list[float] = []
        self._ux: list[float] = []
        self._uy: list[float] = []
        self._sl: list[float] = []
        self._s0: list[float] = []
        self._s1: list[float] = []
        self._clear_action_state()

    # -- action -------------------------------------------------------------------------

    def reset(self, path: np.ndarray, tolerance_m: float, attempt: bool) -> None:
        """Start a new action: ``path`` n×2 ENU m (n >= 1; consecutive duplicates are
        dropped), goal ``tolerance_m`` (m, > 0), ``attempt`` True when it attempts a
        stochastic edge (never completed on dead reckoning)."""
        pts = np.asarray(path, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
            raise ValueError(f"path must be n×2 with n >= 1, got shape {pts.shape}")
        if not np.isfinite(pts).all():
            raise ValueError("path has non-finite points")
        if not (math.isfinite(tolerance_m) and tolerance_m > 0):
            raise ValueError(f"tolerance_m must be > 0, got {tolerance_m}")
        keep = np.ones(len(pts), dtype=bool)
        keep[1:] = np.hypot(*np.diff(pts, axis=0).T) > 1e-9
        pts = pts[keep]
        seg = np.diff(pts, axis=0)
        ls = np.hypot(seg[:, 0], seg[:, 1])
        u = seg / ls[:, None] if len(ls) else seg
        s1 = np.cumsum(ls)
        self._sx, self._sy = pts[:-1, 0].tolist(), pts[:-1, 1].tolist()
        self._ux, self._uy = u[:, 0].tolist(), u[:, 1].tolist()
        self._sl = ls.tolist()
        self._s1 = s1.tolist()
        self._s0 = (s1 - ls).tolist()
        self._length = float(s1[-1]) if len(s1) else 0.0
        self._end = (float(pts[-1, 0]), float(pts[-1, 1]))
        self._tol = float(tolerance_m)
        self._attempt = bool(attempt)
        self._has_path = True
        self._clear_action_state()

    def _clear_action_state(self) -> None:
        self._done = False
        self._reason = ""
        self._t_done: float | None = None
        self._done_dr = False
        self._counts = [0, 0, 0]
        self._anchor: float | None = None  # furthest progress seen (m)
        self._anchor_t = 0.0

    # -- inputs -------------------------------------------------------------------------

    def on_odom(self, t: float, speed_mps: float, yaw_rad: float) -> None:
        """One ``nav/odom`` sample: clock ``t`` (s), forward speed (m/s), yaw (rad, ENU, CCW
        from east). Non-finite or out-of-order samples are ignored."""
        if not (math.isfinite(t) and math.isfinite(speed_mps) and math.isfinite(yaw_rad)):
            return
        vx, vy = speed_mps * math.cos(yaw_rad), speed_mps * math.sin(yaw_rad)
        if self._ot:
            if t <= self._ot[-1]:
                return
            raw = t - self._ot[-1]
            if raw > self.params.odom_max_age_s:
                self._odom_gap_t = t
            x, y, d = self._dr(t)
        else:
            x = y = d = 0.0
            self._odom_gap_t = t  # nothing known before the first sample
        self._ot.append(t)
        self._ox.append(x)
        self._oy.append(y)
        self._od.append(d)
        self._ovx.append(vx)
        self._ovy.append(vy)
        self._ospeed.append(abs(speed_mps))
        if len(self._ot) > 512 and self._ot[0] < t - 2 * self._trim_s:
            k = bisect_left(self._ot, t - self._trim_s)
            for lst in (self._ot, self._ox, self._oy, self._od, self._ovx, self._ovy):
                del lst[:k]
            del self._ospeed[:k]

    def on_fix(self, t: float, x: float, y: float, hdop: float) -> None:
        """One GNSS fix: clock ``t`` (s), ENU ``x``, ``y`` (m), ``hdop`` (unitless). Evaluates
        the completion rules on the filtered position at ``t``. Refused (counted in
        :attr:`rejected_fixes`): non-finite values, HDOP not in (0, max_hdop], a stamp not
        after the newest fix."""
        p = self.params
        ok = all(math.isfinite(v) for v in (t, x, y, hdop)) and 0 < hdop <= p.max_hdop
        if not ok or t <= self._last_fix_t:
            self.rejected_fixes += 1
            return
        if t - self._last_fix_t > p.fix_max_age_s:  # a new run of fixes: the window restarts
            self._ft.clear()
            self._fox.clear()
            self._foy.clear()
            self._fw.clear()
            self._counts = [0, 0, 0]
        dx, dy, dd = self._dr(t)
        h = max(hdop, p.min_hdop)
        self._ft.append(t)
        self._fox.append(x - dx)
        self._foy.append(y - dy)
        self._fw.append(1.0 / (h * h))
        self._last_fix_t = t
        k = bisect_left(self._ft, t - p.max_window_s)
        if k:
            for lst in (self._ft, self._fox, self._foy, self._fw):
                del lst[:k]
        n = len(self._ft)
        i = min(bisect_left(self._ft, t - p.window_s), max(n - p.min_fixes, 0))
        if n - i < p.min_fixes:
            self._win, self._win_n = None, n - i
            return
        sw = sx = sy = 0.0
        for j in range(i, n):
            w = self._fw[j]
            sw += w
            sx += w * self._fox[j]
            sy += w * self._foy[j]
        self._win, self._win_n = (sx / sw, sy / sw), n - i
        self._valid_off, self._valid_t, self._valid_dist = self._win, t, dd
        if self._has_path and not self._done:
            off = self._win
            self._evaluate(t, (dx + off[0], dy + off[1]), None)

    # -- output -------------------------------------------------------------------------

    def status(self, t: float) -> Completion:
        """The completion state at clock ``t`` (s). During a fix outage this is where a
        move may complete on dead reckoning (module doc), so call it at the executor's rate."""
        p = self.params
        fix_age = t - self._last_fix_t
        pos: tuple[float, float] | None = None
        dr = False
        dr_dist = 0.0
        dx, dy, dd = self._dr(t)
        if self._win is not None and fix_age <= p.fix_max_age_s:
            pos = (dx + self._win[0], dy + self._win[1])
        elif self._valid_off is not None and self._dr_ok(t):
            dr_dist = dd - self._valid_dist
            if dr_dist <= p.dr_max_distance_m:
                pos = (dx + self._valid_off[0], dy + self._valid_off[1])
                dr = True
        if pos is not None and dr and self._has_path and not self._done and not self._attempt:
            self._evaluate(t, pos, p.dr_error_fraction * dr_dist)
        prog = xt = dend = math.nan
        if pos is not None and self._has_path:
            prog, xt = self._project(pos[0], pos[1], t, update=False)
            dend = math.hypot(pos[0] - self._end[0], pos[1] - self._end[1])
        return Completion(
            done=self._done,
            reason=self._reason,
            progress_m=prog,
            cross_track_m=xt,
            dead_reckoning=dr,
            fix_age_s=fix_age,
            position=pos,
            distance_to_end_m=dend,
            dr_distance_m=dr_dist,
            n_fixes=self._win_n if not dr else 0,
            t_done=self._t_done,
            done_on_dead_reckoning=self._done_dr,
        )

    # -- internals ----------------------------------------------------------------------

    def _dr(self, t: float) -> tuple[float, float, float]:
        """Dead-reckoned x, y (m, the odometry's own frame) and distance travelled (m) at t."""
        if not self._ot:
            return 0.0, 0.0, 0.0
        i = bisect_right(self._ot, t) - 1
        if i < 0:
            return self._ox[0], self._oy[0], self._od[0]
        h = min(t - self._ot[i], self.params.odom_max_age_s)
        return (
            self._ox[i] + self._ovx[i] * h,
            self._oy[i] + self._ovy[i] * h,
            self._od[i] + self._ospeed[i] * h,
        )

    def _dr_ok(self, t: float) -> bool:
        """Odometry is fresh at ``t`` and had no gap since the last valid window's fix."""
        return (
            bool(self._ot)
            and t - self._ot[-1] <= self.params.odom_max_age_s
            and self._odom_gap_t <= self._valid_t
        )

    def _project(self, px: float, py: float, t: float, update: bool) -> tuple[float, float]:
        """Progress (m) and signed cross-track error (m, left positive) of (px, py) on the
        path, searched around the furthest progress seen; ``update`` moves that anchor."""
        m = len(self._sl)
        if m == 0:
            return 0.0, math.hypot(px - self._end[0], py - self._end[1])
        p = self.params
        if self._anchor is None:
            i0, i1 = 0, m
        else:
            ahead = p.lookahead_m + p.max_speed_mps * max(t - self._anchor_t, 0.0)
            i0 = min(bisect_left(self._s1, self._anchor - p.lookback_m), m - 1)
            i1 = max(bisect_right(self._s0, self._anchor + ahead), i0 + 1)
        best = math.inf
        s = d = 0.0
        last = m - 1
        for k in range(i0, i1):
            ax, ay = px - self._sx[k], py - self._sy[k]
            ux, uy = self._ux[k], self._uy[k]
            a = ax * ux + ay * uy
            if a < 0.0:
                a = 0.0
            elif a > self._sl[k] and k != last:
                a = self._sl[k]
            ex, ey = ax - a * ux, ay - a * uy
            e2 = ex * ex + ey * ey
            if e2 < best:
                best = e2
                cross = ux * ay - uy * ax
                s = self._s0[k] + a
                d = math.copysign(math.sqrt(e2), cross)
        if update and (self._anchor is None or s > self._anchor):
            self._anchor = s
        if update:
            self._anchor_t = t
        return s, d

    def _evaluate(self, t: float, pos: tuple[float, float], dr_margin: float | None) -> None:
        """Check the rules at ``pos`` (m, ENU) at ``t``: on a fix (``dr_margin`` None) they
        count towards confirmation; on dead reckoning (a move) a rule that holds with the
        margin (m) fires at once."""
        p = self.params
        u = 0.0 if dr_margin is None else dr_margin
        anchor_before = self._anchor
        s, d = self._project(pos[0], pos[1], t, update=True)
        ex, ey = pos[0] - self._end[0], pos[1] - self._end[1]
        conds = [math.hypot(ex, ey) + u <= self._tol, False, False]
        if self._sl:
            ux, uy = self._ux[-1], self._uy[-1]
            beyond = ex * ux + ey * uy
            lateral = abs(ux * ey - uy * ex)
            conds[1] = (
                anchor_before is not None
                and anchor_before >= self._length - p.gate_approach_m
                and beyond - u >= 0.0
                and lateral + u <= p.gate_half_width_m
            )
            conds[2] = s - u >= self._length - self._tol and abs(d) + u <= p.cross_track_max_m
        if dr_margin is None:
            self._counts = [c + 1 if ok else 0 for c, ok in zip(self._counts, conds, strict=True)]
            fired = [c >= p.confirm_fixes for c in self._counts]
        else:
            fired = conds
        for reason, f in zip(REASONS, fired, strict=True):
            if f:
                self._done, self._reason, self._t_done = True, reason, t
                self._done_dr = dr_margin is not None
                return
