"""``services.recorder.track`` (issue 23: ``asv log track``): the boat's track, targets and
samples of a log's records, as GPX 1.1, GeoJSON (RFC 7946, lon/lat order) and a PNG (over
MBTiles tiles when given). Expected positions come from pymap3d directly, not from the
module."""

from __future__ import annotations

import datetime as dt
import json
import logging
from typing import Any

import cv2
import gpxpy
import mercantile
import numpy as np
import pymap3d
import pytest

from common.mbtiles import MBTiles
from common.messages import ExecutorEvent, GlobalPath, Message, MissionOrigin, Odom
from services.recorder.mcapfile import Record
from services.recorder.track import TrackError, build_track, figure, to_geojson, to_gpx

T0_NS = 1_700_000_000 * 10**9
LAT0, LON0 = 43.0, -79.0
V = "tk"
ENU = [(0.0, 0.0), (10.0, 0.0), (20.0, 10.0), (30.0, 10.0), (30.0, 40.0)]
HOLD = (20.0, 10.0)  # the executor's hold at target 2
SAMPLE_LL = (43.0000905, -78.9997546)  # where the sample log says the sample was taken


def geo(x: float, y: float) -> tuple[float, float]:
    lat, lon, _ = pymap3d.enu2geodetic(x, y, 0.0, LAT0, LON0, 0.0)
    return float(lat), float(lon)


def rec(suffix: str, i: float, msg: Message) -> Record:
    t = T0_NS + round(i * 1e9)
    msg.stamp = t / 1e9
    return Record(
        f"asv/{V}/{suffix}", suffix, V, t, t, msg.encode(), f"asv.{type(msg).__name__}", 0
    )


def records(with_origin: bool = True) -> list[Record]:
    out = []
    if with_origin:
        out.append(rec("mission/origin", 0.0, MissionOrigin(lat0=LAT0, lon0=LON0, alt0=0.0)))
    for i, (x, y) in enumerate(ENU):
        lat, lon = geo(x, y)
        out.append(
            rec(
                "nav/odom",
                i + 0.1,
                Odom(lat=lat, lon=lon, x=x, y=y, yaw=0.0, v=1.0, omega=0.0, fix_ok=True, hdop=1.0),
            )
        )
    out.append(
        rec(
            "executor/global_path",
            1.5,
            GlobalPath(
                action_id="n4/sample-2",
                points=np.array([HOLD]),
                speed_hint=0.0,
                goal_tolerance_m=2.0,
                edge_id=-1,
            ),
        )
    )
    out.append(
        rec(
            "executor/global_path",
            0.5,
            GlobalPath(
                action_id="n1",
                points=np.array([[0.0, 0.0], [5.0, 5.0]]),
                speed_hint=1.0,
                goal_tolerance_m=2.0,
                edge_id=-1,
            ),
        )
    )  # a move, not a hold: no target
    data = {
        "v": 1,
        "target_id": 2,
        "name": "North bay",
        "stamp": 0.0,
        "lat": SAMPLE_LL[0],
        "lon": SAMPLE_LL[1],
        "distance_m": 0.5,
        "depth_m": 3.25,
    }
    out.append(
        rec("executor/events", 2.5, ExecutorEvent(kind="sample_logged", text="s", data=data))
    )
    return sorted(out, key=lambda r: r.log_time_ns)


def test_track_targets_and_samples_from_the_log() -> None:
    tr = build_track(records())
    assert [(f.x, f.y) for f in tr.fixes] == ENU
    assert tr.origin_source == "mission/origin"
    assert tr.length_m() == pytest.approx(10 + np.hypot(10, 10) + 10 + 30)
    (t,) = tr.targets
    assert (t.target_id, t.name, t.x, t.y) == (2, "North bay", *HOLD)
    assert (t.lat, t.lon) == pytest.approx(geo(*HOLD), abs=1e-9)
    (s,) = tr.samples
    assert (s.lat, s.lon, s.props["depth_m"]) == (*SAMPLE_LL, 3.25)
    e, n, _ = pymap3d.geodetic2enu(*SAMPLE_LL, 0.0, LAT0, LON0, 0.0)
    assert (s.x, s.y) == pytest.approx((e, n), abs=1e-6)


def test_without_mission_origin_the_origin_comes_from_the_first_fix() -> None:
    tr = build_track(records(with_origin=False))
    assert tr.origin_source == "first fix"
    assert (tr.origin.lat0, tr.origin.lon0) == pytest.approx((LAT0, LON0), abs=1e-9)
    (t,) = tr.targets
    assert (t.lat, t.lon) == pytest.approx(geo(*HOLD), abs=1e-8)


def test_a_policy_gives_the_targets() -> None:
    graph = {
        "n_nodes": 3,
        "start": 0,
        "targets": [1, 2],
        "xy": [[0.0, 0.0], [100.0, 0.0], [0.0, 50.0]],
        "edges": [],
        "stochastic_edges": [],
        "origin": {"lat0": LAT0, "lon0": LON0},
        "nodes": [{"name": "dock"}, {"name": "East", "lat": 43.001, "lon": -78.998}, {}],
    }
    tr = build_track(records(), {"graph": graph})
    east, other = tr.targets
    assert (east.target_id, east.name, east.lat, east.lon) == (1, "East", 43.001, -78.998)
    assert (east.x, east.y) == (100.0, 0.0)
    assert other.name == "North bay"  # no name in the graph: the sample log's
    assert (other.lat, other.lon) == pytest.approx(geo(0.0, 50.0), abs=1e-9)
    with pytest.raises(TrackError, match="not a policy"):
        build_track(records(), {"graph": {"xy": []}})
    with pytest.raises(TrackError, match="not a node id"):
        build_track(records(), {**graph, "targets": [7]})


def test_no_odometry_is_refused() -> None:
    with pytest.raises(TrackError, match="no nav/odom"):
        build_track([r for r in records() if r.suffix != "nav/odom"])


def test_geojson_is_rfc7946_lon_lat() -> None:
    gj = json.loads(json.dumps(to_geojson(build_track(records())), allow_nan=False))
    assert gj["type"] == "FeatureCollection"
    feats = gj["features"]
    assert all(
        f["type"] == "Feature" and set(f) == {"type", "geometry", "properties"} for f in feats
    )
    line = feats[0]
    assert line["geometry"]["type"] == "LineString" and line["properties"]["kind"] == "track"
    coords = line["geometry"]["coordinates"]
    assert len(coords) == len(ENU)
    for (lon, lat), (x, y) in zip(coords, ENU, strict=True):
        assert (lat, lon) == pytest.approx(geo(x, y), abs=1e-8)  # [lon, lat] order
        assert -80 < lon < -78 and 42 < lat < 44
    pts = {f["properties"]["kind"]: f for f in feats[1:]}
    assert set(pts) == {"target", "sample"}
    assert pts["sample"]["geometry"] == {
        "type": "Point",
        "coordinates": [SAMPLE_LL[1], SAMPLE_LL[0]],
    }
    assert pts["sample"]["properties"]["depth_m"] == 3.25
    assert pts["target"]["properties"]["target_id"] == 2
    assert line["properties"]["start"] == "2023-11-14T22:13:20.100000+00:00"


def test_gpx_has_one_segment_with_times_and_waypoints() -> None:
    text = to_gpx(build_track(records()))
    assert 'version="1.1"' in text
    g = gpxpy.parse(text)
    (trk,) = g.tracks
    (seg,) = trk.segments
    assert len(seg.points) == len(ENU)
    for i, (p, (x, y)) in enumerate(zip(seg.points, ENU, strict=True)):
        assert (p.latitude, p.longitude) == pytest.approx(geo(x, y), abs=1e-7)
        want = dt.datetime.fromtimestamp(1_700_000_000 + i + 0.1, tz=dt.UTC)
        assert abs((p.time - want).total_seconds()) < 1e-3
    wps = {w.type: w for w in g.waypoints}
    assert set(wps) == {"target", "sample"}
    assert wps["target"].name == "North bay"
    assert (wps["sample"].latitude, wps["sample"].longitude) == pytest.approx(SAMPLE_LL)
    assert "3.25" in (wps["sample"].comment or "")


def _magenta_tiles(path: Any, z: int = 17) -> Any:
    lat, lon, _ = pymap3d.enu2geodetic(
        np.array([-200.0, 250.0]), np.array([-200.0, 250.0]), 0.0, LAT0, LON0, 0.0
    )
    img = np.empty((256, 256, 3), np.uint8)
    img[:] = (255, 0, 255)
    data = cv2.imencode(".png", img)[1].tobytes()
    with MBTiles(path, "w") as mb:
        for t in mercantile.tiles(lon[0], lat[0], lon[1], lat[1], [z]):
            mb.put(t.z, t.x, t.y, data)
        mb.set_metadata(format="png", attribution="© test tiles")
    return path


def _rgb(fig: Any) -> np.ndarray:
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return img


def _magenta(img: np.ndarray) -> np.ndarray:
    return (img[..., 0] > 200) & (img[..., 2] > 200) & (img[..., 1] < 60)


def test_png_figure_over_tiles(tmp_path: Any, caplog: Any) -> None:
    tr = build_track(records())
    plain = _rgb(figure(tr))
    assert not _magenta(plain).any()
    blue = (plain[..., 2] > 150) & (plain[..., 0] < 80) & (plain[..., 1] < 100)
    assert blue.sum() > 50  # the track is drawn
    over = _rgb(figure(tr, _magenta_tiles(tmp_path / "lake.mbtiles")))
    assert _magenta(over).mean() > 0.1
    broken = tmp_path / "broken.mbtiles"
    broken.write_bytes(b"not sqlite" * 50)
    with caplog.at_level(logging.WARNING, logger="asv.recorder"):
        again = _rgb(figure(tr, broken))
    assert "broken.mbtiles" in caplog.text and not _magenta(again).any()


def test_non_finite_sample_data_is_dropped_or_nulled() -> None:
    recs = [r for r in records() if r.suffix != "executor/events"]
    nan_pos = {"target_id": 2, "name": "A", "lat": float("nan"), "lon": -79.0}
    nan_depth = {"target_id": 2, "name": "B", "lat": 43.0, "lon": -79.0, "depth_m": float("nan")}
    for i, data in enumerate((nan_pos, nan_depth)):
        ev = ExecutorEvent(kind="sample_logged", text="s", data=data)
        recs.append(rec("executor/events", 3.0 + i, ev))
    tr = build_track(recs)
    (s,) = tr.samples  # the sample without a finite position is left out
    assert s.name == "B" and s.props["depth_m"] is None
    json.dumps(to_geojson(tr), allow_nan=False)
    assert gpxpy.parse(to_gpx(tr)).waypoints


def test_fixes_jittering_at_rest_add_no_distance() -> None:
    """10 Hz fixes of a boat at rest jittering by 0.3 m (40 s of them) add < 1 m; then
    10 m east at 0.5 m/s count as 10 m within a metre."""
    from services.recorder.track import Fix, Track

    rng = np.random.default_rng(2)
    jit = rng.normal(0.0, 0.3, (400, 2))
    east = [(0.05 * k, 0.0) for k in range(1, 201)]
    pts = [(float(x), float(y)) for x, y in jit] + east
    fixes = [
        Fix(t_ns=i * 100_000_000, lat=0.0, lon=0.0, x=x, y=y, fix_ok=True)
        for i, (x, y) in enumerate(pts)
    ]
    assert Track(None, fixes[:400], [], [], None, None).length_m() < 1.0
    assert 9.0 <= Track(None, fixes, [], [], None, None).length_m() <= 11.0
