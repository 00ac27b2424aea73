"""``asv run mapper``: camera waterline + sonar → ``map/occupancy`` (DESIGN "mapper"; the
paper's Sec. "Sensor Fusion with Local Occupancy Grid").

Subscribes ``nav/odom`` (pose history), ``perception/waterline``, ``sonar/obstacles`` and
``sonar/depth``. The callbacks only queue (bounded: ``max_queue`` per sensor, the oldest
dropped and counted ``<topic>.overflow``); at ``rate_hz`` (10) the step
(:meth:`MapperNode.step`, which takes the clock time explicitly so tests can drive it):

* without any odometry: nothing is published (no place to put the grid), status degraded;
* rolls the grid to centre it on the newest odometry (whole cells), decays it to ``now``
  (exponential in clock time at each layer's ``log_odds.decay_per_s``);
* integrates the queued waterlines and sonar pings in stamp order, each with the pose
  interpolated at its stamp (:class:`~.poses.PoseBuffer`). An input older than
  ``stale_s`` (by its stamp, at ``now``) is dropped (``<topic>.stale``); one whose stamp
  the pose history does not cover (older than ``pose_horizon_s`` or more than
  ``max_extrapolation_s`` newer than the last odometry) is dropped (``<topic>.no_pose``);
  a waterline with HIT columns lacking a finite point is counted
  ``perception/waterline.malformed`` (those columns are skipped; the rest is used), as is
  one of zero columns; payloads that do not decode or validate (e.g. NaN sonar points)
  are the bus's ``<topic>.dropped_bad``;
* fuses the layers with the dilation radius from the newest ``sonar/depth`` (when fresh,
  ``dilation.stale_s``, and confident, ``dilation.min_confidence``) and publishes
  ``map/occupancy`` stamped ``now``.

Geometry: the camera's and the Ping360's positions and the camera's field of view come from
the vehicle description ``vehicle_description`` (``""``: ``ASV_VEHICLE_DESCRIPTION``, else
``heron``; ``common.vehicle``), read once (:class:`~.mapper.SensorGeometry`).

Health: ``loop_hz`` the achieved publish rate; status degraded without odometry, with
odometry older than ``stale_s``, or when neither sensor has been integrated within
``stale_s`` (the message says which inputs are missing); counters ``waterlines``,
``sonar_pings``, ``hit_columns`` (last waterline), ``dilation_cm``, plus the per-topic
ones above.
"""

from __future__ import annotations

import collections
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from common import clock, vehicle
from common.config import ConfigError, check_number, require_positive
from common.messages import OccupancyGrid, Odom, SonarDepth, SonarObstacles, Waterline
from common.service import Service, ServiceConfig, run_service
from services.mapper.mapper import MapParams, Mapper, SensorGeometry
from services.mapper.poses import Pose, PoseBuffer

WATERLINE, OBSTACLES = Waterline.TOPIC, SonarObstacles.TOPIC


def sensor_geometry(description: str = "") -> SensorGeometry:
    """The camera and Ping360 geometry of vehicle description ``description``
    (``common.vehicle`` resolution); ConfigError naming the file."""
    v = vehicle.load(description)
    try:
        return SensorGeometry.from_vehicle(v)
    except ValueError as e:
        raise ConfigError(f"vehicle description {v.path}: {e}") from e


@dataclass
class MapperConfig(ServiceConfig):
    """The mapper service's settings (TOML-overridable; the algorithm's in ``[map]``). The
    sensors' positions are not here: they are the vehicle description's (DESIGN "Files")."""

    vehicle_description: str = ""
    """Vehicle description name or path; "" = ``ASV_VEHICLE_DESCRIPTION``, else heron."""
    rate_hz: float = 10.0
    """Publish rate of ``map/occupancy`` (clock-Hz)."""
    stale_s: float = 1.0
    """A sensor message older than this (s, by its stamp) is dropped; odometry older than
    this makes the status degraded."""
    pose_horizon_s: float = 3.0
    """Odometry history kept for placing sensor messages at their stamps (s)."""
    max_extrapolation_s: float = 0.25
    """A sensor stamp may be this much (s) newer than the last odometry (extrapolated)."""
    max_queue: int = 64
    """Pending messages kept per sensor topic between steps (oldest dropped)."""
    map: MapParams = field(default_factory=MapParams)

    def __post_init__(self) -> None:
        require_positive(self, ("stale_s", "pose_horizon_s"))
        check_number("max_extrapolation_s", self.max_extrapolation_s, ge=0)
        check_number("max_queue", self.max_queue, gt=0, integer=True)
        sensor_geometry(self.vehicle_description)  # refuse a bad description at load (exit 2)


class MapperNode(Service):
    """Rolling occupancy grid: nav/odom + perception/waterline + sonar/* → map/occupancy."""

    name = "mapper"
    Config = MapperConfig
    inputs = {
        Odom.TOPIC: Odom,
        Waterline.TOPIC: Waterline,
        SonarObstacles.TOPIC: SonarObstacles,
        SonarDepth.TOPIC: SonarDepth,
    }
    outputs = {OccupancyGrid.TOPIC: OccupancyGrid}

    def setup(self) -> None:
        cfg: MapperConfig = self.config  # type: ignore[assignment]
        self.cfg = cfg
        self.geometry = sensor_geometry(cfg.vehicle_description)
        self.mapper = Mapper(cfg.map, self.geometry)
        self.poses = PoseBuffer(cfg.pose_horizon_s, cfg.max_extrapolation_s)
        self._lock = threading.Lock()
        self._odom: list[Odom] = []
        self._pending: dict[str, collections.deque] = {
            WATERLINE: collections.deque(),
            OBSTACLES: collections.deque(),
        }
        self._depth: SonarDepth | None = None
        self._last_in: dict[str, float] = {}
        self.last: OccupancyGrid | None = None
        self._inputs: dict[str, Callable] = {
            Odom.TOPIC: self._on_odom,
            WATERLINE: self._on_sensor(WATERLINE),
            OBSTACLES: self._on_sensor(OBSTACLES),
            SonarDepth.TOPIC: self._on_depth,
        }
        self.subscribe(Odom.TOPIC, self._inputs[Odom.TOPIC])
        self.subscribe(WATERLINE, self._inputs[WATERLINE])
        self.subscribe(OBSTACLES, self._inputs[OBSTACLES])
        self.subscribe(SonarDepth.TOPIC, self._inputs[SonarDepth.TOPIC])
        self.timer(cfg.rate_hz, self._tick, name="publish", main=True)

    # -- inputs (subscription threads): queue only -------------------------------
    def feed(self, topic: str, msg: Odom | Waterline | SonarObstacles | SonarDepth) -> None:
        """Hand one input message to the node as its subscription would (an offline replay
        that drives :meth:`step` itself: ``sim.campaign.mapcheck``); KeyError for a topic
        the node does not take."""
        self._inputs[topic](msg)

    def _on_odom(self, msg: Odom) -> None:
        with self._lock:
            self._odom.append(msg)

    def _on_sensor(self, topic: str) -> Callable[[Waterline | SonarObstacles], None]:
        q = self._pending[topic]

        def on(msg: Waterline | SonarObstacles) -> None:
            with self._lock:
                if len(q) >= self.cfg.max_queue:
                    q.popleft()
                    self.count(f"{topic}.overflow")
                q.append(msg)

        return on

    def _on_depth(self, msg: SonarDepth) -> None:
        with self._lock:
            if self._depth is None or msg.stamp >= self._depth.stamp:
                self._depth = msg

    # -- the step ---------------------------------------------------------------------
    def _tick(self) -> None:
        self.step(clock.now())

    def depth_for(self, now: float) -> float | None:
        """The echosounder depth (m) used for dilation at ``now``, or None."""
        d, dc = self._depth, self.cfg.map.dilation
        if d is None or d.confidence < dc.min_confidence or abs(now - d.stamp) > dc.stale_s:
            return None
        return float(d.depth_m)

    def step(self, now: float) -> OccupancyGrid | None:
        """Integrate what arrived, decay, fuse and publish at clock time ``now``; the
        published grid (None without odometry)."""
        with self._lock:
            odoms, self._odom = self._odom, []
            inputs = [(m.stamp, t, m) for t, q in self._pending.items() for m in q]
            for q in self._pending.values():
                q.clear()
        for o in odoms:
            self.poses.add(o.stamp, o.x, o.y, o.yaw, o.v, o.omega)
        latest = self.poses.latest
        if latest is None:
            if inputs:
                self.count("no_odom_dropped", len(inputs))
            self.set_status("degraded", "no odometry")
            return None
        self.mapper.recenter(latest.x, latest.y)
        self.mapper.decay_to(now)
        inputs.sort(key=lambda it: it[0])
        for stamp, topic, msg in inputs:
            if now - stamp > self.cfg.stale_s:
                self.count(f"{topic}.stale")
                continue
            pose = self.poses.at(stamp)
            if pose is None:
                self.count(f"{topic}.no_pose")
                continue
            if topic == WATERLINE:
                self._waterline(msg, pose)
            else:
                self._sonar(msg, pose)
            self._last_in[topic] = now
        depth = self.depth_for(now)
        prob = self.mapper.output(depth)
        ox, oy = self.mapper.grid.origin
        n = self.mapper.grid.n
        grid = OccupancyGrid(
            origin_x=ox,
            origin_y=oy,
            resolution=self.mapper.grid.resolution,
            width=n,
            height=n,
            prob=prob,
            stamp=now,
        )
        self.publish(OccupancyGrid.TOPIC, grid)
        self.last = grid
        r = self.mapper.dilation_radius_cells(depth) * self.mapper.grid.resolution
        self.counters["dilation_cm"] = int(round(100 * r))
        self._status(now, latest.t, depth)
        return grid

    def _waterline(self, msg: Waterline, pose: Pose) -> None:
        if msg.state.shape[0] == 0:
            self.count(f"{WATERLINE}.malformed")
            return
        st = self.mapper.integrate_waterline(msg.state, msg.points, pose)
        if st.bad:
            self.count(f"{WATERLINE}.malformed")
        self.count("waterlines")
        self.counters["hit_columns"] = st.hits

    def _sonar(self, msg: SonarObstacles, pose: Pose) -> None:
        self.mapper.integrate_sonar(msg.points, msg.clear_angles, msg.clear_range_m, pose)
        self.count("sonar_pings")

    def _status(self, now: float, odom_stamp: float, depth: float | None) -> None:
        missing = [
            name
            for topic, name in ((WATERLINE, "camera"), (OBSTACLES, "sonar"))
            if now - self._last_in.get(topic, -1e18) > self.cfg.stale_s
        ]
        note = (f"no {' / '.join(missing)}" if missing else "") + (
            "; no depth: base dilation" if depth is None else ""
        )
        if now - odom_stamp > self.cfg.stale_s:
            self.set_status("degraded", f"odometry stale (> {self.cfg.stale_s:g} s)")
        elif len(missing) == 2:
            self.set_status("degraded", note.lstrip("; "))
        else:
            self.set_status("ok", note.lstrip("; "))


def main(argv: list[str] | None = None) -> int:
    return run_service(MapperNode, argv)


if __name__ == "__main__":
    raise SystemExit(main())
