"""`asv up`: children restarted after SIGKILL with their heartbeat back; Ctrl-C stops all."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from support.helpers import ROOT, child_env, free_port, wait_for

from common.bus import Bus, BusConfig
from common.config import ConfigError
from common.messages import Health
from common.supervisor import (
    ProcessSpec,
    Stack,
    StackRunningError,
    StackSection,
    Supervisor,
    die_with_parent,
    load_stack,
    router_taken,
)


def write_stack(
    tmp_path: Path, vehicle: str, port: int, extra: str = "", stack_extra: str = ""
) -> Path:
    p = tmp_path / "stack.toml"
    p.write_text(f"""
[stack]
vehicle = "{vehicle}"
router = "tcp/127.0.0.1:{port}"
backoff_s = 0.2
stable_s = 2.0
{stack_extra}

[env]
ASV_TEST_MARK = "1"

[[process]]
name = "ticker"
cmd = ["{sys.executable}", "{ROOT / "tests/support/ticker.py"}"]
{extra}
""")
    return p


def start_up(stack: Path, stderr: int = subprocess.DEVNULL) -> subprocess.Popen:
    """`asv up --stack STACK` as a child process."""
    return subprocess.Popen(
        [sys.executable, "-m", "asv_cli", "up", "--stack", str(stack)],
        env=child_env(),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        text=True,
        preexec_fn=die_with_parent,
    )


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still "exists"; check its state.
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_restart_after_sigkill_and_ctrl_c_stops_all(tmp_path: Path, vehicle: str) -> None:
    port = free_port()
    sup = start_up(write_stack(tmp_path, vehicle, port), stderr=subprocess.PIPE)
    bus = None
    try:
        # Started before or after the router: the bus waits for it either way.
        bus = Bus(BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"], vehicle=vehicle))
        bus.require_connected(20)
        beats: list[Health] = []
        routers: list[Health] = []
        bus.subscribe("health/ticker", beats.append)
        bus.subscribe("health/router", routers.append)
        assert wait_for(lambda: beats and routers, timeout=15), "no heartbeats from the stack"
        pid1 = beats[-1].counters["pid"]
        router_pid = routers[-1].counters["pid"]
        assert alive(pid1)
        os.kill(pid1, signal.SIGKILL)
        assert wait_for(lambda: beats[-1].counters["pid"] != pid1, timeout=15), (
            "heartbeat did not return after SIGKILL"
        )
        pid2 = beats[-1].counters["pid"]
        assert alive(pid2) and not alive(pid1)
        n = len(beats)
        assert wait_for(lambda: len(beats) >= n + 2, timeout=5)  # it keeps beating
        sup.send_signal(signal.SIGINT)
        rc = sup.wait(timeout=20)
        assert rc == 0
        assert wait_for(lambda: not alive(pid2) and not alive(router_pid), timeout=5)
    finally:
        if bus is not None:
            bus.close()
        if sup.poll() is None:
            sup.kill()
            sup.wait()
    err = sup.stderr.read() if sup.stderr else ""
    assert "[ticker]" in err and "restarting" in err


def test_a_killed_supervisor_leaves_no_orphans(tmp_path: Path, vehicle: str) -> None:
    """SIGKILL of `asv up` itself: its children (router, ticker) get SIGTERM from the
    kernel (PR_SET_PDEATHSIG) and go."""
    port = free_port()
    sup = start_up(write_stack(tmp_path, vehicle, port))
    bus = Bus(BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"], vehicle=vehicle))
    try:
        bus.require_connected(20)
        pids: dict[str, int] = {}
        bus.subscribe("health/*", lambda t, h: pids.__setitem__(t, h.counters["pid"]))
        assert wait_for(lambda: {"health/ticker", "health/router"} <= set(pids), timeout=20)
        sup.kill()
        sup.wait()
        # Gone within 2 s (issue 22; 0.04 s measured: SIGTERM from the kernel at once).
        assert wait_for(lambda: not any(alive(p) for p in pids.values()), timeout=2.0), (
            f"orphans left 2 s after: {[n for n, p in pids.items() if alive(p)]}"
        )
    finally:
        bus.close()
        if sup.poll() is None:
            sup.kill()
            sup.wait()


def test_backoff_grows_for_a_crash_loop(tmp_path: Path) -> None:
    """A child that dies at once is restarted with doubling delays, capped."""
    stack = Stack(
        stack=StackSection(start_router=False, backoff_s=0.1, backoff_max_s=0.4, stable_s=5.0),
        process=[ProcessSpec(name="dies", cmd=[sys.executable, "-c", "raise SystemExit(3)"])],
    )
    sup = Supervisor(stack)
    sup.start()
    starts: list[float] = []
    c = sup.child("dies")
    t_end = time.monotonic() + 3.0
    last = c.restarts
    starts.append(time.monotonic())
    try:
        while time.monotonic() < t_end:
            sup.poll()
            if c.restarts != last:
                last = c.restarts
                starts.append(time.monotonic())
            time.sleep(0.01)
    finally:
        sup.stop()
    gaps = [b - a for a, b in zip(starts, starts[1:], strict=False)]
    assert len(gaps) >= 4, gaps
    assert gaps[0] < gaps[2]  # 0.1 → 0.4
    assert max(gaps) < 0.4 + 0.4  # capped at backoff_max_s (+ process start time)


def test_kill_holds_the_child_down_then_restarts_it(tmp_path: Path) -> None:
    """Supervisor.kill: SIGKILL now, no restart before down_s, then the usual restart."""
    stack = Stack(
        stack=StackSection(start_router=False, backoff_s=0.05, stable_s=5.0),
        process=[
            ProcessSpec(name="sleeper", cmd=[sys.executable, "-c", "import time; time.sleep(600)"])
        ],
    )
    sup = Supervisor(stack)
    sup.start()
    c = sup.child("sleeper")
    try:
        with pytest.raises(ValueError, match="no process 'nope'"):
            sup.kill("nope")
        with pytest.raises(ValueError, match="down_s"):
            sup.kill("sleeper", down_s=-1.0)
        old = c.pid
        t0 = time.monotonic()
        assert sup.kill("sleeper", down_s=1.5) == old
        assert wait_for(lambda: (sup.poll(), c.pid != old)[1], timeout=10, step=0.01)
        down = time.monotonic() - t0
    finally:
        sup.stop()
    assert down >= 1.5, down  # held down, not restarted after the 0.05 s backoff
    assert c.restarts == 1


def test_restart_never_and_on_failure(tmp_path: Path) -> None:
    stack = Stack(
        stack=StackSection(start_router=False, backoff_s=0.05),
        process=[
            ProcessSpec(name="ok", cmd=[sys.executable, "-c", "pass"], restart="on-failure"),
            ProcessSpec(
                name="bad", cmd=[sys.executable, "-c", "raise SystemExit(1)"], restart="never"
            ),
        ],
    )
    sup = Supervisor(stack)
    sup.start()
    try:
        assert wait_for(lambda: (sup.poll(), all(c.done for c in sup.children))[1], timeout=5)
    finally:
        sup.stop()
    assert all(c.restarts == 0 for c in sup.children)


def test_children_get_epoch_scale_and_vehicle(tmp_path: Path) -> None:
    out = tmp_path / "env.txt"
    code = (
        f"import os;open({str(out)!r},'w').write(' '.join(os.environ[k] for k in "
        "('ASV_EPOCH','ASV_TIME_SCALE','ASV_VEHICLE','ASV_ZENOH_CONNECT','MARK')))"
    )
    stack = Stack(
        stack=StackSection(start_router=False, time_scale=4.0, vehicle="v9"),
        env={"MARK": "m"},
        process=[ProcessSpec(name="envdump", cmd=[sys.executable, "-c", code], restart="never")],
    )
    sup = Supervisor(stack, epoch=1234.5)
    sup.start()
    try:
        assert wait_for(lambda: out.exists() and out.read_text(), timeout=5)
    finally:
        sup.stop()
    epoch, scale, veh, connect, mark = out.read_text().split()
    assert float(epoch) == 1234.5 and float(scale) == 4.0 and veh == "v9" and mark == "m"
    assert connect == "tcp/127.0.0.1:7447"


def test_host_filter(tmp_path: Path) -> None:
    stack = Stack(
        stack=StackSection(start_router=False),
        process=[
            ProcessSpec(name="a", cmd=["true"], host="atom"),
            ProcessSpec(name="j", cmd=["true"], host="jetson"),
            ProcessSpec(name="any", cmd=["true"]),
        ],
    )
    assert [c.spec.name for c in Supervisor(stack, host="jetson").children] == ["j", "any"]
    assert len(Supervisor(stack).children) == 3


@pytest.mark.parametrize(
    "body, needle",
    [
        ('[[process]]\nname = "x"\n', "exactly one of run or cmd"),
        ('[[process]]\nname = "x"\nrun = "planner"\ncmd = ["true"]\n', "exactly one of run or cmd"),
        ('[[process]]\nname = "x"\nrun = "planner"\nrestart = "sometimes"\n', "restart"),
        ('[[process]]\nname = "x"\nrun = "a"\n[[process]]\nname = "x"\nrun = "b"\n', "duplicate"),
        ('[stack]\nrouterr = "tcp/127.0.0.1:1"\n', "routerr"),
        ("[stack]\ntime_scale = -1.0\n", "time_scale"),
        ('[[process]]\nname = "x"\nrun = "planner"\nconfig = "missing.toml"\n', "missing.toml"),
        ("[stack\n", "not valid TOML"),
    ],
)
def test_bad_stack_files_are_refused(tmp_path: Path, body: str, needle: str) -> None:
    p = tmp_path / "s.toml"
    p.write_text(body)
    with pytest.raises(ConfigError, match=needle.replace("[", r"\[")):
        load_stack(p)


def test_bundled_stack_loads() -> None:
    st = load_stack(ROOT / "common/stacks/local.toml")
    assert st.stack.router.startswith("tcp/127.0.0.1:")


def test_bundled_sim_stack_runs_the_simulator() -> None:
    from asv_cli import entry_point

    st = load_stack(ROOT / "common/stacks/sim.toml")
    assert st.stack.router.startswith("tcp/127.0.0.1:")
    (sim,) = [p for p in st.process if p.name == "sim"]
    assert sim.run == "sim" and entry_point("sim") is not None


def test_tcp_address_and_wait_listening() -> None:
    import socket

    from common.supervisor import tcp_address, wait_listening

    assert tcp_address("tcp/127.0.0.1:7447") == ("127.0.0.1", 7447)
    assert tcp_address("tcp/[::1]:7447") == ("::1", 7447)
    assert tcp_address("udp/127.0.0.1:7447") is None and tcp_address("tcp/x") is None
    port = free_port()
    assert not wait_listening(f"tcp/127.0.0.1:{port}", 0.2)
    assert not wait_listening(f"tcp/127.0.0.1:{port}", 30, alive=lambda: False)
    with socket.socket() as s:
        s.bind(("127.0.0.1", port))
        s.listen()
        assert wait_listening(f"tcp/127.0.0.1:{port}", 5)


def up_once(stack: Path, *flags: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    """`asv up --stack STACK FLAGS` to its end."""
    return subprocess.run(
        [sys.executable, "-m", "asv_cli", "up", "--stack", str(stack), *flags],
        env=child_env(),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def ticker_pids(port: int, vehicle: str) -> tuple[Bus, list[int]]:
    """A client on the stack's router and the pids the ticker's health names, as they come."""
    bus = Bus(BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"], vehicle=vehicle))
    bus.require_connected(20)
    pids: list[int] = []
    bus.subscribe("health/ticker", lambda h: pids.append(h.counters["pid"]), msg_type=Health)
    return bus, pids


def test_a_second_supervisor_of_a_running_stack_is_refused(tmp_path: Path, vehicle: str) -> None:
    port = free_port()
    stack = write_stack(tmp_path, vehicle, port)
    first = start_up(stack)
    bus, pids = ticker_pids(port, vehicle)
    try:
        assert wait_for(lambda: pids, timeout=20), "no heartbeat from the first stack"
        second = up_once(stack, "--duration", "5")
        assert second.returncode == 1, second.stderr[-2000:]
        assert "already running" in second.stderr and f"pid {first.pid}" in second.stderr
        # Another vehicle id on the same router address: refused too, for the address.
        (tmp_path / "b").mkdir()
        third = up_once(write_stack(tmp_path / "b", "x" + vehicle, port), "--duration", "5")
        assert third.returncode == 1 and "already listens on" in third.stderr, third.stderr
        n = len(pids)
        assert wait_for(lambda: len(pids) >= n + 2, timeout=10)  # the first one goes on
        assert first.poll() is None and len(set(pids)) == 1  # its ticker never restarted
    finally:
        bus.close()
        first.send_signal(signal.SIGINT)
        first.wait(timeout=30)


def test_a_child_that_can_never_start_is_given_up_and_up_exits_1(
    tmp_path: Path, vehicle: str
) -> None:
    port = free_port()
    ghost = '\n[[process]]\nname = "ghost"\ncmd = ["/nonexistent/asv-ghost"]\n'
    r = up_once(write_stack(tmp_path, vehicle, port, extra=ghost), "--duration", "60")
    assert r.returncode == 1, r.stderr[-2000:]
    assert "ghost given up: cannot start '/nonexistent/asv-ghost'" in r.stderr
    assert "Traceback" not in r.stderr
    assert not router_taken(f"tcp/127.0.0.1:{port}")  # the router stopped with the rest


def test_refused_config_and_crash_loops_are_given_up(vehicle: str) -> None:
    stack = Stack(
        stack=StackSection(
            vehicle=vehicle, start_router=False, backoff_s=0.05, max_quick_failures=3
        ),
        process=[
            ProcessSpec(name="refuses", cmd=[sys.executable, "-c", "raise SystemExit(2)"]),
            ProcessSpec(name="crashes", cmd=[sys.executable, "-c", "raise SystemExit(3)"]),
        ],
    )
    sup = Supervisor(stack)
    sup.start()
    try:
        assert wait_for(lambda: (sup.poll(), len(sup.failed) == 2)[1], timeout=30, step=0.02)
        with pytest.raises(StackRunningError, match="already running"):
            Supervisor(stack).start()  # the first still holds the vehicle's lock
    finally:
        sup.stop()
    refuses, crashes = sup.child("refuses"), sup.child("crashes")
    assert "exited 2" in refuses.failed and refuses.restarts == 0  # never retried
    assert "3 times in a row" in crashes.failed and crashes.restarts == 2
    again = Supervisor(stack)  # the lock went with the first: a new one may start
    again.start()
    again.stop()


def test_a_hung_service_is_killed_and_restarted_by_the_watchdog(
    tmp_path: Path, vehicle: str
) -> None:
    port = free_port()
    up = start_up(write_stack(tmp_path, vehicle, port, stack_extra="watchdog_s = 3.0"))
    bus, pids = ticker_pids(port, vehicle)
    try:
        assert wait_for(lambda: pids, timeout=20), "no heartbeat"
        hung = pids[-1]
        os.kill(hung, signal.SIGSTOP)  # alive, silent: only a watchdog can tell
        assert wait_for(lambda: pids[-1] != hung, timeout=60), "the hung ticker was not restarted"
        assert wait_for(lambda: not alive(hung), timeout=10)
    finally:
        bus.close()
        up.send_signal(signal.SIGINT)
        up.wait(timeout=30)


def test_a_router_outage_makes_the_watchdog_restart_nobody(tmp_path: Path, vehicle: str) -> None:
    port = free_port()
    up = start_up(write_stack(tmp_path, vehicle, port, stack_extra="watchdog_s = 2.0"))
    bus, pids = ticker_pids(port, vehicle)
    routers: list[int] = []
    bus.subscribe("health/router", lambda h: routers.append(h.counters["pid"]), msg_type=Health)
    try:
        assert wait_for(lambda: pids and routers, timeout=20), "no heartbeats"
        ticker, router = pids[-1], routers[-1]
        os.kill(router, signal.SIGSTOP)  # nobody heard for 3x the watchdog's time
        time.sleep(6.0)  # the outage itself (not a synchronisation)
        os.kill(router, signal.SIGCONT)
        n = len(pids)
        assert wait_for(lambda: len(pids) >= n + 2, timeout=20), "no heartbeat after the outage"
        assert set(pids[n:]) == {ticker}  # the same ticker: not killed for the router's silence
    finally:
        bus.close()
        up.send_signal(signal.SIGINT)
        up.wait(timeout=30)
