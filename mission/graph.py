"""Mission graph: the input of the PCCTP planner (DESIGN "Files", `*.graph.json`).

A mission graph is an undirected multigraph over node ids ``0 .. n_nodes - 1``:
deterministic edges (always traversable) and stochastic edges (blocked with
probability ``p_block``, independently; the state is learnt only by attempting
the edge). The boat starts at ``start``, visits every reachable target and
returns home. All lengths and coordinates are in metres (ENU, relative to
``origin``).

The file format is a superset of the benchmark instance format of
``../shared/bench/README.md``, whose lines load as-is: top-level keys this
module does not know (e.g. ``reference``, ``optimal``) are kept verbatim in
:attr:`MissionGraph.extra` and written back by :meth:`MissionGraph.to_dict`.

Everything that is refused raises :class:`GraphError`, whose message names the
item: ``"stochastic_edges[3]: p_block 1.2 outside [0, 1]"``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, NamedTuple, NoReturn

import networkx as nx
import numpy as np

from common.fileio import atomic_write_json
from mission.inputs import InputError, parse_json, read_json

EDGE_KINDS = ("pinch", "windy")
"""Allowed values of :attr:`StochasticEdge.kind`: a short pinch point or a long windy crossing."""

Polyline = tuple[tuple[float, float], ...]
"""An ENU polyline in metres: ``((x0, y0), (x1, y1), ...)``, at least two points."""


class GraphError(ValueError):
    """An invalid mission graph or graph file; the message names the offending item."""


# --------------------------------------------------------------------------- checks


def _fail(message: str) -> NoReturn:
    raise GraphError(message)


def _is_number(x: object) -> bool:
    """True for int/float (and numpy scalars), False for bool: True is not 1 metre."""
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(
        x, bool | np.bool_
    )


def _number(x: object, where: str) -> float:
    """``x`` as a float; refuses non-numbers (bools and strings included)."""
    if not _is_number(x):
        _fail(f"{where} {x!r} is not a number ({type(x).__name__})")
    return float(x)  # type: ignore[arg-type]


def _finite(x: object, where: str, *, lo: float | None = None, hi: float | None = None) -> float:
    """``x`` as a finite float, optionally inside ``[lo, hi]``."""
    value = _number(x, where)
    if not math.isfinite(value):
        _fail(f"{where} {value} is not finite")
    if hi is not None and lo is not None and not lo <= value <= hi:
        _fail(f"{where} {value} outside [{lo:g}, {hi:g}]")
    if lo is not None and value < lo:
        _fail(f"{where} {value} is negative" if lo == 0 else f"{where} {value} below {lo:g}")
    return value


def _int(x: object, where: str) -> int:
    """``x`` as an int; refuses bools, floats (even 3.0) and strings."""
    if isinstance(x, bool | np.bool_) or not isinstance(x, int | np.integer):
        _fail(f"{where} {x!r} is not an int ({type(x).__name__})")
    return int(x)


def _node(x: object, where: str, n_nodes: int) -> int:
    """``x`` as a node id in ``[0, n_nodes)``."""
    node = _int(x, where)
    if not 0 <= node < n_nodes:
        _fail(f"{where} {node} is not a node id (n_nodes {n_nodes})")
    return node


def _str(x: object, where: str) -> str:
    if not isinstance(x, str):
        _fail(f"{where} {x!r} is not a string ({type(x).__name__})")
    return x


def _seq(x: object, where: str) -> list | tuple:
    """``x`` if it is a JSON array (list or tuple)."""
    if not isinstance(x, list | tuple):
        _fail(f"{where}: expected a list, got {type(x).__name__}")
    return x


def _record(d: object, where: str, required: Iterable[str], known: Iterable[str]) -> Mapping:
    """``d`` if it is an object holding every ``required`` key and no key outside ``known``."""
    if not isinstance(d, Mapping):
        _fail(f"{where}: expected an object, got {type(d).__name__}")
    for key in required:
        if key not in d:
            _fail(f"{where}: missing required key {key!r}")
    unknown = sorted(str(k) for k in d if k not in known)
    if unknown:
        _fail(f"{where}: unknown key(s) {', '.join(map(repr, unknown))}")
    return d


def _path(x: object, where: str) -> Polyline:
    """An ENU polyline (list of ``[x, y]`` in metres) as a tuple of float pairs."""
    points = _seq(x, where)
    if len(points) < 2:
        _fail(f"{where} has {len(points)} point(s); a polyline needs at least 2")
    out = []
    for i, p in enumerate(points):
        p = _seq(p, f"{where}[{i}]")
        if len(p) != 2:
            _fail(f"{where}[{i}] has {len(p)} coordinates, expected [x, y]")
        out.append((_finite(p[0], f"{where}[{i}].x"), _finite(p[1], f"{where}[{i}].y")))
    return tuple(out)


def _path_ll(x: object, where: str) -> Polyline:
    """A WGS84 polyline (list of ``[lat, lon]`` in degrees) as a tuple of float pairs."""
    points = _path(x, where)
    for i, (lat, lon) in enumerate(points):
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            _fail(f"{where}[{i}] [{lat}, {lon}] is not a [lat, lon] in degrees")
    return points


def _jsonable(value: Any) -> Any:
    """Tuples (paths, targets) as lists, arrays as nested lists, numpy scalars as Python."""
    if isinstance(value, tuple | list):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


# --------------------------------------------------------------------------- edges


def _check_link(e: Edge | StochasticEdge, where: str, n_nodes: int) -> None:
    """Checks shared by both edge kinds: endpoints, self-loop, length, path."""
    u = _node(e.u, f"{where}: u", n_nodes)
    v = _node(e.v, f"{where}: v", n_nodes)
    if u == v:
        _fail(f"{where}: self-loop on node {u}")
    _finite(e.length, f"{where}: length", lo=0.0)
    if e.path is not None:
        _path(e.path, f"{where}: path")
    if e.path_ll is not None:
        _path_ll(e.path_ll, f"{where}: path_ll")


# Parser of each edge field, from its JSON value (named in the messages).
_PARSERS: dict[str, Callable[[Any, str], Any]] = {
    "u": _int,
    "v": _int,
    "length": _number,
    "p_block": _number,
    "cost_blocked": _number,
    "kind": _str,
    "path": _path,
    "path_ll": _path_ll,
}


def _from_record(cls: type, d: object, where: str) -> Any:
    """Build the dataclass ``cls`` from a JSON object: required keys checked, unknown refused.

    An optional key whose value is ``null`` counts as absent.
    """
    required = [f.name for f in fields(cls) if f.default is MISSING]
    rec = _record(d, where, required, [f.name for f in fields(cls)])
    kwargs = {
        name: _PARSERS[name](value, f"{where}: {name}")
        for name, value in rec.items()
        if value is not None or name in required
    }
    return cls(**kwargs)


def _to_record(obj: Any) -> dict:
    """A dataclass as a JSON object, ``None`` fields omitted."""
    out = {}
    for f in fields(obj):
        value = getattr(obj, f.name)
        if value is not None:
            out[f.name] = _jsonable(value)
    return out


@dataclass(frozen=True)
class Edge:
    """A deterministic (always traversable) undirected edge.

    Attributes:
        u, v: end node ids.
        length: traversal cost, metres (>= 0, finite; zero is legal).
        path: optional ENU polyline in metres, for plotting and the executor.
        path_ll: optional same polyline as WGS84 ``[lat, lon]`` degrees (satellite pipeline).
    """

    u: int
    v: int
    length: float
    path: Polyline | None = None
    path_ll: Polyline | None = None

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "edge") -> Edge:
        """Parse ``{"u", "v", "length", "path"?}``; :meth:`MissionGraph.validate` checks values."""
        return _from_record(cls, d, where)

    def to_dict(self) -> dict:
        """The JSON object of this edge (``path`` omitted when ``None``)."""
        return _to_record(self)


@dataclass(frozen=True)
class StochasticEdge:
    """An undirected edge blocked with probability ``p_block``; its id is its list index.

    Attributes:
        u, v: end node ids.
        length: cost of a successful traversal, metres.
        p_block: probability in [0, 1] that the edge is blocked. 0 means surely
            open, 1 surely blocked.
        kind: ``"pinch"`` (a narrow passage) or ``"windy"`` (an exposed crossing).
        cost_blocked: cost in metres of an attempt that finds the edge blocked
            (the boat ends where it started); ``None`` means ``length``.
        path: optional ENU polyline in metres.
        path_ll: optional same polyline as WGS84 ``[lat, lon]`` degrees.
    """

    u: int
    v: int
    length: float
    p_block: float
    kind: str = "pinch"
    cost_blocked: float | None = None
    path: Polyline | None = None
    path_ll: Polyline | None = None

    @property
    def blocked_cost(self) -> float:
        """Cost of a blocked attempt, metres: ``cost_blocked``, else ``length``."""
        return self.length if self.cost_blocked is None else self.cost_blocked

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "stochastic edge") -> StochasticEdge:
        """Parse a ``stochastic_edges`` item; :meth:`MissionGraph.validate` checks values."""
        return _from_record(cls, d, where)

    def to_dict(self) -> dict:
        """The JSON object of this edge (``cost_blocked`` and ``path`` omitted when ``None``)."""
        return _to_record(self)


@dataclass
class Scenario:
    """One weighted joint assumption on the stochastic edges (e.g. a wind regime).

    Attributes:
        weight: relative weight (>= 0, finite); the weights of a graph sum to > 0.
        p_block: blocking probability of each stochastic edge, by edge id.
    """

    weight: float
    p_block: tuple[float, ...]

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "scenario") -> Scenario:
        """Parse ``{"weight", "p_block": [...]}``."""
        rec = _record(d, where, ("weight", "p_block"), ("weight", "p_block"))
        ps = _seq(rec["p_block"], f"{where}: p_block")
        return cls(
            weight=_number(rec["weight"], f"{where}: weight"),
            p_block=tuple(_number(p, f"{where}: p_block[{i}]") for i, p in enumerate(ps)),
        )

    def to_dict(self) -> dict:
        """The JSON object of this scenario."""
        return _to_record(self)


class Arc(NamedTuple):
    """One direction of an edge in :meth:`MissionGraph.adjacency`."""

    to: int
    """The node at the other end."""
    length: float
    """Traversal cost, metres."""
    edge_id: int | None
    """The stochastic edge id, or ``None`` for a deterministic edge."""


# --------------------------------------------------------------------------- reachability


@dataclass
class ReachabilityReport:
    """Which targets the boat can reach from the start, given the edge uncertainty.

    An edge with ``p_block == 0`` counts as deterministic (surely open); an edge
    with ``p_block == 1`` as absent (surely blocked). The others are uncertain.
    ``always``, ``possibly`` and ``never`` partition the targets, each in the
    order of :attr:`MissionGraph.targets`.

    Attributes:
        always: targets reachable whatever the uncertain edges turn out to be.
        possibly: targets reachable when every uncertain edge is open, but not
            when every one is blocked.
        never: targets unreachable even with every uncertain edge open.
        critical_edges: sorted ids of the uncertain stochastic edges that lie on
            every path from the start to at least one ``possibly`` target
            (bridges to a target in the optimistic graph): if such an edge is
            blocked, that target is given up.
        critical_for: for each ``possibly`` target, the sorted ids of the
            edges each of which alone cuts it off (may be empty: a target behind
            two parallel uncertain edges needs both blocked to be lost).
        surely_open: ids of the stochastic edges with ``p_block == 0``.
        surely_blocked: ids of the stochastic edges with ``p_block == 1``.
    """

    always: tuple[int, ...]
    possibly: tuple[int, ...]
    never: tuple[int, ...]
    critical_edges: tuple[int, ...]
    critical_for: dict[int, tuple[int, ...]] = field(default_factory=dict)
    surely_open: tuple[int, ...] = ()
    surely_blocked: tuple[int, ...] = ()

    def __str__(self) -> str:
        def ids(xs: Iterable[int]) -> str:
            return ", ".join(map(str, xs)) or "none"

        n = len(self.always) + len(self.possibly) + len(self.never)
        lines = [f"Reachability of {n} target(s) from the start:"]
        rows = [("always reachable", self.always), ("only if edges are open", self.possibly)]
        rows += [
            (f"  target {t} needs edge(s)", self.critical_for[t])
            for t in self.possibly
            if self.critical_for.get(t)
        ]
        rows += [
            ("never reachable", self.never),
            ("critical stochastic edges", self.critical_edges),
        ]
        if self.surely_open:
            rows.append(("surely open (p_block 0)", self.surely_open))
        if self.surely_blocked:
            rows.append(("surely blocked (p_block 1)", self.surely_blocked))
        lines += [f"  {label + ':':<30} {ids(xs)}" for label, xs in rows]
        return "\n".join(lines)


# --------------------------------------------------------------------------- graph

_REQUIRED_KEYS = ("n_nodes", "start", "targets", "edges", "stochastic_edges")
_OPTIONAL_KEYS = ("name", "xy", "origin", "crs", "nodes", "raster", "scenarios")
_KNOWN_KEYS = frozenset(_REQUIRED_KEYS + _OPTIONAL_KEYS)


def _parse_json(text: str) -> Any:
    """JSON text to a Python value (:func:`mission.inputs.parse_json`: syntax errors with
    their position, NaN / Infinity and too deep nesting refused) or GraphError."""
    try:
        return parse_json(text)
    except InputError as exc:
        _fail(str(exc))


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (
            isinstance(a, np.ndarray)
            and isinstance(b, np.ndarray)
            and a.shape == b.shape
            and bool(np.array_equal(a, b))
        )
    return a == b


@dataclass
class MissionGraph:
    """A PCCTP instance: nodes, deterministic and stochastic edges, start and targets.

    Attributes:
        n_nodes: number of nodes; node ids are ``0 .. n_nodes - 1``.
        start: the home node.
        targets: the node ids to visit (distinct, not ``start``; may be empty).
        edges: deterministic undirected edges (lengths in metres).
        stochastic_edges: uncertain undirected edges; an edge's id is its index.
        xy: optional ``(n_nodes, 2)`` float64 ENU positions, metres.
        name: a label.
        origin: ``{"lat0", "lon0"}`` (degrees) of the ENU frame, from the satellite pipeline.
        crs: the projected CRS of the source raster (e.g. ``"EPSG:32633"``).
        nodes: per node ``{"kind": start|target|pinch, "name", "lat", "lon"}``;
            only its length (``n_nodes``) and ``lat``/``lon`` (finite) are checked.
        raster: path of the water-probability GeoTIFF the graph came from.
        scenarios: optional weighted scenarios, each with one ``p_block`` per stochastic edge.
        extra: any other top-level keys, kept verbatim and never interpreted.

    ``__post_init__`` does not validate (a graph may be assembled step by step);
    :meth:`from_dict`, :meth:`load`, :meth:`save` and :meth:`reachability` do.
    """

    n_nodes: int
    start: int
    targets: tuple[int, ...]
    edges: tuple[Edge, ...]
    stochastic_edges: tuple[StochasticEdge, ...]
    xy: np.ndarray | None = None
    name: str = ""
    origin: dict | None = None
    crs: str | None = None
    nodes: list[dict] | None = None
    raster: str | None = None
    scenarios: tuple[Scenario, ...] | None = None
    extra: dict = field(default_factory=dict)

    def __eq__(self, other: object) -> bool:
        """Field-wise equality (``xy`` compared element-wise)."""
        if not isinstance(other, MissionGraph):
            return NotImplemented
        return all(_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    @property
    def k(self) -> int:
        """Number of stochastic edges."""
        return len(self.stochastic_edges)

    # ----------------------------------------------------------------- validation

    def validate(self) -> None:
        """Check the whole graph; raise :class:`GraphError` naming the first bad item.

        Parallel edges (any mix of deterministic and stochastic) are legal.
        """
        n = _int(self.n_nodes, "n_nodes")
        if n < 1:
            _fail(f"n_nodes {n} is not positive")
        start = _node(self.start, "start", n)
        self._check_targets(start, n)
        for name, cls in (("edges", Edge), ("stochastic_edges", StochasticEdge)):
            for i, e in enumerate(_seq(getattr(self, name), name)):
                where = f"{name}[{i}]"
                if not isinstance(e, cls):
                    _fail(f"{where}: expected {cls.__name__}, got {type(e).__name__}")
                _check_link(e, where, n)
                if isinstance(e, StochasticEdge):
                    self._check_stochastic(e, where)
        self._check_xy(n)
        self._check_metadata(n)
        self._check_scenarios()
        clash = sorted(_KNOWN_KEYS.intersection(self.extra))
        if clash:
            _fail(f"extra: key(s) {', '.join(map(repr, clash))} shadow graph fields")

    def _check_targets(self, start: int, n: int) -> None:
        seen: set[int] = set()
        for i, t in enumerate(_seq(self.targets, "targets")):
            t = _node(t, f"targets[{i}]", n)
            if t == start:
                _fail(f"targets[{i}]: {t} is the start node")
            if t in seen:
                _fail(f"targets[{i}]: duplicate target {t}")
            seen.add(t)

    @staticmethod
    def _check_stochastic(e: StochasticEdge, where: str) -> None:
        _finite(e.p_block, f"{where}: p_block", lo=0.0, hi=1.0)
        if e.kind not in EDGE_KINDS:
            _fail(f"{where}: kind {e.kind!r} is not one of {', '.join(EDGE_KINDS)}")
        if e.cost_blocked is not None:
            _finite(e.cost_blocked, f"{where}: cost_blocked", lo=0.0)

    def _check_xy(self, n: int) -> None:
        if self.xy is None:
            return
        xy = self.xy
        if not isinstance(xy, np.ndarray) or xy.dtype.kind not in "iuf":
            _fail(f"xy: expected a numeric numpy array, got {type(xy).__name__}")
        if xy.shape != (n, 2):
            _fail(f"xy: shape {xy.shape} is not (n_nodes, 2) = ({n}, 2)")
        bad = np.argwhere(~np.isfinite(xy))
        if len(bad):
            _fail(f"xy[{bad[0][0]}]: {xy[bad[0][0]].tolist()} is not finite")

    def _check_metadata(self, n: int) -> None:
        _str(self.name, "name")
        for key in ("crs", "raster"):
            if getattr(self, key) is not None:
                _str(getattr(self, key), key)
        if self.origin is not None:
            _record(self.origin, "origin", ("lat0", "lon0"), self.origin)
            _finite(self.origin["lat0"], "origin: lat0", lo=-90.0, hi=90.0)
            _finite(self.origin["lon0"], "origin: lon0", lo=-180.0, hi=180.0)
        if self.nodes is not None:
            nodes = _seq(self.nodes, "nodes")
            if len(nodes) != n:
                _fail(f"nodes: {len(nodes)} entries for n_nodes {n}")
            for i, d in enumerate(nodes):
                _record(d, f"nodes[{i}]", (), d)
                for key in ("lat", "lon"):
                    if d.get(key) is not None:
                        _finite(d[key], f"nodes[{i}]: {key}")

    def _check_scenarios(self) -> None:
        if self.scenarios is None:
            return
        total = 0.0
        for i, s in enumerate(_seq(self.scenarios, "scenarios")):
            where = f"scenarios[{i}]"
            if not isinstance(s, Scenario):
                _fail(f"{where}: expected Scenario, got {type(s).__name__}")
            total += _finite(s.weight, f"{where}: weight", lo=0.0)
            ps = _seq(s.p_block, f"{where}: p_block")
            if len(ps) != self.k:
                _fail(f"{where}: p_block has {len(ps)} entries for {self.k} stochastic edges")
            for j, p in enumerate(ps):
                _finite(p, f"{where}: p_block[{j}]", lo=0.0, hi=1.0)
        if not total > 0:
            _fail(f"scenarios: weights sum to {total}, must be > 0")

    # ----------------------------------------------------------------- (de)serialisation

    @classmethod
    def from_dict(cls, d: Mapping) -> MissionGraph:
        """Parse and validate a graph object (a ``*.graph.json`` or a benchmark line).

        Unknown top-level keys go to :attr:`extra` verbatim (deep-copied); an
        optional key whose value is ``null`` counts as absent.
        """
        _record(d, "graph", _REQUIRED_KEYS, d)

        def items(key: str) -> list | tuple:
            return _seq(d[key], key)

        def opt(key: str, parse: Callable[[Any], Any]) -> Any:
            return None if d.get(key) is None else parse(d[key])

        graph = cls(
            n_nodes=_int(d["n_nodes"], "n_nodes"),
            start=_int(d["start"], "start"),
            targets=tuple(_int(t, f"targets[{i}]") for i, t in enumerate(items("targets"))),
            edges=tuple(Edge.from_dict(e, f"edges[{i}]") for i, e in enumerate(items("edges"))),
            stochastic_edges=tuple(
                StochasticEdge.from_dict(e, f"stochastic_edges[{i}]")
                for i, e in enumerate(items("stochastic_edges"))
            ),
            xy=opt("xy", _xy_from_json),
            name=opt("name", lambda x: _str(x, "name")) or "",
            origin=opt("origin", copy.deepcopy),
            crs=opt("crs", lambda x: _str(x, "crs")),
            nodes=opt("nodes", lambda x: copy.deepcopy(list(_seq(x, "nodes")))),
            raster=opt("raster", lambda x: _str(x, "raster")),
            scenarios=opt(
                "scenarios",
                lambda x: tuple(
                    Scenario.from_dict(s, f"scenarios[{i}]")
                    for i, s in enumerate(_seq(x, "scenarios"))
                ),
            ),
            extra={k: copy.deepcopy(v) for k, v in d.items() if k not in _KNOWN_KEYS},
        )
        graph.validate()
        return graph

    def to_dict(self) -> dict:
        """The JSON object of this graph; ``from_dict(g.to_dict()) == g``.

        ``None`` optionals (and an empty ``name``) are omitted; :attr:`extra`
        keys follow the graph's own, deep-copied.
        """
        out: dict[str, Any] = {"name": self.name} if self.name else {}
        out |= {
            "n_nodes": self.n_nodes,
            "start": self.start,
            "targets": _jsonable(self.targets),
        }
        if self.xy is not None:
            out["xy"] = _jsonable(self.xy)
        out["edges"] = [e.to_dict() for e in self.edges]
        out["stochastic_edges"] = [e.to_dict() for e in self.stochastic_edges]
        for key in ("origin", "crs", "nodes", "raster"):
            value = getattr(self, key)
            if value is not None:
                out[key] = copy.deepcopy(value)
        if self.scenarios is not None:
            out["scenarios"] = [s.to_dict() for s in self.scenarios]
        out |= copy.deepcopy(self.extra)
        return out

    @classmethod
    def load(cls, path: str | Path) -> MissionGraph:
        """Read and validate a ``*.graph.json``.

        Raises:
            GraphError: ``"<path>: <reason>"`` for a missing or unreadable file,
                a directory, non-UTF-8 or non-JSON text (truncated files
                included), JSON nested deeper than ``mission.inputs.MAX_JSON_DEPTH``,
                or an invalid graph.
        """
        p = Path(path)
        try:
            return cls.from_dict(read_json(p))
        except (GraphError, InputError) as exc:
            raise GraphError(f"{p}: {exc}") from exc

    def save(self, path: str | Path) -> None:
        """Validate, then write atomically (temp file, fsync, rename) as JSON.

        Raises:
            GraphError: the graph is invalid, or :attr:`extra` holds something
                JSON cannot represent (the file is then left untouched).
        """
        self.validate()
        try:
            atomic_write_json(path, self.to_dict())
        except (TypeError, ValueError) as exc:
            raise GraphError(f"{path}: cannot write as JSON ({exc})") from exc

    # ----------------------------------------------------------------- structure

    def adjacency(self, stochastic: bool = True) -> list[list[Arc]]:
        """Per node, the arcs leaving it (each undirected edge appears at both ends).

        Deterministic arcs come first, in edge order, then stochastic ones (with
        their ``edge_id``) when ``stochastic`` is true, whatever their ``p_block``.
        """
        adj: list[list[Arc]] = [[] for _ in range(self.n_nodes)]
        links: list[tuple[Edge | StochasticEdge, int | None]] = [(e, None) for e in self.edges]
        if stochastic:
            links += [(e, i) for i, e in enumerate(self.stochastic_edges)]
        for e, eid in links:
            adj[e.u].append(Arc(e.v, e.length, eid))
            adj[e.v].append(Arc(e.u, e.length, eid))
        return adj

    def to_networkx(self, stochastic: Iterable[int] | None = None) -> nx.MultiGraph:
        """An undirected ``networkx.MultiGraph`` over all ``n_nodes`` nodes.

        It holds every deterministic edge (key ``("edge", i)``) and the
        stochastic edges whose ids are in ``stochastic`` (all when ``None``;
        key ``("stochastic", id)``). Edge attributes: ``length`` (metres),
        ``edge_id`` (stochastic id or ``None``), and ``p_block`` on stochastic edges.
        """
        g = nx.MultiGraph()
        g.add_nodes_from(range(self.n_nodes))
        for i, e in enumerate(self.edges):
            g.add_edge(e.u, e.v, key=("edge", i), length=e.length, edge_id=None)
        ids = range(self.k) if stochastic is None else stochastic
        for i in ids:
            e = self.stochastic_edges[i]
            g.add_edge(
                e.u, e.v, key=("stochastic", i), length=e.length, edge_id=i, p_block=e.p_block
            )
        return g

    def reachability(self) -> ReachabilityReport:
        """Classify the targets as always / possibly / never reachable from the start.

        Uses each edge's own ``p_block`` (not the scenarios): ``p_block == 0``
        edges count as open, ``p_block == 1`` edges as blocked, the others are
        open in the optimistic graph only. See :class:`ReachabilityReport`.
        """
        self.validate()
        ps = [e.p_block for e in self.stochastic_edges]
        surely_open = [i for i, p in enumerate(ps) if p == 0.0]
        uncertain = [i for i, p in enumerate(ps) if 0.0 < p < 1.0]
        sure = nx.node_connected_component(self.to_networkx(surely_open), self.start)
        optimistic = self.to_networkx(surely_open + uncertain)
        hopeful = nx.node_connected_component(optimistic, self.start)
        possibly = tuple(t for t in self.targets if t in hopeful and t not in sure)
        critical_for: dict[int, list[int]] = {t: [] for t in possibly}
        for i in uncertain:
            e = self.stochastic_edges[i]
            if e.u not in hopeful:
                continue  # not in the start's component: cannot cut anything off
            key = ("stochastic", i)
            attrs = optimistic.edges[e.u, e.v, key]
            optimistic.remove_edge(e.u, e.v, key=key)
            still = nx.node_connected_component(optimistic, self.start)
            for t in possibly:
                if t not in still:
                    critical_for[t].append(i)
            optimistic.add_edge(e.u, e.v, key=key, **attrs)
        return ReachabilityReport(
            always=tuple(t for t in self.targets if t in sure),
            possibly=possibly,
            never=tuple(t for t in self.targets if t not in hopeful),
            critical_edges=tuple(sorted({i for ids in critical_for.values() for i in ids})),
            critical_for={t: tuple(ids) for t, ids in critical_for.items()},
            surely_open=tuple(surely_open),
            surely_blocked=tuple(i for i, p in enumerate(ps) if p == 1.0),
        )


def _xy_from_json(x: object) -> np.ndarray:
    """``[[x, y], ...]`` (metres) as a float64 array; the shape is checked by validate."""
    rows = _seq(x, "xy")
    out = np.empty((len(rows), 2), dtype=np.float64)
    for i, row in enumerate(rows):
        row = _seq(row, f"xy[{i}]")
        if len(row) != 2:
            _fail(f"xy[{i}] has {len(row)} coordinates, expected [x, y]")
        out[i] = [_number(c, f"xy[{i}]") for c in row]
    return out


def load_instances(path: str | Path) -> Iterator[MissionGraph]:
    """Yield the graphs of a ``.jsonl`` benchmark file, one JSON object per line.

    Blank lines are skipped. The file is opened on the first ``next()``.

    Raises:
        GraphError: ``"<path>: line <n>: <reason>"`` for a bad line, or
            ``"<path>: <reason>"`` when the file cannot be read.
    """
    p = Path(path)
    try:
        f = p.open("rb")
    except OSError as exc:
        raise GraphError(f"{p}: cannot read ({exc.strerror or exc})") from exc
    with f:
        lineno = 0
        try:
            for raw in f:
                lineno += 1
                line = raw.decode("utf-8")
                if line.strip():
                    yield MissionGraph.from_dict(_parse_json(line))
        except GraphError as exc:
            raise GraphError(f"{p}: line {lineno}: {exc}") from exc
        except UnicodeDecodeError as exc:
            raise GraphError(f"{p}: line {lineno}: not UTF-8 text ({exc.reason})") from exc
        except OSError as exc:
            raise GraphError(f"{p}: cannot read ({exc.strerror or exc})") from exc
