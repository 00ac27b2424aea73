"""Bad input to the ``asv`` commands (issue 22): one line on stderr naming the bad value and
what is allowed, exit code 2, no traceback, and nothing written (nor any session opened)
before the refusal. The bus tools are pointed at a port nobody listens on, so a check that
came after the session opened would say "unreachable" instead."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest
from support.helpers import ROOT, free_port, run_asv

from common import bustools
from common.bus import Bus
from common.config import ConfigError, check_number, load
from common.messages import Reply, VehicleCommand

GAINS = ROOT / "common" / "vehicles" / "heron-sim.gains.toml"


def refused(r: Any, *needles: str) -> str:  # noqa: ANN401 - subprocess.CompletedProcess
    """The one stderr line of a refused command (exit 2, no traceback), holding ``needles``."""
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def files(folder: Path) -> set[Path]:
    return {p.relative_to(folder) for p in folder.rglob("*")}


def nobody() -> list[str]:
    """Bus flags to a port nobody listens on, waiting only a second."""
    return ["--connect", f"tcp/127.0.0.1:{free_port()}", "--wait", "1"]


# -- 1. keys of the bus tools -------------------------------------------------------------
@pytest.mark.parametrize(
    ("key", "why"),
    [
        ("", "it is empty"),
        ("a//b", "empty segment"),
        ("/nav/odom", "starts with '/'"),
        ("nav/odom/", "ends with '/'"),
        ("nav/$*", "'$'"),
    ],
)
def test_echo_refuses_a_key_that_is_no_key_expression(key: str, why: str) -> None:
    line = refused(run_asv("topic", "echo", key, *nobody()), "asv topic echo:", why)
    assert repr(key) in line and "a topic is" in line


def test_echo_refuses_a_key_with_no_message_type() -> None:
    # Bus.subscribe refused the untyped key (BusError) after the session was open, and the
    # tool did not catch it: echo decodes by the registry's type, so it is refused up front.
    refused(run_asv("topic", "echo", "no/such", *nobody()), "'no/such'", "typed topics: ")


def test_check_topic_rules() -> None:
    for ok in [("echo", "nav/odom"), ("echo", "health/*"), ("hz", "no/such"), ("echo", "**")]:
        bustools.check_topic(*ok)
    bad = [
        ("echo", "no/*", "no message type"),
        ("echo", "nav/od*", "whole segments"),
        ("pub", "nav/*", "one exact key"),
        ("hz", "a b", "' '"),
        ("echo", "vehicle/command", "queryable"),
        ("call", "nav/odom", "not a queryable"),
        ("pub", "no/such", "no message type"),
    ]
    for command, key, why in bad:
        with pytest.raises(bustools.TopicError, match=why):
            bustools.check_topic(command, key)


# -- 2. durations --------------------------------------------------------------------------
@pytest.mark.parametrize(
    "args",
    [
        ("topic", "list", "--duration", "-1"),
        ("topic", "list", "--duration", "nan"),
        ("status", "--once", "-1"),
        ("status", "--once", "nan"),
        ("topic", "hz", "nav/odom", "--window", "0"),
        ("topic", "pub", "control/thrust", '{"left": 0, "right": 0}', "--count", "0"),
    ],
)
def test_bus_tools_refuse_numbers_out_of_bounds(args: tuple[str, ...]) -> None:
    flag = next(a for a in args if a.startswith("--"))
    refused(run_asv(*args, *nobody()), f"{flag} must be ", f"got {args[args.index(flag) + 1]}")


def test_check_number_says_what_is_allowed() -> None:
    with pytest.raises(ConfigError, match=r"^--n must be an integer >= 1, got 0$"):
        check_number("--n", 0, ge=1, integer=True)
    with pytest.raises(ConfigError, match=r"> 0 and <= 16, got inf"):
        check_number("--time-scale", float("inf"), gt=0, le=16)
    with pytest.raises(ConfigError, match="got True"):
        check_number("x", True, ge=0)
    check_number("x", 0.5, ge=0, le=1)


# -- 3, 4. a service's flags and config, before its bus opens ------------------------------
@pytest.mark.parametrize(
    ("toml", "needle"),
    [
        ("health_hz = 0\n", "health_hz must be a finite number > 0, got 0.0"),
        ("rate_hz = -5\n", "rate_hz must be a finite number > 0, got -5.0"),
        ("max_queue = -1\n", "max_queue must be an integer > 0, got -1"),
        ('log_level = "LOUD"\n', "got 'LOUD'"),
    ],
)
def test_mapper_refuses_a_bad_config_before_its_bus(tmp_path: Path, toml: str, needle: str) -> None:
    cfg = tmp_path / "mapper.toml"
    cfg.write_text(toml)
    r = run_asv("run", "mapper", "--config", str(cfg), *nobody()[:2])
    refused(r, "asv run mapper:", needle)


def test_an_unknown_log_level_is_refused() -> None:
    r = run_asv("run", "mapper", "--log-level", "LOUD", *nobody()[:2])
    refused(r, "log_level (--log-level) must be one of DEBUG, INFO", "got 'LOUD'")


def test_the_webui_refuses_a_bad_log_level_before_making_its_token(tmp_path: Path) -> None:
    state = tmp_path / "webui"
    r = run_asv("run", "webui", "--log-level", "LOUD", "--state-dir", str(state), *nobody()[:2])
    refused(r, "asv run webui:", "got 'LOUD'")
    assert not state.exists() or not any(state.iterdir())  # no operator token written


def _rates(cls: type, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """The paths of every numeric ``*_hz`` field of a config dataclass and its sections."""
    out: list[tuple[str, ...]] = []
    default = cls()
    for f in dataclasses.fields(cls):
        value = getattr(default, f.name)
        if dataclasses.is_dataclass(value):
            out += _rates(type(value), (*prefix, f.name))
        elif f.name.endswith("_hz") and isinstance(value, int | float):
            out.append((*prefix, f.name))
    return out


def test_every_rate_of_every_service_config_must_be_positive() -> None:
    from asv_cli import node_classes

    checked = 0
    for node in node_classes():
        for path in _rates(node.Config):
            for bad in (0, -5.0):
                override: dict[str, Any] = {path[-1]: bad}
                for section in reversed(path[:-1]):
                    override = {section: override}
                with pytest.raises(ConfigError, match=f"{'.'.join(path)} must be a finite"):
                    load(node.Config, None, override)
            checked += 1
    assert checked >= 15  # health_hz of each node and the services' own rates


# -- 5. a queryable is asked, not published to ---------------------------------------------
@pytest.mark.parametrize("key", ["vehicle/command", "executor/command"])
def test_pub_to_a_queryable_points_to_call(key: str) -> None:
    r = run_asv("topic", "pub", key, '{"op": "start"}', *nobody())
    refused(r, f"{key} is a queryable", f"asv topic call {key} ")


def test_the_queryables_are_what_the_nodes_serve() -> None:
    from asv_cli import node_classes

    served = {k for n in node_classes() for k in n.ports()["serves"]}
    assert served == set(bustools.QUERYABLES)


def test_call_sends_the_request_and_prints_the_reply(capsys: pytest.CaptureFixture[str]) -> None:
    bus = Bus.memory("bad-input")
    try:
        bus.serve(VehicleCommand.TOPIC, lambda req: Reply(ok=req.op == "arm", error=None))
        assert bustools.topic_call(bus, VehicleCommand.TOPIC, '{"op": "arm"}') == 0
        assert json.loads(capsys.readouterr().out)["ok"] is True
    finally:
        bus.close()


# -- 6. sim render -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("toml", "needle"),
    [
        ('[lake]\ngraph = "missing.graph.json"\n', "[lake] graph = 'missing.graph.json'"),
        ("[edges]\nopen = [99]\n", "[edges] open = [99]: not stochastic edge ids"),
    ],
)
def test_render_refuses_a_lake_it_cannot_build(tmp_path: Path, toml: str, needle: str) -> None:
    sc = tmp_path / "sc.toml"
    sc.write_text(toml)
    before = files(tmp_path)
    r = run_asv("sim", "render", "--scenario", str(sc), "--n", "1", "-o", str(tmp_path / "o"))
    refused(r, "asv sim render:", needle)
    assert files(tmp_path) == before


# -- 7. perception export ------------------------------------------------------------------
def test_export_refuses_a_folder_and_an_unsupported_opset(tmp_path: Path) -> None:
    (tmp_path / "dir").mkdir()
    r = run_asv("perception", "export", "-o", str(tmp_path / "dir"))
    refused(r, "asv perception export:", "it is a folder")
    r = run_asv("perception", "export", "-o", str(tmp_path / "m.onnx"), "--opset", "3")
    refused(r, "--opset must be one of 9..", "got 3")
    assert files(tmp_path) == {Path("dir")}


# -- 8. demo -------------------------------------------------------------------------------
def test_demo_refuses_a_missing_stack_before_writing(tmp_path: Path) -> None:
    r = run_asv("demo", "--stack", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o"))
    refused(r, "asv demo:", "missing.toml does not exist")
    assert files(tmp_path) == set()


# -- 9. controller calibrate ---------------------------------------------------------------
def test_calibrate_does_not_overwrite_gains_without_force(tmp_path: Path) -> None:
    committed = GAINS.read_bytes()
    refused(run_asv("controller", "calibrate", "--sim"), str(GAINS), "--force")
    assert GAINS.read_bytes() == committed
    mine = tmp_path / "g.toml"
    mine.write_text("# mine\n")
    args = ("controller", "calibrate", "--vehicle-description", "heron", "-o", str(mine))
    refused(run_asv(*args, *nobody()), f"{mine} exists; refusing to overwrite it")
    assert mine.read_text() == "# mine\n"
    # With --force the check passes and the calibration goes on (to the absent router).
    r = run_asv(*args, "--force", *nobody())
    assert r.returncode == 2 and "unreachable" in r.stderr and mine.read_text() == "# mine\n"
