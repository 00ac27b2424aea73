"""``asv run sim [--scenario FILE]``: the simulator process.

Physics at ``physics_hz`` (50) simulator-Hz in scaled time (``ASV_TIME_SCALE``), each tick
advancing by the clock time elapsed (capped at ``max_step_s`` so a stall never makes the
boat jump); ``sim/truth`` at 10 Hz and ``mission/origin`` (latched) at 1 Hz on the bus;
the MAVLink autopilot, Ping360 and Ping1D emulators on their UDP ports (DESIGN "Device
interfaces"); the stereo camera (``sim/camera.py``) at ``camera_hz`` (5) simulator-Hz on
``camera/left``, ``camera/right`` (JPEG; rendered only while it has a subscriber) and
``camera/depth`` (float16 m). The three
messages of one frame carry one stamp, the clock time of the pose it was rendered at (the
last physics tick's, not the time rendering and encoding ended), as a stereo camera's grab
gives the left image and its depth one timestamp; depth is published first, so a consumer
holding a left frame normally holds its depth already. Without
``--scenario`` the bundled ``sim/scenarios/example.toml`` runs on
the example lake. ``sim/fault`` (queryable, :class:`~common.messages.SimFault`) switches a
fault (``sim/faults.py``) on at once, for fault drills. ``trace`` (``--trace FILE``) appends
one JSON line per fault switch (``{"t", "kind": "fault", "fault", "active"}``), thrust
turning neutral or driving (``{"t", "kind": "thrust", "neutral"}``) and collision
(``{"t", "kind": "collision", "collisions"}``), ``t`` in clock seconds: what a drill
measures (thrust neutral within 0.5 s of the router's death) even while the bus is down.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common import clock, vehicle
from common.config import ConfigError, load
from common.fileio import append_line
from common.messages import CameraImage, DepthImage, MissionOrigin, Reply, SimFault, SimTruth
from common.service import Service, ServiceConfig, run_service, service_argparser
from sim.boat import sim_vehicle
from sim.camera import CameraConfig, CameraRig, StereoCamera
from sim.runner import SimParams, Simulation
from sim.scenario import load_scenario
from sim.world import build_world


@dataclass
class SimConfig(ServiceConfig):
    """The simulator's settings (TOML-overridable); ``scenario`` "" = the bundled example."""

    scenario: str = ""
    truth_hz: float = 10.0
    origin_hz: float = 1.0
    max_step_s: float = 0.2
    camera_enabled: bool = True
    camera_hz: float = 5.0
    trace: str = ""
    """JSON-lines file for fault drills (module docstring); "" = none."""
    vehicle_description: str = ""
    """The boat whose camera geometry the simulator renders (``common.vehicle``: a name or a
    path; "" = ``sim.boat.sim_vehicle``'s: ``ASV_VEHICLE_DESCRIPTION``, else heron-sim)."""
    sim: SimParams = field(default_factory=SimParams)
    camera: CameraConfig = field(default_factory=CameraConfig)

    def __post_init__(self) -> None:
        camera_geometry(self.vehicle_description)  # refuse a bad description at load (exit 2)


def camera_geometry(description: str = "") -> vehicle.Camera:
    """The ``[camera]`` of vehicle description ``description``, checked for the renderer;
    ConfigError naming the file."""
    v = sim_vehicle(description)
    try:
        CameraRig.of(v.camera)
    except ValueError as e:
        raise ConfigError(f"vehicle description {v.path}: {e}") from e
    return v.camera


class SimNode(Service):
    """The simulator: physics, device emulators, ``sim/truth`` and ``mission/origin``."""

    name = "sim"
    Config = SimConfig
    outputs = {
        SimTruth.TOPIC: SimTruth,
        MissionOrigin.TOPIC: MissionOrigin,
        "camera/left": CameraImage,
        "camera/right": CameraImage,
        DepthImage.TOPIC: DepthImage,
    }
    serves = {SimFault.TOPIC: SimFault}

    def setup(self) -> None:
        cfg: SimConfig = self.config  # type: ignore[assignment]
        try:
            scenario = load_scenario(cfg.scenario or None)
            world = build_world(scenario, res_m=cfg.sim.world_res_m)
        except (ConfigError, ValueError, OSError) as e:
            raise ConfigError(f"scenario: {e}") from e
        self.sim = Simulation(world, cfg.sim)
        self.log.info(
            "scenario %s: %d stochastic edges, blocked %s; devices %s",
            scenario.name,
            len(world.blocked),
            sorted(k for k, b in world.blocked.items() if b) or "none",
            "on" if cfg.sim.devices.enabled else "off",
        )
        self._last = clock.now()
        # (clock time, true pose at that time), replaced whole after each physics tick so
        # the camera thread reads a consistent pair.
        self._pose_at: tuple[float, tuple[float, float, float]] = (self._last, self.sim.pose())
        self.timer(cfg.sim.physics_hz, self.physics, main=True)
        self.timer(cfg.truth_hz, self.publish_truth)
        self.timer(cfg.origin_hz, self.publish_origin)
        self.serve(SimFault.TOPIC, self.on_fault)
        self.camera: StereoCamera | None = None
        if cfg.camera_enabled:
            geometry = camera_geometry(cfg.vehicle_description)
            self.camera = StereoCamera(world, cfg.camera, geometry)
            self.timer(cfg.camera_hz, self.publish_camera)

    def physics(self) -> None:
        now = clock.now()
        dt = min(max(0.0, now - self._last), self.config.max_step_s)  # type: ignore[attr-defined]
        self._last = now
        if dt <= 0:
            return
        before, hits = len(self.sim.events), self.sim.boat.collisions
        self.sim.step(dt, now)
        self._pose_at = (now, self.sim.pose())
        for ev in self.sim.events[before:]:
            self.count(f"fault.{ev.kind}.{'on' if ev.active else 'off'}")
            self.trace({"t": now, "kind": "fault", "fault": ev.kind, "active": ev.active})
        thrust, self.sim.thrust_events = self.sim.thrust_events, []
        for stamp, neutral in thrust:
            self.trace({"t": stamp, "kind": "thrust", "neutral": neutral})
        if self.sim.boat.collisions > hits:
            self.trace({"t": now, "kind": "collision", "collisions": self.sim.boat.collisions})

    def trace(self, record: dict[str, Any]) -> None:
        """Append ``record`` to the drill trace, when one is configured."""
        path = self.config.trace  # type: ignore[attr-defined]
        if path:
            append_line(path, json.dumps(record), fsync=False)

    def on_fault(self, req: SimFault) -> Reply:
        """``sim/fault``: switch a fault on now for ``duration_s`` simulator seconds."""
        spec = self.sim.inject(req.kind, req.duration_s)
        self.log.warning("fault %s requested for %.1f s at t=%.1f s", spec.kind,
                         spec.duration_s, spec.at_s)  # fmt: skip
        return Reply(ok=True)

    def publish_truth(self) -> None:
        t = self.sim.truth()
        self.publish(
            SimTruth.TOPIC,
            SimTruth(
                x=t.x, y=t.y, yaw=t.yaw, v=t.v, collisions=t.collisions, in_contact=t.in_contact
            ),
        )
        self.counters["collisions"] = t.collisions

    def publish_camera(self) -> None:
        """Render the stereo frame at the boat's true pose and publish camera/depth, then
        camera/left and camera/right, all stamped with the time of that pose.

        Rendering and encoding take tens of ms (hundreds on a busy machine) while physics
        goes on; stamping each message when it was made would date the frame after the
        pose it shows and give the depth another stamp than its left image.

        The right image is rendered and published only while camera/right has a
        subscriber (Zenoh matching status: the recorder, a viewer); perception takes the
        left image and the depth, so in a mission stack nothing does, and the second view
        was about a sixth of the simulator's CPU (py-spy on a rock-garden mission at 2x).
        Counter ``camera_right_skipped``: frames without it."""
        assert self.camera is not None
        stamp, (x, y, yaw) = self._pose_at
        want_right = self.bus.has_subscriber("camera/right", CameraImage.QOS)
        f = self.camera.render(x, y, yaw, right=want_right)
        intr = self.camera.cfg.intrinsics()
        depth = DepthImage(depth=f.depth.astype(np.float16), stamp=stamp)
        left = CameraImage(jpeg=self.camera.encode(f.left), **intr, stamp=stamp)
        self.publish(DepthImage.TOPIC, depth)
        self.publish("camera/left", left)
        if f.right is not None:
            right = CameraImage(jpeg=self.camera.encode(f.right), **intr, stamp=stamp)
            self.publish("camera/right", right)
        else:
            self.counters["camera_right_skipped"] += 1

    def publish_origin(self) -> None:
        o = self.sim.world.origin
        self.publish(MissionOrigin.TOPIC, MissionOrigin(lat0=o.lat0, lon0=o.lon0, alt0=o.alt0))

    def teardown(self) -> None:
        self.sim.close()


def main(argv: list[str] | None = None) -> int:
    ap: argparse.ArgumentParser = service_argparser("sim", "the simulator (lake, boat, devices)")
    ap.add_argument("--scenario", default=None, help="scenario TOML (default: bundled example)")
    ap.add_argument(
        "--trace", default=None, metavar="FILE", help="JSON lines of faults, thrust, contacts"
    )

    def overrides(args: argparse.Namespace) -> dict[str, Any]:
        o = {"scenario": args.scenario} if args.scenario else {}
        return {**o, "trace": args.trace} if args.trace else o

    # Refuse a bad config or scenario before any network is opened (exit 2, the reason).
    args, _ = ap.parse_known_args(argv)
    try:
        cfg = load(SimConfig, args.config, overrides(args))
        load_scenario(cfg.scenario or None)
    except ConfigError as e:
        print(f"asv run sim: {e}", file=sys.stderr)
        return 2
    return run_service(SimNode, argv, ap, overrides)
