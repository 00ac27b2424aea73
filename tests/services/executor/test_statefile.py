"""The executor's state file (services/executor/statefile.py): atomic save, refusal of a
missing/corrupt file, an unknown version or another policy's state, and the policy hash."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

from services.executor import statefile
from services.executor.statefile import StateFileError, load, policy_hash, save

STATE = {
    "policy_node": 12,
    "phase": "attempting",
    "visited": [3, 5],
    "edges": {"0": "T", "1": "A"},
    "timer_start": 1234.5,
    "distance_m": 812.25,
}


@pytest.fixture
def policy(tmp_path: Path) -> Path:
    p = tmp_path / "lake.policy.json"
    p.write_bytes(b'{"nodes": [1, 2, 3]}\n')
    return p


def test_policy_hash_is_sha256_of_the_bytes(policy: Path) -> None:
    assert policy_hash(policy) == hashlib.sha256(policy.read_bytes()).hexdigest()
    other = policy.with_name("other.policy.json")
    other.write_bytes(policy.read_bytes() + b" ")
    assert policy_hash(other) != policy_hash(policy)


def test_policy_hash_of_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(StateFileError, match="cannot read the policy file"):
        policy_hash(tmp_path / "nope.json")


def test_save_then_load_round_trips(tmp_path: Path, policy: Path) -> None:
    h = policy_hash(policy)
    path = tmp_path / "state" / "executor.json"
    assert save(path, STATE, h) == path
    assert load(path, h) == STATE
    doc = json.loads(path.read_text())
    assert doc["version"] == statefile.STATE_VERSION and doc["policy_sha256"] == h


def test_save_is_atomic(tmp_path: Path, policy: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    h = policy_hash(policy)
    path = tmp_path / "executor.json"
    save(path, STATE, h)
    before = path.read_bytes()

    def crash(*_: object) -> None:
        raise OSError("disk gone")

    monkeypatch.setattr(os, "replace", crash)  # the rename never happens
    with pytest.raises(OSError):
        save(path, STATE | {"phase": "sampling"}, h)
    assert path.read_bytes() == before  # the old state is intact
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == sorted(["executor.json", policy.name])  # no temporary file left behind


def test_save_refuses_what_json_cannot_hold(tmp_path: Path, policy: Path) -> None:
    h = policy_hash(policy)
    path = tmp_path / "executor.json"
    save(path, STATE, h)
    before = path.read_bytes()
    for bad in ({"timer_start": float("nan")}, {"x": {1, 2}}):
        with pytest.raises(StateFileError):
            save(path, bad, h)
    with pytest.raises(StateFileError):
        save(path, [1, 2], h)  # type: ignore[arg-type]
    with pytest.raises(StateFileError):
        save(path, STATE, "abc")
    assert path.read_bytes() == before


def test_load_refuses_a_missing_file(tmp_path: Path, policy: Path) -> None:
    with pytest.raises(StateFileError, match="no executor state file"):
        load(tmp_path / "executor.json", policy_hash(policy))


@pytest.mark.parametrize(
    "text, why",
    [
        ('{"version": 1, "policy_sha256": ', "not JSON"),
        ("", "not JSON"),
        ("[1]", "not a JSON object"),
        ('{"version": 1, "state": {}}', "missing"),
        ('{"version": 1, "policy_sha256": "zz", "state": {}}', "policy_sha256"),
        ('{"version": 1, "policy_sha256": "H", "state": [1]}', "state is not a JSON object"),
    ],
)
def test_load_refuses_a_corrupt_file(tmp_path: Path, policy: Path, text: str, why: str) -> None:
    h = policy_hash(policy)
    path = tmp_path / "executor.json"
    path.write_text(text.replace('"H"', f'"{h}"'))
    with pytest.raises(StateFileError, match=why):
        load(path, h)


@pytest.mark.parametrize("version", [0, 2, "1", None, True])
def test_load_refuses_an_unknown_version(tmp_path: Path, policy: Path, version: object) -> None:
    h = policy_hash(policy)
    path = tmp_path / "executor.json"
    path.write_text(json.dumps({"version": version, "policy_sha256": h, "state": STATE}))
    with pytest.raises(StateFileError, match="version"):
        load(path, h)


def test_load_refuses_another_policys_state_naming_both_hashes(
    tmp_path: Path, policy: Path
) -> None:
    path = tmp_path / "executor.json"
    old = policy_hash(policy)
    save(path, STATE, old)
    policy.write_bytes(b'{"nodes": [1, 2, 4]}\n')  # the policy changed since
    new = policy_hash(policy)
    assert new != old
    with pytest.raises(StateFileError) as info:
        load(path, new)
    assert old in str(info.value) and new in str(info.value)
