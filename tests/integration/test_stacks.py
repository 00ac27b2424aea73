"""The bundled stack files (local, sim, and the real boat's atom and jetson): they load, name
processes `asv run` knows and files that exist, and listen only where they say."""

from __future__ import annotations

import ipaddress
from pathlib import Path

import pytest
from support.helpers import ROOT, free_port, wait_or_fail

from asv_cli import available
from common.bus import Bus, BusConfig
from common.config import ConfigError
from common.messages import Health
from common.supervisor import (
    RunningStack,
    Stack,
    StackSection,
    Supervisor,
    load_stack,
    router_listen,
    tcp_address,
    wait_listening,
)

STACKS = ROOT / "common/stacks"
BUNDLED = sorted(p.stem for p in STACKS.glob("*.toml"))
WILDCARDS = ("0.0.0.0", "::", "[::]", "*")


def test_the_real_boat_stacks_are_bundled() -> None:
    assert {"local", "sim", "atom", "jetson"} <= set(BUNDLED)


def arg_value(args: list[str], flag: str) -> str | None:
    return args[args.index(flag) + 1] if flag in args else None


@pytest.mark.parametrize("name", BUNDLED)
def test_bundled_stack_loads_and_names_real_processes(name: str) -> None:
    st = load_stack(STACKS / f"{name}.toml")
    known = set(available())
    for p in st.process:
        assert p.run, f"{name}: {p.name} runs a cmd, not `asv run`"
        assert p.run in known, f"{name}: `asv run {p.run}` is unknown (known: {sorted(known)})"
        if p.config:
            assert (st.base / p.config).is_file()
        for a in p.args:  # every path-looking argument outside /dev names a file
            if a.endswith((".toml", ".json", ".mbtiles")):
                assert (st.base / a).is_file(), f"{name}: {p.name} names missing {a}"


@pytest.mark.parametrize("name", BUNDLED)
def test_nothing_listens_on_a_wildcard_address(name: str) -> None:
    st = load_stack(STACKS / f"{name}.toml")
    endpoints = router_listen(st) if st.stack.start_router else []
    for ep in endpoints:
        addr = tcp_address(ep)
        assert addr is not None, f"{name}: router endpoint {ep} is not tcp/HOST:PORT"
        ipaddress.ip_address(addr[0])  # a literal address, not a name
        assert addr[0] not in WILDCARDS, f"{name}: the router listens on {ep}"
    for p in st.process:
        for a in p.args:
            assert "0.0.0.0" not in a and "[::]" not in a, f"{name}: {p.name} {a}"
        if p.run == "webui":  # the dashboard's default is loopback; an explicit one is named
            listen = arg_value(p.args, "--listen")
            if listen is not None:
                host = listen.rpartition(":")[0]
                assert ipaddress.ip_address(host.strip("[]")).is_private, listen


def test_atom_stack_routes_the_boat() -> None:
    st = load_stack(STACKS / "atom.toml")
    s = st.stack
    assert s.start_router and s.description == "heron" and s.time_scale == 1.0
    hosts = [tcp_address(ep)[0] for ep in router_listen(st)]  # type: ignore[index]
    assert hosts[0] == "127.0.0.1" and s.router == router_listen(st)[0]
    assert len(hosts) == 3 and all(ipaddress.ip_address(h).is_private for h in hosts)
    runs = {p.run for p in st.process}
    assert runs == {
        "vehicle",
        "sonar",
        "mapper",
        "planner",
        "controller",
        "executor",
        "webui",
        "recorder",
    }
    by = {p.run: p for p in st.process}
    assert arg_value(by["vehicle"].args, "--url")
    assert arg_value(by["sonar"].args, "--ping360") and arg_value(by["sonar"].args, "--ping1d")
    webui = arg_value(by["webui"].args, "--listen")
    assert webui is not None and webui.rpartition(":")[0] in hosts  # the Wi-Fi address
    # The router gets one --listen per endpoint.
    (router,) = [c for c in Supervisor(st).children if c.spec.name == "router"]
    assert [router.argv[i + 1] for i, a in enumerate(router.argv) if a == "--listen"] == s.listen


def test_atom_device_urls_parse() -> None:
    """The device URLs the atom stack gives are ones the services accept."""
    from services.sonar.device import parse_url as sonar_url
    from services.vehicle.link import parse_url as mavlink_url

    by = {p.run: p for p in load_stack(STACKS / "atom.toml").process}
    mavlink_url(arg_value(by["vehicle"].args, "--url") or "")
    sonar_url(arg_value(by["sonar"].args, "--ping360") or "")
    sonar_url(arg_value(by["sonar"].args, "--ping1d") or "")


def test_jetson_stack_connects_to_the_atom() -> None:
    st = load_stack(STACKS / "jetson.toml")
    atom = load_stack(STACKS / "atom.toml")
    assert not st.stack.start_router and st.stack.description == "heron"
    assert st.stack.router in router_listen(atom) and not st.stack.router.startswith("tcp/127.")
    assert [p.run for p in st.process] == ["camera", "perception"]
    by = {p.run: p for p in st.process}
    assert arg_value(by["perception"].args, "--backend") == "onnx"
    assert all(p.host == "jetson" and p.restart == "always" for p in st.process)


def test_listen_must_include_the_router(tmp_path: Path) -> None:
    p = tmp_path / "s.toml"
    p.write_text('[stack]\nrouter = "tcp/127.0.0.1:1"\nlisten = ["tcp/127.0.0.1:2"]\n')
    with pytest.raises(ConfigError, match="listen"):
        load_stack(p)


def test_router_listens_on_every_endpoint_of_the_stack(vehicle: str) -> None:
    """stack.listen: the started router accepts clients on each endpoint."""
    eps = [f"tcp/127.0.0.1:{free_port()}" for _ in range(2)]
    stack = Stack(stack=StackSection(vehicle=vehicle, router=eps[0], listen=eps))
    with RunningStack(stack):
        assert all(wait_listening(ep, 20) for ep in eps)
        bus = Bus(BusConfig(mode="client", connect=[eps[1]], vehicle=vehicle))
        try:
            bus.require_connected(20)
            beats: list[Health] = []
            bus.subscribe("health/router", beats.append)
            wait_or_fail(lambda: beats, 20, "health/router through the second endpoint")
        finally:
            bus.close()
