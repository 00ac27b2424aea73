"""Nobody outside the stack commands the boat (issue 22): a router with Zenoh user/password
authentication and the access control ``common.acl`` derives from the services' declared
ports, as ``asv up`` starts it for a stack with ``auth = true`` (a real router process)."""

from __future__ import annotations

import stat
from pathlib import Path

import pytest
from support.helpers import free_port, wait_for

import asv_cli
from common.acl import DICTIONARY, OPERATOR, access_control, read_password
from common.bus import Bus, BusConfig, BusError
from common.config import ConfigError
from common.messages import Health, Reply, Thrust, VehicleCommand
from common.supervisor import ProcessSpec, RunningStack, Stack, StackSection, credentials_dir

PORTS = {c.name: c.ports() for c in asv_cli.node_classes()}


def test_the_rules_give_each_service_its_own_ports_only() -> None:
    acl = access_control("v", PORTS)
    assert acl["default_permission"] == "deny"
    allowed: dict[tuple[str, str], set[str]] = {}
    by_id = {r["id"]: r for r in acl["rules"]}
    for pol in acl["policies"]:
        for user in pol["subjects"]:
            for rid in pol["rules"]:
                r = by_id[rid]
                if r["flows"] == ["ingress"]:
                    for m in r["messages"]:
                        allowed.setdefault((user, m), set()).update(r["key_exprs"])
    assert "asv/v/control/thrust" in allowed[("controller", "put")]
    assert "asv/v/control/thrust" not in allowed[("mapper", "put")]
    assert allowed[("mapper", "put")] >= {"asv/v/map/occupancy", "asv/v/health/mapper"}
    assert "asv/v/health/vehicle" not in allowed[("mapper", "put")]
    queriers = {u for (u, m), keys in allowed.items() if m == "query" and
                "asv/v/vehicle/command" in keys}  # fmt: skip
    assert queriers == {"executor", "webui"}
    assert {
        u for (u, m), k in allowed.items() if m == "query" and "asv/v/executor/command" in k
    } == {"webui"}
    assert (OPERATOR, "put") not in allowed and (OPERATOR, "query") not in allowed


def test_a_password_file_others_can_read_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "x.password"
    p.write_text("secret\n")
    p.chmod(0o644)
    with pytest.raises(ConfigError, match="readable by others"):
        read_password(p)
    p.chmod(0o600)
    assert read_password(p) == "secret"


@pytest.fixture
def stack(tmp_path: Path, vehicle: str):  # noqa: ANN201
    # The services run on another host of the stack (as perception on the Jetson): this
    # host starts only the router, whose dictionary and rules cover them all.
    st = Stack(
        stack=StackSection(
            vehicle=vehicle, router=f"tcp/127.0.0.1:{free_port()}", auth=True, watchdog_s=0
        ),
        process=[
            ProcessSpec(name=n, run=n, host="other")
            for n in ("vehicle", "controller", "mapper", "executor")
        ],
        base=tmp_path,
    )
    with RunningStack(st, ports=PORTS, host="this") as rs:
        yield rs


def test_unauthenticated_clients_are_refused(stack: RunningStack) -> None:
    folder = credentials_dir(stack.stack)
    for name in ("mapper.password", "operator.password", DICTIONARY, "acl.json"):
        assert stat.S_IMODE((folder / name).stat().st_mode) == 0o600, name
    stack.client(user="mapper")  # the right password: connected
    wrong = folder / "wrong.password"
    wrong.write_text("not-the-password\n")
    wrong.chmod(0o600)
    for cfg in (
        BusConfig(mode="client", connect=[stack.router], vehicle=stack.vehicle),
        BusConfig(
            mode="client",
            connect=[stack.router],
            vehicle=stack.vehicle,
            user="mapper",
            password_file=str(wrong),
        ),
    ):
        bus = Bus(cfg)
        try:
            with pytest.raises(BusError):
                bus.require_connected(3.0)
        finally:
            bus.close()


def test_a_service_may_publish_and_query_only_what_it_declares(stack: RunningStack) -> None:
    vehicle = stack.client(user="vehicle")
    thrusts: list[Thrust] = []
    commands: list[VehicleCommand] = []
    vehicle.subscribe(Thrust.TOPIC, thrusts.append, latest_only=False)

    def answer(req: VehicleCommand) -> Reply:
        commands.append(req)
        return Reply(ok=True)

    vehicle.serve(VehicleCommand.TOPIC, answer)
    health: list[tuple[str, Health]] = []
    operator = stack.client()
    operator.subscribe("health/*", lambda t, m: health.append((t, m)), msg_type=Health)
    mapper, controller = stack.client(user="mapper"), stack.client(user="controller")
    executor = stack.client(user="executor")
    # The controller's thrust arrives; the mapper's (sent first, and again after) never.
    forged = Thrust(left=0.9, right=0.9)
    mapper.publish(Thrust.TOPIC, forged)
    assert wait_for(
        lambda: (controller.publish(Thrust.TOPIC, Thrust(left=0.1, right=0.1)), thrusts)[1], 10.0
    ), "the controller's thrust did not arrive"
    mapper.publish(Thrust.TOPIC, forged)
    controller.publish(Thrust.TOPIC, Thrust(left=0.2, right=0.2))
    assert wait_for(lambda: any(t.left == 0.2 for t in thrusts), 10.0)
    assert all(t.left != 0.9 for t in thrusts), thrusts
    # Arming: the executor may query vehicle/command, the mapper may not (no reply).
    r = mapper.query(VehicleCommand.TOPIC, VehicleCommand(op="arm"), timeout=2.0)
    assert not r.ok and commands == []
    assert executor.query(VehicleCommand.TOPIC, VehicleCommand(op="arm"), timeout=5.0).ok
    assert [c.op for c in commands] == ["arm"]

    # A forged health/vehicle from the mapper is dropped; its own health/mapper passes.
    def beat(text: str) -> Health:
        return Health(status="ok", message=text, loop_hz=1.0, counters={}, latency_ms=0.0)

    mapper.publish("health/vehicle", beat("forged"))
    mapper.publish("health/mapper", beat("mine"))
    assert wait_for(lambda: any(m.message == "mine" for _, m in health), 10.0)
    assert not any(m.message == "forged" for _, m in health), health
    # The operator (the command-line tools) only listens.
    assert not operator.query(VehicleCommand.TOPIC, VehicleCommand(op="arm"), timeout=2.0).ok
    assert [c.op for c in commands] == ["arm"]
