"""Dashboard benchmark (issue 20): bus → browser latency and the webui's CPU, during a
simulated mission with 5 browsers connected (no arguments; JSON on stdout, logs on stderr;
~65 s wall on 2 cores, ~100 s when the machine is busy).

What it measures
    * ``bus_to_browser_ms_p50`` (target < 100): a ``nav/odom`` published on the bus → the
      boat marker updated in the page, measured in the page. A probe vehicle (its own
      vehicle id, a second client Bus on the stack's router) publishes ``health/probe``
      and ``mission/origin`` once (so the webui lists it and the page can place the
      marker), then ``nav/odom`` at ``PROBE_HZ`` (4 Hz, under the webui's 5 Hz push limit
      per client, so each probe is pushed at once: this is the bus → WebSocket → render
      path, not the throttle's sampling), ``stamp = time.time()`` taken just before
      ``Bus.publish`` (clock time is wall time at time scale 1) and ``x`` the sequence
      number. One page follows the probe vehicle; the page
      (services/webui/static/js/main.js) appends ``{stamp, x, y, t_ms}`` to
      ``window.asvMetrics.poseRenders`` in the ``requestAnimationFrame`` after the marker
      moved, ``t_ms = performance.timeOrigin + performance.now()`` (wall ms). Latency per
      probe = ``t_ms - stamp * 1000``, over the probes published in the window (p50, p95,
      max; ``probes_missed`` = published in the window but never rendered).
      ``page_clock_offset_ms`` is the page clock minus ``time.time()`` (midpoint of an
      ``evaluate`` round trip, ± ``page_clock_rtt_ms`` / 2): both are the system clock, so
      it should be ~0; it is reported, not subtracted.
    * ``bus_to_ws_ms_p50`` / ``_p95`` (a diagnostic, no target): the same probes received
      by a plain WebSocket client of this process on ``/ws?vehicle=<probe>`` (no
      browser), to split the latency into the server's part and the page's. It is a sixth
      client of the webui (``webui_clients`` counts it), of the probe vehicle only.
    * ``cpu_fraction`` (target < 0.15): CPU time of the webui process (utime + stime of
      ``/proc/<pid>/stat``, every thread; the pid from its ``health/webui`` counters) over
      the window's wall time, as a fraction of one core.

How
    1. The example lake's policy (``mission/examples/lake/lake.graph.json``) solved with
       ``mission.pcctp.solve`` and written with ``policy_document`` in a temporary folder.
    2. ``sim.stack.SimStack("mission-open", SERVICES, time_scale=1, camera=CAMERA)``: router,
       simulator and vehicle, controller, planner, executor, sonar, mapper, webui on free
       loopback ports; the executor and the webui get the policy (and their own state
       folders). Every service's health is awaited; the boat is armed, put in MANUAL and
       the executor started: the mission runs during the measurement.
    3. One Debian chromium (``/usr/bin/chromium``, headless, driven by Playwright; never a
       downloaded build), ``BROWSERS`` (5) contexts: 4 pages on the mission vehicle
       (``/?vehicle=ID``) and 1 on the probe vehicle. After ``WARMUP_S`` the window of
       ``WINDOW_S`` opens: CPU, health counters and the machine's idle time are read at its
       start and end; the renders and probes inside it are counted.
    4. Everything (the probe thread, its bus, the browser, the stack) is stopped in
       ``finally``; the exit status is 1, with the reason on stderr, when something could
       not be measured (a service not up, no probe rendered, no webui pid).

Output keys: ``bus_to_browser_ms_p50``, ``_p95``, ``_max``, ``_min``, ``samples`` (probes
rendered in the window), ``probes_published``, ``probes_missed``, ``probe_hz``,
``bus_to_ws_ms_p50``, ``_p95``, ``bus_to_ws_samples``, ``ws_probe_error``,
``page_clock_offset_ms``, ``page_clock_rtt_ms``, ``cpu_fraction``, ``browsers``,
``window_s``, ``webui_pushes`` (its ``pushes`` counter at the window's end; pushes to all
clients), ``webui_pushes_per_s`` (over the window), ``webui_clients``,
``mission_pages_pose_renders_per_s`` (mean over the 4 mission pages; the boat's pose is
pushed at most 5 Hz), ``mission_pages_pose_renders_per_s_min``, ``camera`` (the simulated
stereo camera on: its ``camera/left`` frames reach the webui, which decodes them and serves
JPEGs to the pages), ``camera_left_hz_at_webui``, ``services``, ``time_scale``,
``mission_phase`` (executor phase at the window's end), ``cpu_fractions`` (every stack
process by name, ``browser`` = Playwright's driver and chromium's processes, ``bench`` =
this process), ``machine_busy_cores`` (of ``os.cpu_count()``, over the window),
``loadavg_1min`` (at the start; other work on the machine moves every number here),
``page_errors``, ``policy_solve_s``, ``startup_s``, ``wall_s``, ``targets``, ``ok``.

Environment: ``ASV_BENCH_CAMERA=0`` runs without the simulated camera. Default on: the
machine copes (``camera_left_hz_at_webui`` is the simulator's nominal 5 Hz; the camera
costs the simulator ~0.2 of a core at time scale 1, the webui no measurable CPU).
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.bus import Bus, BusConfig  # noqa: E402
from common.bustools import wait_for_health  # noqa: E402
from common.fileio import atomic_write_json  # noqa: E402
from common.messages import (  # noqa: E402
    ExecutorCommand,
    ExecutorState,
    Health,
    MissionOrigin,
    Odom,
    VehicleCommand,
)
from mission.graph import MissionGraph  # noqa: E402
from mission.pcctp import solve  # noqa: E402
from mission.policy import policy_document  # noqa: E402
from sim.stack import SimStack  # noqa: E402
from tools.browser import CHROMIUM, launch  # noqa: E402

log = logging.getLogger("bench.webui")
LAKE = ROOT / "mission" / "examples" / "lake" / "lake.graph.json"
SCENARIO = "mission-open"
SERVICES = ("vehicle", "controller", "planner", "executor", "sonar", "mapper", "webui")
TIME_SCALE = 1.0
CAMERA = os.environ.get("ASV_BENCH_CAMERA", "1") != "0"
SHOTS = os.environ.get("ASV_BENCH_SCREENSHOTS", "")
"""A folder: screenshots of a mission page after the window (docs/img for the docs)."""
BROWSERS = 5  # 4 on the mission vehicle, 1 on the probe
PROBE_HZ = 4.0
WARMUP_S = 5.0
WINDOW_S = 35.0
TARGETS = {"bus_to_browser_ms_p50": 100.0, "cpu_fraction": 0.15}
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


class BenchError(RuntimeError):
    """Something could not be measured (the message says what)."""


def wait_until(pred: Callable[[], bool], timeout: float, step: float = 0.2) -> bool:
    end = time.monotonic() + timeout
    while True:
        if pred():
            return True
        if time.monotonic() >= end:
            return False
        time.sleep(step)


# ----------------------------------------------------------------------------- /proc
def cpu_s(pid: int) -> float | None:
    """utime + stime of ``pid`` (all its threads) in seconds; None when it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "
    return (int(fields[11]) + int(fields[12])) * TICK_S  # fields 14 and 15 of stat(5)


def _ppids() -> dict[int, tuple[int, str]]:
    """pid → (ppid, comm) of every process."""
    out = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            text = (d / "stat").read_text()
        except OSError:
            continue
        comm = text[text.index("(") + 1 : text.rindex(")")]
        out[int(d.name)] = (int(text[text.rindex(")") + 2 :].split()[1]), comm)
    return out


def browser_pids() -> list[int]:
    """Playwright's driver (a ``node`` child of this process) and all its descendants."""
    procs = _ppids()
    me = os.getpid()
    roots = [p for p, (pp, comm) in procs.items() if pp == me and comm.startswith("node")]
    children: dict[int, list[int]] = {}
    for p, (pp, _) in procs.items():
        children.setdefault(pp, []).append(p)
    out, todo = [], list(roots)
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, ()))
    return out


def machine_busy_s() -> float:
    """Non-idle CPU seconds of the whole machine since boot (all cores; /proc/stat)."""
    f = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    v = [int(x) for x in f]
    idle = v[3] + (v[4] if len(v) > 4 else 0)  # idle + iowait
    total = sum(v[:8])  # guest time is already in user/nice
    return (total - idle) * TICK_S


def percentile(xs: list[float], q: float) -> float:
    """Linear-interpolated percentile (q in [0, 100]) of a non-empty list."""
    s = sorted(xs)
    k = (len(s) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


# ----------------------------------------------------------------------------- bus side
@dataclass
class Watch:
    """The bench's side of the mission vehicle's bus: latest health and executor state."""

    bus: Bus
    lock: threading.Lock = field(default_factory=threading.Lock)
    health: dict[str, tuple[float, Health]] = field(default_factory=dict)
    phase: str = ""

    def __post_init__(self) -> None:
        self.bus.subscribe("health/*", self._on_health, msg_type=Health)
        self.bus.subscribe(ExecutorState.TOPIC, self._on_state)

    def _on_health(self, topic: str, h: Health) -> None:
        with self.lock:
            self.health[topic.split("/", 1)[1]] = (time.time(), h)

    def _on_state(self, s: ExecutorState) -> None:
        self.phase = s.phase

    def latest(self, name: str) -> Health | None:
        with self.lock:
            got = self.health.get(name)
        return got[1] if got else None

    def pids(self) -> dict[str, int]:
        with self.lock:
            return {n: int(h.counters.get("pid", 0)) for n, (_, h) in self.health.items()}

    def fresh(self, name: str, after: float, timeout: float) -> Health | None:
        """The first ``health/<name>`` received after wall time ``after``."""

        def got() -> bool:
            with self.lock:
                h = self.health.get(name)
            return h is not None and h[0] > after

        if not wait_until(got, timeout, 0.05):
            return None
        return self.latest(name)

    def said(self) -> str:
        with self.lock:
            return "; ".join(f"{n} {h.status}: {h.message}" for n, (_, h) in self.health.items())


def query_ok(bus: Bus, topic: str, msg: Any) -> bool:
    r = bus.query(topic, msg, timeout=5.0)
    if not r.ok:
        log.info("%s %s: %s", topic, getattr(msg, "op", ""), r.error)
    return bool(r.ok)


class Probe:
    """The probe vehicle: ``nav/odom`` at PROBE_HZ with wall-time stamps, in a thread."""

    def __init__(self, router: str, origin: dict[str, float]) -> None:
        self.vehicle = "probe" + uuid.uuid4().hex[:6]
        self.bus = Bus(BusConfig(mode="client", connect=[router], vehicle=self.vehicle))
        self.bus.require_connected(20.0)
        self.sent: list[tuple[int, float]] = []  # (seq, stamp)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.bus.publish(
            "health/probe",
            Health(status="ok", message="bench probe", loop_hz=PROBE_HZ, counters={}, latency_ms=0),
        )
        self.bus.publish(
            "mission/origin",
            MissionOrigin(lat0=float(origin["lat0"]), lon0=float(origin["lon0"]), alt0=0.0),
        )

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="bench:probe", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        period, seq = 1.0 / PROBE_HZ, 0
        t_next = time.monotonic()
        while not self._stop.is_set():
            stamp = time.time()
            self.bus.publish(
                "nav/odom",
                Odom(
                    stamp=stamp,
                    lat=0.0,
                    lon=0.0,
                    x=float(seq % 200),
                    y=float(seq // 200),
                    yaw=0.3,
                    v=0.5,
                    omega=0.0,
                    fix_ok=True,
                    hdop=0.8,
                ),  # fmt: skip
            )
            self.sent.append((seq, stamp))
            seq += 1
            t_next += period
            self._stop.wait(max(0.0, t_next - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        self.bus.close()


class WsProbe:
    """A plain WebSocket client on ``/ws?vehicle=<probe>`` (no browser): the wall time each
    pushed probe pose arrives, to split the latency into server and page."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.got: dict[float, float] = {}  # pose stamp → first arrival (wall s)
        self.error = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench:ws", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from websockets.sync.client import connect

        try:
            with connect(self.url, max_size=None, open_timeout=20) as ws:
                while not self._stop.is_set():
                    try:
                        text = ws.recv(timeout=0.5)
                    except TimeoutError:
                        continue
                    t = time.time()
                    msg = json.loads(text)
                    pose = msg.get("pose") if msg.get("type") == "state" else None
                    if isinstance(pose, dict) and not msg.get("full"):
                        self.got.setdefault(float(pose["stamp"]), t)
        except Exception as e:  # noqa: BLE001 - a diagnostic: reported, not fatal
            self.error = f"{type(e).__name__}: {e}"

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


# ----------------------------------------------------------------------------- browser
def page_clock_offset(page: Any) -> tuple[float, float]:
    """(page wall ms − time.time() ms, round trip ms), from the fastest of 5 evaluates."""
    best: tuple[float, float] | None = None
    for _ in range(5):
        t0 = time.time()
        t_page = float(page.evaluate("performance.timeOrigin + performance.now()"))
        t1 = time.time()
        rtt = (t1 - t0) * 1000.0
        off = t_page - (t0 + t1) * 500.0
        if best is None or rtt < best[1]:
            best = (off, rtt)
    assert best is not None
    return best


def renders(page: Any) -> list[dict[str, float]]:
    return list(page.evaluate("window.asvMetrics ? window.asvMetrics.poseRenders : []"))


# ----------------------------------------------------------------------------- the run
def solve_policy(folder: Path) -> tuple[Path, dict[str, Any], float]:
    t0 = time.perf_counter()
    g = MissionGraph.load(LAKE)
    doc = policy_document(g, solve(g))
    path = folder / "lake.policy.json"
    atomic_write_json(path, doc)
    dt = time.perf_counter() - t0
    log.info("policy solved in %.2f s: %s (%d nodes)", dt, path, len(doc["nodes"]))
    return path, doc, dt


def run(tmp: Path, t_begin: float) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.exists():
        raise BenchError(f"{CHROMIUM} missing (apt-get install chromium)")
    policy, doc, solve_s = solve_policy(tmp)
    origin = doc["graph"].get("origin") or MissionGraph.load(LAKE).origin
    from offline.tiles.build import DEMO_ZOOMS, build_tiles

    tiles = build_tiles(LAKE.parent / "prob.tif", tmp / "lake.mbtiles", DEMO_ZOOMS, progress=False)
    log.info("base map: %d tiles in %.1f s", tiles["tiles"], tiles["seconds"])
    args = {
        "executor": ["--policy", str(policy), "--state-dir", str(tmp / "executor")],
        "webui": [
            "--policy", str(policy), "--state-dir", str(tmp / "webui"),
            "--tiles", str(tmp / "lake.mbtiles"),
        ],
    }  # fmt: skip
    log.info("starting %s: sim + %s, camera %s", SCENARIO, ", ".join(SERVICES), CAMERA)
    probe: Probe | None = None
    ws: WsProbe | None = None
    with SimStack(
        SCENARIO, services=SERVICES, time_scale=TIME_SCALE, camera=CAMERA, args=args
    ) as st:
        try:
            bus = st.client()
            watch = Watch(bus)
            silent = wait_for_health(bus, ("sim", *SERVICES), 60.0)
            if silent:
                raise BenchError(f"no health from {sorted(silent)} in 60 s; {watch.said()}")
            url = f"http://127.0.0.1:{st.ports['webui']}"
            startup_s = time.perf_counter() - t_begin
            log.info("stack up (%.1f s since start); dashboard %s", startup_s, url)
            if not wait_until(
                lambda: query_ok(bus, "vehicle/command", VehicleCommand(op="arm")), 60, 0.5
            ):
                raise BenchError(f"could not arm; {watch.said()}")
            # a new command per try: each stamped now (a stale one is refused as a replay)
            mode = lambda: VehicleCommand(op="mode", mode="MANUAL")  # noqa: E731
            if not wait_until(lambda: query_ok(bus, "vehicle/command", mode()), 20, 0.5):
                raise BenchError(f"could not set MANUAL; {watch.said()}")
            start = lambda: ExecutorCommand(op="start")  # noqa: E731
            if not wait_until(lambda: query_ok(bus, "executor/command", start()), 60, 0.5):
                raise BenchError(f"the executor did not start; {watch.said()}")
            log.info("mission started (armed, MANUAL, executor start)")
            probe = Probe(st.router, origin)
            probe.start()
            ws = WsProbe(f"ws://127.0.0.1:{st.ports['webui']}/ws?vehicle={probe.vehicle}")
            result = measure(st, watch, probe, ws, url, sync_playwright)
        finally:
            if ws is not None:
                ws.close()
            if probe is not None:
                probe.close()
    result.update(policy_solve_s=round(solve_s, 3), startup_s=round(startup_s, 1))
    return result


def measure(
    st: SimStack, watch: Watch, probe: Probe, ws: WsProbe, url: str, sync_playwright: Any
) -> dict[str, Any]:
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = launch(pw)
        try:
            pages = []
            for i in range(BROWSERS):
                vid = probe.vehicle if i == BROWSERS - 1 else st.vehicle
                ctx = browser.new_context(viewport={"width": 1366, "height": 768})
                page = ctx.new_page()
                page.on("pageerror", lambda e: errors.append(str(e)))
                page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
                page.goto(f"{url}/?vehicle={vid}", wait_until="commit")  # load in parallel
                pages.append(page)
            for page in pages:
                page.wait_for_selector("#boat", state="attached", timeout=30_000)
            log.info(
                "%d pages live (%d on %s, 1 on probe %s); warm-up %.0f s",
                BROWSERS,
                BROWSERS - 1,
                st.vehicle,
                probe.vehicle,
                WARMUP_S,
            )
            time.sleep(WARMUP_S)
            offset_ms, rtt_ms = page_clock_offset(pages[-1])

            pids = watch.pids()
            webui_pid = pids.get("webui", 0)
            if cpu_s(webui_pid) is None:
                raise BenchError(f"no webui process (pid {webui_pid} from health/webui)")
            bpids = browser_pids()
            # window start
            w0 = time.time()
            h0 = watch.latest("webui")
            cpu0 = {n: cpu_s(p) for n, p in pids.items() if p}
            b0 = {p: cpu_s(p) for p in bpids}
            me0 = time.process_time()
            m0 = machine_busy_s()
            t0 = time.monotonic()
            log.info("window of %.0f s (webui pid %d)", WINDOW_S, webui_pid)
            time.sleep(WINDOW_S)
            # window end
            t1 = time.monotonic()
            w1 = time.time()
            cpu1 = {n: cpu_s(p) for n, p in pids.items() if p}
            b1 = {p: cpu_s(p) for p in bpids}
            me1 = time.process_time()
            m1 = machine_busy_s()
            wall = t1 - t0
            h1 = watch.fresh("webui", w1, 3.0) or watch.latest("webui")
            phase = watch.phase
            time.sleep(1.0)  # renders of the window's last probes
            got = [renders(p) for p in pages]
            if SHOTS:
                screenshots(pages[0], Path(SHOTS))
        finally:
            browser.close()

    c0, c1 = cpu0.get("webui"), cpu1.get("webui")
    if c0 is None or c1 is None:
        raise BenchError(f"the webui (pid {webui_pid}) went away during the window; {watch.said()}")
    cpu_fraction = (c1 - c0) / wall
    fractions = {
        n: round((cpu1[n] - v) / wall, 3)  # type: ignore[operator]
        for n, v in cpu0.items()
        if v is not None and cpu1.get(n) is not None
    }
    fractions["browser"] = round(
        sum(b1[p] - v for p, v in b0.items() if v is not None and b1.get(p) is not None) / wall, 3
    )
    fractions["bench"] = round((me1 - me0) / wall, 3)

    # latency: each probe published in the window, its first render on the probe page
    first: dict[float, float] = {}
    for r in got[-1]:
        first.setdefault(float(r["stamp"]), float(r["t_ms"]))
    sent = [(q, s) for q, s in probe.sent if w0 <= s <= w1]
    lat = [first[s] - s * 1000.0 for _, s in sent if s in first]
    if not lat:
        raise BenchError(
            f"no probe rendered on the probe page ({len(sent)} published in the window, "
            f"{len(got[-1])} renders; page errors {errors[:3]})"
        )
    ws_lat = [(ws.got[s] - s) * 1000.0 for _, s in sent if s in ws.got]
    rates = [sum(1 for r in g if w0 * 1000 <= r["t_ms"] <= w1 * 1000) / wall for g in got[:-1]]
    if min(rates) <= 0:
        raise BenchError(f"a mission page rendered no pose in the window: {rates}")

    pushes_per_s = None
    if h0 is not None and h1 is not None and h1.stamp > h0.stamp:
        pushes_per_s = (h1.counters.get("pushes", 0) - h0.counters.get("pushes", 0)) / (
            h1.stamp - h0.stamp
        )
    cam_hz = None
    key = "camera/left.received"
    if h0 is not None and h1 is not None and h1.stamp > h0.stamp and key in h1.counters:
        cam_hz = (h1.counters[key] - h0.counters.get(key, 0)) / (h1.stamp - h0.stamp)
    p50 = percentile(lat, 50)
    return {
        "bus_to_browser_ms_p50": round(p50, 1),
        "bus_to_browser_ms_p95": round(percentile(lat, 95), 1),
        "bus_to_browser_ms_max": round(max(lat), 1),
        "bus_to_browser_ms_min": round(min(lat), 1),
        "samples": len(lat),
        "probes_published": len(sent),
        "probes_missed": len(sent) - len(lat),
        "probe_hz": PROBE_HZ,
        "bus_to_ws_ms_p50": round(percentile(ws_lat, 50), 1) if ws_lat else None,
        "bus_to_ws_ms_p95": round(percentile(ws_lat, 95), 1) if ws_lat else None,
        "bus_to_ws_samples": len(ws_lat),
        "ws_probe_error": ws.error or None,
        "page_clock_offset_ms": round(offset_ms, 2),
        "page_clock_rtt_ms": round(rtt_ms, 2),
        "cpu_fraction": round(cpu_fraction, 4),
        "browsers": BROWSERS,
        "window_s": round(wall, 2),
        "webui_pushes": int(h1.counters.get("pushes", 0)) if h1 else None,
        "webui_pushes_per_s": round(pushes_per_s, 2) if pushes_per_s is not None else None,
        "webui_clients": int(h1.counters.get("clients", 0)) if h1 else None,
        "mission_pages_pose_renders_per_s": round(sum(rates) / len(rates), 2),
        "mission_pages_pose_renders_per_s_min": round(min(rates), 2),
        "camera": CAMERA,
        "camera_left_hz_at_webui": round(cam_hz, 2) if cam_hz is not None else None,
        "services": list(SERVICES),
        "scenario": SCENARIO,
        "time_scale": TIME_SCALE,
        "mission_phase": phase,
        "cpu_fractions": fractions,
        "machine_busy_cores": round((m1 - m0) / wall, 2),
        "cpu_count": os.cpu_count(),
        "page_errors": errors[:10],
        "targets": dict(TARGETS),
        "ok": {
            "bus_to_browser_ms_p50": p50 < TARGETS["bus_to_browser_ms_p50"],
            "cpu_fraction": cpu_fraction < TARGETS["cpu_fraction"],
        },
    }


def screenshots(page: Any, folder: Path) -> None:
    """The dashboard of the running mission, as a laptop and as a phone see it
    (``ASV_BENCH_SCREENSHOTS=docs/img`` refreshes the documentation's pictures)."""
    folder.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(folder / "webui-mission.png"))
    page.set_viewport_size({"width": 390, "height": 844})
    page.wait_for_timeout(1500)  # the map re-lays out (a picture, not a measurement)
    page.screenshot(path=str(folder / "webui-mission-phone.png"), full_page=True)
    log.info("screenshots in %s", folder)


def main() -> int:
    logging.basicConfig(
        level=logging.INFO,
        stream=sys.stderr,
        format="%(name)s: [%(relativeCreated)6.0f ms] %(message)s",
    )
    t_begin = time.perf_counter()
    load1 = os.getloadavg()[0]
    try:
        with tempfile.TemporaryDirectory(prefix="bench-webui-") as d:
            result = run(Path(d), t_begin)
    except BenchError as e:
        print(f"bench/webui.py: {e}", file=sys.stderr)
        return 1
    result["loadavg_1min"] = round(load1, 2)
    result["wall_s"] = round(time.perf_counter() - t_begin, 1)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
