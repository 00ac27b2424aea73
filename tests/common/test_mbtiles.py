"""common/mbtiles.py: the MBTiles 1.3 reader/writer (round trip, the TMS row flip checked
with raw SQL, batched commits, read-only opening, refusal of files that are not MBTiles)."""

from __future__ import annotations

import sqlite3
import threading
from pathlib import Path

import pytest

from common.mbtiles import MBTiles, MBTilesError


def _write(path: Path, tiles: dict[tuple[int, int, int], bytes], **meta: object) -> None:
    with MBTiles(path, mode="w") as mb:
        for (z, x, y), data in tiles.items():
            mb.put(z, x, y, data)
        if meta:
            mb.set_metadata(meta)


def test_round_trip_of_tiles_and_typed_metadata(tmp_path: Path) -> None:
    f = tmp_path / "a.mbtiles"
    tiles = {(0, 0, 0): b"\x89PNG zero", (3, 2, 1): b"three", (15, 17000, 11500): bytes(range(256))}
    _write(
        f,
        tiles,
        name="lake",
        format="png",
        bounds=(9.0, 46.95, 9.04, 46.98),
        center=(9.02, 46.965, 14),
        minzoom=0,
        maxzoom=15,
        type="baselayer",
    )
    with MBTiles(f) as mb:
        for (z, x, y), data in tiles.items():
            assert mb.get(z, x, y) == data
            assert mb.has(z, x, y)
        assert mb.get(3, 2, 2) is None and not mb.has(3, 2, 2)
        assert mb.get(3, 8, 0) is None  # out of range: no such tile, no error
        assert mb.count() == 3 and mb.count(3) == 1
        assert mb.keys() == set(tiles)
        m = mb.metadata()
    assert m["bounds"] == (9.0, 46.95, 9.04, 46.98)
    assert all(isinstance(v, float) for v in m["bounds"])
    assert m["center"] == (9.02, 46.965, 14)
    assert m["minzoom"] == 0 and m["maxzoom"] == 15
    assert isinstance(m["minzoom"], int) and isinstance(m["maxzoom"], int)
    assert (m["name"], m["format"], m["type"]) == ("lake", "png", "baselayer")


def test_rows_are_in_tms_order_in_sqlite(tmp_path: Path) -> None:
    f = tmp_path / "tms.mbtiles"
    _write(f, {(3, 2, 1): b"a", (10, 5, 1000): b"b"})
    db = sqlite3.connect(f)
    rows = set(db.execute("SELECT zoom_level, tile_column, tile_row, tile_data FROM tiles"))
    idx = db.execute("SELECT sql FROM sqlite_master WHERE name='tile_index'").fetchone()[0]
    db.close()
    assert rows == {(3, 2, 2**3 - 1 - 1, b"a"), (10, 5, 2**10 - 1 - 1000, b"b")}
    assert "UNIQUE" in idx.upper()


def test_a_tile_written_by_raw_sql_in_tms_is_read_back_in_xyz(tmp_path: Path) -> None:
    f = tmp_path / "raw.mbtiles"
    _write(f, {})
    db = sqlite3.connect(f)
    db.execute("INSERT INTO tiles VALUES (2, 1, 0, ?)", (b"south row",))  # TMS row 0 = south
    db.commit()
    db.close()
    with MBTiles(f) as mb:
        assert mb.get(2, 1, 3) == b"south row"  # XYZ row 3 = south at z=2


def test_put_replaces_and_out_of_range_put_is_refused(tmp_path: Path) -> None:
    f = tmp_path / "r.mbtiles"
    with MBTiles(f, mode="w") as mb:
        mb.put(1, 0, 0, b"old")
        mb.put(1, 0, 0, b"new")
        assert mb.count() == 1 and mb.get(1, 0, 0) == b"new"
        with pytest.raises(ValueError):
            mb.put(1, 2, 0, b"x")


def test_missing_marks_survive_and_a_put_clears_them(tmp_path: Path) -> None:
    f = tmp_path / "m.mbtiles"
    with MBTiles(f, mode="w") as mb:
        mb.mark_missing(4, 3, 2)
        mb.mark_missing(4, 3, 3)
    with MBTiles(f) as mb:
        assert mb.missing() == {(4, 3, 2), (4, 3, 3)}
    with MBTiles(f, mode="w") as mb:
        mb.put(4, 3, 3, b"came back")
    with MBTiles(f) as mb:
        assert mb.missing() == {(4, 3, 2)} and mb.keys() == {(4, 3, 3)}


def test_batches_are_committed_so_an_abandoned_writer_leaves_a_valid_file(tmp_path: Path) -> None:
    f = tmp_path / "b.mbtiles"
    mb = MBTiles(f, mode="w", batch=4)
    for i in range(10):
        mb.put(5, i, 0, b"t%d" % i)
    with MBTiles(f) as reader:  # a concurrent reader sees the committed batches only
        assert reader.count() == 8
    mb._db.close()  # the process dies without close(): the open batch is rolled back
    with MBTiles(f) as mb2:
        assert mb2.count() == 8
        assert mb2.get(5, 7, 0) == b"t7"


def test_close_on_an_exception_commits_what_was_put(tmp_path: Path) -> None:
    f = tmp_path / "e.mbtiles"
    with pytest.raises(KeyboardInterrupt), MBTiles(f, mode="w", batch=100) as mb:
        mb.put(2, 0, 0, b"a")
        mb.put(2, 1, 0, b"b")
        raise KeyboardInterrupt
    with MBTiles(f) as mb:
        assert mb.count() == 2


def test_a_writer_resumes_an_existing_file(tmp_path: Path) -> None:
    f = tmp_path / "w.mbtiles"
    _write(f, {(1, 0, 0): b"a"}, name="x")
    with MBTiles(f, mode="w") as mb:
        mb.put(1, 1, 1, b"b")
        mb.set_metadata(format="png")
    with MBTiles(f) as mb:
        assert mb.keys() == {(1, 0, 0), (1, 1, 1)}
        assert mb.metadata() == {"name": "x", "format": "png"}


def test_reading_is_read_only_and_creates_nothing(tmp_path: Path) -> None:
    f = tmp_path / "ro.mbtiles"
    with pytest.raises(MBTilesError, match="no such file"):
        MBTiles(f)
    assert not f.exists()
    _write(f, {(0, 0, 0): b"a"})
    before = f.read_bytes()
    with MBTiles(f) as mb:
        with pytest.raises(MBTilesError, match="read-only"):
            mb.put(0, 0, 0, b"b")
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            mb._db.execute("DELETE FROM tiles")
    assert f.read_bytes() == before


def test_a_reader_is_shared_by_threads(tmp_path: Path) -> None:
    f = tmp_path / "t.mbtiles"
    tiles = {(8, x, y): b"%d,%d" % (x, y) for x in range(16) for y in range(16)}
    _write(f, tiles)
    errors: list[BaseException] = []
    with MBTiles(f) as mb:

        def work() -> None:
            try:
                for _ in range(5):
                    for (z, x, y), data in tiles.items():
                        assert mb.get(z, x, y) == data
            except BaseException as e:  # noqa: BLE001 - reported below
                errors.append(e)

        threads = [threading.Thread(target=work) for _ in range(6)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert not errors, errors


def test_files_that_are_not_mbtiles_are_refused_with_the_reason(tmp_path: Path) -> None:
    junk = tmp_path / "junk.mbtiles"
    junk.write_bytes(b"this is not a database at all, just some text" * 50)
    with pytest.raises(MBTilesError, match="not an SQLite database"):
        MBTiles(junk)
    with pytest.raises(MBTilesError, match="not an SQLite database"):
        MBTiles(junk, mode="w")

    other = tmp_path / "other.sqlite"
    db = sqlite3.connect(other)
    db.execute("CREATE TABLE birds (name TEXT)")
    db.commit()
    db.close()
    with pytest.raises(MBTilesError, match="no 'tiles' table.*birds"):
        MBTiles(other)
    with pytest.raises(MBTilesError, match="no 'tiles' table"):
        MBTiles(other, mode="w")  # never turned into an MBTiles

    cols = tmp_path / "cols.mbtiles"
    db = sqlite3.connect(cols)
    db.execute("CREATE TABLE tiles (zoom_level INTEGER, x INTEGER, y INTEGER, data BLOB)")
    db.commit()
    db.close()
    with pytest.raises(MBTilesError, match="lacks"):
        MBTiles(cols)


def test_malformed_metadata_is_named(tmp_path: Path) -> None:
    f = tmp_path / "meta.mbtiles"
    _write(f, {}, bounds="9,46,9.1")
    with MBTiles(f) as mb, pytest.raises(MBTilesError, match="bounds|4 finite"):
        mb.metadata()
