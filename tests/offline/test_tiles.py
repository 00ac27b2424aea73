"""offline/tiles: ``asv tiles build`` (tile counts from the web-mercator formulas, pixels
at the right lon/lat on a synthetic GeoTIFF) and ``asv tiles fetch`` against a tile server
on 127.0.0.1 (404s, a 503 retried, interruption and resume, the rate limit on a fake
clock). The expected tiles and pixel positions are computed here from the OSM "Slippy map
tilenames" formulas, not with mercantile or the code under test."""

from __future__ import annotations

import io
import math
import re
import sqlite3
import threading
import warnings
from collections import Counter
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
import rasterio
from affine import Affine
from rasterio.errors import NotGeoreferencedWarning

from common.mbtiles import MBTiles
from offline.tiles import TileError, parse_zooms
from offline.tiles.build import LAND, WATER, build_tiles, default_zooms, encode_png
from offline.tiles.cli import main
from offline.tiles.fetch import Interrupted, RateLimiter, fetch_tiles, make_getter

ROOT = Path(__file__).resolve().parents[2]

# -- the web-mercator formulas, written out independently ----------------------------------


def tile_x(lon: float, z: int) -> int:
    return math.floor((lon + 180.0) / 360.0 * 2**z)


def tile_y(lat: float, z: int) -> int:
    phi = math.radians(lat)
    return math.floor((1.0 - math.log(math.tan(phi) + 1.0 / math.cos(phi)) / math.pi) / 2 * 2**z)


def expected_tiles(w: float, s: float, e: float, n: float, zooms: range) -> set[tuple]:
    return {
        (z, x, y)
        for z in zooms
        for x in range(tile_x(w, z), tile_x(e, z) + 1)
        for y in range(tile_y(n, z), tile_y(s, z) + 1)
    }


def pixel_lonlat(z: int, x: int, y: int) -> tuple[np.ndarray, np.ndarray]:
    """lon, lat (256, 256) degrees of the centres of the pixels of XYZ tile (z, x, y)."""
    k = (np.arange(256) + 0.5) / 256
    lon = (x + k) / 2**z * 360.0 - 180.0
    lat = np.degrees(np.arctan(np.sinh(np.pi * (1 - 2 * (y + k) / 2**z))))
    return np.broadcast_to(lon[None, :], (256, 256)), np.broadcast_to(lat[:, None], (256, 256))


def decode(png: bytes) -> np.ndarray:
    """RGBA (H, W, 4) uint8 of a PNG, decoded by matplotlib (Pillow)."""
    a = mpimg.imread(io.BytesIO(png), format="png")
    return np.rint(a * 255).astype(np.uint8)


# -- build -------------------------------------------------------------------------------

# A water probability on EPSG:4326: water (1) west of BOUNDARY_LON, land (0) east of it, a
# strip of nodata along the north edge.
# N puts the south edges of the raster and of the strip 0.09 and 0.17 z16 pixel rows above a
# row centre, so that a one-pixel shift either way moves a checked pixel across them.
W, N, RES = 9.0031, 46.978707, 0.0001  # north-west corner and pixel (degrees)
COLS, ROWS, NODATA_ROWS = 370, 260, 20
BOUNDARY_LON = W + 180 * RES
E, S = W + COLS * RES, N - ROWS * RES


@pytest.fixture
def split_tif(tmp_path: Path) -> Path:
    p = np.zeros((ROWS, COLS), np.float32)
    p[:, :180] = 1.0
    p[:NODATA_ROWS, :] = -1.0
    f = tmp_path / "split.tif"
    with rasterio.open(
        f,
        "w",
        driver="GTiff",
        width=COLS,
        height=ROWS,
        count=1,
        dtype="float32",
        crs="EPSG:4326",
        transform=Affine(RES, 0.0, W, 0.0, -RES, N),
        nodata=-1.0,
    ) as ds:
        ds.write(p, 1)
    return f


def test_build_writes_every_tile_of_the_bbox_with_metadata(split_tif: Path, tmp_path: Path) -> None:
    out = tmp_path / "split.mbtiles"
    s = build_tiles(split_tif, out, "12-15", progress=False)
    want = expected_tiles(W, S, E, N, range(12, 16))
    with MBTiles(out) as mb:
        assert mb.keys() == want
        m = mb.metadata()
    assert s["tiles"] == len(want) and s["zooms"] == [12, 15] and s["kind"] == "probability"
    assert m["bounds"] == pytest.approx((W, S, E, N), abs=1e-6)
    assert (m["minzoom"], m["maxzoom"], m["format"], m["type"]) == (12, 15, "png", "baselayer")
    assert m["center"][:2] == pytest.approx(((W + E) / 2, (S + N) / 2), abs=1e-6)
    assert 12 <= m["center"][2] <= 15
    assert m["name"] == "split" and m["attribution"] and m["description"]


def test_build_pixels_sit_at_the_right_lon_lat(split_tif: Path, tmp_path: Path) -> None:
    out = tmp_path / "split16.mbtiles"
    build_tiles(split_tif, out, 16, progress=False)
    # 0.3 tile pixel off every edge (degrees): beyond the warper's 0.125 px approximation
    mx = 0.3 * 360 / 2**16 / 256
    my = mx * math.cos(math.radians(S))
    water = np.array([*WATER, 255], np.uint8)
    land = np.array([*LAND, 255], np.uint8)
    top = N - NODATA_ROWS * RES  # the nodata strip's south edge
    seen = Counter()
    with MBTiles(out) as mb:
        for z, x, y in sorted(mb.keys()):
            rgba = decode(mb.get(z, x, y))
            lon, lat = pixel_lonlat(z, x, y)
            inside_lon = (lon > W + mx) & (lon < E - mx)
            data = inside_lon & (lat > S + my) & (lat < top - my)
            masks = {
                "water": data & (lon < BOUNDARY_LON - mx),
                "land": data & (lon > BOUNDARY_LON + mx),
                "outside": (lon < W - mx) | (lon > E + mx) | (lat < S - my) | (lat > N + my),
                "nodata": inside_lon & (lat > top + my) & (lat < N - my),
            }
            for kind, mask in masks.items():
                seen[kind] += int(mask.sum())
                if kind == "water":
                    assert (rgba[mask] == water).all(), (z, x, y, kind)
                elif kind == "land":
                    assert (rgba[mask] == land).all(), (z, x, y, kind)
                else:
                    assert (rgba[mask][:, 3] == 0).all(), (z, x, y, kind)
            # the tile holding the boundary's middle has both colours, split at its column
            mid_lat = (S + N - NODATA_ROWS * RES) / 2
            if (x, y) == (tile_x(BOUNDARY_LON, z), tile_y(mid_lat, z)):
                col = (BOUNDARY_LON + 180) / 360 * 2**z * 256 - x * 256
                row = int(np.argmin(np.abs(lat[:, 0] - mid_lat)))
                assert (rgba[row, : int(col) - 8] == water).all()
                assert (rgba[row, int(col) + 8 :] == land).all()
                seen["boundary"] += 1
    assert seen["boundary"] == 1
    assert min(seen["water"], seen["land"], seen["outside"], seen["nodata"]) > 1000, seen


def test_build_of_a_colour_raster_stretches_to_8_bit(tmp_path: Path) -> None:
    f = tmp_path / "rgb.tif"
    a = np.full((3, 100, 100), 300, np.uint16)
    a[:, :, 50:] = 3000
    a[0, :, 50:] = 2000  # red band stretched to its own limits
    with rasterio.open(
        f,
        "w",
        driver="GTiff",
        width=100,
        height=100,
        count=3,
        dtype="uint16",
        crs="EPSG:32632",
        transform=Affine(10.0, 0.0, 500000.0, 0.0, -10.0, 5202000.0),
    ) as ds:
        ds.write(a)
        ds.descriptions = ("B04", "B03", "B02")
    out = tmp_path / "rgb.mbtiles"
    s = build_tiles(f, out, 15, progress=False)
    assert s["kind"] == "rgb"
    colours: set[tuple[int, ...]] = set()
    with MBTiles(out) as mb:
        for key in mb.keys():
            rgba = decode(mb.get(*key))
            colours |= {tuple(c) for c in rgba[rgba[..., 3] == 255][:, :3]}
    assert (0, 0, 0) in colours and (255, 255, 255) in colours


def test_the_example_lake_builds_in_a_few_hundred_tiles(tmp_path: Path) -> None:
    from offline.tiles.build import DEMO_ZOOMS

    s = build_tiles(ROOT / "mission/examples/lake/prob.tif", tmp_path / "lake.mbtiles", DEMO_ZOOMS)
    assert 0 < s["tiles"] <= 300 and s["empty"] == 0
    w, so, e, n = s["bounds"]
    assert 8.9 < w < e < 9.1 and 46.9 < so < n < 47.0


def test_default_zooms_follow_the_raster_pixel() -> None:
    # web-mercator pixel at zoom z: 40075016.686 m / (256 * 2**z); z14 = 9.55 m, z13 = 19.1 m
    assert default_zooms(14.66) == range(12, 15)
    assert default_zooms(9.56) == range(12, 15)
    assert default_zooms(9.5) == range(12, 16)
    assert default_zooms(0.05) == range(12, 19)  # capped at 18
    assert default_zooms(500.0) == range(9, 10)  # coarse: one zoom


def test_zoom_specs() -> None:
    assert parse_zooms("12-18") == range(12, 19)
    assert parse_zooms("15") == range(15, 16)
    for bad in ("18-12", "x", "12-", "-3", "12-40", ""):
        with pytest.raises(TileError, match="bad zoom"):
            parse_zooms(bad)


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_build_cli_refuses_bad_input_in_one_line(
    split_tif: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "o.mbtiles"
    text = tmp_path / "notes.tif"
    text.write_text("not a raster")
    nocrs = tmp_path / "nocrs.tif"
    with warnings.catch_warnings():  # the test's own write of an ungeoreferenced raster
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        with rasterio.open(
            nocrs, "w", driver="GTiff", width=8, height=8, count=1, dtype="float32"
        ) as ds:
            ds.write(np.zeros((8, 8), np.float32), 1)
    cases = [
        ((str(tmp_path / "absent.tif"),), "no such raster"),
        ((str(text),), "not a readable raster"),
        ((str(nocrs),), "no CRS"),
        ((str(split_tif), "--zoom", "18-12"), "bad zoom"),
        ((str(split_tif), "--zoom", "twelve"), "bad zoom"),
        ((str(split_tif), "--bands", "1,2"), "--bands"),
    ]
    for args, reason in cases:
        rc, _, err = _cli(capsys, "build", *args, "-o", str(out), "--quiet")
        assert rc == 2, args
        assert reason in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
    rc, stdout, _ = _cli(capsys, "build", str(split_tif), "-o", str(out), "--zoom", "13", "--quiet")
    assert rc == 0 and "tiles" in stdout and out.exists()


# -- fetch ---------------------------------------------------------------------------------


class TileServer:
    """A tile server on 127.0.0.1 (port 0) serving ``/{z}/{x}/{y}.png`` as generated PNGs:
    404 for ``not_found``, 503 once for each of ``fail_once``, always 503 for
    ``always_fail``; counts requests per tile and records the User-Agent."""

    def __init__(self) -> None:
        self.not_found: set[tuple[int, int, int]] = set()
        self.fail_once: set[tuple[int, int, int]] = set()
        self.always_fail: set[tuple[int, int, int]] = set()
        self.retry_after: str | None = None
        self.requests: Counter[tuple[int, int, int]] = Counter()
        self.agents: set[str] = set()
        self.lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 - http.server's name
                m = re.fullmatch(r"/(\d+)/(\d+)/(\d+)\.png", self.path)
                if m is None:
                    self.send_error(400)
                    return
                key = (int(m[1]), int(m[2]), int(m[3]))
                with server.lock:
                    server.requests[key] += 1
                    server.agents.add(self.headers.get("User-Agent", ""))
                    first_failure = key in server.fail_once
                    server.fail_once.discard(key)
                if key in server.not_found:
                    self.send_error(404)
                elif first_failure or key in server.always_fail:
                    self.send_response(503)
                    if server.retry_after is not None:
                        self.send_header("Retry-After", server.retry_after)
                    self.send_header("Content-Length", "0")
                    self.end_headers()
                else:
                    body = server.png(*key)
                    self.send_response(200)
                    self.send_header("Content-Type", "image/png")
                    self.send_header("Content-Length", str(len(body)))
                    self.end_headers()
                    self.wfile.write(body)

            def log_message(self, *args: object) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/{{z}}/{{x}}/{{y}}.png"
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.02,), daemon=True)
        self.thread.start()

    @staticmethod
    def png(z: int, x: int, y: int) -> bytes:
        a = np.zeros((4, 4, 4), np.uint8)
        a[...] = (z * 10 % 256, x % 256, y % 256, 255)
        return encode_png(a)

    def total(self) -> int:
        with self.lock:
            return sum(self.requests.values())

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join()


class FakeClock:
    """A clock whose ``sleep`` advances it (no real waiting); records the sleeps."""

    def __init__(self) -> None:
        self.t = 1000.0
        self.sleeps: list[float] = []

    def clock(self) -> float:
        return self.t

    def sleep(self, d: float) -> None:
        self.sleeps.append(d)
        self.t += d


@pytest.fixture
def server() -> Iterator[TileServer]:
    s = TileServer()
    yield s
    s.close()


BBOX = (9.0, 46.953, 9.04, 46.981)  # the example lake (degrees)
ZOOMS = range(13, 16)


def _fetch(server: TileServer, out: Path, fake: FakeClock, **kw: object) -> dict:
    return fetch_tiles(
        server.url,
        BBOX,
        ZOOMS,
        out,
        progress=False,
        get=make_getter("asv-test/1", timeout=10.0, proxies={}),  # never through a proxy
        clock=fake.clock,
        sleep=fake.sleep,
        **kw,  # type: ignore[arg-type]
    )


def test_fetch_gets_every_tile_counts_404s_and_retries_a_503(
    server: TileServer, tmp_path: Path
) -> None:
    want = expected_tiles(*BBOX, ZOOMS)
    order = sorted(want)
    gone, flaky = order[3], order[7]
    server.not_found.add(gone)
    server.fail_once.add(flaky)
    out = tmp_path / "f.mbtiles"
    fake = FakeClock()
    s = _fetch(server, out, fake, rate=2.0, retries=3)
    assert s["tiles"] == len(want)
    assert (s["fetched"], s["missing"], s["failed"], s["skipped"]) == (len(want) - 1, 1, 0, 0)
    assert server.requests[flaky] == 2 and server.requests[gone] == 1
    assert set(server.requests) == want and s["requests"] == len(want) + 1
    assert 1.0 in fake.sleeps  # the backoff before the 503's retry
    assert server.agents == {"asv-test/1"}
    with MBTiles(out) as mb:
        assert mb.keys() == want - {gone}
        assert mb.missing() == {gone}
        assert mb.get(*flaky) == TileServer.png(*flaky)
        assert s["bytes"] == sum(len(mb.get(*k)) for k in mb.keys())
        m = mb.metadata()
    assert m["bounds"] == pytest.approx(BBOX)
    assert (m["minzoom"], m["maxzoom"], m["format"]) == (13, 15, "png")

    again = _fetch(server, out, fake)  # nothing left to ask, the 404 not asked again
    assert (again["fetched"], again["skipped"], again["missing"], again["requests"]) == (
        0,
        len(want) - 1,
        1,
        0,
    )
    assert server.requests[gone] == 1


def test_an_interrupted_fetch_leaves_a_valid_file_and_resumes(
    server: TileServer, tmp_path: Path
) -> None:
    want = expected_tiles(*BBOX, ZOOMS)
    out = tmp_path / "i.mbtiles"
    n_stop = 5
    fetched: list[dict] = []

    def stop_after(event: dict) -> None:
        if event["status"] == "fetched":
            fetched.append(event)
            if len(fetched) == n_stop:
                raise KeyboardInterrupt

    with pytest.raises(Interrupted) as info:
        _fetch(server, out, FakeClock(), on_tile=stop_after)
    assert info.value.summary["fetched"] == n_stop and info.value.summary["interrupted"]
    db = sqlite3.connect(out)  # a valid SQLite/MBTiles file, as any reader sees it
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert db.execute("SELECT COUNT(*) FROM tiles").fetchone()[0] == n_stop
    db.close()
    first = Counter(server.requests)
    assert server.total() == n_stop

    s = _fetch(server, out, FakeClock())
    assert (s["skipped"], s["fetched"]) == (n_stop, len(want) - n_stop)
    second = server.requests - first
    assert set(second) == want - set(first) and all(v == 1 for v in second.values())
    with MBTiles(out) as mb:
        assert mb.keys() == want


def test_the_rate_limit_spaces_requests_on_the_fake_clock(
    server: TileServer, tmp_path: Path
) -> None:
    fake = FakeClock()
    stamps: list[float] = []
    real = make_getter("asv-test/1", timeout=10.0, proxies={})

    def get(url: str):  # noqa: ANN202 - the getter's own type
        stamps.append(fake.t)
        return real(url)

    rate = 4.0
    s = fetch_tiles(
        server.url,
        BBOX,
        ZOOMS,
        tmp_path / "r.mbtiles",
        rate=rate,
        progress=False,
        get=get,
        clock=fake.clock,
        sleep=fake.sleep,
    )
    k = len(stamps)
    assert k == s["requests"] == len(expected_tiles(*BBOX, ZOOMS)) and k > 10
    assert stamps[-1] - stamps[0] >= (k - 1) / rate - 1e-9
    assert min(np.diff(stamps)) >= 1 / rate - 1e-9
    assert s["seconds"] >= (k - 1) / rate - 1e-9


def test_rate_limiter_alone() -> None:
    fake = FakeClock()
    lim = RateLimiter(2.0, fake.clock, fake.sleep)
    t0 = fake.t
    for _ in range(7):
        lim.wait()
    assert fake.t - t0 == pytest.approx(3.0)
    fake.t += 10  # idle: the next call does not wait
    n = len(fake.sleeps)
    lim.wait()
    assert len(fake.sleeps) == n


def test_a_tile_that_keeps_failing_is_counted_failed_after_the_retries(
    server: TileServer, tmp_path: Path
) -> None:
    bad = sorted(expected_tiles(*BBOX, ZOOMS))[0]
    server.always_fail.add(bad)
    server.retry_after = "7"
    fake = FakeClock()
    s = _fetch(server, tmp_path / "x.mbtiles", fake, retries=2, rate=0)
    assert s["failed"] == 1 and server.requests[bad] == 3
    assert fake.sleeps == [7.0, 7.0]  # the server's Retry-After, once per retry
    with MBTiles(tmp_path / "x.mbtiles") as mb:
        assert not mb.has(*bad) and bad not in mb.missing()


def test_fetch_cli(
    server: TileServer,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    for var in ("http_proxy", "HTTP_PROXY", "https_proxy", "HTTPS_PROXY", "all_proxy"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("no_proxy", "127.0.0.1")
    out = tmp_path / "c.mbtiles"
    bbox = ",".join(map(str, BBOX))
    base = ["fetch", "--url", server.url, "--bbox", bbox, "-o", str(out), "--quiet"]
    rc, stdout, _ = _cli(capsys, *base, "--zoom", "13-14", "--rate", "0", "--user-agent", "me/2")
    assert rc == 0
    assert re.search(r"fetched \d+, skipped 0, missing 0, failed 0", stdout), stdout
    assert server.agents == {"me/2"}
    for args, reason in [
        (["--zoom", "14-13"], "bad zoom"),
        (["--zoom", "13", "--bbox", "9,47,8,48"], "bad --bbox"),
        (["--zoom", "13", "--bbox", "nine"], "bad --bbox"),
        (["--zoom", "13", "--url", "file:///etc/{z}/{x}/{y}"], "http"),
        (["--zoom", "13", "--url", "http://127.0.0.1:1/{z}/{x}.png"], "{y}"),
        (["--zoom", "0-18", "--max-tiles", "100"], "max-tiles"),
    ]:
        n = server.total()
        rc, _, err = _cli(capsys, *base, *args)
        assert rc == 2 and reason in err and len(err.strip().splitlines()) == 1, (args, err)
        assert server.total() == n
