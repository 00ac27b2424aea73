"""Campaign mission rock-garden-01019's line of rocks as the mapper pictures it: a planner
test grid (tests/services/planner/test_wider_way.py, test_session.py)."""

from __future__ import annotations

import numpy as np

from services.planner.collision import Grid
from support.planner_grids import GridBuilder

CLEARANCE = 0.49 + 0.5  # the simulated Heron's half-width + the default margin
INFLATE_M = 0.5 + 0.5  # the mapper's: a 0.5 m halo round a rock, then a 0.5 m dilation
LINE_P = 34.0
"""Where the line crosses the path (m along it)."""
ROCKS = (
    (-30.10, 1.05), (-26.98, 0.83), (-24.02, 1.21), (-20.85, 0.68), (-17.24, 1.45),
    (-13.97, 0.63), (-11.61, 0.90), (-8.59, 1.03), (-2.30, 0.56), (-0.75, 0.54),
    (1.95, 0.91), (4.68, 1.02), (7.12, 0.99), (10.34, 0.94), (13.10, 1.12),
    (16.14, 0.72), (19.70, 1.45), (23.30, 1.07), (26.35, 1.18), (28.85, 0.53),
    (30.73, 0.25), (41.72, 1.34), (45.42, 1.49), (49.25, 1.50), (52.77, 1.36),
    (56.45, 1.38), (59.30, 0.57),
)  # fmt: skip
"""The mission's 27 rocks as (q, radius) m: scenario.toml's [[obstacle]] in the frame of
the edge the boat was on (node 0 (0, 0) → node 3 (94.34, 70.75) of lake.graph.json), all
at p = 34.0 m. Openings: 4.70 m between q -7.56 and -2.86 (the narrow one), 9.40 m between
q 30.98 and 40.38 (the wide one); every other gap is under 1.5 m (shut once inflated)."""
NARROW = (-7.56 + INFLATE_M, -2.86 - INFLATE_M)
WIDE = (30.98 + INFLATE_M, 40.38 - INFLATE_M)
PATH = np.column_stack([np.linspace(0.0, 118.0, 119), np.zeros(119)])  # the 118 m edge


def rock_line(wide_open: bool = True) -> Grid:
    """The mapper's picture of the line (0.5 m cells, 120 m square, so that the widest
    window stays in it): each rock inflated by ``INFLATE_M``; the line runs on from its end
    rocks to the grid's edges (shore to shore, as the campaign's rock garden draws it);
    with ``wide_open`` False the wide opening is shut too (the narrow one the only way)."""
    gb = GridBuilder(size_m=120.0, origin=(-20.0, -60.0))
    for q, r in ROCKS:
        gb.disc(LINE_P, q, r + INFLATE_M)
    gb.box(LINE_P - 1.0, -60.0, LINE_P + 1.0, -30.1).box(LINE_P - 1.0, 59.3, LINE_P + 1.0, 60.0)
    if not wide_open:
        gb.box(LINE_P - 1.0, 30.0, LINE_P + 1.0, 42.0)
    return gb.grid()
