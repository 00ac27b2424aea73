"""``asv run controller``: MPC path tracking (DESIGN "controller"); the wiring only.

Subscribes ``nav/odom``, ``planner/local_path`` and ``executor/global_path`` (its
``speed_hint``; ``default_speed`` 0.8 m/s until one arrives). At ``rate_hz`` (10) the
control step (:meth:`ControllerNode.step`, which takes the time explicitly so tests can
drive it) publishes exactly one ``control/cmd`` (v, omega) and one ``control/thrust``
(left, right), decided by the pure modules:

* :mod:`.gating`: no or stale odometry → zero thrust; no usable local path → hold
  station where the boat is (health degraded with the reason); a one-point local path
  (the planner passing on the executor's hold) → hold station at *that* point
  (:meth:`~.station.StationKeeper.hold_at`: driven to at the station speed if the boat is
  elsewhere; health ok, "holding station at (x, y) as asked": holding was asked for);
  else track;
* :mod:`.pose_filter`: every ``nav/odom`` position is smoothed by dead reckoning from
  its speed and heading (the GNSS error's fast part would otherwise be chased by the
  MPC); everything below sees the filtered position;
* :mod:`.veering`: on a local path farther than 1 m from the executor's global path (the
  planner going around an obstacle) the path speed is capped at 0.5 m/s;
* :mod:`.prediction`: the pose predicted over the odometry's age plus
  ``actuation_delay_s`` (delay compensation);
* :mod:`.reference` + :mod:`.mpc`: the reference along the path and one MPC solve;
  :mod:`.station`: the one-point reference of station keeping, solved by the same MPC;
* :mod:`.evasive`: stuck → back off → hold station and ask ``planner/replan`` (reason
  "stuck", on a background thread so the loop never blocks on the query) → track again
  when a new local path arrives. It is fed a path tangent only while tracking: holding
  (also at a given point) restarts its window, so a held boat is never "stuck";
* :mod:`.thrust_model`: (v, omega) → thrust with the gains of the vehicle description
  (:mod:`.vehicle_gains`; ``vehicle_description`` "" = ``$ASV_VEHICLE_DESCRIPTION``,
  else ``heron``). Without gains (an uncalibrated boat) the physics-derived defaults
  drive, and health stays degraded saying so.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field, replace

import numpy as np

from common import clock, vehicle
from common.messages import ControlCmd, GlobalPath, LocalPath, Odom, ReplanRequest, Thrust
from common.service import Service, ServiceConfig, Status, run_service
from services.controller.evasive import EvasiveConfig, EvasiveManoeuvre
from services.controller.gating import HOLD_POINT, Gate, gate
from services.controller.mpc import MpcConfig, MpcController, MpcResult
from services.controller.pose_filter import PoseFilter, PoseFilterConfig
from services.controller.prediction import Pose, lag_s, predict
from services.controller.reference import Polyline, Reference, sample_reference
from services.controller.station import StationConfig, StationKeeper
from services.controller.thrust_model import ThrustGains, thrust_from_cmd
from services.controller.veering import VeerConfig, is_detour
from services.controller.vehicle_gains import gains_for, uncalibrated_message


@dataclass
class ControllerConfig(ServiceConfig):
    """The controller's settings (TOML-overridable)."""

    rate_hz: float = 10.0
    """Control loop rate (clock-Hz); should be 1 / mpc.h."""
    stale_s: float = 1.0
    """Odometry (→ zero thrust) or a local path (→ station keeping) older than this (s)."""
    default_speed: float = 0.8
    """Cruise speed (m/s) until an executor/global_path gives a speed_hint."""
    vehicle_description: str = ""
    """The vehicle description (common/vehicle.py); "" = $ASV_VEHICLE_DESCRIPTION, else
    heron. Its [thrust] gains_file gives the thrust gains."""
    gains_file: str = ""
    """Thrust gains TOML overriding the description's; "" = the description's."""
    actuation_delay_s: float = 0.15
    """Command-to-motion delay (s) the pose is predicted over, plus the odometry's age."""
    max_lag_s: float = 0.5
    """Longest prediction (s) of the delay compensation."""
    replan_timeout_s: float = 2.0
    """Timeout of the planner/replan query (s)."""
    mpc: MpcConfig = field(default_factory=MpcConfig)
    evasive: EvasiveConfig = field(default_factory=EvasiveConfig)
    station: StationConfig = field(default_factory=StationConfig)
    pose_filter: PoseFilterConfig = field(default_factory=PoseFilterConfig)
    veer: VeerConfig = field(default_factory=VeerConfig)


class ControllerNode(Service):
    """MPC path tracking: nav/odom + planner/local_path → control/cmd + control/thrust."""

    name = "controller"
    Config = ControllerConfig
    inputs = {
        "nav/odom": Odom,
        "planner/local_path": LocalPath,
        "executor/global_path": GlobalPath,
    }
    outputs = {"control/cmd": ControlCmd, "control/thrust": Thrust}
    calls = {"planner/replan": ReplanRequest}

    def setup(self) -> None:
        cfg: ControllerConfig = self.config  # type: ignore[assignment]
        self.cfg = cfg
        self.vehicle = vehicle.load(cfg.vehicle_description)
        choice = gains_for(self.vehicle, cfg.gains_file)
        self.gains, self.calibrated = choice.gains, choice.calibrated
        self._hold_gains = replace(self.gains, k_v_fb=cfg.station.k_v_fb)
        self._uncalibrated = "" if choice.calibrated else uncalibrated_message(self.vehicle)
        if choice.calibrated:
            self.log.info(
                "vehicle %s: thrust gains from %s: %s", self.vehicle.name, choice.path, self.gains
            )
        else:
            self.log.warning(
                "vehicle %s (%s) has no thrust gains: physics-derived defaults %s; run "
                "asv controller calibrate --vehicle-description %s",
                self.vehicle.name,
                self.vehicle.path,
                self.gains,
                self.vehicle.name,
            )
        self.mpc = MpcController(cfg.mpc)
        self.evasive = EvasiveManoeuvre(cfg.evasive)
        self.station = StationKeeper(cfg.station)
        self.pose_filter = PoseFilter(cfg.pose_filter)
        self._lock = threading.Lock()
        self._odom: Odom | None = None
        self._path: LocalPath | None = None
        self._new_path = False
        self._speed_hint: float | None = None
        self._global_points: np.ndarray | None = None
        self._detour = False  # the local path leaves the global path (.veering)
        self._polyline: Polyline | None = None
        self._progress: float | None = None
        self._mode = ""
        self.last_cmd = (0.0, 0.0)
        self.last_result: MpcResult | None = None
        self.replan_thread: threading.Thread | None = None
        self._status("degraded", "no odometry")
        self.subscribe("nav/odom", self._on_odom)
        self.subscribe("planner/local_path", self._on_path)
        self.subscribe("executor/global_path", self._on_global)
        self.timer(cfg.rate_hz, self._tick, name="control", main=True)
        if abs(cfg.rate_hz * cfg.mpc.h - 1.0) > 0.05:
            self.log.warning(
                "rate_hz %.3g does not match 1 / mpc.h = %.3g Hz", cfg.rate_hz, 1.0 / cfg.mpc.h
            )
        self.log.info(
            "MPC K=%d h=%.2f s: %d variables, %d constraints, nnz(A)=%d nnz(P)=%d",
            self.mpc.K,
            cfg.mpc.h,
            self.mpc.n,
            self.mpc.m,
            self.mpc.nnz_A,
            self.mpc.nnz_P,
        )

    # -- inputs (subscription threads) ---------------------------------------------
    def _on_odom(self, msg: Odom) -> None:
        with self._lock:
            x, y = self.pose_filter.update(msg.stamp, msg.x, msg.y, msg.yaw, msg.v)
            self._odom = replace(msg, x=x, y=y)

    def _on_path(self, msg: LocalPath) -> None:
        with self._lock:
            self._path = msg
            self._new_path = True
            self._update_detour()

    def _on_global(self, msg: GlobalPath) -> None:
        with self._lock:
            self._speed_hint = float(msg.speed_hint)
            pts = np.asarray(msg.points, float).reshape(-1, 2)
            if self._global_points is None or not np.array_equal(pts, self._global_points):
                self._global_points = pts
                self._update_detour()

    def _update_detour(self) -> None:
        """(Under the lock.) Whether the local path is a detour from the global path."""
        was = self._detour
        path = self._path
        self._detour = path is not None and is_detour(
            path.points, self._global_points, self.cfg.veer
        )
        if self._detour and not was:
            self.count("veer_paths")

    # -- the control step ---------------------------------------------------------------
    def _tick(self) -> None:
        self.step(clock.now())

    def step(self, now: float) -> None:
        """One control cycle at clock time ``now`` (the timer passes ``clock.now()``)."""
        with self._lock:
            odom, path, hint, new_path = self._odom, self._path, self._speed_hint, self._new_path
            self._new_path = False
        if new_path:
            self._polyline, self._progress = None, None
            self.evasive.path_received(now)
        g = gate(
            now,
            self.cfg.stale_s,
            None if odom is None else odom.stamp,
            None if path is None else path.stamp,
            path is not None and bool(path.feasible),
            0 if path is None else len(path.points),
        )
        if g.action == "stop":
            self.count(g.counter)
            self.station.release()
            self._stop(now, g.reason)
            return
        assert odom is not None
        lag = lag_s(now, odom.stamp, self.cfg.actuation_delay_s, self.cfg.max_lag_s)
        pose = predict(odom.x, odom.y, odom.yaw, odom.v, odom.omega, lag)
        ref = None
        if g.action == "track":
            assert path is not None
            g, ref = self._reference(path, pose, hint)
        # The speed asked along the path: the MPC's command without its corrections above
        # the path speed (evasive module doc).
        v_path = self.last_cmd[0]
        if ref is not None:
            v_path = min(v_path, float(ref.controls[0, 0]))
        path_yaw = None if ref is None else ref.yaw0
        ev = self.evasive.update(now, v_path, odom.v, odom.x, odom.y, path_yaw, odom.yaw)
        if ev.replan:
            self._request_replan("stuck")
        if ev.override:
            self._enter("evasive")
            self._command(now, ev.v, ev.omega)
            self._status("degraded", f"evasive manoeuvre: {ev.mode.lower()}")
        elif ev.hold:
            self._hold(now, odom, pose, "evasive manoeuvre: waiting for a new path")
        elif ref is None:
            self.count(g.counter)
            at = None
            if g.reason == HOLD_POINT:
                assert path is not None
                at = (float(path.points[0][0]), float(path.points[0][1]))
            self._hold(now, odom, pose, g.reason, at)
        else:
            self.station.release()
            self._track(now, odom, pose, ref)

    def _reference(
        self, path: LocalPath, pose: Pose, hint: float | None
    ) -> tuple[Gate, Reference | None]:
        """The MPC reference along ``path`` from ``pose``; (a hold Gate, None) when the
        path turns out unusable."""
        if self._polyline is None:
            try:
                self._polyline = Polyline.of(path.points)
            except ValueError as e:
                return Gate("hold", f"local path unusable ({e})"), None
        if self._polyline.n_seg == 0:
            return Gate("hold", "local path empty"), None
        c = self.cfg.mpc
        speed = float(np.clip(self.cfg.default_speed if hint is None else hint, 0.0, c.v_max))
        with self._lock:
            detour = self._detour
        if detour:
            speed = min(speed, self.cfg.veer.speed_mps)
        ref = sample_reference(
            self._polyline,
            pose.x,
            pose.y,
            speed,
            c.K,
            c.h,
            stop_decel=c.stop_decel,
            s_hint=self._progress,
        )
        self._progress = ref.progress
        return Gate("track"), ref

    def _track(self, now: float, odom: Odom, pose: Pose, ref: Reference) -> None:
        self._enter("track")
        res = self._solve(now, odom, pose, ref)
        if res is not None:
            at_goal = ref.at_end and abs(res.v) < 0.02
            self._status("ok", "at goal" if at_goal else "tracking")

    def _hold(
        self,
        now: float,
        odom: Odom,
        pose: Pose,
        reason: str,
        at: tuple[float, float] | None = None,
    ) -> None:
        """Station keeping (``reason`` goes into health): at the latched point, or at the
        given point ``at`` (ENU m: the explicit hold, health ok)."""
        if not self.cfg.station.enabled:
            self._stop(now, reason)
            return
        self._enter("hold")
        latches = self.station.latches
        if at is None:
            p = self.station.hold(odom.x, odom.y, odom.yaw)
        else:
            p = self.station.hold_at(at[0], at[1], odom.yaw)
        if self.station.latches != latches:
            self.count("station_latches")
            self.log.info("%s: holding station at (%.1f, %.1f)", reason, p.x, p.y)
        ref = self.station.reference(pose, self.cfg.mpc.K)
        res = self._solve(now, odom, pose, ref, self.cfg.station.v_max, self._hold_gains)
        if res is None:
            return
        if at is None:
            self._status("degraded", f"{reason}: holding station")
        else:
            self._status("ok", f"holding station at ({p.x:.1f}, {p.y:.1f}) as asked")

    def _solve(
        self,
        now: float,
        odom: Odom,
        pose: Pose,
        ref: Reference,
        v_max: float | None = None,
        gains: ThrustGains | None = None,
    ) -> MpcResult | None:
        """One MPC solve and its command (thrust by ``gains``, default the boat's); None
        (and a stop) when the QP failed."""
        res = self.mpc.solve((pose.x, pose.y, pose.yaw), ref, u_prev=self.last_cmd, v_max=v_max)
        self.last_result = res
        if not res.ok:
            self.count("qp_failed")
            self._stop(now, f"QP failed: {res.status}")
            return None
        self._command(now, res.v, res.omega, odom.omega, odom.v, gains)
        return res

    def _enter(self, mode: str) -> None:
        """A change of what drives the boat: the MPC's warm start no longer applies."""
        if mode != self._mode:
            self.mpc.reset()
            self._mode = mode

    def _status(self, status: Status, message: str) -> None:
        """``set_status``, degraded with the uncalibrated-gains notice when it applies."""
        if self._uncalibrated:
            ok = status == "ok"
            status = "degraded" if ok else status
            message = self._uncalibrated if ok else f"{message}; {self._uncalibrated}"
        self.set_status(status, message)

    def _command(
        self,
        now: float,
        v: float,
        omega: float,
        omega_meas: float | None = None,
        v_meas: float | None = None,
        gains: ThrustGains | None = None,
    ) -> None:
        g = self.gains if gains is None else gains
        left, right = thrust_from_cmd(v, omega, g, omega_meas, v_meas)
        self.publish("control/cmd", ControlCmd(v=float(v), omega=float(omega), stamp=now))
        self.publish("control/thrust", Thrust(left=left, right=right, stamp=now))
        self.last_cmd = (float(v), float(omega))

    def _stop(self, now: float, reason: str) -> None:
        self._enter("stop")
        self.publish("control/cmd", ControlCmd(v=0.0, omega=0.0, stamp=now))
        self.publish("control/thrust", Thrust(left=0.0, right=0.0, stamp=now))
        self.last_cmd = (0.0, 0.0)
        self._status("degraded", reason)

    # -- evasive manoeuvre: replan request ----------------------------------------------
    def _request_replan(self, reason: str) -> None:
        if self.replan_thread is not None and self.replan_thread.is_alive():
            return
        self.count("replan_requests")
        self.log.warning("stuck: asking planner/replan (%s)", reason)

        def ask() -> None:
            reply = self.query(
                "planner/replan", ReplanRequest(reason=reason), timeout=self.cfg.replan_timeout_s
            )
            self.count("replan_ok" if reply.ok else "replan_failed")
            if not reply.ok:
                self.log.warning("planner/replan: %s", reply.error)

        self.replan_thread = threading.Thread(target=ask, name="controller:replan", daemon=True)
        self.replan_thread.start()


def main(argv: list[str] | None = None) -> int:
    return run_service(ControllerNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
