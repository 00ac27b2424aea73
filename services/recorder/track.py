"""The boat's track of a recorded log, with its targets and samples: what ``asv log track FILE
-o track.{gpx,geojson,png}`` writes.

Pure: :func:`build_track` takes the records of a log (:class:`services.recorder.mcapfile.Record`)
and, optionally, a policy or graph document (the parsed JSON of ``*.policy.json`` /
``*.graph.json``), and returns a :class:`Track`; :func:`to_gpx`, :func:`to_geojson` and
:func:`figure` turn it into GPX 1.1 text, a GeoJSON object and a matplotlib figure. The CLI
writes them (atomically).

What goes in:

* the track: every ``nav/odom`` fix (lat, lon, ENU x, y; time = the record's log time, ns of
  ``common.clock``, read as UTC);
* targets: with a policy/graph, its ``targets`` (position from the graph's ``nodes[i]`` lat/lon
  when present, else its ``xy`` through the graph's ``origin`` or the log's); without one, the
  executor's sampling holds: an ``executor/global_path`` of one point whose ``action_id`` ends in
  ``/sample-<target id>`` (the walker's HoldStation at the target), through the log's origin;
* samples: the executor's ``sample_logged`` events (the sample log's record: target, name,
  lat, lon, depth).

The ENU origin is ``mission/origin`` when the log has it, else the graph's ``origin``, else
one derived from the first odometry fix (its lat/lon moved by ``-x, -y`` metres: the
origin the vehicle bridge projected it with, to centimetres at lake scale).

GPX: one track with one segment (time, lat, lon per fix) and a waypoint per target and sample.
GeoJSON (RFC 7946, WGS84 ``[lon, lat]``): a FeatureCollection of the track's LineString
(``properties.kind`` ``"track"``) and a Point per target (``"target"``) and sample
(``"sample"``). PNG: the track over ENU metres, targets and samples marked, over the
dashboard's MBTiles base map when given (:func:`common.tilemap.tile_mosaic`, as the mission
report draws it).
"""

from __future__ import annotations

import datetime as dt
import logging
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.geo import Origin, enu_to_geodetic, geodetic_to_enu
from common.messages import ExecutorEvent, GlobalPath, MissionOrigin, Odom
from common.plotting import pyplot
from services.recorder.summary import decode_message, finite_or_none

log = logging.getLogger("asv.recorder")

SAMPLE_ACTION = re.compile(r"/sample-(\d+)$")
"""The executor's hold-at-target action id (``<policy node>/sample-<target id>``)."""

TRACK_BLUE, TARGET_RED, SAMPLE_GREEN = "#1f3fbf", "#d62728", "#2ca02c"
DPI = 110


class TrackError(ValueError):
    """A track that cannot be made (no odometry in the log, a bad policy document)."""


@dataclass(frozen=True)
class Fix:
    """One odometry fix: log time ``t_ns`` (ns), WGS84 ``lat``/``lon`` (deg), ENU ``x``/``y``
    (m), ``fix_ok``."""

    t_ns: int
    lat: float
    lon: float
    x: float
    y: float
    fix_ok: bool


@dataclass(frozen=True)
class Place:
    """A target or a sample: ``kind`` ``"target"`` | ``"sample"``, ``target_id``, ``name``,
    WGS84 ``lat``/``lon`` (deg; None when unknown), ENU ``x``/``y`` (m; None when unknown),
    ``t_ns`` (log time of a sample) and extra ``props`` (a sample's depth_m, distance_m)."""

    kind: str
    target_id: int | None
    name: str
    lat: float | None
    lon: float | None
    x: float | None
    y: float | None
    t_ns: int | None = None
    props: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Track:
    """The track of a log: ``fixes`` in time order, ``targets``, ``samples``, the ENU
    ``origin`` used (None when none could be found) and where it came from."""

    vehicle: str | None
    fixes: list[Fix]
    targets: list[Place]
    samples: list[Place]
    origin: Origin | None
    origin_source: str | None
    graph: Mapping[str, Any] | None = None

    def length_m(self, min_step_m: float = 1.0, bin_s: float = 1.0) -> float:
        """Distance travelled along the fixes, metres: the fixes averaged per ``bin_s``
        seconds of log time, then a mean counted once it is at least ``min_step_m`` from
        the last counted one (10 Hz fixes jittering by decimetres would otherwise add up
        to far more than the boat moved)."""
        if len(self.fixes) < 2:
            return 0.0
        t = np.array([f.t_ns for f in self.fixes], dtype=np.int64)
        xy = np.array([(f.x, f.y) for f in self.fixes], float)
        _, inv = np.unique(t // int(bin_s * 1e9), return_inverse=True)
        n = np.bincount(inv)
        means = np.column_stack([np.bincount(inv, w) / n for w in xy.T])
        total, last = 0.0, means[0]
        for p in means[1:]:
            d = float(np.hypot(*(p - last)))
            if d >= min_step_m:
                total, last = total + d, p
        return total


# --------------------------------------------------------------------------- building


def graph_of(doc: Any) -> Mapping[str, Any]:
    """The mission graph of a policy document (its ``graph``) or of a graph document;
    TrackError when it is neither."""
    if isinstance(doc, Mapping) and isinstance(doc.get("graph"), Mapping):
        doc = doc["graph"]
    if not (isinstance(doc, Mapping) and isinstance(doc.get("targets"), list)):
        raise TrackError("not a policy or mission graph (no graph with targets)")
    n = doc.get("n_nodes")
    for t in doc["targets"]:
        if not isinstance(t, int) or isinstance(t, bool) or (isinstance(n, int) and t >= n):
            raise TrackError(f"graph target {t!r} is not a node id")
    return doc


def _graph_origin(g: Mapping[str, Any]) -> Origin | None:
    o = g.get("origin")
    if isinstance(o, Mapping) and "lat0" in o and "lon0" in o:
        try:
            return Origin(float(o["lat0"]), float(o["lon0"]), float(o.get("alt0", 0.0)))
        except (TypeError, ValueError):
            return None
    return None


def _to_geo(x: float, y: float, origin: Origin | None) -> tuple[float | None, float | None]:
    if origin is None:
        return None, None
    lat, lon, _ = enu_to_geodetic(x, y, 0.0, origin)
    return float(lat), float(lon)


def _to_enu(lat: float, lon: float, origin: Origin | None) -> tuple[float | None, float | None]:
    if origin is None:
        return None, None
    e, n, _ = geodetic_to_enu(lat, lon, origin.alt0, origin)
    return float(e), float(n)


def _graph_targets(g: Mapping[str, Any], origin: Origin | None) -> list[Place]:
    nodes = g.get("nodes") if isinstance(g.get("nodes"), list) else []
    xy = g.get("xy") if isinstance(g.get("xy"), list) else None
    out = []
    for t in g["targets"]:
        node = nodes[t] if t < len(nodes) and isinstance(nodes[t], Mapping) else {}
        name = str(node.get("name") or f"target {t}")
        x = y = lat = lon = None
        if xy is not None and t < len(xy):
            x, y = float(xy[t][0]), float(xy[t][1])
        if isinstance(node.get("lat"), int | float) and isinstance(node.get("lon"), int | float):
            lat, lon = float(node["lat"]), float(node["lon"])
        elif x is not None and y is not None:
            lat, lon = _to_geo(x, y, origin)
        if x is None and lat is not None and lon is not None:
            x, y = _to_enu(lat, lon, origin)
        out.append(Place("target", t, name, lat, lon, x, y))
    return out


def build_track(records: Iterable[Any], policy: Any = None) -> Track:
    """The :class:`Track` of ``records`` (module docstring); ``policy``: a parsed policy or
    graph document for the targets (TrackError when it is neither). TrackError when the
    records hold no decodable ``nav/odom``."""
    g = graph_of(policy) if policy is not None else None
    fixes: list[Fix] = []
    holds: dict[int, tuple[float, float]] = {}
    samples_raw: list[tuple[int, ExecutorEvent]] = []
    log_origin: Origin | None = None
    vehicle = None
    for rec in records:
        if rec.suffix not in (
            Odom.TOPIC,
            GlobalPath.TOPIC,
            ExecutorEvent.TOPIC,
            MissionOrigin.TOPIC,
        ):
            continue
        msg = decode_message(rec)
        vehicle = vehicle or rec.vehicle
        if isinstance(msg, Odom):
            fixes.append(Fix(rec.log_time_ns, msg.lat, msg.lon, msg.x, msg.y, msg.fix_ok))
        elif isinstance(msg, GlobalPath):
            m = SAMPLE_ACTION.search(msg.action_id)
            if m and len(msg.points) == 1:
                holds[int(m.group(1))] = (float(msg.points[0, 0]), float(msg.points[0, 1]))
        elif isinstance(msg, ExecutorEvent) and msg.kind == "sample_logged":
            samples_raw.append((rec.log_time_ns, msg))
        elif isinstance(msg, MissionOrigin) and log_origin is None:
            log_origin = Origin(msg.lat0, msg.lon0, msg.alt0)
    if not fixes:
        raise TrackError("the log holds no nav/odom fix")
    fixes.sort(key=lambda f: f.t_ns)
    origin, source = log_origin, "mission/origin" if log_origin is not None else None
    if origin is None and g is not None and _graph_origin(g) is not None:
        origin, source = _graph_origin(g), "graph"
    if origin is None:
        f = fixes[0]
        lat, lon, _ = enu_to_geodetic(-f.x, -f.y, 0.0, Origin(f.lat, f.lon))
        origin, source = Origin(float(lat), float(lon)), "first fix"
    if g is not None:
        targets = _graph_targets(g, _graph_origin(g) or origin)
    else:
        targets = []
        for tid in sorted(holds):
            x, y = holds[tid]
            lat, lon = _to_geo(x, y, origin)
            targets.append(Place("target", tid, f"target {tid}", lat, lon, x, y))
    names = {p.target_id: p.name for p in targets}
    samples = []
    for t_ns, ev in samples_raw:
        d = ev.data
        tid = d.get("target_id")
        tid = int(tid) if isinstance(tid, int) and not isinstance(tid, bool) else None
        lat, lon = finite_or_none(d.get("lat")), finite_or_none(d.get("lon"))
        if not (isinstance(lat, int | float) and isinstance(lon, int | float)):
            continue  # a sample without a position: the summary lists it, the map cannot
        x, y = _to_enu(float(lat), float(lon), origin)
        name = str(d.get("name") or names.get(tid) or f"target {tid}")
        props = {k: finite_or_none(d[k]) for k in ("depth_m", "distance_m") if k in d}
        samples.append(Place("sample", tid, name, float(lat), float(lon), x, y, t_ns, props))
    for p in targets:  # a hold's name from the sample log, when the policy gave none
        if p.name == f"target {p.target_id}":
            better = next((s.name for s in samples if s.target_id == p.target_id), None)
            if better:
                targets[targets.index(p)] = Place(
                    p.kind, p.target_id, better, p.lat, p.lon, p.x, p.y
                )
    return Track(vehicle, fixes, targets, samples, origin, source, g)


# --------------------------------------------------------------------------- GPX / GeoJSON


def utc(t_ns: int) -> dt.datetime:
    """Log time (ns since the Unix epoch) as an aware UTC datetime."""
    return dt.datetime.fromtimestamp(t_ns / 1e9, tz=dt.UTC)


def to_gpx(track: Track) -> str:
    """GPX 1.1 (gpxpy): one track, one segment of (time, lat, lon); a waypoint per target and
    per sample (type ``target`` / ``sample``)."""
    import gpxpy.gpx

    gpx = gpxpy.gpx.GPX()
    gpx.creator = "asv-nav asv log track"
    t = gpxpy.gpx.GPXTrack(name=f"{track.vehicle or 'asv'} track")
    seg = gpxpy.gpx.GPXTrackSegment()
    for f in track.fixes:
        seg.points.append(gpxpy.gpx.GPXTrackPoint(f.lat, f.lon, time=utc(f.t_ns)))
    t.segments.append(seg)
    gpx.tracks.append(t)
    for p in [*track.targets, *track.samples]:
        if p.lat is None or p.lon is None:
            continue
        w = gpxpy.gpx.GPXWaypoint(
            p.lat,
            p.lon,
            time=None if p.t_ns is None else utc(p.t_ns),
            name=p.name if p.kind == "target" else f"sample {p.name}",
            type=p.kind,
        )
        if p.kind == "sample" and p.props.get("depth_m") is not None:
            w.comment = f"depth {p.props['depth_m']:.2f} m"
        gpx.waypoints.append(w)
    return gpx.to_xml(version="1.1")


def _lonlat(lon: float, lat: float) -> list[float]:
    return [round(float(lon), 8), round(float(lat), 8)]


def to_geojson(track: Track) -> dict[str, Any]:
    """A GeoJSON FeatureCollection (RFC 7946, ``[lon, lat]``): the track LineString
    (properties kind, vehicle, start/end ISO times, points, length_m) and a Point per target
    and per sample (kind, target_id, name, and a sample's time, depth_m, distance_m)."""
    feats: list[dict[str, Any]] = [
        {
            "type": "Feature",
            "geometry": {
                "type": "LineString",
                "coordinates": [_lonlat(f.lon, f.lat) for f in track.fixes],
            },
            "properties": {
                "kind": "track",
                "vehicle": track.vehicle,
                "start": utc(track.fixes[0].t_ns).isoformat() if track.fixes else None,
                "end": utc(track.fixes[-1].t_ns).isoformat() if track.fixes else None,
                "points": len(track.fixes),
                "length_m": round(track.length_m(), 2),
            },
        }
    ]
    for p in [*track.targets, *track.samples]:
        if p.lat is None or p.lon is None:
            continue
        props: dict[str, Any] = {"kind": p.kind, "target_id": p.target_id, "name": p.name}
        if p.t_ns is not None:
            props["time"] = utc(p.t_ns).isoformat()
        props.update(p.props)
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "Point", "coordinates": _lonlat(p.lon, p.lat)},
                "properties": props,
            }
        )
    return {"type": "FeatureCollection", "features": feats}


# --------------------------------------------------------------------------- PNG


def _draw_graph(ax: Any, g: Mapping[str, Any]) -> list[np.ndarray]:
    xy = g.get("xy")
    if not xy:
        return []
    p = np.asarray(xy, float).reshape(-1, 2)
    drawn = [p]
    for key, colour, lw in (("edges", "#9a9a9a", 0.8), ("stochastic_edges", "#ff7f0e", 2.5)):
        for e in g.get(key, []):
            line = np.asarray(e.get("path") or [p[e["u"]], p[e["v"]]], float).reshape(-1, 2)
            ax.plot(line[:, 0], line[:, 1], color=colour, lw=lw, alpha=0.6, zorder=1)
    return drawn


def figure(track: Track, tiles: Any = None) -> Any:
    """The track's matplotlib figure on ENU metres: the track blue (its end a triangle),
    targets red, samples green rings, the graph's edges grey/orange when a graph was given,
    over the MBTiles base map ``tiles`` (path or open file) when given and usable (else a
    warning is logged and the map left out)."""
    from common.tilemap import TileMapError, draw_base_map

    plt = pyplot()
    xy = np.array([(f.x, f.y) for f in track.fixes], float).reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(8.0, 8.0), dpi=DPI, layout="constrained")
    drawn = [xy] + (_draw_graph(ax, track.graph) if track.graph is not None else [])
    tgt = np.array([(p.x, p.y) for p in track.targets if p.x is not None], float).reshape(-1, 2)
    smp = np.array([(p.x, p.y) for p in track.samples if p.x is not None], float).reshape(-1, 2)
    allp = np.vstack([*drawn, tgt, smp])
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    mid, half = (lo + hi) / 2.0, 0.54 * float(max(hi - lo)) or 10.0  # square, 8 % margin
    box = [mid[0] - half, mid[1] - half, mid[0] + half, mid[1] + half]
    if tiles is not None and track.origin is not None:
        try:
            draw_base_map(ax, tiles, track.origin, box)
        except TileMapError as e:
            log.warning("track PNG without the base map: %s", e)
    ax.plot(xy[:, 0], xy[:, 1], color=TRACK_BLUE, lw=1.4, zorder=5, label="track")
    ax.scatter(xy[-1:, 0], xy[-1:, 1], marker="^", s=60, c=TRACK_BLUE, zorder=6)
    if len(tgt):
        ax.scatter(
            tgt[:, 0], tgt[:, 1], s=70, c=TARGET_RED, edgecolors="black", zorder=7, label="target"
        )
        for p in track.targets:
            if p.x is not None:
                ax.annotate(
                    p.name,
                    (p.x, p.y),
                    xytext=(6, -12),
                    textcoords="offset points",
                    fontsize=8,
                    color=TARGET_RED,
                    zorder=9,
                )
    if len(smp):
        ax.scatter(
            smp[:, 0],
            smp[:, 1],
            s=220,
            facecolors="none",
            edgecolors=SAMPLE_GREEN,
            linewidths=2.2,
            zorder=8,
            label="sample",
        )
    ax.set_xlim(box[0], box[2])
    ax.set_ylim(box[1], box[3])
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(
        f"{track.vehicle or 'asv'}: {len(track.fixes)} fixes, {track.length_m():,.0f} m, "
        f"{len(track.samples)} sample(s)",
        fontsize=11,
    )
    return fig
