"""Bus benchmark: one-way latency and reliable throughput between two processes.

What it measures
    The project's ``common.bus.Bus`` end to end between two separate OS processes on
    this host, through a Zenoh router on loopback: a sender process (Zenoh client)
    publishes ``ExecutorEvent`` messages (real msgpack encoding and validation,
    topic ``executor/events``, QoS ``reliable`` = congestion control *block*) carrying
    a ``blob`` of N bytes, and a receiver process (Zenoh client) subscribes with
    ``Bus.subscribe`` (decode on Zenoh's thread, callback on the Bus worker thread).

How
    * The router runs in its own process (``python -m common.router --listen
      tcp/127.0.0.1:PORT``) on a random free port; the bench waits until the port
      accepts TCP connections. A random vehicle id keeps parallel runs apart.
    * The parent process only orchestrates: it drives both children over a line
      protocol on their stdin/stdout (JSON lines prefixed ``@@bench``); the bus
      carries only the measured traffic. Every wait has a timeout, and every child
      is terminated (then killed) in ``finally``.
    * A warm-up phase repeats small bursts until the receiver sees one, so the
      subscription is known to the router before anything is timed.
    * For each size in ``SIZES``:
      (a) latency: ``LAT_COUNT`` messages paced at ``LAT_RATE`` msg/s; the message
      ``stamp`` is ``time.time()`` taken just before ``Bus.publish`` (so encoding
      is included) and the receiver takes ``time.time()`` in its callback: one-way
      latency = receive - stamp (same host, same clock). Reported: p50 and p99 ms.
      (b) throughput: publish as fast as possible for ``TPUT_SECONDS`` (or
      ``TPUT_MAX_COUNT`` messages); after a drain wait (until everything arrived
      or nothing new arrives for ``DRAIN_IDLE_S``) ``msgs_per_s`` = received /
      (last receipt - first receipt) and ``loss`` = 1 - unique received / sent.

Output: a JSON array on stdout, one object per size with ``size_bytes``,
``latency_ms_p50``, ``latency_ms_p99``, ``msgs_per_s``, ``loss`` and extra detail
keys (``sent``/``received``, the latency phase's own counts, ``send_msgs_per_s``,
``tput_latency_ms_p50`` = queueing latency under flat-out load, and ``encode_us`` /
``decode_us``: the in-process cost of ``ExecutorEvent.encode``/``decode`` at that size,
timed in the sender / receiver after the phases, to locate the bottleneck); logs on stderr.
Targets (reported, not asserted): 1 kB p50 < 1 ms, >= 5,000 msg/s received, loss 0 with
reliable QoS.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import queue
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO, Any

ROOT = Path(__file__).resolve().parents[1]
TAG = "@@bench "

SIZES = [64, 1024, 16384, 262144]
LAT_RATE = 200.0  # msg/s, latency phase
LAT_COUNT = 600
TPUT_SECONDS = 3.0
TPUT_MAX_COUNT = 200_000
DRAIN_IDLE_S = 1.5
DRAIN_MAX_S = 20.0
DEADLINE_S = 110.0  # watchdog: everything is killed after this, partial results printed
TOPIC = "executor/events"
TARGETS = {"latency_ms_p50_1k": 1.0, "msgs_per_s": 5000.0, "loss": 0.0}

log = logging.getLogger("bench.bus")


# --- children ------------------------------------------------------------------------------


def _reply(obj: dict[str, Any]) -> None:
    sys.stdout.write(TAG + json.dumps(obj) + "\n")
    sys.stdout.flush()


def _percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p99": None, "max": None}
    import numpy as np

    a = np.asarray(values) * 1e3
    p50, p99 = np.percentile(a, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(a.max())}


def _open_bus(connect: str, vehicle: str) -> Any:
    from common.bus import Bus, BusConfig

    return Bus(BusConfig(mode="client", connect=[connect], vehicle=vehicle))


def _codec_us(size: int, reps: int = 200) -> dict[str, float]:
    """Mean microseconds of ExecutorEvent encode and decode at this size (in-process)."""
    from common.messages import ExecutorEvent

    msg = ExecutorEvent(kind="bench", text="", data={"phase": "x", "seq": 0, "blob": b"x" * size})
    t0 = time.perf_counter()
    for _ in range(reps):
        payload = msg.encode()
    t1 = time.perf_counter()
    for _ in range(reps):
        ExecutorEvent.decode(payload)
    t2 = time.perf_counter()
    return {"encode_us": (t1 - t0) / reps * 1e6, "decode_us": (t2 - t1) / reps * 1e6}


class _Receiver:
    """Counts and timestamps the messages of the armed phase (runs on the Bus worker thread)."""

    def __init__(self) -> None:
        self.phase = ""
        self.lat: list[float] = []
        self.seqs: set[int] = set()
        self.count = 0
        self.dups = 0
        self.stray = 0
        self.first = 0.0
        self.last = 0.0

    def arm(self, phase: str) -> None:
        self.lat, self.seqs = [], set()
        self.count = self.dups = self.stray = 0
        self.first = self.last = 0.0
        self.phase = phase

    def on_msg(self, msg: Any) -> None:
        now = time.time()
        data = msg.data
        if data.get("phase") != self.phase:
            self.stray += 1
            return
        if self.count == 0:
            self.first = now
        self.last = now
        self.count += 1
        seq = data["seq"]
        if seq in self.seqs:
            self.dups += 1
        self.seqs.add(seq)
        self.lat.append(now - msg.stamp)

    def report(self) -> dict[str, Any]:
        lat = list(self.lat)
        span = self.last - self.first
        return {
            "count": self.count,
            "unique": len(self.seqs),
            "dups": self.dups,
            "stray": self.stray,
            "span_s": span,
            "latency_ms": _percentiles(lat),
        }


def run_receiver(connect: str, vehicle: str) -> int:
    from common.messages import ExecutorEvent

    rx = _Receiver()
    bus = _open_bus(connect, vehicle)
    try:
        bus.subscribe(TOPIC, rx.on_msg, ExecutorEvent)
        _reply({"ready": True})
        for line in sys.stdin:
            cmd = json.loads(line)
            op = cmd["cmd"]
            if op == "arm":
                rx.arm(cmd["phase"])
                _reply({"ok": True})
            elif op == "count":
                _reply({"count": rx.count})
            elif op == "report":
                _reply(rx.report())
            elif op == "codec":
                _reply(_codec_us(cmd["size"]))
            elif op == "stats":
                _reply({t: vars(s) for t, s in bus.stats().items()})
            elif op == "quit":
                _reply({"ok": True})
                break
    finally:
        bus.close()
    return 0


def run_sender(connect: str, vehicle: str) -> int:
    from common.messages import ExecutorEvent

    bus = _open_bus(connect, vehicle)
    try:
        _reply({"ready": True})
        for line in sys.stdin:
            cmd = json.loads(line)
            if cmd["cmd"] == "quit":
                _reply({"ok": True})
                break
            if cmd["cmd"] == "codec":
                _reply(_codec_us(cmd["size"]))
                continue
            # cmd == "send": count messages of phase/size, paced at rate (0 = flat out)
            phase, blob = cmd["phase"], b"x" * cmd["size"]
            count, rate, max_s = cmd["count"], cmd["rate"], cmd["max_s"]
            period = 1.0 / rate if rate > 0 else 0.0
            t0 = time.perf_counter()
            sent, payload_len = 0, 0
            for i in range(count):
                if period:
                    delay = t0 + i * period - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                msg = ExecutorEvent(
                    stamp=time.time(),
                    kind="bench",
                    text="",
                    data={"phase": phase, "seq": i, "blob": blob},
                )
                bus.publish(TOPIC, msg)
                sent += 1
                if i == 0:
                    payload_len = len(msg.encode())
                if (i & 63) == 0 and time.perf_counter() - t0 > max_s:
                    break
            elapsed = time.perf_counter() - t0
            _reply({"sent": sent, "elapsed_s": elapsed, "payload_bytes": payload_len})
    finally:
        bus.close()
    return 0


# --- parent --------------------------------------------------------------------------------


class BenchError(RuntimeError):
    """The benchmark could not proceed (a child died, timed out or answered nonsense)."""


class Child:
    """A child process answering JSON-line commands; stdout read by a thread into a queue."""

    def __init__(self, name: str, argv: list[str], env: dict[str, str]) -> None:
        self.name = name
        self.proc = subprocess.Popen(
            argv,
            cwd=ROOT,
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=None,  # children log straight to our stderr
            text=True,
            bufsize=1,
        )
        self._lines: queue.Queue[str | None] = queue.Queue()
        self._reader = threading.Thread(
            target=self._read, args=(self.proc.stdout,), name=f"read:{name}", daemon=True
        )
        self._reader.start()

    def _read(self, stream: IO[str] | None) -> None:
        assert stream is not None
        for line in stream:
            if line.startswith(TAG):
                self._lines.put(line[len(TAG) :])
            elif line.strip():
                sys.stderr.write(f"[{self.name} stdout] {line}")
        self._lines.put(None)

    def expect(self, timeout: float) -> dict[str, Any]:
        """The next reply of the child, or BenchError on timeout/exit."""
        try:
            line = self._lines.get(timeout=timeout)
        except queue.Empty:
            raise BenchError(f"{self.name}: no answer within {timeout:g} s") from None
        if line is None:
            raise BenchError(f"{self.name}: exited (rc={self.proc.poll()})")
        return json.loads(line)

    def call(self, cmd: dict[str, Any], timeout: float) -> dict[str, Any]:
        if self.proc.poll() is not None:
            raise BenchError(f"{self.name}: exited (rc={self.proc.returncode})")
        assert self.proc.stdin is not None
        try:
            self.proc.stdin.write(json.dumps(cmd) + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError) as e:
            raise BenchError(f"{self.name}: cannot send command: {e}") from None
        return self.expect(timeout)

    def stop(self) -> None:
        """Close its stdin (a polite quit), then terminate, then kill."""
        if self.proc.poll() is None and self.proc.stdin is not None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
        stop_process(self.proc)


def stop_process(p: subprocess.Popen[Any], grace: float = 2.0) -> None:
    """Give ``p`` ``grace`` s to exit by itself, then terminate it, then kill it."""
    for action, wait_s in ((None, grace), (p.terminate, 3.0), (p.kill, 3.0)):
        if p.poll() is not None:
            return
        if action is not None:
            action()
        try:
            p.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue


def _die_with_parent() -> None:
    """preexec_fn: SIGTERM this child if the bench dies (Linux), so no router lingers."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_port(port: int, proc: subprocess.Popen[Any], timeout: float) -> None:
    from common.supervisor import wait_listening

    if wait_listening(f"tcp/127.0.0.1:{port}", timeout, lambda: proc.poll() is None):
        return
    if proc.poll() is not None:
        raise BenchError(f"router exited early (rc={proc.returncode})")
    raise BenchError(f"router port {port} not accepting connections after {timeout:g} s")


def warm_up(rx: Child, tx: Child, timeout: float = 15.0) -> float:
    """Send small bursts until the receiver sees one; return the seconds it took."""
    t0 = time.monotonic()
    rx.call({"cmd": "arm", "phase": "warm"}, 5.0)
    while time.monotonic() - t0 < timeout:
        tx.call(
            {"cmd": "send", "phase": "warm", "size": 16, "count": 5, "rate": 100.0, "max_s": 1.0},
            5.0,
        )
        if rx.call({"cmd": "count"}, 5.0)["count"] > 0:
            return time.monotonic() - t0
        time.sleep(0.1)
    raise BenchError(f"receiver saw no warm-up message within {timeout:g} s")


def run_phase(
    rx: Child, tx: Child, phase: str, size: int, count: int, rate: float, max_s: float
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Arm the receiver, send, drain; return (sender reply, receiver report)."""
    rx.call({"cmd": "arm", "phase": phase}, 5.0)
    sent = tx.call(
        {"cmd": "send", "phase": phase, "size": size, "count": count, "rate": rate, "max_s": max_s},
        timeout=max_s + count / max(rate, 1.0) + 30.0 if rate else max_s + 30.0,
    )
    t_end = time.monotonic()
    last_count, last_change = -1, t_end
    while True:
        n = rx.call({"cmd": "count"}, 5.0)["count"]
        now = time.monotonic()
        if n >= sent["sent"]:
            break
        if n != last_count:
            last_count, last_change = n, now
        elif now - last_change > DRAIN_IDLE_S:
            log.warning("%s: drain stalled at %d/%d", phase, n, sent["sent"])
            break
        if now - t_end > DRAIN_MAX_S:
            log.warning(
                "%s: drain gave up after %g s at %d/%d", phase, DRAIN_MAX_S, n, sent["sent"]
            )
            break
        time.sleep(0.05)
    sent["drain_s"] = time.monotonic() - t_end
    return sent, rx.call({"cmd": "report"}, 30.0)


def bench_size(rx: Child, tx: Child, size: int) -> dict[str, Any]:
    lat_tx, lat_rx = run_phase(rx, tx, f"lat-{size}", size, LAT_COUNT, LAT_RATE, 30.0)
    tp_tx, tp_rx = run_phase(rx, tx, f"tput-{size}", size, TPUT_MAX_COUNT, 0.0, TPUT_SECONDS)
    span = tp_rx["span_s"]
    received = tp_rx["count"]
    rate = received / span if span > 0 else None
    sent = tp_tx["sent"]
    loss = 1.0 - tp_rx["unique"] / sent if sent else None
    enc = tx.call({"cmd": "codec", "size": size}, 30.0)
    dec = rx.call({"cmd": "codec", "size": size}, 30.0)
    lat = lat_rx["latency_ms"]
    return {
        "size_bytes": size,
        "latency_ms_p50": _round(lat["p50"]),
        "latency_ms_p99": _round(lat["p99"]),
        "msgs_per_s": _round(rate, 1),
        "loss": _round(loss, 6),
        "qos": "reliable",
        "payload_bytes": tp_tx["payload_bytes"],
        "latency_ms_max": _round(lat["max"]),
        "latency_sent": lat_tx["sent"],
        "latency_received": lat_rx["count"],
        "latency_loss": _round(1.0 - lat_rx["unique"] / lat_tx["sent"], 6),
        "sent": sent,
        "received": received,
        "duplicates": tp_rx["dups"],
        "send_msgs_per_s": _round(sent / tp_tx["elapsed_s"], 1),
        "recv_span_s": _round(span),
        "recv_mb_per_s": _round(rate * size / 1e6, 2) if rate else None,
        "drain_s": _round(tp_tx["drain_s"]),
        "tput_latency_ms_p50": _round(tp_rx["latency_ms"]["p50"]),
        "encode_us": _round(enc["encode_us"], 1),
        "decode_us": _round(dec["decode_us"], 1),
    }


def _round(x: float | None, nd: int = 3) -> float | None:
    return None if x is None else round(x, nd)


def main_parent() -> int:
    logging.basicConfig(
        level=logging.INFO,
        stream=sys.stderr,
        format="%(asctime)s %(name)s %(levelname)s %(message)s",
    )
    t_start = time.monotonic()
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    vehicle = "bench" + secrets.token_hex(4)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    env.pop("ASV_ZENOH_CONNECT", None)
    env["ASV_VEHICLE"] = vehicle
    me = [sys.executable, str(Path(__file__).resolve())]
    results: list[dict[str, Any]] = []
    router: subprocess.Popen[Any] | None = None
    children: list[Child] = []
    rc = 0

    def expire() -> None:
        log.error("deadline of %g s reached: killing the children", DEADLINE_S)
        for p in [c.proc for c in children] + ([router] if router is not None else []):
            if p.poll() is None:
                p.kill()

    watchdog = threading.Timer(DEADLINE_S, expire)
    watchdog.daemon = True
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # so that finally cleans up
    try:
        log.info("router on %s, vehicle %s", endpoint, vehicle)
        router_argv = [
            sys.executable,
            "-m",
            "common.router",
            "--listen",
            endpoint,
            "--vehicle",
            vehicle,
        ]
        router = subprocess.Popen(
            router_argv,
            cwd=ROOT,
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=sys.stderr,
            preexec_fn=_die_with_parent,
        )
        watchdog.start()
        wait_port(port, router, 20.0)
        rx = Child(
            "receiver",
            [*me, "--role", "receiver", "--endpoint", endpoint, "--vehicle", vehicle],
            env,
        )
        children.append(rx)
        tx = Child(
            "sender", [*me, "--role", "sender", "--endpoint", endpoint, "--vehicle", vehicle], env
        )
        children.append(tx)
        rx.expect(20.0)
        tx.expect(20.0)
        log.info(
            "clients up after %.1f s; warm-up took %.2f s",
            time.monotonic() - t_start,
            warm_up(rx, tx),
        )
        for size in SIZES:
            t0 = time.monotonic()
            res = bench_size(rx, tx, size)
            results.append(res)
            log.info(
                "size %d done in %.1f s: p50 %s ms p99 %s ms, %s msg/s, loss %s",
                size,
                time.monotonic() - t0,
                res["latency_ms_p50"],
                res["latency_ms_p99"],
                res["msgs_per_s"],
                res["loss"],
            )
        one_k = next(r for r in results if r["size_bytes"] == 1024)
        log.info(
            "targets: 1 kB p50 %s ms (< %g) %s; 1 kB %s msg/s (>= %g) %s; loss %s (== 0) %s",
            one_k["latency_ms_p50"],
            TARGETS["latency_ms_p50_1k"],
            "MET" if (one_k["latency_ms_p50"] or 1e9) < TARGETS["latency_ms_p50_1k"] else "MISSED",
            one_k["msgs_per_s"],
            TARGETS["msgs_per_s"],
            "MET" if (one_k["msgs_per_s"] or 0) >= TARGETS["msgs_per_s"] else "MISSED",
            [r["loss"] for r in results],
            "MET" if all(r["loss"] == 0 for r in results) else "MISSED",
        )
        for c in children:
            try:
                c.call({"cmd": "quit"}, 5.0)
            except BenchError as e:
                log.warning("%s", e)
    except (BenchError, OSError, ValueError, KeyError) as e:
        log.error("bench failed: %s", e)
        rc = 1
    finally:
        watchdog.cancel()
        for c in reversed(children):
            c.stop()
        if router is not None:
            stop_process(router, grace=0.0)
        log.info("total %.1f s", time.monotonic() - t_start)
    print(json.dumps(results, indent=2))
    return rc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--role", choices=["receiver", "sender"], help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", default="", help=argparse.SUPPRESS)
    ap.add_argument("--vehicle", default="", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role is None:
        return main_parent()
    logging.basicConfig(
        level=logging.WARNING,
        stream=sys.stderr,
        format=f"%(asctime)s {args.role} %(name)s %(levelname)s %(message)s",
    )
    if args.role == "receiver":
        return run_receiver(args.endpoint, args.vehicle)
    return run_sender(args.endpoint, args.vehicle)


if __name__ == "__main__":
    sys.exit(main())
