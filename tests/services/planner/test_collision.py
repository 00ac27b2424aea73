"""The collision model's disc cover (services/planner/collision.py): a motion it clears is
free and crosses no unknown cell at every dense point, checked against the grid's geometry."""

from __future__ import annotations

import numpy as np
from support.planner_grids import GridBuilder, densify, distance_to_occupied

from services.planner.collision import ClearanceField, CollisionParams
from services.planner.curvilinear import CurvilinearFrame

CLEARANCE = 0.99


def field(gb: GridBuilder) -> ClearanceField:
    return ClearanceField(gb.grid(), CLEARANCE, CollisionParams(), (-15.0, -30.0, 55.0, 30.0))


def obstacles() -> GridBuilder:
    gb = GridBuilder()
    for x, y, r in ((10, 2, 1.5), (20, -4, 2.5), (30, 6, 1.0), (40, 0, 3.0)):
        gb.disc(x, y, r)
    return gb.box(24.0, 10.0, 30.0, 14.0, value=128)  # unknown water


def test_free_radius_is_a_radius_of_free_points_and_shrinks_near_obstacles() -> None:
    gb = obstacles()
    fld = field(gb)
    rng = np.random.default_rng(3)
    centres = rng.uniform((-5, -20), (50, 20), (400, 2))
    r = fld.free_radius(centres)
    assert (r < 0).any() and (r > 2).any()
    for c, rad in zip(centres, r, strict=True):
        if rad <= 0:
            continue
        ang = rng.uniform(0, 2 * np.pi, 40)
        rr = rad * np.sqrt(rng.uniform(0, 1, 40))
        pts = c + np.column_stack([rr * np.cos(ang), rr * np.sin(ang)])
        assert fld.free(pts).all()
        assert distance_to_occupied(gb.grid(), pts).min() >= CLEARANCE - 1e-9
    # outside the field's box: nothing is free
    assert np.isneginf(fld.free_radius(np.array([[500.0, 0.0]])))[0]


def test_a_covered_motion_is_free_and_known_at_every_dense_point() -> None:
    gb = obstacles()
    fld = field(gb)
    frame = CurvilinearFrame(
        np.column_stack([np.linspace(0, 50, 26), 3 * np.sin(np.linspace(0, 3, 26))])
    )
    rng = np.random.default_rng(7)
    covered = uncovered = 0
    for _ in range(3000):
        p1, p2 = rng.uniform(0, 48, 2)
        q1, q2 = rng.uniform(-15, 15, 2)
        bound = frame.enu_length_bound(p2 - p1, q2 - q1, max(abs(q1), abs(q2)))
        if not fld.covers(frame.point(p1, q1), frame.point(p2, q2), bound):
            uncovered += 1
            continue
        covered += 1
        t = np.linspace(0, 1, max(2, int(np.ceil(bound / 0.02)) + 1))
        xy = frame.to_enu(p1 + t * (p2 - p1), q1 + t * (q2 - q1))
        assert fld.free(xy).all() and not fld.unknown(xy).any()
        assert distance_to_occupied(gb.grid(), xy).min() >= CLEARANCE - 1e-9
    assert covered > 100 and uncovered > 100  # both outcomes exercised


def test_unknown_radius_keeps_covered_motions_out_of_unknown_cells() -> None:
    fld = field(GridBuilder().box(10.0, -2.0, 12.0, 2.0, value=128))
    # a motion across the unknown patch is never covered, one beside it can be
    assert not fld.covers((5.0, 0.0), (17.0, 0.0), 12.0)
    assert fld.covers((5.0, 10.0), (17.0, 10.0), 12.0)


def gap(half_gap: float = 0.6, r: float = 1.0) -> GridBuilder:
    """Two mapped rocks across y = 0 at x = 20 leaving ``2 * half_gap`` m between them (a
    corridor narrower than the clearance), walled on to the grid's edges: the only way."""
    gb = GridBuilder().disc(20.0, half_gap + r, r).disc(20.0, -half_gap - r, r)
    return gb.box(19.5, half_gap + r, 20.5, 40.0).box(19.5, -40.0, 20.5, -half_gap - r)


def test_relaxed_near_the_boat_no_point_is_nearer_an_obstacle_than_the_boat() -> None:
    # campaign rock-garden-01010/-01013/-01016: the boat in the mouth of an opening narrower
    # than its clearance; the relaxed disc (1.5 m) reaching the opening's narrowest part
    g = gap().grid()
    boat = np.array([18.6, 0.0])
    d_boat = distance_to_occupied(g, boat[None])[0]
    assert CLEARANCE < d_boat < CLEARANCE + 0.3  # outside the clearance, the gap within reach
    through = np.array([[18.6, 0.0], [19.2, 0.0], [20.0, 0.0], [20.8, 0.0]])
    pts = densify(through, 0.05)
    assert distance_to_occupied(g, pts).min() < d_boat - 0.4  # the gap is nearer the rocks
    for slack, passes in ((1e9, True), (CollisionParams().relax_slack_m, False)):
        # an unbounded slack is the rule before: only occupied cells count near the boat
        fld = ClearanceField(g, CLEARANCE, CollisionParams(relax_slack_m=slack), (0, -20, 40, 20))
        fld.relax_near(*boat, 1.5)
        inside = pts[np.hypot(*(pts - boat).T) <= 1.5]
        assert bool(fld.free(inside).all()) is passes
        assert all(fld.free_point(*p) for p in inside) is passes
        assert fld.check(inside)[0] is passes
    # away from the rocks and along them at the boat's own distance stay free
    fld = ClearanceField(g, CLEARANCE, CollisionParams(), (0, -20, 40, 20))
    fld.relax_near(*boat, 1.5)
    away = densify(np.array([[18.6, 0.0], [17.5, 0.0]]), 0.05)
    assert fld.free(away).all() and fld.check(away)[0]


def test_a_boat_nearer_than_its_half_width_can_still_plan_away() -> None:
    # a rock mapped 0.3 m from the boat (hull half-width 0.49 m): away is free, closer is not
    g = GridBuilder().box(20.0, -40.0, 40.0, 40.0).grid()  # a wall east of x = 20
    boat = np.array([19.6, 0.0])
    fld = ClearanceField(g, CLEARANCE, CollisionParams(), (0, -20, 40, 20))
    fld.relax_near(*boat, 1.5)
    assert fld.free(boat[None])[0]
    west = densify(np.array([[19.6, 0.0], [18.5, 0.0]]), 0.05)
    along = densify(np.array([[19.6, 0.0], [19.6, 1.2]]), 0.05)
    closer = np.array([[19.85, 0.3]])
    assert fld.free(west).all() and fld.free(along).all() and not fld.free(closer)[0]


def test_relaxed_far_from_obstacles_every_point_outside_the_clearance_stays_free() -> None:
    # the relaxed floor only ever frees points inside the clearance: in open water (the
    # boat 14 m from a rock) the points round the boat are free whatever their distance
    g = GridBuilder().disc(15.0, 0.0, 1.0).grid()
    fld = ClearanceField(g, CLEARANCE, CollisionParams(), (-5, -20, 40, 20))
    fld.relax_near(0.0, 0.0, 1.5)
    ang = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.column_stack([np.cos(ang), np.sin(ang)]) * np.linspace(0.1, 1.5, 24)[:, None]
    assert fld.free(ring).all() and fld.check(ring)[0]
    assert all(fld.free_point(*p) for p in ring)
