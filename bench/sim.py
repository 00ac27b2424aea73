"""Simulator CPU benchmark (no arguments; JSON on stdout, logs on stderr).

Starts a Zenoh router and ``asv run sim`` (the bundled example scenario) at
``ASV_TIME_SCALE=4``, with its MAVLink autopilot, Ping360 and Ping1D emulators on free
loopback ports. This process then plays the onboard services' device side for
``WINDOW_S`` wall seconds: a pymavlink ground station (system 255) arms, selects
MANUAL and sends RC overrides at 10 Hz, a stock ``brping.Ping360`` pings continuously
(1 gradian steps, 600 samples, ~20 m), and a stock ``brping.Ping1D`` reads the distance
at 10 Hz (device-time; 40 Hz wall at 4x). The simulator's CPU time (user + system,
``/proc/<pid>/stat``) over the window divided by the window's wall time is
``cpu_fraction_at_4x`` (of one core; target < 0.3), measured with the simulator's camera
off (the issue's core simulator); a second run with the stereo camera rendering at 5 Hz
simulator time (20 frames a second wall) gives ``cpu_fraction_at_4x_with_camera``.

Other keys: ``window_s``, ``ping360_pings_per_s`` and ``ping1d_reads_per_s`` (wall),
``physics_loop_hz`` (the sim's physics timer in clock-Hz, from ``health/sim``: 50 means it
keeps up, i.e. 200 wall-Hz at 4x), ``time_scale``.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from brping import Ping1D, Ping360, definitions  # noqa: E402
from helpers import child_env, free_port, stop_process, wait_port  # noqa: E402
from mavgcs import Gcs  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav2  # noqa: E402

from common.bus import Bus, BusConfig  # noqa: E402
from common.messages import Health  # noqa: E402

TIME_SCALE = 4.0
WINDOW_S = 20.0


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def measure(camera: bool) -> dict:
    """One run of the simulator process (camera on or off); the window's figures."""
    vehicle = "b" + uuid.uuid4().hex[:8]
    rport = free_port()
    router = f"tcp/127.0.0.1:{rport}"
    ports = {k: free_port() for k in ("mav", "p360", "p1d")}
    env = child_env(ASV_TIME_SCALE=str(TIME_SCALE), ASV_EPOCH=f"{time.time():.3f}")
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory(prefix="asv-bench-sim-") as tmp:
        cfg = Path(tmp) / "sim.toml"
        cfg.write_text(
            f"camera_enabled = {'true' if camera else 'false'}\n"
            f'[sim.devices]\nmavlink_endpoint = "udpin:127.0.0.1:{ports["mav"]}"\n'
            f"ping360_port = {ports['p360']}\nping1d_port = {ports['p1d']}\n"
        )
        py = [sys.executable, "-m", "asv_cli", "run"]
        try:
            procs.append(
                subprocess.Popen(
                    [*py, "router", "--listen", router, "--vehicle", vehicle],
                    env=child_env(),
                    cwd=ROOT,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )
            )
            wait_port(rport)
            sim = subprocess.Popen(
                [*py, "sim", "--config", str(cfg), "--connect", router, "--vehicle", vehicle],
                env=env,
                cwd=ROOT,
                stdout=subprocess.DEVNULL,
                stderr=sys.stderr,
            )
            procs.append(sim)
            return run_window(sim, router, vehicle, ports)
        finally:
            for p in reversed(procs):
                stop_process(p, 10)


def main() -> int:
    core = measure(camera=False)
    with_cam = measure(camera=True)
    out = {**core, "cpu_fraction_at_4x_with_camera": with_cam["cpu_fraction_at_4x"]}
    print(json.dumps(out))
    return 0


def run_window(sim: subprocess.Popen, router: str, vehicle: str, ports: dict) -> dict:
    health: list[Health] = []
    bus = Bus(BusConfig(mode="client", connect=[router], vehicle=vehicle))
    bus.subscribe("health/sim", health.append)
    gcs = Gcs(ports["mav"])
    gcs.start_heartbeats()
    gcs.recv("HEARTBEAT", 60.0)  # the world is built: the sim is up
    print("simulator up; arming and driving", file=sys.stderr)
    gcs.command(mav2.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    gcs.set_mode(0)
    sonar = Ping360()
    echo = Ping1D(payload_dict=definitions.payload_dict_ping1d)
    with contextlib.redirect_stdout(sys.stderr):  # brping prints "Opening ..."
        sonar.connect_udp("127.0.0.1", ports["p360"])
        echo.connect_udp("127.0.0.1", ports["p1d"])
    if not (sonar.initialize() and echo.initialize()):
        raise RuntimeError("sonar emulators did not initialise")
    pings = reads = 0
    angle = 0
    t0, c0 = time.monotonic(), cpu_seconds(sim.pid)
    next_rc = next_echo = t0
    while (now := time.monotonic()) - t0 < WINDOW_S:
        if now >= next_rc:
            gcs.rc(1550, 1650)  # a slow right-hand circle
            next_rc += 0.1
        if now >= next_echo:
            if echo.get_distance() is not None:
                reads += 1
            next_echo += 0.1 / TIME_SCALE
        sonar.control_transducer(1, 1, angle, 32, 80, 740, 600, 1, 0)
        if sonar.wait_message([definitions.PING360_DEVICE_DATA], 1.0) is not None:
            pings += 1
        angle = (angle + 1) % 400
    wall = time.monotonic() - t0
    cpu = cpu_seconds(sim.pid) - c0
    gcs.close()
    bus.close()
    loop_hz = [h.loop_hz for h in health[-5:]]
    out = {
        "cpu_fraction_at_4x": round(cpu / wall, 3),
        "window_s": round(wall, 1),
        "time_scale": TIME_SCALE,
        "ping360_pings_per_s": round(pings / wall, 1),
        "ping1d_reads_per_s": round(reads / wall, 1),
        "physics_loop_hz": round(sum(loop_hz) / len(loop_hz), 1) if loop_hz else None,
    }
    return out


if __name__ == "__main__":
    sys.exit(main())
