"""Tests for mission/synth.py (procedural Sentinel-2-like lake stack)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import ndimage

rasterio = pytest.importorskip("rasterio")

from rasterio.warp import transform as warp_transform  # noqa: E402

from mission.synth import SCL_CLOUD_CLASSES, SCL_SHADOW, SCL_WATER, main, synth_lake  # noqa: E402

SIZE = 200


@pytest.fixture(scope="module")
def lake(tmp_path_factory):
    return synth_lake(tmp_path_factory.mktemp("synth"), seed=3, size_px=SIZE, n_dates=6)


def _bands(lake, sd, date):
    stem = f"T32TMT_{date}"
    return sd / f"{stem}_B03_10m.tif", sd / f"{stem}_B08_10m.tif", sd / f"{stem}_SCL_20m.tif"


def test_files_grid_and_dtypes(lake):
    assert lake.crs == "EPSG:32632"
    assert len(lake.scene_dirs) == len(lake.dates) == 6
    assert all(len(d) == 8 and d.isdigit() for d in lake.dates)
    for sd, date in zip(lake.scene_dirs, lake.dates, strict=True):
        assert sd.name == f"S2_{date}"
        b03, b08, scl = _bands(lake, sd, date)
        for p in (b03, b08):
            with rasterio.open(p) as ds:
                assert ds.crs.to_string() == "EPSG:32632"
                assert ds.transform == lake.transform
                assert ds.dtypes[0] == "uint16"
                assert (ds.height, ds.width) == (SIZE, SIZE)
                tags = ds.tags()
                assert tags["BOA_ADD_OFFSET"] == "-1000"
                assert tags["PROCESSING_BASELINE"] == "05.10"
        with rasterio.open(scl) as ds:
            assert ds.dtypes[0] == "uint8"
            assert (ds.height, ds.width) == (SIZE // 2, SIZE // 2)
            assert ds.res == (20.0, 20.0)
            assert tuple(ds.bounds) == pytest.approx(
                rasterio.transform.array_bounds(SIZE, SIZE, lake.transform)
            )
    t = lake.transform
    assert (t.a, t.e) == (10.0, -10.0)
    assert 450000 < t.c < 550000 and 5150000 < t.f < 5250000
    with rasterio.open(lake.out_dir / "truth_prob.tif") as ds:
        assert ds.dtypes[0] == "float32" and ds.count == 2
        assert ds.transform == lake.transform
        np.testing.assert_array_equal(ds.read(1), lake.truth)
        assert np.all(ds.read(2) == 6)


def test_reflectances_in_range(lake):
    for sd, date in zip(lake.scene_dirs, lake.dates, strict=True):
        b03, b08, scl_p = _bands(lake, sd, date)
        with rasterio.open(b03) as a, rasterio.open(b08) as b, rasterio.open(scl_p) as s:
            off = float(a.tags()["BOA_ADD_OFFSET"])
            g = (a.read(1).astype(float) + off) / 10000.0
            nir = (b.read(1).astype(float) + off) / 10000.0
            scl = np.repeat(np.repeat(s.read(1), 2, axis=0), 2, axis=1)
        assert g.min() >= 0.0 and g.max() <= 1.0
        assert nir.min() >= 0.0 and nir.max() <= 1.0
        clear = ~np.isin(scl, (*SCL_CLOUD_CLASSES, SCL_SHADOW))
        deep = clear & (lake.truth == 1.0)
        dry = clear & (lake.truth == 0.0) & ~lake.island_mask
        assert deep.sum() > 100 and dry.sum() > 100
        # Deep water: dark in NIR, modest green; land: bright NIR.
        assert np.median(nir[deep]) < 0.06 and 0.02 < np.median(g[deep]) < 0.15
        assert np.median(nir[dry]) > 0.18
        assert np.mean(scl[deep] == SCL_WATER) > 0.95


def test_truth_and_strait(lake):
    t = lake.truth
    assert t.dtype == np.float32 and t.shape == (SIZE, SIZE)
    assert t.min() >= 0.0 and t.max() <= 1.0
    assert (t == 0).any() and (t == 1).any()
    sp = lake.strait_pixels
    assert sp.ndim == 2 and sp.shape[1] == 2 and len(sp) >= 5
    ts = t[sp[:, 0], sp[:, 1]]
    assert np.all((ts > 0) & (ts < 1))
    w = lake.water_by_date[:, sp[:, 0], sp[:, 1]]
    assert w.all(axis=1).any() and (~w).all(axis=1).any()  # open some dates, closed others
    # Channel is narrow: 2-4 rows wide.
    assert 2 <= len(np.unique(sp[:, 0])) <= 4
    # Island: always land, surrounded by water.
    assert lake.island_mask.sum() > 20 and np.all(t[lake.island_mask] == 0)


def test_targets_and_start(lake):
    def pix(lat, lon):
        x, y = warp_transform("EPSG:4326", "EPSG:32632", [lon], [lat])
        r, c = rasterio.transform.rowcol(lake.transform, x[0], y[0])
        return int(r), int(c)

    assert [n for n, _, _ in lake.targets] == ["T1", "T2", "T3", "T4", "T5"]
    shore_dist = ndimage.distance_transform_edt(lake.truth > 0.9)
    for _, lat, lon in lake.targets:
        r, c = pix(lat, lon)
        assert lake.truth[r, c] > 0.9 and shore_dist[r, c] >= 5
    gj = json.loads((lake.out_dir / "targets.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and len(gj["features"]) == 5
    f0 = gj["features"][0]
    assert f0["properties"]["name"] == "T1"
    assert f0["geometry"]["coordinates"] == pytest.approx([lake.targets[0][2], lake.targets[0][1]])
    st = json.loads((lake.out_dir / "start.json").read_text())
    assert (st["lat"], st["lon"]) == pytest.approx(lake.start)
    r, c = pix(*lake.start)
    assert lake.truth[r, c] > 0.9
    assert lake.truth[r - 5 : r + 6, c - 5 : c + 6].min() < 0.9  # near the shore


def test_cloud_fraction(lake):
    for sd, date in zip(lake.scene_dirs, lake.dates, strict=True):
        with rasterio.open(_bands(lake, sd, date)[2]) as ds:
            scl = ds.read(1)
        cloud = np.isin(scl, SCL_CLOUD_CLASSES).mean()
        assert 0.05 <= cloud <= 0.25
        assert 0.05 <= cloud + (scl == SCL_SHADOW).mean() <= 0.25
        assert (scl == SCL_SHADOW).any()


def test_seed_reproducible(tmp_path, capsys):
    a = synth_lake(tmp_path / "a", seed=7, size_px=120, n_dates=4)
    b = synth_lake(tmp_path / "b", seed=7, size_px=120, n_dates=4)
    c = synth_lake(tmp_path / "c", seed=8, size_px=120, n_dates=4)
    np.testing.assert_array_equal(a.truth, b.truth)
    assert a.dates == b.dates and a.targets == b.targets
    assert not np.array_equal(a.truth, c.truth)
    assert main(["--seed", "1", "-o", str(tmp_path / "cli"), "--size", "120"]) == 0
    assert "synth:" in capsys.readouterr().err
    assert (tmp_path / "cli" / "truth_prob.tif").exists()


def test_bad_args(tmp_path):
    with pytest.raises(ValueError):
        synth_lake(tmp_path, size_px=121)
    with pytest.raises(ValueError):
        synth_lake(tmp_path, n_dates=1)
