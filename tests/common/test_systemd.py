"""`asv systemd install`: units that systemd accepts and that run what `asv up` runs."""

from __future__ import annotations

import contextlib
import io
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support.helpers import ROOT

from common import systemd
from common.supervisor import ProcessSpec, Stack, StackSection, Supervisor, load_stack

STACKS = ROOT / "common/stacks"
ASV = Path(sys.executable).parent / "asv"  # the venv's console script (verify checks it)


def unit_values(text: str, key: str) -> list[str]:
    """Every value of ``key=`` in a unit file's text."""
    return [ln.split("=", 1)[1] for ln in text.splitlines() if ln.startswith(f"{key}=")]


def units_of(name: str, host: str = "") -> tuple[Stack, systemd.UnitSet]:
    path = STACKS / f"{name}.toml"
    stack = load_stack(path)
    return stack, systemd.render(stack, path, ASV.absolute(), host=host)


@pytest.mark.parametrize("name", ["atom", "sim", "jetson"])
def test_units_pass_systemd_analyze_verify(name: str, tmp_path: Path) -> None:
    exe = shutil.which("systemd-analyze") or (
        "/usr/bin/systemd-analyze" if Path("/usr/bin/systemd-analyze").exists() else None
    )
    if exe is None:
        pytest.skip("systemd-analyze is not installed (apt-get install systemd)")
    assert ASV.is_file(), f"{ASV} missing: the venv has no asv console script"
    _stack, units = units_of(name)
    written, stale = systemd.install(units, tmp_path)
    assert sorted(p.name for p in written) == sorted(units.files) and stale == []
    paths = sorted(str(p) for p in tmp_path.glob("*.service")) + [str(tmp_path / "asv.target")]
    r = subprocess.run(
        [exe, "verify", "--man=no", *paths], capture_output=True, text=True, timeout=120
    )
    ours = [ln for ln in (r.stdout + r.stderr).splitlines() if "asv" in ln]
    assert r.returncode == 0 and not ours, r.stdout + r.stderr


@pytest.mark.parametrize("name", ["atom", "sim", "jetson"])
def test_exec_start_is_what_the_supervisor_runs(name: str) -> None:
    stack, units = units_of(name)
    children = Supervisor(stack, epoch=1234.5).children
    assert [c.spec.name for c in children] == [ln.spec.name for ln in units.launches]
    for c in children:
        text = units.files[systemd.unit_name(c.spec.name)]
        (exec_start,) = unit_values(text, "ExecStart")
        # The supervisor runs `python -m asv_cli ...`, the unit the asv executable.
        assert c.argv[:3] == [sys.executable, "-m", "asv_cli"]
        assert shlex.split(exec_start) == [str(ASV.absolute()), *c.argv[3:]]
        assert c.argv[3:5] == ["run", c.spec.run]
        if c.spec.name != "router":
            assert c.argv[5:9] == [
                "--vehicle",
                stack.stack.vehicle,
                "--connect",
                stack.stack.router,
            ]
        env = dict(shlex.split(v)[0].split("=", 1) for v in unit_values(text, "Environment"))
        # Everything the stack sets, as the supervisor sets it (but the shared epoch: the
        # units run at real time, where the epoch does not matter).
        assert env == {k: c.env[k] for k in env}
        assert set(env) >= {"ASV_VEHICLE", "ASV_VEHICLE_DESCRIPTION", "ASV_ZENOH_CONNECT"}
        assert env["ASV_VEHICLE_DESCRIPTION"] == stack.stack.description
        assert "ASV_EPOCH" not in env and c.env["ASV_EPOCH"] == "1234.5"
        assert unit_values(text, "WorkingDirectory") == [str(STACKS)]
        assert unit_values(text, "Type") == ["notify"]
        assert unit_values(text, "NotifyAccess") == ["main"]
        assert unit_values(text, "WatchdogSec") == ["10s"]
        assert unit_values(text, "Restart") == ["always"]
        assert unit_values(text, "PartOf") == ["asv.target"]
        if stack.stack.start_router and c.spec.name != "router":
            for key in ("After", "Wants"):
                assert "asv-router.service" in unit_values(text, key)[0].split()
    target = units.files["asv.target"]
    assert unit_values(target, "Wants")[0].split() == [
        systemd.unit_name(c.spec.name) for c in children
    ]
    assert unit_values(target, "WantedBy") == ["multi-user.target"]


def test_atom_router_unit_listens_on_every_endpoint() -> None:
    stack, units = units_of("atom")
    (exec_start,) = unit_values(units.files["asv-router.service"], "ExecStart")
    argv = shlex.split(exec_start)
    listen = [argv[i + 1] for i, a in enumerate(argv) if a == "--listen"]
    assert listen == stack.stack.listen and len(listen) == 3
    assert unit_values(units.files["asv-router.service"], "RestartSec") == ["1s"]


def test_host_filter_and_no_router_unit_without_a_router() -> None:
    _stack, units = units_of("jetson", host="jetson")
    assert sorted(units.files) == ["asv-camera.service", "asv-perception.service", "asv.target"]
    text = units.files["asv-perception.service"]
    assert (
        "asv-router.service" not in text
        and "asv-router.service" not in units.files["asv-camera.service"]
    )
    with pytest.raises(systemd.SystemdError, match="host"):
        units_of("jetson", host="atom")
    stack = load_stack(STACKS / "jetson.toml")
    as_user = systemd.render(stack, STACKS / "jetson.toml", ASV.absolute(), user="asv")
    assert unit_values(as_user.files["asv-perception.service"], "User") == ["asv"]
    assert "User=" not in text  # root unless asked


def test_refuses_to_overwrite_a_foreign_file(tmp_path: Path) -> None:
    _stack, units = units_of("atom")
    foreign = tmp_path / "asv-webui.service"
    foreign.write_text("[Service]\nExecStart=/usr/bin/true\n")
    with pytest.raises(systemd.SystemdError, match="asv-webui.service"):
        systemd.install(units, tmp_path)
    assert foreign.read_text() == "[Service]\nExecStart=/usr/bin/true\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["asv-webui.service"]  # nothing else
    foreign.unlink()
    systemd.install(units, tmp_path)
    written, stale = systemd.install(units, tmp_path)  # its own files: replaced
    assert len(written) == len(units.files) and stale == []
    assert all(systemd.is_ours(p) for p in written)
    assert all(p.stat().st_mode & 0o777 == 0o644 for p in written)
    # A process gone from the stack: its old unit is reported, not removed.
    (tmp_path / "asv-old.service").write_text(systemd.HEADER + "\n[Service]\n")
    assert systemd.install(units, tmp_path)[1] == [tmp_path / "asv-old.service"]


def test_cli_install(tmp_path: Path) -> None:
    from asv_cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["systemd", "install", "--stack", "jetson", "--dest", str(tmp_path)])
    assert rc == 0, err.getvalue()
    text = out.getvalue()
    assert f"wrote {tmp_path / 'asv-perception.service'}" in text
    assert "systemctl daemon-reload && systemctl enable --now asv.target" in text
    (exec_start,) = unit_values((tmp_path / "asv-perception.service").read_text(), "ExecStart")
    assert Path(shlex.split(exec_start)[0]).is_absolute()
    (tmp_path / "asv.target").write_text("# mine\n")
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["systemd", "install", "--stack", "jetson", "--dest", str(tmp_path)])
    assert rc == 2 and "refusing to overwrite" in err.getvalue()


def test_refused_stacks() -> None:
    scaled = Stack(stack=StackSection(time_scale=4.0), process=[ProcessSpec("p", run="planner")])
    with pytest.raises(systemd.SystemdError, match="time_scale"):
        systemd.render(scaled, Path("/x/s.toml"), ASV.absolute())
    with pytest.raises(systemd.SystemdError, match="absolute"):
        systemd.render(load_stack(STACKS / "atom.toml"), Path("/x/s.toml"), Path("asv"))
    with pytest.raises(systemd.SystemdError, match="unit name"):
        systemd.unit_name("a b")


def test_quoting() -> None:
    assert systemd.exec_word("/usr/bin/asv") == "/usr/bin/asv"
    assert systemd.exec_word("50%") == "50%%"
    assert systemd.exec_word("$HOME") == "$$HOME"
    assert systemd.exec_word("a b") == '"a b"'
    assert systemd.exec_word('say "hi"\\') == '"say \\"hi\\"\\\\"'
    assert systemd.exec_word("") == '""'
    assert systemd.exec_word(";") == '";"'
    assert systemd.env_line("K", 'a "b" 5%') == 'Environment="K=a \\"b\\" 5%%"'
    with pytest.raises(systemd.SystemdError):
        systemd.env_line("BAD-NAME", "x")
