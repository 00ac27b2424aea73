"""The dashboard in a real browser: Debian's chromium driven by Playwright (never a
downloaded browser build), against a real router, a real ``asv run webui`` process and a
real ``asv run executor`` process, the test publishing the boat's odometry on the bus.

* the page loads with every non-loopback request refused (and none attempted) and no
  script error;
* the boat marker moves as ``nav/odom`` is published;
* a stochastic edge turns red when ``executor/state`` reports U (a second boat whose
  executor the test plays, found by the page from its health);
* pause from the page with the operator token pauses the real executor (its state says
  so), abort without the token shows the refusal and changes nothing, abort with it
  changes the executor's phase (``returning``: home over known-open edges).

Screenshots go to ``$ASV_SCREENSHOT_DIR`` (docs/img when refreshing the documentation's
pictures) or the test's temporary folder.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import pytest
from support.executor_policies import tiny, write_policy
from support.helpers import (
    ROOT,
    child_env,
    free_port,
    start_router,
    stop_process,
    wait_or_fail,
    wait_port,
)

from common.bus import Bus, BusConfig
from common.messages import (
    ExecutorCommand,
    ExecutorEvent,
    ExecutorState,
    Health,
    MissionOrigin,
    Odom,
)
from mission.policy import Policy
from tools.browser import CHROMIUM, launch

playwright_api = pytest.importorskip("playwright.sync_api")
pytestmark = [
    pytest.mark.skipif(
        not CHROMIUM.exists(), reason="Debian chromium missing (make test installs it with apt)"
    ),
    pytest.mark.timeout(240),
]
SHOTS = (
    Path(os.environ.get("ASV_SCREENSHOT_DIR", "")) if os.environ.get("ASV_SCREENSHOT_DIR") else None
)
LOOPBACK = {"127.0.0.1", "localhost", "::1", "[::1]"}


class Stack:
    """Router, executor and webui processes on free loopback ports, and a test bus."""

    def __init__(self, tmp: Path) -> None:
        self.vehicle = "w" + uuid.uuid4().hex[:8]
        self.other = self.vehicle + "b"
        port = free_port()
        self.router_ep = f"tcp/127.0.0.1:{port}"
        self.policy_path = write_policy(tmp / "lake.policy.json", tiny())
        self.policy = Policy.load(self.policy_path)
        self.web_port = free_port()
        self.url = f"http://127.0.0.1:{self.web_port}"
        self.procs: list[subprocess.Popen] = []
        self.logs: list[Path] = []
        self.router = start_router(self.router_ep, self.vehicle)
        wait_port(port)
        common = ["--vehicle", self.vehicle, "--connect", self.router_ep]
        self._spawn(
            tmp,
            "executor",
            ["--policy", str(self.policy_path), "--state-dir", str(tmp / "executor"), *common],
        )
        self.web_state = tmp / "webui"
        self._spawn(
            tmp,
            "webui",
            [
                "--listen",
                f"127.0.0.1:{self.web_port}",
                "--policy",
                str(self.policy_path),
                "--state-dir",
                str(self.web_state),
                *common,
            ],
        )
        self.bus = Bus(BusConfig(connect=[self.router_ep], vehicle=self.vehicle))
        self.bus.require_connected(20.0)
        self.states: list[ExecutorState] = []
        self._got_state = threading.Condition()
        self.bus.subscribe("executor/state", self._on_state)
        wait_port(self.web_port, timeout=60.0)
        self.token = (self.web_state / "operator-token").read_text().strip()

    def _spawn(self, tmp: Path, name: str, args: list[str]) -> None:
        log = tmp / f"{name}.log"
        self.logs.append(log)
        self.procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "asv_cli", "run", name, *args],
                env=child_env(),
                stdout=log.open("w"),
                stderr=subprocess.STDOUT,
                cwd=ROOT,
            )
        )

    def _on_state(self, msg: ExecutorState) -> None:
        with self._got_state:
            self.states.append(msg)
            self._got_state.notify_all()

    def wait_state(self, pred: Any, what: str, timeout: float = 30.0) -> ExecutorState:
        """The first executor/state from now on for which ``pred`` holds."""
        with self._got_state:
            start = len(self.states)
            ok = self._got_state.wait_for(
                lambda: any(pred(s) for s in self.states[start:]), timeout=timeout
            )
            assert ok, f"the executor never reported {what}; last: {self.states[-1:]}"
            return next(s for s in self.states[start:] if pred(s))

    def publish_other(self, topic: str, msg: Any) -> None:
        """Publish as the second boat (its own vehicle id on the same router)."""
        self.other_bus.publish(topic, msg)

    def close(self) -> None:
        self.bus.close()
        if hasattr(self, "other_bus"):
            self.other_bus.close()
        for p in self.procs:
            stop_process(p)
        stop_process(self.router)


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    st = Stack(tmp_path_factory.mktemp("webui-browser"))
    try:
        yield st
    except BaseException:
        raise
    finally:
        st.close()
        if os.environ.get("ASV_KEEP_LOGS"):
            for log in st.logs:
                shutil.copy(log, Path(os.environ["ASV_KEEP_LOGS"]) / log.name)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with playwright_api.sync_playwright() as pw:
        b = launch(pw)
        yield b
        b.close()


class Page:
    """A page with every request outside loopback refused and recorded, script errors
    recorded."""

    def __init__(self, browser: Any, url: str, viewport: dict[str, int] | None = None) -> None:
        self.ctx = browser.new_context(viewport=viewport or {"width": 1366, "height": 768})
        self.page = self.ctx.new_page()
        self.foreign: list[str] = []
        self.errors: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.route("**/*", self._route)
        self.page.on("dialog", lambda d: d.accept())
        self.page.goto(url)

    def _route(self, route: Any) -> None:
        host = urlparse(route.request.url).hostname or ""
        if route.request.url.startswith(("data:", "blob:")) or host in LOOPBACK:
            route.continue_()
        else:
            self.foreign.append(route.request.url)
            route.abort("internetdisconnected")

    def shot(self, name: str, tmp: Path) -> Path:
        folder = SHOTS or tmp
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / name
        self.page.screenshot(path=str(path))
        return path

    def close(self) -> None:
        self.ctx.close()


def odom(x: float, y: float, yaw: float = 0.3) -> Odom:
    return Odom(lat=0.0, lon=0.0, x=x, y=y, yaw=yaw, v=0.8, omega=0.0, fix_ok=True, hdop=0.8)


def on_map(page: Any) -> tuple[float, float]:
    """The boat marker's place (px) relative to the map's corner: the page's layout may
    shift as panels fill (a health table growing moved the map 130 px down in one run)."""
    boat, map_ = page.locator("#boat").bounding_box(), page.locator("#map").bounding_box()
    assert boat is not None and map_ is not None
    return boat["x"] - map_["x"], boat["y"] - map_["y"]


def test_page_loads_with_only_loopback_and_the_boat_marker_follows_odom(
    stack: Stack, browser: Any, tmp_path: Path
) -> None:
    p = Page(browser, f"{stack.url}/?vehicle={stack.vehicle}")
    try:
        page = p.page
        page.wait_for_selector("#action")
        stack.bus.publish("nav/odom", odom(10.0, 5.0))
        page.wait_for_selector('#boat[data-x="10.0"], #boat[data-x="10"]', timeout=20_000)
        box0 = on_map(page)
        stack.bus.publish("nav/odom", odom(60.0, 5.0))
        page.wait_for_selector('#boat[data-x="60.0"], #boat[data-x="60"]', timeout=20_000)
        box1 = on_map(page)
        assert box1[0] > box0[0] + 5  # 50 m east is to the right on a north-up map
        assert abs(box1[1] - box0[1]) < 3
        # the policy's edges are drawn, the health table lists the real services
        page.wait_for_selector("path.edge-stoch.edge-0", state="attached")
        page.wait_for_selector('[data-service="executor"]', timeout=20_000)
        p.shot("webui-dashboard.png", tmp_path)
        assert p.foreign == [], f"the page asked for non-loopback addresses: {p.foreign}"
        assert p.errors == [], f"script errors: {p.errors}"
    finally:
        p.close()


def test_an_edge_turns_red_when_the_executor_reports_it_untraversable(
    stack: Stack, browser: Any, tmp_path: Path
) -> None:
    stack.other_bus = Bus(BusConfig(connect=[stack.router_ep], vehicle=stack.other))
    stack.other_bus.require_connected(20.0)
    ob = stack.other_bus
    origin = stack.policy.graph.origin or {"lat0": 43.0, "lon0": -79.0}
    n_edges = len(stack.policy.graph.stochastic_edges)

    def state(edges: list[str]) -> ExecutorState:
        return ExecutorState(
            policy_node=str(stack.policy.root), phase="attempting", visited=[], edges=edges,
            timer_left_s=41.0, last_event="attempting",
        )  # fmt: skip

    ob.publish(
        "health/executor", Health(status="ok", message="", loop_hz=5.0, counters={}, latency_ms=0.0)
    )
    ob.publish(
        "mission/origin",
        MissionOrigin(lat0=float(origin["lat0"]), lon0=float(origin["lon0"]), alt0=0.0),
    )
    ob.publish(
        "executor/events",
        ExecutorEvent(kind="load", text="loaded", data={"path": str(stack.policy_path)}),
    )
    ob.publish("executor/state", state(["A"] * n_edges))
    p = Page(browser, f"{stack.url}/?vehicle={stack.other}")
    try:
        page = p.page
        edge = page.locator("path.edge-stoch.edge-0")
        edge.wait_for(timeout=20_000, state="attached")
        page.wait_for_selector(
            'path.edge-stoch.edge-0[data-status="A"]', timeout=20_000, state="attached"
        )
        assert edge.get_attribute("stroke") == "#ffc800"
        ob.publish("executor/state", state(["U"] + ["A"] * (n_edges - 1)))
        page.wait_for_selector(
            'path.edge-stoch.edge-0[data-status="U"]', timeout=20_000, state="attached"
        )
        assert edge.get_attribute("stroke") == "#e00000"
        other = page.locator("path.edge-stoch.edge-1")
        assert other.get_attribute("data-status") == "A"
        # the page lists both boats
        ids = page.locator("#vehicle option").evaluate_all("os => os.map(o => o.value)")
        assert {stack.vehicle, stack.other} <= set(ids)
        p.shot("webui-edge-untraversable.png", tmp_path)
        assert p.foreign == [] and p.errors == []
    finally:
        p.close()


def test_pause_with_the_token_pauses_the_real_executor_and_without_it_is_refused(
    stack: Stack, browser: Any, tmp_path: Path
) -> None:
    reply = stack.bus.query("executor/command", ExecutorCommand(op="start"), timeout=10.0)
    assert reply.ok, reply.error
    stack.wait_state(lambda s: s.phase == "moving", "phase moving after start")
    p = Page(browser, f"{stack.url}/?vehicle={stack.vehicle}")
    try:
        page = p.page
        page.wait_for_selector("#cmd-pause")
        # without the token: the refusal is shown, the executor goes on
        page.fill("#token", "")
        page.click("#cmd-pause")
        answer = page.locator("#cmd-answer")
        wait_or_fail(lambda: "refused" in answer.inner_text().lower(), 20.0, "the refusal shown")
        assert "token" in answer.inner_text().lower()
        p.shot("webui-refused.png", tmp_path)
        # with the token: the real executor pauses
        page.fill("#token", stack.token)
        page.click("#cmd-pause")
        st = stack.wait_state(lambda s: s.paused, "paused")
        assert st.phase == "moving"  # DESIGN has no paused phase: pause keeps it
        wait_or_fail(lambda: "ok" in answer.inner_text().lower(), 20.0, "the answer ok")
        wait_or_fail(
            lambda: "paused" in page.locator("#action").inner_text().lower(), 20.0, "paused shown"
        )
        # abort without the token: refused, the phase stays
        page.fill("#token", "not-the-token-at-all")
        page.click("#cmd-abort")
        wait_or_fail(lambda: "refused" in answer.inner_text().lower(), 20.0, "the refusal")
        assert stack.states[-1].phase == "moving"
        # abort with it: the executor's phase changes
        page.fill("#token", stack.token)
        page.click("#cmd-abort")
        st = stack.wait_state(
            lambda s: s.phase != "moving" and "abort" in s.last_event, "a phase after abort"
        )
        assert st.phase in ("returning", "aborted")  # going home, or home already
        wait_or_fail(
            lambda: st.phase in page.locator("#phase").inner_text().lower(), 20.0, "phase shown"
        )
        p.shot("webui-aborted.png", tmp_path)
        assert p.foreign == []
        # the refused commands' 401s are logged by the browser; nothing else may be
        others = [e for e in p.errors if "status of 401" not in e]
        assert others == [] and len(p.errors) == 2, p.errors
    finally:
        p.close()


def test_the_page_fits_a_phone(stack: Stack, browser: Any, tmp_path: Path) -> None:
    p = Page(browser, f"{stack.url}/?vehicle={stack.vehicle}", {"width": 390, "height": 844})
    try:
        page = p.page
        page.wait_for_selector("#action")
        stack.bus.publish("nav/odom", odom(20.0, 10.0))
        page.wait_for_selector("#boat", timeout=20_000)
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= 390, f"the page is {width} px wide on a 390 px phone"
        p.shot("webui-phone.png", tmp_path)
        assert p.errors == []
    finally:
        p.close()
