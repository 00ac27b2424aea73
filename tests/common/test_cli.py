"""`asv` command groups: every one the README and the architecture document name exists."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from common.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _documented_groups() -> set[str]:
    text = (ROOT / "README.md").read_text() + (ROOT / "docs" / "architecture.md").read_text()
    return set(re.findall(r"\basv ([a-z]+)\b", text))


def test_the_documents_name_command_groups() -> None:
    groups = _documented_groups()
    # Guards the regex: these are certainly documented.
    assert {"demo", "run", "mission", "perception", "sim"} <= groups


@pytest.mark.parametrize("group", sorted(_documented_groups() - {"run"}))
def test_every_documented_group_answers_help(
    group: str, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        code = main([group, "--help"])
    except SystemExit as e:  # argparse's --help exits
        code = e.code
    assert code == 0, group
    assert "usage:" in capsys.readouterr().out


def test_run_lists_the_processes(capsys: pytest.CaptureFixture[str]) -> None:
    main(["run"])
    out = capsys.readouterr()
    assert "router" in out.out + out.err and "sim" in out.out + out.err
