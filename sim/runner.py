"""The simulation loop's core: world + boat + wind + GPS + device emulators + faults.

:class:`Simulation` owns no bus: :meth:`step` advances physics by ``dt`` simulator
seconds (substeps of ``1 / physics_hz``), and the node (``sim/node.py``) publishes
:meth:`truth` and the world's origin. The devices are real network endpoints, all on
127.0.0.1 by default:

- MAVLink autopilot (:mod:`sim.mavlink_autopilot`), ``udpin`` port 14550: polled and
  updated every physics step with the true state plus the GPS error (position: the
  Gauss-Markov error; velocity: the receiver's lagged, noisy Doppler velocity, which
  becomes GLOBAL_POSITION_INT vx/vy and GPS_RAW_INT vel/cog, and so the vehicle
  bridge's ``nav/odom`` speed);
- Ping360 (:mod:`sim.ping360`), UDP 12345, and Ping1D (:mod:`sim.ping1d`), UDP 12346:
  background threads whose model functions read the boat's latest pose.

Faults (:mod:`sim.faults`) switch the emulators' hooks: ``link_loss`` → the autopilot's
``link_down``, ``sonar_dropout`` / ``echo_dropout`` → the emulators' ``dropout``,
``sonar_spikes`` → Ping360 ``noise_spikes``, ``gps_outage`` → no fix.

For fault drills the loop also notes when the thrust the autopilot applies turns neutral
(both sides below ``NEUTRAL``) or driving again: ``thrust_events``, (clock stamp, neutral)
pairs, drained by the node into its trace (``sim/node.py``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

from common.geo import wrap_angle
from sim.boat import Boat, BoatConfig
from sim.faults import FaultEvent, FaultTimeline
from sim.gps import GaussMarkovGps, GnssVelocity
from sim.mavlink_autopilot import Autopilot, AutopilotConfig, NavSample
from sim.ping1d import Ping1DEmulator
from sim.ping360 import Ping360Emulator
from sim.scenario import FaultSpec, Scenario
from sim.sonar_model import SonarModel, SonarModelConfig
from sim.world import Wind, World

log = logging.getLogger("asv.sim")

NEUTRAL = 1e-6
"""|thrust| (fraction of full) below which a side counts as neutral."""


@dataclass
class DevicesConfig:
    """Where the emulated devices listen (loopback by default); ``enabled`` false → none."""

    enabled: bool = True
    mavlink_endpoint: str = "udpin:127.0.0.1:14550"
    ping360_host: str = "127.0.0.1"
    ping360_port: int = 12345
    ping1d_host: str = "127.0.0.1"
    ping1d_port: int = 12346
    mavlink_signing_key_file: str = ""
    """The autopilot's MAVLink 2 signing key (the vehicle bridge's ``signing_key_file``);
    "" = unsigned."""


@dataclass
class SimParams:
    """Physics rate and world resolution."""

    physics_hz: float = 50.0
    world_res_m: float = 1.0
    seed: int = 0
    devices: DevicesConfig = field(default_factory=DevicesConfig)

    def __post_init__(self) -> None:
        if not self.physics_hz > 0 or not self.world_res_m > 0:
            raise ValueError("physics_hz and world_res_m must be > 0")


@dataclass(frozen=True)
class Truth:
    """The boat's true state: ENU x, y (m), yaw (rad), forward speed v (m/s), contacts."""

    t: float
    x: float
    y: float
    yaw: float
    v: float
    collisions: int
    in_contact: bool


class Simulation:
    """World, boat and devices advanced together; thread-safe reads of the latest pose."""

    def __init__(
        self,
        world: World,
        params: SimParams | None = None,
        boat: BoatConfig | None = None,
        time_scale: float | None = None,
    ) -> None:
        import numpy as np

        self.world = world
        self.params = params or SimParams()
        sc: Scenario = world.scenario
        x, y, yaw = world.start_pose()
        self.boat = Boat(boat, x, y, yaw)
        rng = np.random.default_rng(self.params.seed)
        w = sc.wind
        self.wind = Wind(w.speed_mps, w.from_deg, w.gust_std_mps, w.gust_tau_s, rng)
        self.gps = GaussMarkovGps(sc.gps.sigma_m, sc.gps.tau_s, sc.gps.hdop, seed=self.params.seed)
        # its own random stream, so the position errors of a seed are what they were
        self.gps_velocity = GnssVelocity(
            sc.gps.velocity_sigma_mps,
            sc.gps.velocity_delay_s,
            sc.gps.v_rate_hz,
            seed=(self.params.seed, 1),
        )
        self.faults = FaultTimeline(sc.fault)
        self.t = 0.0
        self.events: list[FaultEvent] = []
        self.thrust_events: list[tuple[float, bool]] = []  # (stamp, neutral) at each change
        self._neutral: bool | None = None
        self._pose = (x, y, yaw)
        self._gps_err = (0.0, 0.0)
        self.autopilot: Autopilot | None = None
        self.ping360: Ping360Emulator | None = None
        self.ping1d: Ping1DEmulator | None = None
        dev = self.params.devices
        if dev.enabled:
            self.autopilot = Autopilot(
                AutopilotConfig(
                    endpoint=dev.mavlink_endpoint, signing_key_file=dev.mavlink_signing_key_file
                )
            )
            model = SonarModel(world, self.pose, SonarModelConfig(seed=self.params.seed))
            self.ping360 = Ping360Emulator(
                model.ping360_fn, dev.ping360_host, dev.ping360_port, time_scale=time_scale
            )
            self.ping1d = Ping1DEmulator(
                model.ping1d_fn, dev.ping1d_host, dev.ping1d_port, time_scale=time_scale
            )
            self.ping360.start()
            self.ping1d.start()

    # ------------------------------------------------------------------ reads

    def pose(self) -> tuple[float, float, float]:
        """The boat's latest true (x, y, yaw) — safe to call from the emulators' threads."""
        return self._pose

    def truth(self) -> Truth:
        s = self.boat.state
        return Truth(
            self.t,
            s.x,
            s.y,
            float(wrap_angle(s.yaw)),
            s.u,
            self.boat.collisions,
            self.boat.in_contact,
        )

    # ------------------------------------------------------------------ loop

    def _apply_faults(self) -> None:
        for ev in self.faults.advance(self.t):
            self.events.append(ev)
            log.warning("fault %s %s at t=%.1f s", ev.kind, "on" if ev.active else "off", ev.t)
        on = self.faults.is_active
        if self.autopilot is not None:
            self.autopilot.link_down = on("link_loss")
        if self.ping360 is not None:
            self.ping360.dropout = on("sonar_dropout")
            self.ping360.noise_spikes = on("sonar_spikes")
        if self.ping1d is not None:
            self.ping1d.dropout = on("echo_dropout")

    def inject(self, kind: str, duration_s: float) -> FaultSpec:
        """Switch fault ``kind`` on from the current simulator time for ``duration_s`` s (it
        takes effect at the next physics step); ValueError for an unknown kind or duration."""
        spec = FaultSpec(kind=kind, at_s=self.t, duration_s=duration_s)
        self.faults.add(spec)
        return spec

    def nav_sample(self, h: float) -> NavSample:
        """The GNSS/EKF view of the true state after a step of ``h`` s (GPS position and
        velocity errors added; ``sim.gps``)."""
        s = self.boat.state
        sigma, hdop = self.world.gps_conditions(s.x, s.y)
        reading = self.gps.step(
            h, sigma_m=sigma, hdop=hdop, outage=self.faults.is_active("gps_outage")
        )
        if reading.fix_ok:
            self._gps_err = (float(reading.east_m or 0.0), float(reading.north_m or 0.0))
        ex, ey = self._gps_err  # during an outage the last error is held (dead reckoning)
        glat, glon = self.world.latlon(s.x + ex, s.y + ey)
        open_sigma = self.world.scenario.gps.sigma_m
        vx, vy = self.gps_velocity.step(
            h,
            *self.boat.velocity_world(),
            scale=sigma / open_sigma if open_sigma > 0 else 1.0,
            outage=not reading.fix_ok,
        )
        return NavSample(
            lat=glat,
            lon=glon,
            yaw=s.yaw,
            yaw_rate=s.r,
            vx_east=vx,
            vy_north=vy,
            fix_ok=reading.fix_ok,
            hdop=reading.hdop,
            gps_lat=glat if reading.fix_ok else None,
            gps_lon=glon if reading.fix_ok else None,
            satellites=reading.satellites,
        )

    def step(self, dt: float, now: float | None = None) -> Truth:
        """Advance ``dt`` simulator seconds; ``now`` (clock seconds) stamps MAVLink timing."""
        n = max(1, math.ceil(dt * self.params.physics_hz - 1e-9))
        h = dt / n
        for _ in range(n):
            self.t += h
            self._apply_faults()
            stamp = self.t if now is None else now
            left = right = 0.0
            if self.autopilot is not None:
                self.autopilot.poll(stamp)
                left, right = self.autopilot.thrust(stamp)
            neutral = abs(left) < NEUTRAL and abs(right) < NEUTRAL
            if neutral != self._neutral:
                self._neutral = neutral
                self.thrust_events.append((stamp, neutral))
            self.wind.step(h)
            self.boat.step(h, left, right, self.world, self.wind)
            s = self.boat.state
            self._pose = (s.x, s.y, s.yaw)
            if self.autopilot is not None:
                self.autopilot.update(stamp, self.nav_sample(h))
        return self.truth()

    def close(self) -> None:
        for dev in (self.ping360, self.ping1d):
            if dev is not None:
                dev.stop()
        if self.autopilot is not None:
            self.autopilot.close()
