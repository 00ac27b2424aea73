"""``asv run sonar``: Ping360 obstacle detection and Ping1D depth (DESIGN "sonar").

The process only: configuration, the two device links, their supervision and the bus. The
algorithms are pure modules — the paper's "Obstacle Detection with Sonar" per ping in
:mod:`services.sonar.pipeline` (:class:`~services.sonar.pipeline.Scanner`: the sweep,
:mod:`~services.sonar.detect`, :mod:`~services.sonar.persistence`, the ``sonar/scan`` and
``sonar/obstacles`` messages), the motion compensation's pose in
:mod:`services.sonar.motion`, the Ping1D depth in :mod:`services.sonar.depth`, the device
loss / retry state machine in :mod:`common.device_link` — and the devices' I/O is
:mod:`services.sonar.device`.

The Ping360 (a stock ``brping.Ping360`` on ``ping360_url``) is driven ping by ping: the
head steps back and forth over a sector ahead (``sector_deg`` 120 at ``step_deg`` 1.8 = 2
gradians, :mod:`services.sonar.angles`), ``n_samples`` (1200) samples over ``range_m``
(20 m) at ``gain_setting`` (2, high). Each ping, as soon as it arrives:

* ``sonar/scan`` (:class:`SonarScan`): the boat-frame angle (rad, CCW, 0 = bow), the range
  the samples cover and the raw intensities, stamped with the time the ping was commanded;
* ``sonar/obstacles`` (:class:`SonarObstacles`, same stamp): ``points`` the confirmed
  obstacle (0 or 1 rows, boat FLU m: ``mount + r (cos a, sin a)``; more when the ping
  completes a run of detections of this sweep that confirms the run's earlier ones,
  :mod:`~.persistence`), ``clear_angles`` the
  ping's angle, ``clear_range_m`` how far (from the transducer) that angle is clear — the
  detection's range, or the full range when nothing was detected. The blind zone
  (``detect.min_range_m`` = 2.5 m from the transducer) is unknown, never free.

Geometry comes from the vehicle description (``vehicle_description``, "" = the
``ASV_VEHICLE_DESCRIPTION`` the stack sets, else the Heron; :mod:`common.vehicle`): the
Ping360 mount's (forward, left) position is ``mount``, the Ping1D mount's depth is added to
its distance. The persistence filter is motion-compensated with a dead-reckoned pose from
``nav/odom`` (forward speed along the heading), when odometry is fresher than
``odom_max_age_s``. The Ping1D (``ping1d_url``, ``brping.Ping1D`` with the Ping1D payload
layouts) is read at ``depth_hz`` (5) into ``sonar/depth``.

Device loss (:class:`common.device_link.DeviceLink`, one per device): ``lost_after`` (3)
successive pings (or depth reads) without a usable reply — timeouts
(``reply_timeout_s``), NACKs, malformed replies — or an I/O error mark the device lost:
health "degraded" with a message naming it ("Ping360 lost: ...; retrying every 2 s"), the
link closed and reopened every ``retry_interval_s`` (2 s) until it identifies itself again
and answers; then scanning resumes (the persistence filter and the sweep start afresh),
"Ping360 back" is logged and the status returns to "ok". Nothing the devices send can crash
the service. Health counters: ``pings``, ``detections``, ``confirmed``,
``ping360_timeouts``, ``ping360_nacks``, ``ping360_bad``, ``ping360_malformed``
(checksum/framing errors), ``ping360_stale`` (replies for another angle),
``ping360_errors`` (I/O), ``ping360_reconnects``, ``ping360_open_failed``, the
``ping1d_*`` equivalents, ``depth_reads``. Health ``latency_ms``: command → publish of a
ping (the device's time included); ``loop_hz``: pings per second.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass, field
from typing import Any

from common import clock, vehicle
from common.bus import Bus
from common.config import ConfigError, require_positive
from common.device_link import DeviceLink
from common.messages import Odom, SonarDepth, SonarObstacles, SonarScan
from common.service import Service, ServiceConfig, run_service, service_argparser
from common.vehicle import Vehicle
from services.sonar.angles import sector_angles
from services.sonar.depth import depth_message
from services.sonar.detect import DetectConfig
from services.sonar.device import (
    DeviceError,
    Ping1DLink,
    Ping360Link,
    PingSettings,
    parse_url,
    ping_settings,
)
from services.sonar.motion import DeadReckoning
from services.sonar.persistence import PersistenceConfig
from services.sonar.pipeline import PingResult, Scanner


@dataclass
class SonarConfig(ServiceConfig):
    """The sonar service's settings (TOML-overridable; sections ``[detect]``,
    ``[persistence]``). Angles in degrees, lengths in metres, times in clock seconds."""

    ping360_url: str = "udp:127.0.0.1:12345"
    """``udp:HOST:PORT`` or ``serial:DEVICE[:BAUD]`` (e.g. ``serial:/dev/ttyUSB0:115200``)."""
    ping360_port: int = 0
    """> 0: replaces the port of a udp ``ping360_url`` (the simulator stack sets this)."""
    ping1d_url: str = "udp:127.0.0.1:12346"
    """The Ping1D echosounder, same forms."""
    ping1d_port: int = 0
    """> 0: replaces the port of a udp ``ping1d_url``."""
    ping1d_enabled: bool = True
    sector_deg: float = 120.0
    """Width of the scanned sector (deg), centred on ``sector_centre_deg``."""
    sector_centre_deg: float = 0.0
    """Centre of the sector, boat frame (deg, CCW positive, 0 = bow)."""
    step_deg: float = 1.8
    """Head step between pings (deg; a multiple of 0.9 = one gradian)."""
    range_m: float = 20.0
    n_samples: int = 1200
    gain_setting: int = 2
    """Ping360 analog gain: 0 low, 1 normal, 2 high. High by default: a rock under the
    surface, which only the sonar sees, is found in >= 80 % of pings out to 14 m (median
    over rock sizes, tops and depths) at high gain, 10 m at normal, 7 m at low, with no
    false detection in open water at any gain (``python bench/sonar_range.py``, the
    simulator's echo model); at normal gain the autonomy campaign's boat met submerged
    rocks mapped too late to steer round (rock-garden-01014/-01015/-01016)."""
    transmit_frequency_khz: int = 740
    speed_of_sound: float = 1500.0
    """m/s (fresh water ~1480-1500)."""
    vehicle_description: str = ""
    """The vehicle description with the Ping360 and Ping1D mounts (``common.vehicle``; ""
    = ``ASV_VEHICLE_DESCRIPTION``, else ``heron``; a name or a TOML path)."""
    reply_timeout_s: float = 1.0
    """A ping (or open) without reply for this long is a timeout."""
    lost_after: int = 3
    """Successive failed pings / depth reads that mark a device lost."""
    retry_interval_s: float = 2.0
    """A lost device is reopened this often."""
    max_ping_hz: float = 100.0
    """Upper bound of the ping loop (the device's own timing paces it, ~25 Hz at 20 m)."""
    depth_hz: float = 5.0
    ping1d_timeout_s: float = 0.15
    odom_max_age_s: float = 0.5
    """Odometry older than this is not used for motion compensation."""
    detect: DetectConfig = field(default_factory=DetectConfig)
    persistence: PersistenceConfig = field(default_factory=PersistenceConfig)

    def __post_init__(self) -> None:
        parse_url(self.ping360_url, self.ping360_port)
        parse_url(self.ping1d_url, self.ping1d_port)
        ping_settings(
            self.range_m,
            self.n_samples,
            self.gain_setting,
            self.transmit_frequency_khz,
            self.speed_of_sound,
        )
        sector_angles(self.sector_deg, self.step_deg, self.sector_centre_deg)
        require_positive(
            self,
            (
                "reply_timeout_s",
                "retry_interval_s",
                "max_ping_hz",
                "depth_hz",
                "ping1d_timeout_s",
                "odom_max_age_s",
            ),
        )
        if self.lost_after < 1:
            raise ValueError(f"lost_after must be >= 1, got {self.lost_after}")
        try:  # refused with the config (exit 2), before any device is opened
            vehicle.load(self.vehicle_description)
        except ConfigError as e:
            raise ConfigError(f"vehicle_description: {e}") from e


class SonarNode(Service):
    """Sonar: Ping360 → sonar/scan + sonar/obstacles, Ping1D → sonar/depth."""

    name = "sonar"
    Config = SonarConfig
    inputs = {Odom.TOPIC: Odom}
    outputs = {
        SonarScan.TOPIC: SonarScan,
        SonarObstacles.TOPIC: SonarObstacles,
        SonarDepth.TOPIC: SonarDepth,
    }

    def __init__(
        self,
        bus: Bus,
        config: SonarConfig | None = None,
        ping360: Ping360Link | None = None,
        ping1d: Ping1DLink | None = None,
    ) -> None:
        self._links: tuple[Ping360Link | None, Ping1DLink | None] = (ping360, ping1d)
        super().__init__(bus, config)

    def setup(self) -> None:
        cfg: SonarConfig = self.config  # type: ignore[assignment]
        self.cfg = cfg
        self.vehicle: Vehicle = vehicle.load(cfg.vehicle_description)
        self.settings: PingSettings = ping_settings(
            cfg.range_m,
            cfg.n_samples,
            cfg.gain_setting,
            cfg.transmit_frequency_khz,
            cfg.speed_of_sound,
        )
        self.scanner = Scanner(
            sector_angles(cfg.sector_deg, cfg.step_deg, cfg.sector_centre_deg),
            self.settings.range_m,
            self.vehicle.ping360.xy,
            cfg.persistence,
            cfg.detect,
        )
        self.motion = DeadReckoning(cfg.odom_max_age_s)
        self._odom_lock = threading.Lock()
        p360, p1d = self._links
        self.p360 = p360 or Ping360Link(parse_url(cfg.ping360_url, cfg.ping360_port))
        self.p1d = p1d
        if self.p1d is None and cfg.ping1d_enabled:
            self.p1d = Ping1DLink(parse_url(cfg.ping1d_url, cfg.ping1d_port))
        self.d360 = DeviceLink("Ping360", cfg.lost_after, cfg.retry_interval_s)
        self.d1d = DeviceLink("Ping1D", cfg.lost_after, cfg.retry_interval_s)
        self._status_lock = threading.Lock()
        for k in ("pings", "detections", "confirmed", "depth_reads"):
            self.counters[k] = 0
        for dev in ("ping360", "ping1d"):
            for k in ("timeouts", "nacks", "bad", "malformed", "stale", "errors", "reconnects"):
                self.counters[f"{dev}_{k}"] = 0
        self.subscribe(Odom.TOPIC, self._on_odom)
        self.timer(cfg.max_ping_hz, self._ping_tick, name="ping", main=True, hz_is_limit=True)
        if self.p1d is not None:
            self.timer(cfg.depth_hz, self.depth_once, name="depth")
        self.set_status("ok", f"connecting to the Ping360 at {self.p360.url}")

    def teardown(self) -> None:
        self.p360.close()
        if self.p1d is not None:
            self.p1d.close()

    # -- inputs ---------------------------------------------------------------------------
    def _on_odom(self, msg: Odom) -> None:
        with self._odom_lock:
            self.motion.update(msg.stamp, msg.yaw, msg.v, msg.omega)

    def pose_at(self, t: float) -> tuple[float, float, float] | None:
        """The dead-reckoned local pose (x m, y m, yaw rad) at clock time ``t`` (s), or None
        without fresh odometry."""
        with self._odom_lock:
            return self.motion.pose_at(t)

    # -- device supervision (common.device_link) ------------------------------------------
    def _refresh_status(self) -> None:
        with self._status_lock:
            problems = [d.status_text for d in (self.d360, self.d1d) if d.is_lost]
            if problems:
                self.set_status("degraded", "; ".join(problems))
            elif self.d360.is_up:
                self.set_status("ok", "")

    def _ensure_open(self, d: DeviceLink, link: Ping360Link | Ping1DLink, key: str) -> bool:
        """Open ``link`` when it is closed and a retry is due; True when it is open."""
        if link.is_open:
            return True
        if not d.should_retry(clock.monotonic()):
            return False
        if d.opens:
            self.count(f"{key}_reconnects")
        try:
            link.open(clock.to_wall(self.cfg.reply_timeout_s))
        except DeviceError as e:
            self.count(f"{key}_open_failed")
            d.on_open_failed(clock.monotonic(), str(e))
            self._refresh_status()
            return False
        d.on_open(clock.monotonic())
        self.log.info("%s at %s identified", d.name, link.url)
        return True

    def _failed(
        self, d: DeviceLink, link: Ping360Link | Ping1DLink, why: str, fatal: bool = False
    ) -> None:
        """One failed exchange; a lost device's link is closed (reopened when due)."""
        event = d.on_failure(clock.monotonic(), why, fatal=fatal)
        if event is None:
            return
        link.close()
        if event == "lost":
            self.log.warning("%s lost: %s", d.name, why)
        self._refresh_status()

    def _answered(self, d: DeviceLink) -> None:
        """A usable reply: the device is up (again)."""
        event = d.on_success(clock.monotonic())
        if event is None:
            return
        if event == "back":
            self.log.info("%s back", d.name)
        self._refresh_status()

    def _sync_link_counters(self, link: Ping360Link | Ping1DLink, key: str) -> None:
        for k in ("malformed", "stale", "bad"):
            self.counters[f"{key}_{k}"] = link.counters[k]

    # -- Ping360 ---------------------------------------------------------------------------
    def _ping_tick(self) -> None:
        if self.ping_once() is None and not self.p360.is_open and not self._stopped.is_set():
            # Waiting to retry: sleep a little (interruptible by stop) instead of spinning.
            self._stopped.wait(min(clock.to_wall(self.d360.retry_in(clock.monotonic())), 0.1))

    def ping_once(self) -> PingResult | None:
        """One ping at the sweep's next angle: publish scan + obstacles; the result, or None
        (device not open, no usable reply)."""
        d, link = self.d360, self.p360
        if self._stopped.is_set():
            return None
        was_open = link.is_open
        if not self._ensure_open(d, link, "ping360"):
            return None
        if not was_open:
            self.scanner.restart()
        angle = self.scanner.next_angle()
        stamp = clock.now()
        try:
            reply = link.ping(angle, self.settings, clock.to_wall(self.cfg.reply_timeout_s))
        except DeviceError as e:
            self.count("ping360_errors")
            self._sync_link_counters(link, "ping360")
            self._failed(d, link, str(e), fatal=True)
            return None
        self._sync_link_counters(link, "ping360")
        if reply.status != "ok" or reply.data is None:
            key = {"timeout": "timeouts", "nack": "nacks", "bad": "bad"}[reply.status]
            if reply.status != "bad":  # "bad" is counted by the link
                self.count(f"ping360_{key}")
            why = {
                "timeout": f"no reply to {self.cfg.lost_after} pings "
                f"(timeout {self.cfg.reply_timeout_s:g} s)",
                "nack": f"ping refused: {reply.message}",
                "bad": f"bad reply: {reply.message}",
            }[reply.status]
            self._failed(d, link, why)
            return None
        self._answered(d)
        out = self.scanner.process(reply.data, angle, stamp, self.pose_at(stamp))
        self.publish(SonarScan.TOPIC, out.scan)
        self.publish(SonarObstacles.TOPIC, out.obstacles)
        self.count("pings")
        if out.result.detection is not None:
            self.count("detections")
        if out.result.confirmed:
            self.count("confirmed")
        self.report_latency((clock.now() - stamp) * 1e3)
        return out.result

    # -- Ping1D ----------------------------------------------------------------------------
    def depth_once(self) -> SonarDepth | None:
        """Read the Ping1D once and publish ``sonar/depth``; the message, or None."""
        link, d = self.p1d, self.d1d
        if link is None or self._stopped.is_set():
            return None
        if not self._ensure_open(d, link, "ping1d"):
            return None
        try:
            got = link.distance(clock.to_wall(self.cfg.ping1d_timeout_s))
        except DeviceError as e:
            self.count("ping1d_errors")
            self._sync_link_counters(link, "ping1d")
            self._failed(d, link, str(e), fatal=True)
            return None
        self._sync_link_counters(link, "ping1d")
        if got is None:
            self.count("ping1d_timeouts")
            self._failed(d, link, f"no reply to {self.cfg.lost_after} depth requests")
            return None
        self._answered(d)
        msg = depth_message(*got, mount_depth_m=self.vehicle.ping1d.depth_m)
        self.publish(SonarDepth.TOPIC, msg)
        self.count("depth_reads")
        return msg


def main(argv: list[str] | None = None) -> int:
    ap = service_argparser("sonar", "Ping360 obstacle detection and Ping1D depth (sonar/*)")
    ap.add_argument("--ping360", default=None, help="Ping360 URL (default udp:127.0.0.1:12345)")
    ap.add_argument("--ping1d", default=None, help="Ping1D URL (default udp:127.0.0.1:12346)")

    def overrides(args: Any) -> dict[str, Any]:
        ov: dict[str, Any] = {}
        if args.ping360:
            ov["ping360_url"] = args.ping360
        if args.ping1d:
            ov["ping1d_url"] = args.ping1d
        return ov

    return run_service(SonarNode, argv, ap, overrides)


if __name__ == "__main__":
    sys.exit(main())
