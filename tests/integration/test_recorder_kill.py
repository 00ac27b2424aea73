"""A recorder process killed with -9 leaves a file readable up to its last chunk (issue 23):
a real router, ``asv run recorder`` as a child, a publisher sending a known sequence; the
kill comes once the recorder's health says every message of the first batch is in an
fsynced chunk (``synced``), while a second batch may still be in flight."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from mcap.stream_reader import StreamReader
from support.helpers import ROOT, child_env

from common.bus import Bus
from common.messages import Health, Odom
from services.recorder import mcapfile as mf

FIRST, SECOND = 200, 100


def odom(i: int) -> Odom:
    return Odom(
        lat=47.0, lon=8.0, x=float(i), y=0.0, yaw=0.0, v=1.0, omega=0.0, fix_ok=True, hdop=1.0,
        stamp=1000.0 + i,
    )  # fmt: skip


@pytest.fixture
def recorder(router: str, vehicle: str, tmp_path: Path):  # noqa: ANN201 - yields Popen, dir
    from common.supervisor import die_with_parent

    cfg = tmp_path / "recorder.toml"
    cfg.write_text("health_hz = 10.0\nchunk_bytes = 4096\nflush_s = 0.2\n")
    out = tmp_path / "logs"
    log = (tmp_path / "recorder.log").open("w")
    cmd = [sys.executable, "-m", "services.recorder.node", "--config", str(cfg)]
    cmd += ["--connect", router, "--vehicle", vehicle, "-o", str(out), "--topics", "nav/odom"]
    proc = subprocess.Popen(
        cmd, env=child_env(), stdout=log, stderr=subprocess.STDOUT, cwd=ROOT,
        preexec_fn=die_with_parent,
    )  # fmt: skip
    try:
        yield proc, out
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(timeout=10)
        log.close()


def test_kill_9_leaves_a_file_readable_up_to_its_last_chunk(
    recorder, client_bus: Bus, tmp_path: Path
) -> None:
    proc, out = recorder
    health: list[Health] = []
    cv = threading.Condition()

    def on_health(h: Health) -> None:
        with cv:
            health.append(h)
            cv.notify_all()

    client_bus.subscribe("health/recorder", on_health)

    def counter(name: str, at_least: int, timeout: float = 15.0) -> None:
        def ok() -> bool:
            return bool(health) and health[-1].counters.get(name, 0) >= at_least

        with cv:
            assert cv.wait_for(ok, timeout=timeout), (
                f"recorder {name} < {at_least}: {health[-1] if health else 'no health'}; "
                + (tmp_path / "recorder.log").read_text()[-2000:]
            )

    counter("pid", 1)  # up and publishing its health
    assert client_bus.wait_matching("nav/odom", timeout=10.0), "the recorder never subscribed"
    sent = [odom(i).encode() for i in range(FIRST + SECOND)]
    for p in sent[:FIRST]:
        client_bus.publish_raw("nav/odom", p)
    counter("synced", FIRST)  # the first batch is in fsynced chunks
    for p in sent[FIRST:]:
        client_bus.publish_raw("nav/odom", p)  # the second one may be cut by the kill
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL

    (part,) = out.glob("*.mcap.part")  # unfinished: never renamed
    assert not list(out.glob("*.mcap"))
    try:
        fi = mf.info(part)
        recs = list(mf.iter_records(part))
    except mf.McapFormatError as e:  # killed inside a record: salvage up to the last chunk
        assert e.truncated and f"at byte {e.offset}" in str(e)
        fi = mf.info(part, salvage=True)
        recs = list(mf.iter_records(part, salvage=True))
        assert fi.truncated_at == e.offset
    assert not fi.finished
    got = [r.payload for r in recs]
    assert len(got) >= FIRST and got == sent[: len(got)], (len(got), fi)
    assert [r.sequence for r in recs] == list(range(1, len(got) + 1))

    # the mcap library's own stream reader reads the same messages, then stops at the cut
    seen: list[bytes] = []
    with part.open("rb") as f:
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                if type(rec).__name__ == "Message":
                    seen.append(rec.data)
        except Exception:  # noqa: BLE001, S110 - EndOfFile / short read at the missing footer
            pass
    assert seen[: len(got)] == got and len(seen) >= FIRST


def test_sigterm_finishes_the_file(recorder, client_bus: Bus) -> None:
    proc, out = recorder
    seen = threading.Event()
    written: list[int] = [0]

    def on_health(h: Health) -> None:
        written[0] = h.counters.get("written", 0)
        if written[0] >= 10:
            seen.set()

    client_bus.subscribe("health/recorder", on_health)
    assert client_bus.wait_matching("nav/odom", timeout=10.0), "the recorder never subscribed"
    sent = [odom(i).encode() for i in range(10)]
    for p in sent:
        client_bus.publish_raw("nav/odom", p)
    assert seen.wait(15.0), f"recorder wrote {written[0]} of 10"
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=10) == 0
    (path,) = out.glob("*")
    assert path.suffix == ".mcap"
    fi = mf.info(path)
    assert fi.finished and fi.messages == 10
    assert [r.payload for r in mf.iter_records(path)] == sent
