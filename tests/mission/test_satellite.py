"""mission.satellite: Sentinel-2 L2A scenes -> water probability GeoTIFF (synthetic inputs)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import rasterio
from rasterio.crs import CRS
from rasterio.transform import from_origin
from scipy import ndimage

from mission.satellite import (
    CLOUD_BUFFER_PX,
    SatelliteError,
    load_scene,
    main,
    water_mask,
    water_probability,
    write_probability,
)

N = 60
X0, Y0 = 500_000.0, 5_000_000.0
CRS_UTM = CRS.from_epsg(32632)
T10 = from_origin(X0, Y0, 10, 10)
T20 = from_origin(X0, Y0, 20, 20)
YY, XX = np.mgrid[0:N, 0:N]
DISK = (YY - 30) ** 2 + (XX - 30) ** 2 <= 15**2


def _dn(refl: np.ndarray) -> np.ndarray:
    """Reflectance -> L2A DN with the +1000 offset (BOA_ADD_OFFSET = -1000)."""
    return np.clip(np.round(refl * 10000 + 1000), 1, 65535).astype(np.uint16)


def _bands(water: np.ndarray, gain: float = 1.0, haze: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    g = np.where(water, 0.06, 0.08) * gain + haze + rng.normal(0, 0.004, water.shape)
    n = np.where(water, 0.02, 0.30) * gain + haze + rng.normal(0, 0.004, water.shape)
    return _dn(g), _dn(n)


def _write(path: Path, arrays, transform, crs=CRS_UTM, tags=None, descriptions=None) -> Path:
    arrays = [np.asarray(a) for a in arrays]
    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=arrays[0].shape[1],
        height=arrays[0].shape[0],
        count=len(arrays),
        dtype=arrays[0].dtype,
        crs=crs,
        transform=transform,
    ) as ds:
        for i, a in enumerate(arrays, 1):
            ds.write(a, i)
        if tags:
            ds.update_tags(**tags)
        for i, d in enumerate(descriptions or [], 1):
            ds.set_band_description(i, d)
    return path


def make_folder(
    root: Path,
    date: str,
    water: np.ndarray = DISK,
    scl20: np.ndarray | None = None,
    gain: float = 1.0,
    haze: float = 0.0,
    transform=T10,
    seed: int = 0,
    dn: tuple[np.ndarray, np.ndarray] | None = None,
) -> Path:
    root.mkdir(parents=True)
    g, n = dn if dn is not None else _bands(water, gain, haze, seed)
    tags = {"BOA_ADD_OFFSET": "-1000", "PROCESSING_BASELINE": "05.09"}
    stem = f"T32TMR_{date}T103031"
    _write(root / f"{stem}_B03_10m.tif", [g], transform, tags=tags)
    _write(root / f"{stem}_B08_10m.tif", [n], transform, tags=tags)
    if scl20 is None:
        scl20 = np.full((N // 2, N // 2), 4, dtype=np.uint8)
    t20 = from_origin(transform.c, transform.f, 20, 20)
    _write(root / f"{stem}_SCL_20m.tif", [scl20.astype(np.uint8)], t20)
    return root


def test_gmm_separates_water_under_gain_and_haze(tmp_path: Path) -> None:
    for i, (gain, haze) in enumerate([(0.8, 0.0), (1.3, 0.0), (0.8, 0.03), (1.3, 0.05)]):
        sc = load_scene(make_folder(tmp_path / f"s{i}", "20230615", gain=gain, haze=haze, seed=i))
        assert sc.date == "2023-06-15" and sc.crs == CRS_UTM and sc.valid.all()
        assert sc.green.dtype == np.float32
        mask, info = water_mask(sc)
        acc = float((mask == DISK).mean())
        assert acc > 0.97, (gain, haze, acc)
        assert info["means"][0] > info["means"][1]


def test_reflectance_offset_and_baseline_default(tmp_path: Path) -> None:
    sc = load_scene(make_folder(tmp_path / "a", "20230615"))
    assert sc.meta["boa_add_offset"] == {"B03": -1000.0, "B08": -1000.0}
    land = ~DISK
    assert abs(float(sc.nir[land].mean()) - 0.30) < 0.01
    # a multi-band file tagged only with the baseline defaults to -1000
    g, n = _bands(DISK)
    scl = np.full((N, N), 4, dtype=np.uint8)
    p = _write(
        tmp_path / "S2_20230701_stack.tif",
        [g, n, scl],
        T10,
        tags={"PROCESSING_BASELINE": "04.00"},
    )
    sc2 = load_scene(p)
    assert sc2.meta["boa_add_offset"]["B03"] == -1000.0
    assert sc2.date == "2023-07-01"


def test_safe_layout_with_mtd(tmp_path: Path) -> None:
    safe = tmp_path / "S2A_MSIL2A_20230810T103031_N0509_R108_T32TMR_20230810T170000.SAFE"
    r10 = safe / "GRANULE" / "L2A_T32TMR" / "IMG_DATA" / "R10m"
    r20 = safe / "GRANULE" / "L2A_T32TMR" / "IMG_DATA" / "R20m"
    r10.mkdir(parents=True)
    r20.mkdir(parents=True)
    g, n = _bands(DISK)
    _write(r10 / "T32TMR_20230810T103031_B03_10m.tif", [g], T10)
    _write(r10 / "T32TMR_20230810T103031_B08_10m.tif", [n], T10)
    _write(r20 / "T32TMR_20230810T103031_SCL_20m.tif", [np.full((30, 30), 4, np.uint8)], T20)
    offs = "".join(f'<BOA_ADD_OFFSET band_id="{i}">-1000</BOA_ADD_OFFSET>' for i in range(13))
    (safe / "MTD_MSIL2A.xml").write_text(
        "<n1:Level-2A_User_Product xmlns:n1='x'><PROCESSING_BASELINE>05.09</PROCESSING_BASELINE>"
        f"<BOA_ADD_OFFSET_VALUES_LIST>{offs}</BOA_ADD_OFFSET_VALUES_LIST>"
        "</n1:Level-2A_User_Product>"
    )
    sc = load_scene(safe)
    assert sc.date == "2023-08-10"
    assert sc.meta["boa_add_offset"]["B08"] == -1000.0
    assert float((water_mask(sc)[0] == DISK).mean()) > 0.97


def test_probability_strip_half_and_cloud_counts(tmp_path: Path) -> None:
    strip = (YY >= 2) & (YY < 10)
    scl_cloud = np.full((30, 30), 4, dtype=np.uint8)
    scl_cloud[20:25, 2:6] = 9  # high-probability cloud: 10 m rows 40..49, cols 4..11
    scl_cloud[26:28, 20:24] = 8
    cloud10 = np.kron(scl_cloud, np.ones((2, 2), dtype=np.uint8)) >= 8
    dates = ["20230601", "20230611", "20230621", "20230701"]
    folders = []
    for i, d in enumerate(dates):
        water = DISK | strip if i < 2 else DISK
        scl = scl_cloud if i == 3 else None
        folders.append(make_folder(tmp_path / d, d, water=water, scl20=scl, seed=i))
    prob, n_valid, transform, crs = water_probability(folders)
    assert prob.dtype == np.float32 and n_valid.dtype == np.uint16
    assert crs == CRS_UTM and transform.almost_equals(T10)
    assert abs(float(prob[strip].mean()) - 0.5) < 0.03
    assert float(prob[DISK].mean()) > 0.97
    assert float(prob[~DISK & ~strip].mean()) < 0.03
    # Cloud cells grow by CLOUD_BUFFER_PX cells in every direction (a square buffer).
    side = 2 * CLOUD_BUFFER_PX + 1
    buffered = ndimage.binary_dilation(cloud10, np.ones((side, side), bool))
    assert buffered.sum() > cloud10.sum()
    expected = np.where(buffered, 3, 4)
    np.testing.assert_array_equal(n_valid, expected)
    # date range keeps the first two dates only: the strip is then water
    prob2, n2, _, _ = water_probability(folders, "2023-06-01", "2023-06-15")
    assert int(n2.max()) == 2 and float(prob2[strip].mean()) > 0.97

    out = tmp_path / "out" / "prob.tif"
    assert main([str(f) for f in folders] + ["-o", str(out)]) == 0
    with rasterio.open(out) as ds:
        assert ds.count == 2 and ds.crs == CRS_UTM and ds.res == (10.0, 10.0)
        assert ds.dtypes == ("float32", "float32")
        np.testing.assert_allclose(ds.read(1), prob)
        np.testing.assert_array_equal(ds.read(2), expected.astype(np.float32))
    assert [p.name for p in out.parent.iterdir()] == ["prob.tif"]


def test_multiband_geotiff(tmp_path: Path) -> None:
    g, n = _bands(DISK, gain=1.3)
    scl = np.full((N, N), 4, dtype=np.uint8)
    scl[:5, :5] = 9
    # descriptions in a non-default order
    p = _write(
        tmp_path / "S2_20230615.tif",
        [scl.astype(np.uint16), n, g],
        T10,
        tags={"BOA_ADD_OFFSET": "-1000"},
        descriptions=["SCL", "B08", "B03"],
    )
    sc = load_scene(p)
    masked = (5 + CLOUD_BUFFER_PX) ** 2  # the 5 x 5 corner cloud and its buffer
    assert int((~sc.valid).sum()) == masked
    mask, _ = water_mask(sc)
    assert float((mask == DISK)[sc.valid].mean()) > 0.97
    out = tmp_path / "prob.tif"
    assert main([str(p), "-o", str(out)]) == 0
    with rasterio.open(out) as ds:
        assert int(ds.read(2).sum()) == N * N - masked


def _refused(tmp_path: Path, capsys, args: list[str], needle: str) -> None:
    out = tmp_path / "o" / "prob.tif"
    assert main(args + ["-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err, err
    assert not out.exists()
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_refuse_different_grids(tmp_path: Path, capsys) -> None:
    a = make_folder(tmp_path / "a", "20230601")
    b = make_folder(tmp_path / "b", "20230602", transform=from_origin(X0 + 100, Y0, 10, 10))
    _refused(tmp_path, capsys, [str(a), str(b)], "grids cannot be aligned")
    with pytest.raises(SatelliteError, match=str(b)):
        water_probability([a, b])


def test_refuse_all_cloud(tmp_path: Path, capsys) -> None:
    cloud = np.full((30, 30), 9, dtype=np.uint8)
    a = make_folder(tmp_path / "a", "20230601", scl20=cloud)
    b = make_folder(tmp_path / "b", "20230602", scl20=np.full((30, 30), 8, dtype=np.uint8))
    _refused(tmp_path, capsys, [str(a), str(b)], "no valid observation")


def test_refuse_missing_crs(tmp_path: Path, capsys) -> None:
    g, n = _bands(DISK)
    p = _write(tmp_path / "nocrs.tif", [g, n, np.full((N, N), 4, np.uint16)], T10, crs=None)
    _refused(tmp_path, capsys, [str(p)], "no CRS")
    with pytest.raises(SatelliteError, match="CRS"):
        write_probability(
            tmp_path / "x.tif", np.zeros((N, N), np.float32), np.zeros((N, N)), T10, None
        )
    assert not (tmp_path / "x.tif").exists()


def test_refuse_constant_raster(tmp_path: Path, capsys) -> None:
    const = np.full((N, N), 1800, dtype=np.uint16)
    a = make_folder(tmp_path / "a", "20230601", dn=(const, const))
    with pytest.raises(SatelliteError, match="constant"):
        water_mask(load_scene(a))
    _refused(tmp_path, capsys, [str(a)], "constant")


def test_refuse_bad_inputs(tmp_path: Path, capsys) -> None:
    _refused(tmp_path, capsys, [str(tmp_path / "missing")], "no such file")
    empty = tmp_path / "empty"
    empty.mkdir()
    _refused(tmp_path, capsys, [str(empty)], "_B03_10m")
    a = make_folder(tmp_path / "a", "20230601")
    _refused(tmp_path, capsys, [str(a), "--from", "2024-01-01"], "no scene in the date range")
    _refused(tmp_path, capsys, [str(a), "--from", "June"], "not YYYY-MM-DD")
