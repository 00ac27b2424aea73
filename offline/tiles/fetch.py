"""``asv tiles fetch``: pre-download the tiles of a bounding box from an XYZ tile server
into an MBTiles file, for a dashboard with no network on the lake.

The URL template names the tile with ``{z}``, ``{x}`` and ``{y}`` (or ``{-y}``, the TMS
row); the tiles of every zoom that meet the bbox are enumerated with ``mercantile``. The
download is

- resumable: the tiles already in the file are skipped, so running the same command after
  an interruption (Ctrl-C, a lost link, a crash) requests only the missing ones; puts are
  committed every :data:`COMMIT_EVERY` tiles and on exit, so the file is always valid;
- polite: at most ``rate`` requests per second (:class:`RateLimiter`, on an injectable
  clock and sleep), a ``User-Agent`` naming the tool, and a cap on the tile count
  (``max_tiles``) so that a typo in the bbox does not start a bulk download;
- robust: a 429, a 5xx, a timeout or a dropped connection is retried up to ``retries``
  times after 1, 2, 4, ... s (or the server's ``Retry-After``, at most 60 s); a 404 (or
  204) records the tile as missing in the file (table ``asv_missing``, not asked for again
  unless ``retry_missing``); any other answer counts the tile failed (a rerun retries it).

The metadata says ``bounds`` (the bbox, merged with the file's earlier bounds when it
already held tiles), ``center``, ``minzoom``/``maxzoom`` and the ``format`` of the first
tile's ``Content-Type``.

Source: OpenStreetMap wiki "Slippy map tilenames" (the XYZ scheme) and the OSM Foundation
"Tile Usage Policy" (a valid User-Agent, no bulk downloading, honour HTTP caching and 429);
RFC 9110 Sec. 10.2.3 (Retry-After); MBTiles specification 1.3.
"""

from __future__ import annotations

import http.client
import math
import sys
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mercantile
from tqdm import tqdm

from common.mbtiles import MBTiles
from offline.tiles import TileError, parse_zooms

DEFAULT_USER_AGENT = "asv-nav/0.1 (offline tile prefetch for an autonomous surface vessel)"
DEFAULT_RATE = 2.0  # requests per second
DEFAULT_RETRIES = 3  # extra attempts after a 429, 5xx, timeout or dropped connection
DEFAULT_TIMEOUT_S = 20.0  # per request (seconds)
DEFAULT_MAX_TILES = 20000  # refuse bigger downloads unless asked
BACKOFF_BASE_S = 1.0  # first retry delay (seconds), doubled on each retry
BACKOFF_MAX_S = 60.0  # longest retry delay, Retry-After included (seconds)
COMMIT_EVERY = 32  # tiles per transaction
MAX_LAT = 85.0511287798  # web-mercator latitude limit (degrees)
FORMATS = {
    "image/png": "png",
    "image/jpeg": "jpg",
    "image/jpg": "jpg",
    "image/webp": "webp",
    "application/x-protobuf": "pbf",
    "application/vnd.mapbox-vector-tile": "pbf",
}
MAGIC = ((b"\x89PNG", "png"), (b"\xff\xd8\xff", "jpg"), (b"RIFF", "webp"))


# -- pure --------------------------------------------------------------------------------


def check_template(url: str) -> str:
    """``url`` if it is an http(s) tile template with ``{z}``, ``{x}`` and ``{y}`` (or
    ``{-y}``); :class:`TileError` saying what is wrong otherwise."""
    scheme = urllib.parse.urlsplit(url.replace("{", "").replace("}", "")).scheme
    if scheme not in ("http", "https"):
        raise TileError(f"bad --url {url!r}: need an http:// or https:// template")
    lacking = [k for k in ("{z}", "{x}") if k not in url]
    if "{y}" not in url and "{-y}" not in url:
        lacking.append("{y}")
    if lacking:
        raise TileError(f"bad --url {url!r}: lacks {' '.join(lacking)}")
    return url


def tile_url(template: str, z: int, x: int, y: int) -> str:
    """The URL of XYZ tile ``(z, x, y)``: ``{z}``, ``{x}``, ``{y}`` and ``{-y}`` (the TMS row
    ``2**z - 1 - y``) filled in."""
    return (
        template.replace("{z}", str(z))
        .replace("{x}", str(x))
        .replace("{-y}", str((1 << z) - 1 - y))
        .replace("{y}", str(y))
    )


def parse_bbox(spec: str | Sequence[float]) -> tuple[float, float, float, float]:
    """``"W,S,E,N"`` (degrees) or 4 numbers as ``(west, south, east, north)``;
    :class:`TileError` unless -180 <= W < E <= 180 and -85.05 <= S < N <= 85.05."""
    try:
        parts = spec.split(",") if isinstance(spec, str) else list(spec)
        w, s, e, n = (float(p) for p in parts)
    except (TypeError, ValueError):
        raise TileError(f"bad --bbox {spec!r}: expected W,S,E,N in degrees") from None
    if not all(math.isfinite(v) for v in (w, s, e, n)):
        raise TileError(f"bad --bbox {spec!r}: not finite")
    if not (-180 <= w < e <= 180 and -MAX_LAT <= s < n <= MAX_LAT):
        raise TileError(
            f"bad --bbox {spec!r}: need -180 <= W < E <= 180 and "
            f"-{MAX_LAT:.2f} <= S < N <= {MAX_LAT:.2f} (degrees)"
        )
    return (w, s, e, n)


def tile_format(content_type: str, data: bytes, url: str = "") -> str | None:
    """The MBTiles ``format`` of a tile: from its ``Content-Type``, else its magic bytes,
    else the URL's extension; None when none says."""
    ct = content_type.split(";")[0].strip().lower()
    if ct in FORMATS:
        return FORMATS[ct]
    for magic, fmt in MAGIC:
        if data.startswith(magic):
            return fmt
    ext = Path(urllib.parse.urlsplit(url).path).suffix.lower().lstrip(".")
    return {"jpeg": "jpg"}.get(ext, ext) if ext in ("png", "jpg", "jpeg", "webp", "pbf") else None


def backoff_s(attempt: int, retry_after: float | None = None) -> float:
    """The delay before retry ``attempt`` (0 = the first retry), in seconds: the server's
    ``Retry-After`` when it gave one, else ``BACKOFF_BASE_S * 2**attempt``; at most
    :data:`BACKOFF_MAX_S`."""
    d = retry_after if retry_after is not None else BACKOFF_BASE_S * 2**attempt
    return max(0.0, min(BACKOFF_MAX_S, d))


def merge_bounds(
    a: Sequence[float] | None, b: Sequence[float]
) -> tuple[float, float, float, float]:
    """The smallest (w, s, e, n) holding both boxes (``a`` may be None)."""
    if a is None:
        return (b[0], b[1], b[2], b[3])
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


@dataclass
class RateLimiter:
    """At most ``rate`` calls of :meth:`wait` per second: each returns no sooner than
    ``1 / rate`` seconds (of ``clock``) after the previous one returned, sleeping with
    ``sleep`` (which must let ``clock`` advance). ``rate <= 0`` waits never."""

    rate: float
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    _next: float | None = field(default=None, repr=False)

    def wait(self) -> None:
        """Block until the next call is allowed, then book the one after."""
        if self.rate <= 0:
            return
        now = self.clock()
        while self._next is not None and now < self._next:
            self.sleep(self._next - now)
            now = self.clock()
        self._next = now + 1.0 / self.rate


# -- HTTP ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Reply:
    """One HTTP answer: ``status``, ``body`` (empty for an error), ``content_type`` and the
    ``Retry-After`` delay in seconds when the server gave one as a number."""

    status: int
    body: bytes = b""
    content_type: str = ""
    retry_after: float | None = None


Getter = Callable[[str], Reply]
TRANSIENT = (OSError, http.client.HTTPException)  # timeouts, refused or dropped connections


def make_getter(
    user_agent: str = DEFAULT_USER_AGENT,
    timeout: float = DEFAULT_TIMEOUT_S,
    proxies: Mapping[str, str] | None = None,
) -> Getter:
    """A ``get(url) -> Reply`` on ``urllib`` with ``user_agent`` and ``timeout`` (seconds)
    per request; ``proxies`` None takes the environment's, ``{}`` connects directly. A
    timeout or a connection error raises (one of :data:`TRANSIENT`)."""
    handlers: list[urllib.request.BaseHandler] = []
    if proxies is not None:
        handlers.append(urllib.request.ProxyHandler(dict(proxies)))
    opener = urllib.request.build_opener(*handlers)
    headers = {"User-Agent": user_agent, "Accept": "image/*,*/*;q=0.5"}

    def get(url: str) -> Reply:
        req = urllib.request.Request(url, headers=headers)
        try:
            with opener.open(req, timeout=timeout) as r:
                return Reply(r.status, r.read(), r.headers.get("Content-Type", ""))
        except urllib.error.HTTPError as e:
            with e:
                return Reply(e.code, b"", e.headers.get("Content-Type", ""), _retry_after(e))

    return get


def _retry_after(e: urllib.error.HTTPError) -> float | None:
    try:
        return float(e.headers.get("Retry-After", ""))
    except (TypeError, ValueError):
        return None  # absent, or an HTTP date (then the exponential backoff applies)


@dataclass(frozen=True)
class Outcome:
    """What became of one tile: ``status`` ``"fetched"``, ``"missing"`` (404/204) or
    ``"failed"``; the ``reply`` that decided it (None after an exception), ``requests``
    made and a ``reason`` for a failure."""

    status: str
    reply: Reply | None
    requests: int
    reason: str = ""


def fetch_one(
    get: Getter,
    url: str,
    limiter: RateLimiter,
    retries: int = DEFAULT_RETRIES,
    sleep: Callable[[float], None] = time.sleep,
) -> Outcome:
    """Request ``url`` (each attempt through ``limiter``), retrying a 429, 5xx or
    :data:`TRANSIENT` error up to ``retries`` times after :func:`backoff_s`."""
    reason = ""
    for attempt in range(retries + 1):
        limiter.wait()
        try:
            r = get(url)
        except TRANSIENT as e:
            reason, retry_after = f"{type(e).__name__}: {e}", None
        else:
            if r.status == 200 and r.body and not r.content_type.startswith("text/"):
                return Outcome("fetched", r, attempt + 1)
            if r.status in (404, 204) or (r.status == 200 and not r.body):
                return Outcome("missing", r, attempt + 1)
            reason, retry_after = f"HTTP {r.status} {r.content_type}".strip(), r.retry_after
            if not (r.status == 429 or 500 <= r.status < 600):
                return Outcome("failed", r, attempt + 1, reason)
        if attempt < retries:
            sleep(backoff_s(attempt, retry_after))
    return Outcome("failed", None, retries + 1, reason)


# -- the download ----------------------------------------------------------------------


class Interrupted(KeyboardInterrupt):
    """Ctrl-C (or a KeyboardInterrupt from a hook) during :func:`fetch_tiles`: the file
    holds every tile fetched so far; ``summary`` is the partial summary."""

    def __init__(self, summary: dict[str, Any]):
        super().__init__("interrupted")
        self.summary = summary


def fetch_tiles(
    url: str,
    bbox: str | Sequence[float],
    zooms: str | int | range | tuple[int, int],
    out: str | Path,
    *,
    rate: float = DEFAULT_RATE,
    retries: int = DEFAULT_RETRIES,
    user_agent: str = DEFAULT_USER_AGENT,
    timeout: float = DEFAULT_TIMEOUT_S,
    max_tiles: int = DEFAULT_MAX_TILES,
    retry_missing: bool = False,
    name: str | None = None,
    attribution: str | None = None,
    progress: bool = True,
    get: Getter | None = None,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    on_tile: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """Download the tiles of ``bbox`` (W, S, E, N degrees) at ``zooms`` from template
    ``url`` into ``out`` (created, or resumed: its tiles are skipped), at most ``rate``
    requests per second of ``clock``. ``get`` replaces the urllib getter (tests), and
    ``on_tile({"z", "x", "y", "status"})`` is called after each tile is settled.

    Returns the summary: ``fetched``, ``skipped`` (already in the file), ``missing``
    (404: this run's and, not asked again, earlier runs'), ``failed``, ``bytes`` fetched,
    ``requests``, ``seconds`` (of ``clock``), ``format``, ``path``. Raises
    :class:`TileError` for bad input (nothing written) and :class:`Interrupted` (a
    KeyboardInterrupt carrying the partial summary) on Ctrl-C, the file valid.
    """
    check_template(url)
    box = parse_bbox(bbox)
    zr = parse_zooms(zooms)
    if rate < 0 or retries < 0:
        raise TileError("--rate and --retries must not be negative")
    todo = list(mercantile.tiles(*box, list(zr)))
    if len(todo) > max_tiles:
        raise TileError(
            f"bbox {box} at zoom {zr.start}-{zr.stop - 1} is {len(todo)} tiles, more than "
            f"--max-tiles {max_tiles} (tile servers forbid bulk downloads)"
        )
    get = get or make_getter(user_agent, timeout)
    limiter = RateLimiter(rate, clock, sleep)
    t0 = clock()
    s: dict[str, Any] = {
        "path": str(out),
        "tiles": len(todo),
        "fetched": 0,
        "skipped": 0,
        "missing": 0,
        "failed": 0,
        "bytes": 0,
        "requests": 0,
        "format": None,
        "seconds": 0.0,
    }
    with MBTiles(out, mode="w", batch=COMMIT_EVERY) as mb:
        have, gone = mb.keys(), mb.missing()
        old = mb.metadata()
        s["format"] = old.get("format")
        bounds = merge_bounds(old.get("bounds") if have else None, box)
        lo = min(zr.start, old["minzoom"]) if have and "minzoom" in old else zr.start
        hi = max(zr.stop - 1, old["maxzoom"]) if have and "maxzoom" in old else zr.stop - 1
        mb.set_metadata(
            name=name or old.get("name") or Path(out).stem,
            bounds=bounds,
            center=((bounds[0] + bounds[2]) / 2, (bounds[1] + bounds[3]) / 2, lo),
            minzoom=lo,
            maxzoom=hi,
            type=old.get("type", "baselayer"),
            attribution=attribution or old.get("attribution"),
            description=old.get("description")
            or f"fetched from {urllib.parse.urlsplit(url).netloc} by asv tiles fetch",
        )
        bar = tqdm(
            total=len(todo), desc="tiles", unit="tile", file=sys.stderr, disable=not progress
        )
        try:
            for t in todo:
                key = (t.z, t.x, t.y)
                if key in have:
                    status = "skipped"
                elif key in gone and not retry_missing:
                    status = "missing"
                else:
                    tu = tile_url(url, *key)
                    o = fetch_one(get, tu, limiter, retries, sleep)
                    s["requests"] += o.requests
                    status = o.status
                    if o.status == "fetched" and o.reply is not None:
                        mb.put(*key, o.reply.body)
                        s["bytes"] += len(o.reply.body)
                        if s["format"] is None:
                            s["format"] = tile_format(o.reply.content_type, o.reply.body, tu)
                            if s["format"] is not None:
                                mb.set_metadata(format=s["format"])
                    elif o.status == "missing":
                        mb.mark_missing(*key)
                    else:
                        bar.write(f"tile {t.z}/{t.x}/{t.y}: failed ({o.reason})", file=sys.stderr)
                s[status] += 1
                bar.update()
                if on_tile is not None:
                    on_tile({"z": t.z, "x": t.x, "y": t.y, "status": status})
        except KeyboardInterrupt:
            s["seconds"] = round(clock() - t0, 3)
            s["interrupted"] = True
            raise Interrupted(s) from None
        finally:
            bar.close()
    s["seconds"] = round(clock() - t0, 3)
    return s


def summary_line(s: Mapping[str, Any]) -> str:
    """The one-line summary of :func:`fetch_tiles`."""
    mb = s["bytes"] / 1e6
    head = "interrupted: " if s.get("interrupted") else ""
    return (
        f"{head}fetched {s['fetched']}, skipped {s['skipped']}, missing {s['missing']}, "
        f"failed {s['failed']} of {s['tiles']} tiles; {mb:.2f} MB in {s['requests']} "
        f"requests, {s['seconds']:.1f} s -> {s['path']}"
    )
