"""SonarConfig (TOML overrides, refusals), device URLs and Ping360 settings."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.config import ConfigError, load
from services.sonar.device import DeviceUrl, parse_url, ping_settings
from services.sonar.node import SonarConfig, main


def test_defaults_are_the_paper_s() -> None:
    c = SonarConfig()
    assert (c.sector_deg, c.step_deg, c.range_m, c.n_samples) == (120.0, 1.8, 20.0, 1200)
    d, p = c.detect, c.persistence
    assert (d.min_range_m, d.peak_threshold, d.shadow_threshold) == (2.5, 50.0, 5.0)
    assert (p.n_scans, p.min_cosine, p.range_tolerance_m) == (2, 0.9, 0.5)
    assert c.ping360_url == "udp:127.0.0.1:12345" and c.ping1d_url == "udp:127.0.0.1:12346"


def test_toml_overrides(tmp_path: Path) -> None:
    f = tmp_path / "sonar.toml"
    f.write_text(
        'ping360_url = "serial:/dev/ttyUSB0:115200"\n'
        "ping1d_port = 23456\n"
        "sector_deg = 90.0\nstep_deg = 0.9\nrange_m = 30.0\ngain_setting = 2\n"
        "retry_interval_s = 5.0\n"
        "[detect]\npeak_threshold = 60.0\nshadow_window_m = 4.0\n"
        "[persistence]\nn_scans = 3\nrange_tolerance_m = 0.8\n"
    )
    c = load(SonarConfig, f)
    assert c.ping360_url == "serial:/dev/ttyUSB0:115200" and c.ping1d_port == 23456
    assert (c.sector_deg, c.step_deg, c.range_m, c.gain_setting) == (90.0, 0.9, 30.0, 2)
    assert c.retry_interval_s == 5.0
    assert c.detect.peak_threshold == 60.0 and c.detect.shadow_window_m == 4.0
    assert c.detect.shadow_threshold == 5.0  # untouched keys keep their defaults
    assert c.persistence.n_scans == 3 and c.persistence.range_tolerance_m == 0.8
    assert c.persistence.min_cosine == 0.9


@pytest.mark.parametrize(
    "text, key",
    [
        ("peak_treshold = 40.0\n", "peak_treshold"),  # top level typo
        ("[detect]\npeak_treshold = 40.0\n", "peak_treshold"),  # in a section
        ("[persistance]\nn_scans = 3\n", "persistance"),
        ('range_m = "far"\n', "range_m"),
        ("step_deg = 1.0\n", "step_deg"),  # not a whole number of gradians
        ("n_samples = 5000\n", "n_samples"),
        ("gain_setting = 3\n", "gain_setting"),
        ("range_m = 0.5\n", "sample_period"),  # too short for 1200 samples
        ('ping360_url = "tcp:127.0.0.1:12345"\n', "tcp:127.0.0.1:12345"),
        ('ping1d_url = "udp:127.0.0.1"\n', "udp:127.0.0.1"),
        ('ping360_url = "serial:/dev/ttyUSB0"\nping360_port = 5\n', "serial"),
        ("[persistence]\nmin_cosine = 1.5\n", "min_cosine"),
        ("lost_after = 0\n", "lost_after"),
    ],
)
def test_bad_config_is_refused_naming_the_key(tmp_path: Path, text: str, key: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=key):
        load(SonarConfig, f)
    assert main(["--config", str(f)]) == 2  # `asv run sonar` refuses it before any I/O


def test_entry_point() -> None:
    from asv_cli import entry_point

    assert entry_point("sonar") is main


def test_parse_url() -> None:
    assert parse_url("udp:127.0.0.1:12345") == DeviceUrl("udp", host="127.0.0.1", port=12345)
    assert parse_url(" udp:192.168.2.2:9092 ").port == 9092
    assert parse_url("udp:127.0.0.1:12345", port=40000).port == 40000
    s = parse_url("serial:/dev/ttyUSB0:115200")
    assert (s.kind, s.device, s.baud) == ("serial", "/dev/ttyUSB0", 115200)
    assert parse_url("serial:/dev/ttyUSB1").baud == 115200  # default baud
    assert parse_url("serial:COM5:57600").device == "COM5"
    assert str(parse_url("serial:/dev/ttyAMA0:9600")) == "serial:/dev/ttyAMA0:9600"
    for bad in (
        "",
        "127.0.0.1:12345",
        "udp:",
        "udp:host",
        "udp::12345",
        "udp:host:port",
        "udp:host:70000",
        "tcp:host:1",
        "serial:",
        "serial:/dev/ttyUSB0:0",
    ):
        with pytest.raises(ValueError, match="URL"):
            parse_url(bad)
    with pytest.raises(ValueError, match="serial"):
        parse_url("serial:/dev/ttyUSB0", port=5)


def test_ping_settings() -> None:
    s = ping_settings(20.0, 1200, 1)
    assert s.sample_period == 889  # 2 x 20 m / (1200 x 1500 m/s x 25 ns)
    assert s.range_m == pytest.approx(20.0, abs=0.01)
    assert s.transmit_duration == 107  # Ping Viewer: 8000 x 20 / 1500 us
    assert (s.n_samples, s.gain_setting, s.transmit_frequency) == (1200, 1, 740)
    assert ping_settings(2.0, 200, 0).transmit_duration == 33  # 2.5 x 13.3 us > 8000 x 2 / c
    assert ping_settings(100.0, 1200, 0).transmit_duration == 500  # clamped
    for args in ((20.0, 0, 1), (20.0, 1200, 3), (0.5, 1200, 1), (500.0, 200, 1)):
        with pytest.raises(ValueError):
            ping_settings(*args)
