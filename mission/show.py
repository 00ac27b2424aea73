"""``asv mission show``: PNG pictures of a mission graph or a policy (matplotlib, Agg).

    asv mission show GRAPH|POLICY [--raster prob.tif] -o out.png

A ``*.graph.json`` gives one panel: the nodes on their ENU positions (metres),
deterministic edges thin grey, stochastic edges thick and coloured by kind
(pinch orange, windy gold; thicker = more likely blocked) with their id and
``p_block``, targets red, the start a black star. A ``*.policy.json`` gives two
panels: the graph with the route of the first branch (every attempted edge
open) highlighted, and the policy DAG as a top-down tree (OR nodes as boxes
with their action, AND nodes as diamonds with the open / blocked outcomes).

``--raster`` draws a water-probability GeoTIFF underneath the graph (with
``rasterio``, a dependency of the satellite pipeline).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from common.fileio import atomic_target
from mission.graph import GraphError, MissionGraph  # noqa: E402
from mission.inputs import InputError, check_output_file, read_json  # noqa: E402
from mission.policy import Policy, PolicyError  # noqa: E402

KIND_COLOURS = {"pinch": "#ff7f0e", "windy": "#d4a017"}
"""Colour of a stochastic edge by kind: pinch orange, windy gold."""
TARGET_COLOUR = "#d62728"
EDGE_GREY = "#9a9a9a"
ROUTE_COLOUR = "#1f77b4"
DPI = 110


class ShowError(ValueError):
    """A file that cannot be shown, or a missing optional dependency; the message says why."""


# --------------------------------------------------------------------------- graph panel


def node_positions(graph: MissionGraph) -> np.ndarray:
    """``(n_nodes, 2)`` positions: ``graph.xy`` (ENU m), else a seeded spring layout."""
    if graph.xy is not None:
        return np.asarray(graph.xy, dtype=float)
    g = nx.Graph()
    g.add_nodes_from(range(graph.n_nodes))
    for e in (*graph.edges, *graph.stochastic_edges):
        g.add_edge(e.u, e.v)
    pos = nx.spring_layout(g, seed=0)
    return np.array([pos[i] for i in range(graph.n_nodes)], dtype=float)


def node_label(graph: MissionGraph, i: int) -> str:
    """The node's name from ``graph.nodes``, else ``T<i>`` for a target, ``<i>`` otherwise."""
    if graph.nodes is not None and 0 <= i < len(graph.nodes):
        name = graph.nodes[i].get("name")
        if name:
            return str(name)
    return f"T{i}" if i in graph.targets else str(i)


def edge_polyline(e: Any, xy: np.ndarray, use_path: bool) -> np.ndarray:
    """An edge's drawn line: its ``path`` (ENU m) when ``use_path`` and it has one, else the
    segment between its nodes' positions ``xy``."""
    if use_path and e.path is not None:
        return np.asarray(e.path, dtype=float)
    return np.array([xy[e.u], xy[e.v]], dtype=float)


def point_along(line: np.ndarray, frac: float) -> np.ndarray:
    """The point at fraction ``frac`` of the arc length of a polyline."""
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    total = float(seg.sum())
    if total <= 0:
        return line[0]
    want = frac * total
    acc = 0.0
    for i, s in enumerate(seg):
        if acc + s >= want and s > 0:
            t = (want - acc) / s
            return line[i] + t * (line[i + 1] - line[i])
        acc += s
    return line[-1]


def _draw_raster(ax: Axes, raster: str | Path, graph: MissionGraph) -> None:
    """Draw a GeoTIFF underneath, its extent from its transform (ENU if the graph has an origin)."""
    try:
        import rasterio
        from rasterio.warp import transform as warp_transform
    except ImportError as exc:
        raise ShowError(
            f"--raster {raster}: drawing a GeoTIFF needs rasterio, which is not installed "
            "(pip install rasterio)"
        ) from exc
    try:
        with rasterio.open(raster) as src:
            band = src.read(1, masked=True).astype(float)
            left, bottom, right, top = src.bounds
            crs = src.crs
    except Exception as exc:  # rasterio raises its own error classes
        raise ShowError(f"--raster {raster}: cannot read ({exc})") from exc
    extent = [left, right, bottom, top]
    if graph.origin is not None and crs is not None:
        from common.geo import Origin, geodetic_to_enu

        lon, lat = warp_transform(crs, "EPSG:4326", [left, right], [bottom, top])
        origin = Origin(float(graph.origin["lat0"]), float(graph.origin["lon0"]))
        east, north, _ = geodetic_to_enu(lat, lon, [0.0, 0.0], origin)
        extent = [float(east[0]), float(east[1]), float(north[0]), float(north[1])]
    ax.imshow(
        band, extent=extent, origin="upper", cmap="Blues", vmin=0.0, vmax=1.0, alpha=0.6, zorder=0
    )


def plot_graph(
    graph: MissionGraph,
    ax: Axes,
    raster: str | Path | None = None,
    route: Sequence[tuple[int, int, int | None]] | None = None,
) -> None:
    """Draw the mission graph on ``ax``.

    Args:
        graph: the mission graph.
        ax: matplotlib axes.
        raster: optional water-probability GeoTIFF drawn underneath (needs rasterio).
        route: optional highlighted route as ``(u, v, stochastic edge id or None)`` legs.
    """
    xy = node_positions(graph)
    has_xy = graph.xy is not None
    if raster is not None:
        _draw_raster(ax, raster, graph)
    span = float(np.ptp(xy, axis=0).max()) if graph.n_nodes > 1 else 1.0
    span = span or 1.0
    small = 8 if graph.n_nodes <= 25 else 7

    for e in graph.edges:
        line = edge_polyline(e, xy, has_xy)
        ax.plot(line[:, 0], line[:, 1], color=EDGE_GREY, lw=0.7, alpha=0.45, zorder=1)
    if route:
        _draw_route(ax, graph, xy, route, has_xy)
    lines = []
    for e in graph.stochastic_edges:
        line = edge_polyline(e, xy, has_xy)
        lines.append(line)
        colour = KIND_COLOURS.get(e.kind, KIND_COLOURS["pinch"])
        lw = 2.0 + 5.0 * float(e.p_block)
        ax.plot(line[:, 0], line[:, 1], color=colour, lw=lw, solid_capstyle="butt", zorder=3)

    others = [i for i in range(graph.n_nodes) if i != graph.start and i not in graph.targets]
    if others:
        ax.scatter(xy[others, 0], xy[others, 1], s=18, c="#555555", zorder=4)
    targets = list(graph.targets)
    if targets:
        ax.scatter(
            xy[targets, 0],
            xy[targets, 1],
            s=70,
            c=TARGET_COLOUR,
            edgecolors="black",
            linewidths=0.6,
            zorder=7,
        )
    s = graph.start
    ax.scatter([xy[s, 0]], [xy[s, 1]], marker="*", s=260, c="black", zorder=9)

    ax.set_aspect("equal", adjustable="box")
    pad = 0.08 * span
    ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
    ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
    if has_xy:
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
    else:
        ax.set_xlabel("spring layout (the graph has no xy)")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(graph.name or "mission graph", fontsize=11)
    handles = [
        Line2D([], [], color=EDGE_GREY, lw=1, label="edge"),
        Line2D([], [], color=KIND_COLOURS["pinch"], lw=4, label="pinch (width ~ p_block)"),
        Line2D([], [], color=KIND_COLOURS["windy"], lw=4, label="windy (width ~ p_block)"),
        Line2D([], [], marker="o", ls="", mfc=TARGET_COLOUR, mec="black", ms=8, label="target"),
        Line2D([], [], marker="*", ls="", color="black", ms=13, label="start"),
    ]
    if route:
        handles.append(
            Line2D([], [], color=ROUTE_COLOUR, lw=6, alpha=0.35, label="route if all open")
        )
    ax.legend(
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.1),
        ncol=3,
        fontsize=8,
        frameon=False,
    )

    # Labels last, once the layout has settled, placed where they overlap nothing placed yet.
    ax.figure.canvas.draw()
    placer = _LabelPlacer(ax)
    for i in range(graph.n_nodes):
        placer.block_point(xy[i], 14 if i == s else 6)
    bbox_edge = {"boxstyle": "round,pad=0.2", "fc": "white", "lw": 0.8, "alpha": 0.85}
    for i, (e, line) in enumerate(zip(graph.stochastic_edges, lines, strict=True)):
        colour = KIND_COLOURS.get(e.kind, KIND_COLOURS["pinch"])
        text = f"e{i} p={e.p_block:.2f}"
        spots = [(point_along(line, f), (0, 0)) for f in (0.5, 0.35, 0.65, 0.25, 0.75, 0.15, 0.85)]
        spots += [(point_along(line, 0.5), off) for off in ((0, 12), (0, -12))]
        placer.place(
            text,
            spots,
            fontsize=small,
            ha="center",
            va="center",
            color="#5a3300" if e.kind == "pinch" else "#4d3b00",
            bbox={**bbox_edge, "ec": colour},
            zorder=6,
        )
    corners = ((6, 5), (6, -15), (-8, 5), (-8, -15), (0, 9), (0, -19))
    start_name = node_label(graph, s) if graph.nodes else "start"
    placer.place(
        start_name,
        [(xy[s], (9, -16)), (xy[s], (9, 6)), (xy[s], (-9, 6)), (xy[s], (-9, -16))],
        fontsize=small + 1,
        fontweight="bold",
        zorder=9,
    )
    for i in targets:
        placer.place(
            node_label(graph, i),
            [(xy[i], off) for off in corners],
            fontsize=small + 2,
            fontweight="bold",
            color=TARGET_COLOUR,
            zorder=8,
            bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7},
        )
    for i in others:
        placer.place(
            node_label(graph, i),
            [(xy[i], off) for off in corners],
            fontsize=small - 1,
            color="#555555",
            zorder=5,
        )


class _LabelPlacer:
    """Greedy label placement: the first candidate spot whose box overlaps no placed box.

    Boxes are estimated in display points from the text length and font size; a
    spot is ``(data point, (dx, dy) offset in points)``, the offset's sign choosing
    the alignment (right of / left of, above / below the point).
    """

    def __init__(self, ax: Axes) -> None:
        self.ax = ax
        self.scale = 72.0 / ax.figure.dpi  # pixels -> points
        self.boxes: list[tuple[float, float, float, float]] = []

    def _pt(self, p: Sequence[float]) -> tuple[float, float]:
        x, y = self.ax.transData.transform((float(p[0]), float(p[1])))
        return x * self.scale, y * self.scale

    def block_point(self, p: Sequence[float], r: float) -> None:
        x, y = self._pt(p)
        self.boxes.append((x - r, y - r, x + r, y + r))

    def _overlap(self, b: tuple[float, float, float, float]) -> float:
        total = 0.0
        for c in self.boxes:
            w = min(b[2], c[2]) - max(b[0], c[0])
            h = min(b[3], c[3]) - max(b[1], c[1])
            if w > 0 and h > 0:
                total += w * h
        return total

    def place(self, text: str, spots: Sequence[tuple[Any, tuple[float, float]]], **kw: Any) -> None:
        fs = float(kw.get("fontsize", 8))
        w, h = 0.62 * fs * len(text) + 4, 1.35 * fs + 3
        best = None
        for p, (dx, dy) in spots:
            x, y = self._pt(p)
            x, y = x + dx, y + dy
            x0 = x - w / 2 if dx == 0 else (x if dx > 0 else x - w)
            y0 = y - h / 2 if dy == 0 else (y if dy > 0 else y - h)
            b = (x0, y0, x0 + w, y0 + h)
            score = self._overlap(b)
            if best is None or score < best[0]:
                best = (score, p, (dx, dy), b)
            if score == 0:
                break
        assert best is not None
        _, p, (dx, dy), b = best
        self.boxes.append(b)
        ha = "center" if dx == 0 else ("left" if dx > 0 else "right")
        va = "center" if dy == 0 else ("bottom" if dy > 0 else "top")
        kw = {"ha": ha, "va": va, **{k: v for k, v in kw.items() if k not in ("ha", "va")}}
        self.ax.annotate(text, p, xytext=(dx, dy), textcoords="offset points", **kw)


def _draw_route(
    ax: Axes,
    graph: MissionGraph,
    xy: np.ndarray,
    route: Sequence[tuple[int, int, int | None]],
    has_xy: bool,
) -> None:
    """A wide translucent band along the route, with small arrows showing the direction."""
    shortest: dict[tuple[int, int], Any] = {}
    for e in graph.edges:
        key = (min(e.u, e.v), max(e.u, e.v))
        if key not in shortest or e.length < shortest[key].length:
            shortest[key] = e
    for u, v, eid in route:
        e = graph.stochastic_edges[eid] if eid is not None else shortest.get((min(u, v), max(u, v)))
        line = edge_polyline(e, xy, has_xy) if e is not None else np.array([xy[u], xy[v]])
        if e is not None and e.u != u:
            line = line[::-1]
        ax.plot(
            line[:, 0],
            line[:, 1],
            color=ROUTE_COLOUR,
            lw=8,
            alpha=0.3,
            solid_capstyle="round",
            zorder=2,
        )
        a, b = point_along(line, 0.45), point_along(line, 0.55)
        if np.linalg.norm(b - a) > 0:
            ax.annotate(
                "",
                xy=b,
                xytext=a,
                zorder=2,
                arrowprops={"arrowstyle": "-|>", "color": ROUTE_COLOUR, "alpha": 0.8, "lw": 1.2},
            )


def first_branch_route(policy: Policy) -> list[tuple[int, int, int | None]]:
    """The legs ``(u, v, edge id or None)`` of the branch where every attempted edge is open."""
    g = policy.graph
    at = g.start
    legs: list[tuple[int, int, int | None]] = []
    nid: int | None = policy.root
    seen: set[int] = set()
    while nid is not None and nid not in seen:
        seen.add(nid)
        node = policy.nodes[nid]
        if node["kind"] == "and":
            child = node["traversable"]
            new_at = policy.nodes[child]["state"]["at"]
            if new_at != at:
                legs.append((at, new_at, node["edge_id"]))
                at = new_at
            nid = child
            continue
        act = node["action"]
        for v in (*act["via"], act["to"]):
            if v != at:
                legs.append((at, v, None))
                at = v
        nid = node["next"]
    return legs


# --------------------------------------------------------------------------- tree panel


def tree_layout(
    root: int, successors: Mapping[int, Sequence[int]]
) -> dict[int, tuple[float, float]]:
    """A top-down layered layout of a DAG: ``node -> (x, y)`` with ``y = -depth``.

    The depth of a node is its longest distance from the root (a BFS layering
    that also keeps a shared node below every one of its parents); ``x`` comes
    from in-order leaf counting on the DFS spanning tree (children in the given
    order, left to right): leaves get ``0, 1, 2, ...``, an inner node the middle
    of its tree children. Nodes not reachable from the root are left out.
    """
    order: list[int] = []  # reverse post-order = topological order
    tree_children: dict[int, list[int]] = {}
    visited = {root}
    stack: list[tuple[int, list[int]]] = [(root, list(successors.get(root, ())))]
    tree_children[root] = []
    while stack:
        nid, todo = stack[-1]
        if todo:
            c = todo.pop(0)
            if c not in visited:
                visited.add(c)
                tree_children[nid].append(c)
                tree_children[c] = []
                stack.append((c, list(successors.get(c, ()))))
            continue
        order.append(nid)
        stack.pop()
    order.reverse()
    depth = dict.fromkeys(order, 0)
    for nid in order:
        for c in successors.get(nid, ()):
            if c in depth:
                depth[c] = max(depth[c], depth[nid] + 1)

    x: dict[int, float] = {}
    leaf = 0
    # Iterative post-order on the spanning tree.
    walk: list[tuple[int, int]] = [(root, 0)]
    while walk:
        nid, i = walk.pop()
        kids = tree_children[nid]
        if i < len(kids):
            walk.append((nid, i + 1))
            walk.append((kids[i], 0))
            continue
        if kids:
            x[nid] = (x[kids[0]] + x[kids[-1]]) / 2.0
        else:
            x[nid] = float(leaf)
            leaf += 1
    return {nid: (x[nid], -float(depth[nid])) for nid in order}


def policy_layout(policy: Policy) -> dict[int, tuple[float, float]]:
    """:func:`tree_layout` of a policy DAG (open outcome left of blocked)."""
    succ = {nid: policy.successors(nid) for nid in policy.nodes}
    return tree_layout(policy.root, succ)


def action_label(policy: Policy, nid: int) -> str:
    """Short label of an OR node's action: ``"T3"``, ``"try e2"``, ``"home"``."""
    act = policy.nodes[nid]["action"]
    if act["kind"] == "home":
        return "home"
    if act["kind"] == "attempt":
        return f"try e{act['edge_id']}"
    return node_label(policy.graph, act["to"])


def _fmt_p(p: float) -> str:
    return f"{p:.2f}".removeprefix("0") if 0 <= p < 1 else f"{p:.2f}"


def plot_policy_tree(policy: Policy, ax: Axes) -> None:
    """Draw the policy DAG as a top-down tree on ``ax`` (font size adapts to its size)."""
    pos = policy_layout(policy)
    xs = [p[0] for p in pos.values()]
    ys = [p[1] for p in pos.values()]
    width = max(xs) - min(xs) + 1
    levels = -min(ys) + 1
    fig = ax.figure
    box = ax.get_position()
    w_pt = box.width * fig.get_figwidth() * 72
    h_pt = box.height * fig.get_figheight() * 72
    fs = max(4.5, min(10.0, w_pt / width / 5.5, h_pt / levels / 2.6))

    # Edges first (parents to children); AND outcomes labelled.
    for nid, (x0, y0) in pos.items():
        node = policy.nodes[nid]
        for c in policy.successors(nid):
            x1, y1 = pos[c]
            ax.plot([x0, x1], [y0, y1], color="#666666", lw=0.8, zorder=1)
            if node["kind"] == "and":
                p = node["p_traversable"]
                is_open = c == node["traversable"]
                text = f"open {_fmt_p(p)}" if is_open else f"blocked {_fmt_p(1 - p)}"
                mx, my = x0 + 0.45 * (x1 - x0), y0 + 0.45 * (y1 - y0)
                if x1 < x0:
                    ha, mx = "right", mx - 0.04
                elif x1 > x0:
                    ha, mx = "left", mx + 0.04
                else:
                    ha, mx = "left", mx + 0.06
                ax.annotate(
                    text,
                    (mx, my),
                    fontsize=fs * 0.8,
                    ha=ha,
                    va="center",
                    color="#1a7f37" if is_open else "#b42318",
                    bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.9},
                    zorder=3,
                )
    for nid, (x, y) in pos.items():
        node = policy.nodes[nid]
        if node["kind"] == "and":
            ax.scatter(
                [x],
                [y],
                marker="D",
                s=(fs * 1.4) ** 2,
                c="#ffe8cc",
                edgecolors="#ff7f0e",
                linewidths=1.0,
                zorder=4,
            )
            continue
        kind = node["action"]["kind"]
        fc = {"home": "#e0e0e0", "attempt": "#fff1e0"}.get(kind, "#e8f0fb")
        ec = {"home": "#333333", "attempt": "#ff7f0e"}.get(kind, ROUTE_COLOUR)
        ax.annotate(
            action_label(policy, nid),
            (x, y),
            fontsize=fs,
            ha="center",
            va="center",
            bbox={"boxstyle": "round,pad=0.3", "fc": fc, "ec": ec, "lw": 1.0},
            zorder=5,
        )
    ax.set_xlim(min(xs) - 0.7, max(xs) + 0.7)
    ax.set_ylim(min(ys) - 0.6, max(ys) + 0.6)
    ax.axis("off")
    ax.set_title("policy (left: edge open, right: blocked)", fontsize=11)


# --------------------------------------------------------------------------- files


def load_any(path: str | Path) -> MissionGraph | Policy:
    """A ``*.graph.json`` as a MissionGraph or a ``*.policy.json`` as a Policy (by content)."""
    p = Path(path)
    try:
        d = read_json(p)
    except InputError as exc:
        raise ShowError(f"{p}: {exc}") from exc
    if not isinstance(d, dict):
        raise ShowError(f"{p}: expected a JSON object, got {type(d).__name__}")
    nodes = d.get("nodes")
    is_policy = "graph" in d or (
        isinstance(nodes, list)
        and any(isinstance(n, dict) and n.get("kind") in ("or", "and") for n in nodes)
    )
    try:
        return Policy.from_dict(d) if is_policy else MissionGraph.from_dict(d)
    except (GraphError, PolicyError) as exc:
        raise ShowError(f"{p}: {exc}") from exc


def figure_for(obj: MissionGraph | Policy, raster: str | Path | None = None) -> plt.Figure:
    """The matplotlib figure of a graph (one panel) or a policy (graph + tree)."""
    if isinstance(obj, MissionGraph):
        fig, ax = plt.subplots(figsize=(8.5, 8.0), dpi=DPI, layout="constrained")
        plot_graph(obj, ax, raster=raster)
        return fig
    pos = policy_layout(obj)
    n_cols = max(x for x, _ in pos.values()) + 1
    levels = int(-min(y for _, y in pos.values())) + 1
    tree_w = min(14.0, max(6.0, 0.9 * n_cols + 2.0))
    height = min(11.0, max(7.5, 0.42 * levels + 2.0))
    fig, (ax_g, ax_t) = plt.subplots(
        1,
        2,
        figsize=(8.0 + tree_w, height),
        dpi=DPI,
        layout="constrained",
        gridspec_kw={"width_ratios": [8.0, tree_w]},
    )
    plot_graph(obj.graph, ax_g, raster=raster, route=first_branch_route(obj))
    fig.canvas.draw()  # settle the constrained layout so the tree sizes its fonts
    plot_policy_tree(obj, ax_t)
    name = obj.graph.name or "policy"
    fig.suptitle(
        f"{name}: expected cost {obj.expected_cost:.0f} m, {obj.contingencies()} contingencies, "
        f"depth {obj.depth()}, {len(obj.nodes)} policy nodes",
        fontsize=13,
    )
    return fig


def render(path_in: str | Path, out_png: str | Path, raster: str | Path | None = None) -> Path:
    """Render a graph or policy file to a PNG (parent directory created); returns the path.

    Raises ShowError (nothing written) for an unreadable or invalid input, or an output
    path that cannot be written (checked first).
    """
    try:
        out = check_output_file(out_png)
    except InputError as exc:
        raise ShowError(str(exc)) from exc
    obj = load_any(path_in)
    fig = figure_for(obj, raster=raster)
    try:
        with atomic_target(out, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=DPI, format="png")
    finally:
        plt.close(fig)
    return out


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="asv mission show",
        description="Draw a mission graph or a policy as a PNG.",
    )
    ap.add_argument("input", type=Path, help="a *.graph.json or a *.policy.json")
    ap.add_argument("-o", "--output", type=Path, required=True, help="PNG to write")
    ap.add_argument("--raster", type=Path, default=None, help="water-probability GeoTIFF")
    return ap


def main(argv: list[str] | None = None) -> int:
    """``asv mission show``: 0 when the PNG is written, 2 for a refused input."""
    args = build_parser().parse_args(argv)
    try:
        out = render(args.input, args.output, raster=args.raster)
    except ShowError as exc:
        print(f"asv mission show: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the write itself failed (disk full, a race on the target)
        print(f"asv mission show: cannot write {args.output}: {exc}", file=sys.stderr)
        return 2
    print(f"-> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__ = [
    "ShowError",
    "action_label",
    "first_branch_route",
    "load_any",
    "main",
    "plot_graph",
    "plot_policy_tree",
    "policy_layout",
    "render",
    "tree_layout",
]
