"""``asv map ...``: the mapper's tools.

    asv map snapshot [-o map.png] [--npz grid.npz] [--timeout S] [--settle S]
                     [--vehicle V] [--connect EP]

``snapshot`` listens on the bus until a ``map/occupancy`` grid arrives (exit 1 with the
reason on stderr when none does within ``--timeout``, 5 s), waits up to ``--settle``
(1.5 s; global and local paths come at about 1 Hz) for ``nav/odom``,
``executor/global_path`` and ``planner/local_path``, and writes a PNG: the grid in ENU
(white free, grey unknown, black occupied; east right, north up, metres), the boat as a
red triangle at its odometry pose, the global path blue, the local path orange. With
``--npz FILE`` it also writes the grid itself, atomically, as the occupancy-grid file of
DESIGN "Files" (``origin_x``, ``origin_y``, ``resolution`` in metres, ``prob`` uint8 H×W;
:mod:`common.gridfile`), which ``asv planner plan`` reads. It prints one line saying what
it wrote.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.bus import add_bus_args, client_from_args
from common.cli import parse_or_usage
from common.gridfile import save_grid_npz
from common.messages import GlobalPath, LocalPath, Message, OccupancyGrid, Odom

USAGE = (
    "usage: asv map snapshot [-o map.png] [--npz grid.npz] [--timeout S] "
    "(see asv map snapshot --help)"
)
TOPICS: dict[str, type[Message]] = {
    OccupancyGrid.TOPIC: OccupancyGrid,
    Odom.TOPIC: Odom,
    GlobalPath.TOPIC: GlobalPath,
    LocalPath.TOPIC: LocalPath,
}


@dataclass
class Snapshot:
    """What the bus held: the newest grid and, when they came, odometry and paths."""

    grid: OccupancyGrid
    odom: Odom | None = None
    global_path: GlobalPath | None = None
    local_path: LocalPath | None = None


class NoGrid(RuntimeError):
    """No ``map/occupancy`` arrived within the timeout."""


def collect(bus, timeout: float = 5.0, settle: float = 1.5) -> Snapshot:  # noqa: ANN001 - Bus
    """Listen on ``bus`` (a ``common.bus.Bus``) for a grid (wall-clock ``timeout`` s), then
    up to ``settle`` s more for the odometry and paths; raise :class:`NoGrid` without one."""
    latest: dict[str, Message] = {}
    lock = threading.Lock()
    got_grid = threading.Event()
    got_all = threading.Event()

    def on(topic: str) -> Callable[[Message], None]:
        def cb(msg: Message) -> None:
            with lock:
                latest[topic] = msg
                if len(latest) == len(TOPICS):
                    got_all.set()
            if topic == OccupancyGrid.TOPIC:
                got_grid.set()

        return cb

    subs = [bus.subscribe(t, on(t), msg_type=c) for t, c in TOPICS.items()]
    try:
        if not got_grid.wait(timeout):
            raise NoGrid(
                f"no {OccupancyGrid.TOPIC} on asv/{bus.vehicle}/ within {timeout:g} s "
                "(is the mapper running? see asv status)"
            )
        got_all.wait(settle)  # odometry and paths too, if they come in time
    finally:
        for s in subs:
            s.close()
    with lock:
        return Snapshot(
            grid=latest[OccupancyGrid.TOPIC],  # type: ignore[arg-type]
            odom=latest.get(Odom.TOPIC),  # type: ignore[arg-type]
            global_path=latest.get(GlobalPath.TOPIC),  # type: ignore[arg-type]
            local_path=latest.get(LocalPath.TOPIC),  # type: ignore[arg-type]
        )


def boat_outline(x: float, y: float, yaw: float, length: float = 1.3) -> np.ndarray:
    """A triangle (3×2 ENU m) pointing along ``yaw``, centred near (x, y)."""
    body = np.array([[0.6, 0.0], [-0.4, 0.35], [-0.4, -0.35]]) * length
    c, s = math.cos(yaw), math.sin(yaw)
    return np.column_stack(
        (x + c * body[:, 0] - s * body[:, 1], y + s * body[:, 0] + c * body[:, 1])
    )


def render(snap: Snapshot, path: Path, dpi: int = 100) -> None:
    """Draw a snapshot to a PNG file (matplotlib's Agg canvas; no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    g = snap.grid
    x0, y0 = g.origin_x, g.origin_y
    x1, y1 = x0 + g.width * g.resolution, y0 + g.height * g.resolution
    fig = Figure(figsize=(6.4, 6.4), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(
        g.prob,
        cmap="gray_r",
        vmin=0,
        vmax=255,
        origin="lower",  # row 0 = south
        extent=(x0, x1, y0, y1),
        interpolation="nearest",
    )
    if snap.global_path is not None and len(snap.global_path.points):
        p = snap.global_path.points
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.5, label="global path")
    if snap.local_path is not None and len(snap.local_path.points):
        p = snap.local_path.points
        ax.plot(p[:, 0], p[:, 1], "-", color="tab:orange", lw=2.0, label="local path")
    if snap.odom is not None:
        o = snap.odom
        boat = Polygon(
            boat_outline(o.x, o.y, o.yaw),
            closed=True,
            facecolor="red",
            edgecolor="black",
            lw=0.8,
            zorder=5,
            label="boat",
        )
        ax.add_patch(boat)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"map/occupancy {g.width}×{g.height} @ {g.resolution:g} m, stamp {g.stamp:.1f}")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")


def summary(snap: Snapshot, path: Path, npz: Path | None = None) -> str:
    """The one line ``asv map snapshot`` prints: files written (PNG ``path``, and ``npz``
    when given), grid size (cells, metres per cell), occupied/free counts, what was drawn."""
    from services.mapper.fusion import encode, logit
    from services.mapper.mapper import MapParams

    g = snap.grid
    occ_u8 = int(encode(np.float32(logit(MapParams().occupied_prob))))
    occ = int(np.count_nonzero(g.prob >= occ_u8))
    free = int(np.count_nonzero(g.prob < 128))
    files = f"{path} and {npz}" if npz is not None else f"{path}"
    parts = [f"wrote {files}: {g.width}x{g.height} cells @ {g.resolution:g} m"]
    parts.append(f"{occ} occupied / {free} free cells")
    parts.append("boat" if snap.odom is not None else "no odometry")
    for name, p in (("global", snap.global_path), ("local", snap.local_path)):
        parts.append(f"{name} path {len(p.points)} pts" if p is not None else f"no {name} path")
    return ", ".join(parts)


def snapshot(
    bus,  # noqa: ANN001 - Bus
    out: Path,
    timeout: float = 5.0,
    settle: float = 1.5,
    npz: Path | None = None,
) -> Snapshot:
    """Collect from ``bus`` (waits in seconds) and write the PNG ``out`` and, when given,
    the grid file ``npz``; raises :class:`NoGrid`, ``OSError`` when a write fails."""
    snap = collect(bus, timeout, settle)
    render(snap, out)
    if npz is not None:
        save_grid_npz(npz, snap.grid)
    return snap


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="asv map", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser("snapshot", help="save the current grid with boat and paths as PNG")
    sp.add_argument("-o", "--out", type=Path, default=Path("map.png"), help="PNG to write")
    sp.add_argument(
        "--npz",
        type=Path,
        default=None,
        metavar="FILE",
        help="also write the grid as .npz (origin_x, origin_y, resolution, prob)",
    )
    sp.add_argument("--timeout", type=float, default=5.0, help="wait this long for a grid (s)")
    sp.add_argument(
        "--settle", type=float, default=1.5, help="then wait up to this for odom/paths (s)"
    )
    add_bus_args(sp)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_or_usage(_parser(), argv, USAGE)
    if args is None:
        return 2
    from common.bus import BusError

    try:
        bus = client_from_args(args)
    except BusError as e:
        print(f"asv map snapshot: {e}", file=sys.stderr)
        return 2
    try:
        snap = collect(bus, args.timeout, args.settle)
    except NoGrid as e:
        print(f"asv map snapshot: {e}", file=sys.stderr)
        return 1
    finally:
        bus.close()
    writes: list[tuple[Path, Callable[[], object]]] = [(args.out, lambda: render(snap, args.out))]
    if args.npz is not None:
        writes.append((args.npz, lambda: save_grid_npz(args.npz, snap.grid)))
    for target, write in writes:
        try:
            write()
        except OSError as e:
            print(f"asv map snapshot: cannot write {target}: {e}", file=sys.stderr)
            return 1
    print(summary(snap, args.out, args.npz))
    return 0
