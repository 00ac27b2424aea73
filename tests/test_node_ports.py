"""Every node's declared inputs and outputs (common.service ports) against the topic
tables (DESIGN's, when ../shared is beside the clone, and the project's own in
docs/architecture.md) and against what its node module really wires."""

from __future__ import annotations

import ast
import inspect
import re
from pathlib import Path

import pytest

import asv_cli
from common.bus import Bus
from common.messages import ControlCmd, Message, Odom, Thrust, type_for_topic
from common.service import Service, UndeclaredKeyError, key_matches

ROOT = Path(__file__).resolve().parents[1]
DESIGN = ROOT.parent / "shared" / "DESIGN.md"
NODES = asv_cli.node_classes()
IDS = [n.name for n in NODES]


def table_rows(text: str) -> list[list[str]]:
    """The cells of every markdown table row whose first cell names a key in backticks."""
    rows = []
    for line in text.splitlines():
        if line.startswith("| `"):
            rows.append([c.strip() for c in line.strip().strip("|").split("|")])
    return rows


def keys_of(cell: str) -> list[str]:
    """`a/b`, `c/d` (queryable) → [a/b, c/d]; `health/<service>` → health/*."""
    return [re.sub(r"<[^>]+>", "*", k) for k in re.findall(r"`([^`]+)`", cell)]


def table(text: str, col: int) -> dict[str, str]:
    """Key → the cell in column ``col`` of the topic table in ``text``."""
    out: dict[str, str] = {}
    for cells in table_rows(text):
        if len(cells) > col and "/" in cells[0]:
            for k in keys_of(cells[0]):
                out[k] = cells[col]
    return out


def lookup(tab: dict[str, str], key: str) -> str | None:
    for pattern, cell in tab.items():
        if key_matches(pattern, key) or key_matches(key, pattern):
            return cell
    return None


PROJECT = table((ROOT / "docs" / "architecture.md").read_text(), 1)
PROJECT_NOTES = table((ROOT / "docs" / "architecture.md").read_text(), 2)


def addition(key: str) -> bool:
    """A key the project adds to DESIGN's tables, documented as such in its own table (the
    notes cell starts "not in DESIGN", with the reason): e.g. ``sim/fault``."""
    note = lookup(PROJECT_NOTES, key)
    return note is not None and note.startswith("not in DESIGN")


def test_every_built_process_has_a_node_class() -> None:
    assert sorted(IDS) == sorted(asv_cli.available())
    assert {"vehicle", "controller", "perception", "sonar", "mapper", "sim"} <= set(IDS)


def recorded_everything(kind: str, key: str, cls: type) -> bool:
    """The recorder's one input: every key (``**``, any message: it stores raw payloads)."""
    return kind == "inputs" and "**" in key.split("/") and cls is Message


@pytest.mark.parametrize("node", NODES, ids=IDS)
def test_declared_types_are_the_keys_message_types(node: type[Service]) -> None:
    for kind, ports in node.ports().items():
        for key, cls in ports.items():
            if recorded_everything(kind, key, cls):
                continue
            assert type_for_topic(key) is cls, f"{node.name} {kind} {key}: {cls.__name__}"


@pytest.mark.parametrize("node", NODES, ids=IDS)
def test_declared_keys_are_in_the_projects_topic_table_with_that_type(
    node: type[Service],
) -> None:
    for kind, ports in node.ports().items():
        for key, cls in ports.items():
            if recorded_everything(kind, key, cls):
                continue
            cell = lookup(PROJECT, key)
            assert cell is not None, f"{node.name}: {key} is not in docs/architecture.md"
            assert cls.__name__ in cell, f"{key}: table says {cell!r}, node {cls.__name__}"


@pytest.mark.skipif(not DESIGN.exists(), reason="../shared/DESIGN.md is not beside the clone")
@pytest.mark.parametrize("node", NODES, ids=IDS)
def test_outputs_and_calls_are_designs_and_their_from_column_names_the_node(
    node: type[Service],
) -> None:
    design = table(DESIGN.read_text(), 2)
    if node.name == "router":  # infrastructure: only its health
        assert set(node.ports()["outputs"]) == {"health/router"}
        return
    ports = node.ports()
    # A topic's "from" is its publisher; a queryable's "from" lists who may query it.
    for key in [*ports["outputs"], *ports["calls"]]:
        if addition(key):
            continue
        frm = lookup(design, key)
        assert frm is not None, f"{node.name} uses {key}, which DESIGN does not list"
        assert node.name in frm or "every service" in frm, f"{key}: DESIGN says from {frm!r}"
    for key in [*ports["inputs"], *ports["serves"]]:
        if addition(key):
            continue
        assert lookup(design, key) is not None, f"{node.name} uses {key}, not in DESIGN"


def _constant(module: object, node: ast.expr) -> str | None:
    """The key an argument expression names: a literal, ``Msg.TOPIC`` or a module constant."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        return None  # f-strings (health/{name}) are the runtime's own
    try:
        value = eval(compile(ast.Expression(node), "<key>", "eval"), vars(module))  # noqa: S307
    except Exception:  # noqa: BLE001
        return None
    return value if isinstance(value, str) else None


WIRING = {
    "subscribe": "inputs",
    "subscribe_fleet": "inputs",
    "publish": "outputs",
    "serve": "serves",
    "query": "calls",
}


def wired_in_source(node: type[Service]) -> dict[str, set[str]]:
    """Keys passed to ``self.subscribe/publish/serve/query`` anywhere in the node's module
    (and the modules of its own package it imports nothing from: the node module only)."""
    module = inspect.getmodule(node)
    tree = ast.parse(inspect.getsource(module))
    found: dict[str, set[str]] = {k: set() for k in WIRING.values()}
    for call in ast.walk(tree):
        if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute)):
            continue
        owner = call.func.value
        if call.func.attr in WIRING and isinstance(owner, ast.Name) and owner.id == "self":
            key = _constant(module, call.args[0]) if call.args else None
            assert key is not None, f"{node.name}: cannot read the key of line {call.lineno}"
            found[WIRING[call.func.attr]].add(key)
    return found


@pytest.mark.parametrize("node", NODES, ids=IDS)
def test_node_module_wires_exactly_what_it_declares(node: type[Service]) -> None:
    wired = wired_in_source(node)
    ports = node.ports()
    for kind, keys in wired.items():
        declared = {k for k in ports[kind] if k != f"health/{node.name}"}  # the runtime's
        assert keys == declared, (
            f"{node.name} {kind}: wires {sorted(keys)}, declares {sorted(declared)}"
        )


@pytest.mark.parametrize("node", NODES, ids=IDS)
def test_node_module_never_bypasses_the_declared_wiring(node: type[Service]) -> None:
    source = inspect.getsource(inspect.getmodule(node))
    bypass = re.findall(r"self\.bus\.(subscribe|publish|serve|query)\w*\(", source)
    assert not bypass, f"{node.name} calls self.bus.{bypass} directly"


class Doubler(Service):
    name = "doubler"
    inputs = {"nav/odom": Odom}
    outputs = {"control/cmd": ControlCmd}

    def setup(self) -> None:
        self.subscribe("nav/odom", lambda m: None)


def test_the_runtime_refuses_an_undeclared_key_and_records_the_wired_ones() -> None:
    bus = Bus.memory()
    try:
        node = Doubler(bus)
        assert node.wired["inputs"] == {"nav/odom"}
        node.publish("control/cmd", ControlCmd(v=0.0, omega=0.0))
        assert node.wired["outputs"] == {"control/cmd"}
        with pytest.raises(UndeclaredKeyError, match="control/thrust"):
            node.publish("control/thrust", Thrust(left=0.0, right=0.0))
        with pytest.raises(UndeclaredKeyError, match="sonar/scan"):
            node.subscribe("sonar/scan", lambda m: None)
        node.stop()
    finally:
        bus.close()
