"""Tests of common.config: defaults <- TOML file <- overrides, and strict refusal.

The config classes are defined here (module level, so ``typing.get_type_hints``
resolves their postponed annotations) and every expected value is one of the
defaults or file contents written below.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from common import config
from common.config import ConfigError


@dataclass
class Limits:
    max_speed: float = 1.5
    retries: int = 3
    enabled: bool = True


@dataclass
class NodeConfig:
    name: str = "heron"
    rate_hz: int = 10
    gain: float = 0.5
    verbose: bool = False
    topics: list[str] = field(default_factory=lambda: ["nav/odom", "nav/path"])
    mode: Literal["manual", "auto"] = "manual"
    limits: Limits = field(default_factory=Limits)
    note: str | None = None


@dataclass
class Levelled:
    level: Literal[1, 2, 3] = 1


@dataclass
class Required:
    port: int
    host: str = "localhost"


def write(tmp_path: Path, text: str, name: str = "node.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# --------------------------------------------------------------------------- building


def test_defaults_without_file() -> None:
    cfg = config.load(NodeConfig)
    assert cfg.name == "heron"
    assert cfg.rate_hz == 10
    assert cfg.gain == 0.5
    assert cfg.verbose is False
    assert cfg.topics == ["nav/odom", "nav/path"]
    assert cfg.mode == "manual"
    assert cfg.limits == Limits(max_speed=1.5, retries=3, enabled=True)
    assert cfg.note is None


def test_empty_file_gives_defaults(tmp_path: Path) -> None:
    assert config.load(NodeConfig, write(tmp_path, "")) == NodeConfig()


def test_file_overrides_every_field(tmp_path: Path) -> None:
    p = write(
        tmp_path,
        """
name = "otter"
rate_hz = 25
gain = 1.25
verbose = true
topics = ["a/b", "c"]
mode = "auto"
note = "lake trial"

[limits]
max_speed = 2.5
retries = 0
enabled = false
""",
    )
    cfg = config.load(NodeConfig, p)
    assert cfg == NodeConfig(
        name="otter",
        rate_hz=25,
        gain=1.25,
        verbose=True,
        topics=["a/b", "c"],
        mode="auto",
        limits=Limits(max_speed=2.5, retries=0, enabled=False),
        note="lake trial",
    )
    assert isinstance(cfg.limits, Limits)


def test_load_accepts_str_path(tmp_path: Path) -> None:
    p = write(tmp_path, "rate_hz = 7\n")
    assert config.load(NodeConfig, str(p)).rate_hz == 7


def test_partial_nested_section_keeps_its_defaults(tmp_path: Path) -> None:
    cfg = config.load(NodeConfig, write(tmp_path, "[limits]\nretries = 5\n"))
    assert cfg.limits == Limits(max_speed=1.5, retries=5, enabled=True)
    assert cfg.name == "heron" and cfg.rate_hz == 10


def test_int_accepted_for_float(tmp_path: Path) -> None:
    cfg = config.load(NodeConfig, write(tmp_path, "gain = 2\n[limits]\nmax_speed = 3\n"))
    assert cfg.gain == 2.0 and type(cfg.gain) is float
    assert cfg.limits.max_speed == 3.0 and type(cfg.limits.max_speed) is float


def test_overrides_beat_file(tmp_path: Path) -> None:
    p = write(tmp_path, 'rate_hz = 20\nname = "file"\n[limits]\nmax_speed = 2.0\nretries = 4\n')
    cfg = config.load(NodeConfig, p, {"rate_hz": 30, "limits": {"retries": 9}})
    assert cfg.rate_hz == 30
    assert cfg.name == "file"  # not overridden: from the file
    # The nested override merges into the file's section instead of replacing it.
    assert cfg.limits == Limits(max_speed=2.0, retries=9, enabled=True)


def test_overrides_without_file() -> None:
    cfg = config.load(NodeConfig, None, {"mode": "auto", "topics": ["x"]})
    assert cfg.mode == "auto" and cfg.topics == ["x"]
    assert cfg.rate_hz == 10


def test_optional_field(tmp_path: Path) -> None:
    assert config.load(NodeConfig, write(tmp_path, 'note = "hi"\n')).note == "hi"
    p = write(tmp_path, 'note = "from file"\n', "b.toml")
    assert config.load(NodeConfig, p, {"note": None}).note is None
    with pytest.raises(ConfigError, match="note"):
        config.load(NodeConfig, write(tmp_path, "note = 5\n", "c.toml"))


def test_to_dict_round_trip() -> None:
    cfg = NodeConfig(name="x", limits=Limits(retries=1), topics=["t"], note="n")
    d = config.to_dict(cfg)
    assert d["limits"] == {"max_speed": 1.5, "retries": 1, "enabled": True}
    assert config.from_dict(NodeConfig, d) == cfg


def test_read_toml_returns_nested_dict(tmp_path: Path) -> None:
    d = config.read_toml(write(tmp_path, "a = 1\n[s]\nb = 'x'\n"))
    assert d == {"a": 1, "s": {"b": "x"}}


# --------------------------------------------------------------------------- refusals


@pytest.mark.parametrize(
    ("text", "names"),
    [
        # unknown keys
        ('colour = "red"\n', ["colour"]),
        ("[limits]\nmax_sped = 2.0\n", ["max_sped", "limits"]),
        ("[extra]\nx = 1\n", ["extra"]),
        # wrong types for int
        ('rate_hz = "10"\n', ["rate_hz"]),
        ("rate_hz = true\n", ["rate_hz"]),
        ("rate_hz = 10.0\n", ["rate_hz"]),
        ("[limits]\nretries = 2.5\n", ["limits.retries"]),
        # wrong types for float / bool / str / list / section
        ("gain = true\n", ["gain"]),
        ('gain = "0.5"\n', ["gain"]),
        ("verbose = 1\n", ["verbose"]),
        ("name = 3\n", ["name"]),
        ('topics = "nav/odom"\n', ["topics"]),
        ('topics = ["a", 3]\n', ["topics[1]"]),
        ("limits = 3\n", ["limits"]),
        # non-finite floats
        ("gain = nan\n", ["gain"]),
        ("gain = inf\n", ["gain"]),
        ("gain = -inf\n", ["gain"]),
        ("[limits]\nmax_speed = inf\n", ["limits.max_speed"]),
        # bad Literal
        ('mode = "autopilot"\n', ["mode"]),
        ('mode = "Manual"\n', ["mode"]),
    ],
)
def test_bad_file_refused_naming_key_and_file(tmp_path: Path, text: str, names: list[str]) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        config.load(NodeConfig, p)
    msg = str(ei.value)
    for name in names:
        assert name in msg, f"{name!r} not named in: {msg}"
    assert str(p) in msg, f"file not named in: {msg}"


@pytest.mark.parametrize(
    ("overrides", "name"),
    [
        ({"rate_hz": "x"}, "rate_hz"),
        ({"bogus": 1}, "bogus"),
        ({"limits": {"retries": False}}, "limits.retries"),
        ({"gain": float("nan")}, "gain"),
    ],
)
def test_bad_override_refused(overrides: dict[str, object], name: str) -> None:
    with pytest.raises(ConfigError, match=name.replace(".", r"\.")):
        config.load(NodeConfig, None, overrides)


def test_bad_override_refused_over_good_file(tmp_path: Path) -> None:
    p = write(tmp_path, "rate_hz = 20\n")
    with pytest.raises(ConfigError, match="rate_hz"):
        config.load(NodeConfig, p, {"rate_hz": 1.5})


def test_missing_required_field_refused() -> None:
    with pytest.raises(ConfigError, match="port"):
        config.load(Required)
    assert config.load(Required, None, {"port": 80}) == Required(port=80)


def test_missing_file_names_path(tmp_path: Path) -> None:
    p = tmp_path / "nope" / "missing.toml"
    with pytest.raises(ConfigError) as ei:
        config.load(NodeConfig, p)
    assert str(p) in str(ei.value)


@pytest.mark.parametrize(
    "text",
    ["rate_hz = = 3\n", "[limits\nretries = 1\n", 'name = "unterminated\n', "a = 1\na = 2\n"],
)
def test_malformed_toml_refused_naming_path(tmp_path: Path, text: str) -> None:
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        config.load(NodeConfig, p)
    assert str(p) in str(ei.value)


def test_non_utf8_file_refused_with_config_error(tmp_path: Path) -> None:
    # BUG (common/config.py:134-140): read_toml catches only FileNotFoundError and
    # TOMLDecodeError; tomllib raises UnicodeDecodeError for bytes that are not UTF-8,
    # which escapes load() although it promises ConfigError "on any problem".
    p = tmp_path / "latin1.toml"
    p.write_bytes('name = "Z\u00fcrich"\n'.encode("latin-1"))
    with pytest.raises(ConfigError) as ei:
        config.load(NodeConfig, p)
    assert str(p) in str(ei.value)


def test_directory_path_refused_with_config_error(tmp_path: Path) -> None:
    # BUG (common/config.py:134-140): a directory (or unreadable file) raises a bare
    # IsADirectoryError / PermissionError instead of a ConfigError naming the path.
    with pytest.raises(ConfigError) as ei:
        config.load(NodeConfig, tmp_path)
    assert str(tmp_path) in str(ei.value)


def test_int_literal_accepts_members_and_refuses_others() -> None:
    assert config.from_dict(Levelled, {"level": 2}).level == 2
    with pytest.raises(ConfigError, match="level"):
        config.from_dict(Levelled, {"level": 4})


@pytest.mark.parametrize("value", [True, 1.0])
def test_int_literal_refuses_bool_and_float(value: object) -> None:
    # BUG (common/config.py:55): `value not in allowed` compares with ==, and True == 1 == 1.0,
    # so Literal[1, 2, 3] accepts `true` and `1.0` (keeping the wrong type), although plain
    # int fields refuse both.
    with pytest.raises(ConfigError, match="level"):
        config.from_dict(Levelled, {"level": value})


def test_partial_nested_section_keeps_the_fields_own_defaults(tmp_path) -> None:  # noqa: ANN001
    """`asv run router` with a TOML that sets only `[bus] vehicle` still listens on the
    router default (RouterConfig.bus's default_factory), not BusConfig's empty list."""
    from common.bus import DEFAULT_ROUTER
    from common.router import RouterConfig

    p = tmp_path / "router.toml"
    p.write_text('[bus]\nvehicle = "x1"\n')
    cfg = config.load(RouterConfig, p)
    assert cfg.bus.mode == "router" and cfg.bus.listen == [DEFAULT_ROUTER]
    assert cfg.bus.vehicle == "x1"
    assert config.load(RouterConfig).bus.listen == [DEFAULT_ROUTER]
    over = config.load(RouterConfig, p, {"bus": {"listen": ["tcp/127.0.0.1:9"]}})
    assert over.bus.listen == ["tcp/127.0.0.1:9"] and over.bus.vehicle == "x1"
