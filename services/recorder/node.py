"""``asv run recorder`` / ``asv record``: every message under ``asv/<vehicle>/**`` into MCAP
logs (DESIGN "Files": "Logs: MCAP (zstd), one channel per key, msgpack payloads as sent";
the file format is :mod:`.mcapfile`).

Wiring only. The node subscribes undecoded (``raw``) to ``asv/<vehicle>/**`` (its one
declared input, so with ``[stack] auth`` its ACL lets it subscribe to everything of its
vehicle) and keeps the keys matching ``topics`` (key expressions relative to
``asv/<vehicle>/``, default ``["**"]``: everything, its own ``health/recorder`` too — the
log then holds the recorder's own counters). The subscription callback only stamps the
sample with the receive time (``common.clock.now()``, so the simulator's time scale
applies and log times agree with the messages' stamps) and puts it into a bounded queue
(``max_queue`` messages; never blocks: a full queue drops the sample, counted
``dropped``). One writer thread does the rest:

- camera frames through :class:`~.throttle.Throttle` (``image_hz`` whole JPEG frames per
  second per camera, default 1; ``depth_hz`` whole depth images, default off); every
  other frame is recorded as metadata only on ``<key>/meta`` (``asv.FrameMeta``);
- :class:`~.mcapfile.McapLog`: zstd chunks closed at ``chunk_bytes`` (512 KiB) or
  ``flush_s`` (1 s wall) and fsynced, so ``kill -9`` loses at most the open chunk;
- rotation every ``rotate_min`` (10) wall minutes into a new self-contained file
  ``<out_dir>/<vehicle>-<UTC %Y%m%dT%H%M%SZ>-<seq:03d>.mcap`` (opened by the next
  message; ``.mcap.part`` while it is written, renamed when finished: on rotation and on
  SIGTERM/SIGINT);
- a write error (disk full, folder gone) makes the status degraded with the reason; the
  file is abandoned (what was fsynced stays readable) and a new one is tried every
  ``retry_s`` (5) wall seconds; messages meanwhile are counted ``lost``.

``out_dir`` default: ``$XDG_STATE_HOME/asv-nav/logs/<vehicle>`` (without the variable
``~/.local/state/asv-nav/logs/<vehicle>``).

Health: ok "recording to FILE (N msgs, X MB)"; counters ``received`` (matching samples),
``written`` (messages written, metadata records included), ``throttled`` (frames written
as metadata only), ``dropped`` (queue full), ``lost`` (no file to write to), ``bytes``
(payload bytes written), ``files`` (files opened), ``write_errors``, ``queued`` (waiting
for the writer), ``synced`` (messages in fsynced chunks: what ``kill -9`` would leave).
"""

from __future__ import annotations

import argparse
import errno
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from common import clock
from common.config import ConfigError, check_number, load
from common.fileio import state_dir
from common.messages import Health, Message
from common.service import (
    Service,
    ServiceConfig,
    key_matches,
    log_level,
    run_service,
    service_argparser,
)
from services.recorder.mcapfile import (
    DEFAULT_CHUNK_BYTES,
    DEFAULT_FLUSH_S,
    META_SUFFIX,
    McapLog,
    frame_meta,
)
from services.recorder.throttle import Throttle

COUNTERS = ("received", "written", "throttled", "dropped", "lost", "bytes", "files",
            "write_errors", "queued", "synced")  # fmt: skip
ALL = "**"
"""The recorder's one subscription (under ``asv/<vehicle>/``): every key."""


def default_out_dir(vehicle: str) -> Path:
    """``$XDG_STATE_HOME/asv-nav/logs/<vehicle>`` (``~/.local/state/...`` without it)."""
    return state_dir("logs") / vehicle


def check_topic(expr: str) -> None:
    """Refuse (ConfigError) a ``topics`` entry that is no key expression under
    ``asv/<vehicle>/``."""
    if not isinstance(expr, str) or not expr:
        raise ConfigError(f"topics: {expr!r} is not a key expression (it is empty)")
    if expr.startswith("/") or expr.endswith("/") or "//" in expr or any(c in expr for c in "$?# "):
        raise ConfigError(
            f"topics: {expr!r} is not a key expression relative to asv/<vehicle>/ "
            "(segments separated by '/', '*' = one segment, '**' = any number)"
        )
    import zenoh  # KeyExpr only: the same rules as the subscription

    try:
        zenoh.KeyExpr(f"asv/v/{expr}")
    except Exception as e:  # noqa: BLE001 - zenoh.ZError
        detail = str(e).split(" at ")[0]
        raise ConfigError(f"topics: {expr!r} is not a key expression: {detail}") from None


@dataclass
class RecorderConfig(ServiceConfig):
    """The recorder's settings (TOML-overridable; ``asv record`` flags map onto them)."""

    out_dir: str = ""
    """Log folder; "" = ``$XDG_STATE_HOME/asv-nav/logs/<vehicle>``."""
    topics: list[str] = field(default_factory=lambda: [ALL])
    """Key expressions (relative to ``asv/<vehicle>/``) of what is recorded."""
    rotate_min: float = 10.0
    """A new file every this many wall minutes."""
    image_hz: float = 1.0
    """Whole ``camera/left`` / ``camera/right`` frames kept per second per camera (clock-Hz);
    the others are recorded as metadata (``<key>/meta``)."""
    depth_hz: float = 0.0
    """Whole ``camera/depth`` images per second (clock-Hz); the default 0 keeps metadata
    only (an explicit value must be > 0, as for every ``*_hz``: leave it out for none)."""
    chunk_bytes: int = DEFAULT_CHUNK_BYTES
    """A chunk is closed (and fsynced) at this many uncompressed bytes."""
    flush_s: float = DEFAULT_FLUSH_S
    """... or when it is this many wall seconds old: what ``kill -9`` may lose."""
    max_queue: int = 4000
    """Samples waiting for the writer; beyond, new ones are dropped (``dropped``)."""
    retry_s: float = 5.0
    """After a write error, a new file is tried every this many wall seconds."""

    def __post_init__(self) -> None:
        if not self.topics:
            raise ConfigError("topics must name at least one key expression (default ['**'])")
        for t in self.topics:
            check_topic(t)
        check_number("rotate_min", self.rotate_min, gt=0)
        check_number("chunk_bytes", self.chunk_bytes, ge=1024, integer=True)
        check_number("flush_s", self.flush_s, gt=0)
        check_number("max_queue", self.max_queue, gt=0, integer=True)
        check_number("retry_s", self.retry_s, gt=0)
        check_number("depth_hz", self.depth_hz, ge=0)
        check_number("image_hz", self.image_hz, ge=0)
        if self.out_dir and Path(self.out_dir).exists() and not Path(self.out_dir).is_dir():
            raise ConfigError(f"out_dir {self.out_dir} exists and is not a folder")


class RecorderNode(Service):
    """Every message of the vehicle into MCAP logs (zstd, one channel per key)."""

    name = "recorder"
    Config = RecorderConfig
    inputs = {ALL: Message}
    outputs = {}

    def setup(self) -> None:
        cfg: RecorderConfig = self.config  # type: ignore[assignment]
        self.cfg = cfg
        self.out_dir = Path(cfg.out_dir) if cfg.out_dir else default_out_dir(self.bus.vehicle)
        self.throttle = Throttle(cfg.image_hz, cfg.depth_hz)
        self.now: Callable[[], float] = clock.now
        """The receive-time clock (``common.clock.now``; tests may replace it)."""
        self._queue: queue.Queue[tuple[str, bytes, float] | None] = queue.Queue(cfg.max_queue)
        self._match: dict[str, bool] = {}
        self._log: McapLog | None = None
        self._seq = 0
        self._retry_at = 0.0
        self._synced_before = 0  # messages of the files finished or abandoned
        self._error = ""
        self.finished: list[Path] = []
        """Files finished so far (renamed to ``.mcap``)."""
        for k in COUNTERS:
            self.counters[k] = 0
        self._writer = threading.Thread(target=self._run, name="recorder:writer", daemon=True)
        self.subscribe(ALL, self._on_sample, raw=True)

    # -- the subscription's thread: stamp and queue, never block ----------------------
    def _on_sample(self, suffix: str, payload: bytes) -> None:
        keep = self._match.get(suffix)
        if keep is None:
            keep = self._match[suffix] = any(key_matches(t, suffix) for t in self.cfg.topics)
        if not keep:
            return
        self.counters["received"] += 1
        try:
            self._queue.put_nowait((suffix, payload, self.now()))
        except queue.Full:
            self.counters["dropped"] += 1

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        if not self._writer.is_alive() and not self._stopped.is_set():
            self._writer.start()
        super().start()

    def teardown(self) -> None:
        """Write what is queued, then finish the file (footer, ``.part`` → ``.mcap``)."""
        if self._writer.is_alive():
            self._queue.put(None)  # blocks only while the writer drains a full queue
            self._writer.join(timeout=30.0)
        else:
            self._drain()
        self._finish()

    # -- the writer thread ----------------------------------------------------------------
    def _run(self) -> None:
        poll = min(0.1, self.cfg.flush_s / 4)
        while True:
            try:
                item = self._queue.get(timeout=poll)
            except queue.Empty:
                item = ()  # type: ignore[assignment]
            if item is None:
                return
            if item:
                self._handle(*item)
            self._housekeeping()

    def _drain(self) -> None:
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item:
                self._handle(*item)

    def _housekeeping(self) -> None:
        log = self._log
        if log is None:
            if self._error and time.monotonic() >= self._retry_at:
                self._open()  # after a write error: try a new file every retry_s
            return
        try:
            if log.age_s() >= self.cfg.rotate_min * 60.0:
                self._finish()  # the next message opens the next file
            else:
                log.maybe_flush()
        except OSError as e:
            self._failed(e)

    def _handle(self, suffix: str, payload: bytes, t: float) -> None:
        log = self._log or self._open()
        if log is None:
            self.counters["lost"] += 1
            return
        key = self.bus.key(suffix)
        ns = int(round(t * 1e9))
        try:
            if self.throttle.decide(suffix, t) == "full":
                log.write(key, payload, ns)
                self.counters["bytes"] += len(payload)
            else:
                meta = frame_meta(suffix, payload)
                log.write(key + META_SUFFIX, meta, ns)
                self.counters["throttled"] += 1
                self.counters["bytes"] += len(meta)
            self.counters["written"] += 1
        except OSError as e:
            self.counters["lost"] += 1
            self._failed(e)

    def _next_path(self) -> Path:
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
        while True:
            p = self.out_dir / f"{self.bus.vehicle}-{stamp}-{self._seq:03d}.mcap"
            self._seq += 1
            if not p.exists() and not p.with_name(p.name + ".part").exists():
                return p

    def _open(self) -> McapLog | None:
        """A new file, or None (after an error, until ``retry_s`` has passed)."""
        if time.monotonic() < self._retry_at:
            return None
        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            self._log = McapLog(
                self._next_path(), self.bus.vehicle, self.cfg.chunk_bytes, self.cfg.flush_s
            )
        except OSError as e:
            self._failed(e)
            return None
        self.counters["files"] += 1
        if self._error:
            self.log.info("recording again to %s after: %s", self._log.part_path, self._error)
        self._error = ""
        self.log.info("recording to %s", self._log.part_path)
        return self._log

    def _finish(self) -> None:
        log, self._log = self._log, None
        if log is None:
            return
        try:
            path = log.close()
        except OSError as e:
            self._log = log
            self._failed(e)
            return
        self._synced_before += log.messages
        self.finished.append(path)
        self.log.info("finished %s (%d messages, %.1f MB)", path, log.messages, _mb(log))

    def _failed(self, e: OSError) -> None:
        """A write error: abandon the file (its fsynced chunks stay readable), retry later."""
        self.counters["write_errors"] += 1
        where = getattr(self._log, "part_path", None) or self.out_dir
        full = " (disk full)" if e.errno in (errno.ENOSPC, errno.EDQUOT) else ""
        self._error = f"write error on {where}{full}: {e.strerror or e}"
        log, self._log = self._log, None
        if log is not None:
            log.abandon()  # the half-written chunk is not retried
            self._synced_before += log.synced_messages
        self._retry_at = time.monotonic() + self.cfg.retry_s
        self.log.error("%s; retrying every %g s", self._error, self.cfg.retry_s)

    # -- health ----------------------------------------------------------------------------
    def health(self) -> Health:
        self.counters["queued"] = self._queue.qsize()
        log = self._log
        self.counters["synced"] = self._synced_before + (log.synced_messages if log else 0)
        if self._error:
            self.set_status("degraded", f"{self._error}; retrying every {self.cfg.retry_s:g} s")
        elif log is not None:
            self.set_status(
                "ok",
                f"recording to {log.part_path} ({log.messages} msgs, {_mb(log):.1f} MB)",
            )
        else:
            self.set_status("ok", f"waiting for messages (logs in {self.out_dir})")
        return super().health()


def _mb(log: McapLog) -> float:
    try:
        return log.file_bytes / 1e6
    except (OSError, ValueError):  # closed meanwhile by the writer thread
        return 0.0


# -- command line ---------------------------------------------------------------------------


def _argparser(prog: str) -> argparse.ArgumentParser:
    ap = service_argparser("recorder", "record the bus into MCAP logs")
    ap.prog = prog

    def error(message: str) -> None:  # one line, exit 2 (the house style)
        print(f"{prog}: {message}", file=sys.stderr)
        raise SystemExit(2)

    ap.error = error  # type: ignore[method-assign]
    ap.add_argument(
        "-o", "--out-dir", default=None, metavar="DIR", help="log folder (default "
        "$XDG_STATE_HOME/asv-nav/logs/<vehicle>)"
    )  # fmt: skip
    ap.add_argument(
        "--topics", nargs="+", default=None, metavar="KEYEXPR",
        help="key expressions under asv/<vehicle>/ to record (default **: everything)",
    )  # fmt: skip
    ap.add_argument(
        "--rotate-min", type=float, default=None, metavar="N", help="new file every N min"
    )
    ap.add_argument("--image-hz", type=float, default=None, help="whole camera frames per s (1)")
    ap.add_argument("--depth-hz", type=float, default=None, help="whole depth images per s (off)")
    return ap


def _overrides(args: argparse.Namespace) -> dict[str, object]:
    ov: dict[str, object] = {}
    for flag, key in (
        ("out_dir", "out_dir"),
        ("topics", "topics"),
        ("rotate_min", "rotate_min"),
        ("image_hz", "image_hz"),
        ("depth_hz", "depth_hz"),
    ):
        value = getattr(args, flag, None)
        if value is not None:
            ov[key] = value
    return ov


def main(argv: list[str] | None = None, prog: str = "asv run recorder") -> int:
    """``asv run recorder`` (``asv record`` is :func:`record_main`): exit 0 after a clean
    stop, 2 on a refused flag or config (one stderr line, before the bus opens)."""
    ap = _argparser(prog)
    try:
        args = ap.parse_args(argv)
        clock.configure()
        if args.log_level:
            log_level(args.log_level)
        load(RecorderConfig, args.config, _overrides(args))
    except SystemExit as e:
        return int(e.code or 0)
    except (clock.ClockError, ConfigError) as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    return run_service(RecorderNode, argv, ap, _overrides)


def record_main(argv: list[str] | None = None) -> int:
    """``asv record [-o DIR] [--topics KEYEXPR...] [--rotate-min N]``: ``asv run recorder``."""
    return main(argv, prog="asv record")


if __name__ == "__main__":
    raise SystemExit(main())
