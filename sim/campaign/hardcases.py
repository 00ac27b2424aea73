"""The campaign's scenario sets: ``random`` and the paper's named hard cases, each a
scenario generator with its own success rule and an early verdict.

Source: issue 25 ("Named hard cases, each a scenario generator with its own success rule:
``rock-garden`` (the paper's: rocks across a pinch, a narrow opening near the path and a
wider one 30-40 m to the side), ``log`` (a trunk across the way, partly under water),
``weeds`` (drag slowing the boat near a timer's limit), ``canopy`` (GPS sigma 3 m and
outages at an edge's end), ``gusts``"); Huang, Dugmag, Barfoot, Shkurti, "Stochastic
Planning for ASV Navigation Using Satellite Images", ICRA 2023, its field trials: the local
planner got the boat through a rock garden at a pinch 7 times of 10 (the other 3 trapped or
collided): the bench's ``rock_garden_success`` (0.70 there, target >= 0.95 here) is the
success rate of the ``rock-garden`` set.

:data:`SCENARIO_SETS` maps a set's name to its :class:`HardCase`. A mission of any set is
drawn by :func:`sim.campaign.world.draw_mission` exactly as a ``random`` one (lake, graph,
exact policy, truth, the random scatter, wind, camera: one ``numpy`` Generator seeded with
the mission's seed, so ``<set>-N`` has the lake, policy and drawn truth of ``random-N``);
then the case's ``truth_override`` (weeds only) is applied before the optimum is computed,
and its ``generate`` (drawing from the same Generator, after the camera's seed) returns
what the scenario holds instead of the random scatter:

* **rock-garden**: *replaces* the scatter (only the garden's rocks; open-sky GPS; a light
  wind, 0-2 m/s with gusts <= 0.5 m/s). On the first leg of the policy's walk in the drawn
  world (:func:`truth_walk`; later legs if the first has no room) that has room, on a
  deterministic edge at >= 30 m along the leg from its ends and >= 30 m from the start and
  every target (20 m where no leg has room at 30 m, on the smallest lakes: ``clear_m``),
  where the path crosses the line cleanly: a straight line of rocks across the path
  (perpendicular to it), from shore to shore, or ending in open water 60 m from the path
  (then going round an end is farther than through the wide opening). Rock radii from
  :attr:`WorldConfig.rock_radius_m`, the gap between neighbours 0.2-0.75 of the vehicle's
  clearance *diameter* (0.4-1.5 m for the Heron's 1 m clearance radius: no way through),
  about the last rock and the shore the same (a rock at the shore may touch it, its centre
  in the water); each rock submerged with :attr:`WorldConfig.submerged_fraction` (tops as
  the random scatter's). Two openings
  (surface to surface along the line): a **narrow** one 2-2.5 clearance diameters wide
  (4-5 m) whose centre is within 6 m of the path, and a **wide** one 4-5 diameters wide
  (8-10 m) whose centre is 30-40 m to one side. The narrowest place of the leg is taken (a
  uniform draw among the candidates whose water across the path, capped at 60 m a side, is
  within 10 m of the narrowest); a site where a rock would leave the water or the garden
  would close a passage (:class:`~sim.campaign.world._Space`, the random scatter's rule)
  is dropped and the next is drawn. No site on any leg: :class:`WorldError` (step
  ``rock-garden``) saying why.
  *Success*: past the line (any opening, or round an end) with no collision and no
  intervention: the verdict "passed the rock garden" or the whole mission completed.
* **log**: replaces the scatter (light wind, open sky). A trunk across the way on the same
  kind of site: a floating log (the simulator's ``log``: it floats, half its thickness
  above the water, solid at any draft; camera and sonar see it) 6-10 m long, 0.2-0.35 m in
  radius, across the path (perpendicular +- 20 degrees, its middle within 2 m of the path),
  and its *sunken end*: 3-5 m more of the same trunk under water, as a row of overlapping
  submerged rocks of the trunk's radius along its line (tops from -0.05 m at the floating
  end down to -0.25 m: under the surface, above the Heron's 0.3 m draft, so only the sonar
  sees them and the hull hits them). Span 9-15 m; a passage stays (the scatter's rule).
  *Success*: past the trunk (15 m beyond it) with no collision and no intervention.
* **weeds**: replaces the scatter (light wind, open sky). The first stochastic edge the
  policy attempts (before any outcome is known: the same edge in every world) is forced
  open (truth ``T``) if it was drawn blocked. Weed patches (discs of 8 m) cover the middle
  80 % of its crossing path, with a drag chosen so that the predicted crossing time is 0.8
  of the executor's timer limit ``length / 0.8 m/s * 1.5 + 30 s``
  (:class:`services.executor.walker.WalkerParams` defaults). Derivation: the controller's
  feed-forward thrust for the path speed ``v0`` = 0.8 m/s is ``F = 2 F_max (k_v v0 +
  bias)`` (the vehicle's fitted gains, ``services.controller.thrust_model``; 21.9 N on the
  simulated Heron); the boat's steady surge in drag factor ``k`` solves ``k (X_u U + X_uu
  U^2) = F`` (``sim.boat``: the world's drag multiplies the damping), so ``U(1)`` = 0.85
  m/s in open water; the predicted time is the path's length integrated with ``1 / U(k(s))``
  (``k(s)`` the patch drag where the path is covered, else 1; accelerations and turns
  neglected); the weed speed ``U_w`` that makes it ``0.8 x limit`` gives ``k = F / (X_u U_w
  + X_uu U_w^2)``, with ``U_w`` kept >= 0.45 m/s (above 0.4 of the commanded speed, the
  evasive manoeuvre's stuck threshold, ``services.controller.evasive``; then the
  fraction is lower) and ``k`` >= 1.1. A policy that attempts no stochastic edge (a lake
  whose graph has none) has no timer to test: :class:`WorldError` (step ``weeds``).
  *Success*: the edge decided ``T`` (correct) with no collision and no intervention; the
  verdict comes as soon as the executor decides it.
* **canopy**: replaces the scatter (light wind). A GPS zone (tree cover) of radius 20-30 m,
  ``sigma_m`` 3 m, ``hdop`` 4-5, about the end of the first stochastic edge the policy
  attempts where its decision is made: the far end when that edge is open in the drawn
  truth (the arrival before the timer decides ``T``), else the near end (where the boat
  comes back to); a policy that attempts none (a lake whose graph has no stochastic edge):
  the first target it samples. Outages: ``sim.scenario`` has no position-bound GPS outage (its timed
  ``[[fault]] gps_outage`` counts simulator seconds from the simulator's start, whose
  offset to the mission's is not known when drawing), so the case's run hook switches
  outages on through the simulator's ``sim/fault`` queryable while the boat is in the
  zone: 10 clock s of no fix, then at least 20 s of fix (a run of the scenario file by hand
  has the zone but not the outages). *Success*: the random rule and the edge decided as its
  truth (no edge: the random rule); the verdict ends the run early only on a failure (a
  collision, the edge decided wrong).
* **gusts**: *keeps* the random scatter (rocks, logs, patches, GPS zones) and replaces the
  wind: 6-8 m/s from a uniform direction, gusts std 2-3 m/s, correlation time from
  :attr:`WorldConfig.gust_tau_s`. The wind's drag on the Heron (``sim.world``: ``0.5
  rho_air CdA |w - u| (w - u)``, CdA 0.4 m2) is 8.8-15.7 N at the mean, about half to
  three quarters of the cruise thrust; a 2-sigma gust (10-14 m/s, 25-48 N) can exceed the
  full 40 N for a few seconds. *Success*: the random rule.

Every hard case's run hook (:attr:`HardCase.verdict`) ends the run as soon as its verdict is
known: the first collision (a failure for every rule) and the case's own (past the garden
or the log: seen before its line while the executor drives the line's leg, then 15 m
beyond it within the line's extent widened by 20 m; the weeds' edge decided; the canopy's
edge decided wrong).
``sim.campaign.runner.run_one`` records such an end as ``stopped`` with the reason (``"verdict:
..."``), not as an intervention, and the success rule reads it.

Units: metres, seconds, m/s, newtons; positions ENU metres about the graph's origin; a
line's *lateral* coordinate is along the left normal of the path at the crossing (m).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from mission.graph import MissionGraph
    from sim.campaign.world import WorldConfig
    from sim.world import World

RANDOM, ROCK_GARDEN, LOG, WEEDS, CANOPY, GUSTS = (
    "random",
    "rock-garden",
    "log",
    "weeds",
    "canopy",
    "gusts",
)
VERDICT = "verdict: "
"""The prefix of a stop reason that is a hard case's verdict (not an intervention)."""
PASSED = VERDICT + "passed"
"""The prefix of a verdict that the case's obstacle was passed."""

LEG_END_CLEAR_M = (30.0, 20.0)
"""A garden or log crosses its leg at least this far (along the leg) from its ends, and this
far (straight) from the start and every target: the first where any leg has room, else the
second (the smallest lakes)."""
JOINT_CLEAR_M = 10.0
"""... and this far (along the leg) from a joint of two graph edges (the path bends there)."""
SITE_STEP_M = 4.0
"""Candidate crossings along a leg, this far apart."""
CROSS_CHECK_M = 30.0
"""The leg stays on the near side of the line for this long before the crossing and on the
far side after it (from 3 m off)."""
PASS_M = 15.0
"""The verdict "passed": the boat this far beyond the line (along the path's direction)."""
BAND_M = 20.0
"""... seen before it within the line's lateral extent widened by this much."""
PAST_BAND_M = 80.0
"""... and beyond it within the extent widened by this much: a boat that went round an end
(60 m out in open water) heads on to the leg's end, away from the line (campaign
rock-garden-01006 was 95 m to the side when 15 m beyond it)."""

GARDEN_END_M = 60.0
"""A garden ends at the shore or this far from the path (either side)."""
NARROW_DIAMETERS = (2.0, 2.5)
"""The narrow opening's width, in clearance diameters of the vehicle."""
NARROW_OFFSET_M = 6.0
"""The narrow opening's centre lies within this of the path."""
WIDE_DIAMETERS = (4.0, 5.0)
WIDE_OFFSET_M = (30.0, 40.0)
"""The wide opening's centre, this far to one side of the path."""
GAP_DIAMETERS = (0.2, 0.75)
"""Gap between neighbouring rocks (and the last rock and the shore), in clearance
diameters: always narrower than the boat."""
MIN_ROCK_M = 0.25
"""The smallest rock radius (the last one to the shore or an opening is fitted)."""
NARROWEST_TOL_M = 10.0

LOG_LENGTH_M = (6.0, 10.0)
"""The floating part of the trunk."""
LOG_RADIUS_M = (0.2, 0.35)
LOG_SUNK_M = (3.0, 5.0)
"""Its sunken end (submerged rocks along its line)."""
LOG_OFFSET_M = 2.0
LOG_YAW_DEG = 20.0
"""The trunk lies across the path within this of the perpendicular."""
LOG_SUNK_TOP_M = (-0.05, -0.25)
"""Tops of the sunken end, from the floating end to the tip."""

WEED_FRACTION = 0.8
"""The weeds' predicted crossing time, as a fraction of the timer's limit."""
WEED_COVER = (0.1, 0.9)
"""The stretch of the crossing path the weed covers (fractions of its length)."""
WEED_PATCH_M = 8.0
WEED_MIN_SPEED_MPS = 0.45
WEED_MIN_DRAG = 1.1

CANOPY_RADIUS_M = (20.0, 30.0)
CANOPY_SIGMA_M = 3.0
CANOPY_HDOP = (4.0, 5.0)
CANOPY_OFFSET_M = 5.0
"""The zone's centre lies within this of the edge's end."""
OUTAGE_S = 10.0
"""One GPS outage under the canopy (clock s)."""
OUTAGE_EVERY_S = 30.0
"""Outages start at least this far apart (clock s): 20 s of fix between them."""

LIGHT_WIND_MPS = (0.0, 2.0)
LIGHT_GUST_MPS = (0.0, 0.5)
GALE_MPS = (6.0, 8.0)
GALE_GUST_MPS = (2.0, 3.0)


def _r2(x: float) -> float:
    return round(float(x), 2)


def _xy(p: Any) -> list[float]:
    return [_r2(p[0]), _r2(p[1])]


# ------------------------------------------------------------------------- the walk


@dataclass(frozen=True, eq=False)
class Hop:
    """One graph edge of a leg: ``deterministic`` (``graph.edges[edge]``) or a known-open
    stochastic edge; its polyline (ENU m, travelled direction, densified to 2 m)."""

    deterministic: bool
    edge: int
    points: np.ndarray


@dataclass(frozen=True, eq=False)
class WalkLeg:
    """One path the executor publishes (``services.executor.paths.action_legs``) on the
    policy's walk in the drawn world: ``kind`` route (over known-open edges) or crossing
    (of stochastic edge ``edge_id``), from node ``start`` to ``end``; ``points`` (ENU m);
    its ``hops``; ``samples``: it ends at a target sampled there for the first time;
    ``node``: the policy's OR node whose action it is (``executor/state`` policy_node)."""

    kind: str
    start: int
    end: int
    edge_id: int
    points: np.ndarray
    hops: tuple[Hop, ...]
    samples: bool
    node: int = -1


def _hop(graph: MissionGraph, a: int, b: int, info: str) -> Hop:
    """The executor's hop ``a -> b``: the shortest known-open edge joining them, first in
    file order on ties (``services.executor.paths.known_edge``)."""
    from services.executor.paths import densify, edge_points

    best: tuple[float, bool, int, Any] | None = None
    for i, e in enumerate(graph.edges):
        if {e.u, e.v} == {a, b} and (best is None or e.length < best[0]):
            best = (e.length, True, i, e)
    for i, e in enumerate(graph.stochastic_edges):
        if info[i] == "T" and {e.u, e.v} == {a, b} and (best is None or e.length < best[0]):
            best = (e.length, False, i, e)
    if best is None:
        raise ValueError(f"policy hop {a} -> {b}: no known-open edge (info {info})")
    _, det, i, e = best
    label = f"edges[{i}]" if det else f"stochastic edge {i}"
    return Hop(det, i, densify(edge_points(graph, (label, e), a)))


def truth_walk(
    graph: MissionGraph, doc: Mapping[str, Any], truth: Mapping[int, str]
) -> list[WalkLeg]:
    """The legs the executor drives when it walks the policy ``doc`` in the world
    ``truth`` (each AND node's branch as the truth says), in order."""
    from services.executor.paths import crossing_path

    nodes = {int(n["id"]): n for n in doc["nodes"]}
    targets = set(graph.targets)
    visited: set[int] = set()
    legs: list[WalkLeg] = []
    nid: int | None = int(doc["root"])
    for _ in range(len(nodes) + 1):
        if nid is None:
            break
        node = nodes[nid]
        if node["kind"] == "and":
            e = int(node["edge_id"])
            nid = int(node["traversable"] if truth[e] == "T" else node["blocked"])
            continue
        st, act = node["state"], node["action"]
        walk = [int(st["at"]), *map(int, act.get("via") or []), int(act["to"])]
        hops = tuple(_hop(graph, a, b, st["info"]) for a, b in itertools.pairwise(walk) if a != b)
        pts = _join([h.points for h in hops]) if hops else np.asarray(graph.xy, float)[[walk[0]]]
        end = walk[-1]
        attempt = act["kind"] == "attempt"
        legs.append(WalkLeg("route", walk[0], end, -1, pts, hops,
                            end in targets and end not in visited, nid))  # fmt: skip
        if end in targets:
            visited.add(end)
        if attempt:
            e = int(act["edge_id"])
            se = graph.stochastic_edges[e]
            far = se.v if end == se.u else se.u
            cp = crossing_path(graph, e, end)
            opened = truth[e] == "T"
            legs.append(WalkLeg("crossing", end, far, e, cp, (Hop(False, e, cp),),
                                opened and far in targets and far not in visited, nid))  # fmt: skip
            if opened and far in targets:
                visited.add(far)
        nxt = node.get("next")
        nid = None if nxt is None else int(nxt)
    return legs


def _join(parts: Sequence[np.ndarray]) -> np.ndarray:
    out = [parts[0]] + [p[1:] if len(p) > 1 else p[:0] for p in parts[1:]]
    return np.vstack(out)


def first_attempt(doc: Mapping[str, Any]) -> tuple[int, int] | None:
    """``(edge id, near node)`` of the first stochastic edge the policy ``doc`` attempts:
    before any outcome is known, so the same in every world; None when it attempts none."""
    nodes = {int(n["id"]): n for n in doc["nodes"]}
    nid: int | None = int(doc["root"])
    for _ in range(len(nodes) + 1):
        if nid is None:
            return None
        node = nodes[nid]
        if node["kind"] != "or":
            return None
        act = node["action"]
        if act["kind"] == "attempt":
            return int(act["edge_id"]), int(act["to"])
        nxt = node.get("next")
        nid = None if nxt is None else int(nxt)
    return None


# ------------------------------------------------------------------------- drawing


@dataclass
class Base:
    """The drawn base world a case's generator gets (``sim.campaign.world.draw_mission``):
    the mission's Generator ``rng`` (drawn from after the camera's seed), the config, the
    true ``world`` without obstacles (its edges as ``truth``), the graph, the policy
    document, the policy's ``lines`` and first heading ``yaw`` (``world.policy_lines``),
    ``clear_of`` (the start and the targets, (n, 2) ENU m), ``truth`` (after the case's
    override) and ``drawn_truth`` (before it), the random scatter (``obstacles``,
    ``zones``) and ``wind`` as drawn, the vehicle's clearance ``radius`` (m)."""

    seed: int
    rng: np.random.Generator
    cfg: WorldConfig
    world: World
    graph: MissionGraph
    doc: dict[str, Any]
    lines: list[np.ndarray]
    yaw: float
    clear_of: np.ndarray
    truth: dict[int, str]
    drawn_truth: dict[int, str]
    obstacles: list[dict[str, Any]]
    zones: list[dict[str, float]]
    wind: dict[str, float]
    radius: float
    _walk: list[WalkLeg] | None = field(default=None, repr=False)

    @property
    def walk(self) -> list[WalkLeg]:
        """The policy's walk in the drawn world (:func:`truth_walk`)."""
        if self._walk is None:
            self._walk = truth_walk(self.graph, self.doc, self.truth)
        return self._walk

    def fail(self, case: str, why: str) -> Exception:
        from sim.campaign.passage import WorldError

        return WorldError(self.seed, case, why)


@dataclass
class Placed:
    """What a case puts in the scenario instead of the random scatter: ``[[obstacle]]`` and
    ``[[gps_zone]]`` tables, ``[wind]``, and ``hard_case`` (what it placed, for
    ``MissionSpec.hard_case``: the success rule, the verdict and the report read it)."""

    obstacles: list[dict[str, Any]]
    gps_zones: list[dict[str, float]]
    wind: dict[str, float]
    hard_case: dict[str, Any]


def light_wind(rng: np.random.Generator, cfg: WorldConfig) -> dict[str, float]:
    """The calm cases' wind: 0-2 m/s from a uniform direction, gusts std <= 0.5 m/s."""
    return {
        "speed_mps": _r2(rng.uniform(*LIGHT_WIND_MPS)),
        "from_deg": round(float(rng.uniform(0.0, 360.0)), 1),
        "gust_std_mps": _r2(rng.uniform(*LIGHT_GUST_MPS)),
        "gust_tau_s": _r2(rng.uniform(*cfg.gust_tau_s)),
    }


@dataclass(frozen=True, eq=False)
class Site:
    """A place where a line may cross leg ``leg`` (index in the walk) at arc length ``s``
    (m), ``clear`` (m) from the leg's ends, the start and the targets: the point ``c``, the
    path's unit tangent ``t`` and left normal ``n``, the free water from ``c`` along ``+n``
    (``left``) and ``-n`` (``right``), capped, and whether each ends at the shore."""

    leg: int
    s: float
    clear: float
    c: np.ndarray
    t: np.ndarray
    n: np.ndarray
    left: float
    right: float
    left_shore: bool
    right_shore: bool


def _arc(points: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])


def _at(points: np.ndarray, cum: np.ndarray, s: float) -> np.ndarray:
    s = float(np.clip(s, 0.0, cum[-1]))
    i = int(np.clip(np.searchsorted(cum, s) - 1, 0, len(points) - 2))
    seg = cum[i + 1] - cum[i]
    f = (s - cum[i]) / seg if seg > 0 else 0.0
    return points[i] + f * (points[i + 1] - points[i])


def free_run(
    world: World, c: np.ndarray, d: np.ndarray, cap: float, step: float = 0.25
) -> tuple[float, bool]:
    """Water from ``c`` along the unit direction ``d`` (m, to the first land point on
    ``step`` spacing; at most ``cap``) and whether land ended it."""
    t = np.arange(step, cap + step / 2, step)
    wet = world.is_water(c[0] + t * d[0], c[1] + t * d[1])
    dry = np.flatnonzero(~wet)
    if len(dry):
        return float(t[dry[0]] - step), True
    return float(cap), False


def sites(base: Base, cap: float, clear: float) -> list[list[Site]]:
    """Per route leg of the walk (in order; crossings and legs without room give []), the
    candidate crossings: on a deterministic edge, >= ``clear`` along the leg from its ends
    and straight from the start and every target, >= :data:`JOINT_CLEAR_M` from a joint,
    every :data:`SITE_STEP_M`, where the leg stays on each side of the perpendicular line
    for :data:`CROSS_CHECK_M`; the free water across capped at ``cap``."""
    out: list[list[Site]] = []
    for k, leg in enumerate(base.walk):
        found: list[Site] = []
        out.append(found)
        if leg.kind != "route" or not leg.hops:
            continue
        cum = _arc(leg.points)
        total = float(cum[-1])
        starts = np.cumsum([0.0] + [float(_arc(h.points)[-1]) for h in leg.hops])
        for s in np.arange(clear, total - clear + 1e-9, SITE_STEP_M):
            h = int(np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(leg.hops) - 1))
            if not leg.hops[h].deterministic:
                continue
            if len(starts) > 2 and np.abs(starts[1:-1] - s).min() < JOINT_CLEAR_M:
                continue
            c = _at(leg.points, cum, s)
            if np.hypot(*(base.clear_of - c).T).min() < clear:
                continue
            d = _at(leg.points, cum, s + 5.0) - _at(leg.points, cum, s - 5.0)
            t = d / np.hypot(*d)
            n = np.array([-t[1], t[0]])
            before = (cum >= s - CROSS_CHECK_M) & (cum <= s - 3.0)
            after = (cum >= s + 3.0) & (cum <= s + CROSS_CHECK_M)
            along = (leg.points - c) @ t
            if not ((along[before] < 0).all() and (along[after] > 0).all()):
                continue
            left, ls = free_run(base.world, c, n, cap)
            right, rs = free_run(base.world, c, -n, cap)
            found.append(Site(k, float(s), clear, c, t, n, left, right, ls, rs))
    return out


def _in_water(world: World, x: float, y: float, r: float) -> bool:
    a = np.linspace(0, 2 * math.pi, 32, endpoint=False)
    px = np.concatenate([[x], x + r * np.cos(a)])
    py = np.concatenate([[y], y + r * np.sin(a)])
    return bool(world.is_water(px, py).all())


def _rock(x: float, y: float, r: float, top: float) -> dict[str, Any]:
    return {"kind": "rock", "x": _r2(x), "y": _r2(y), "radius_m": _r2(r), "top_m": _r2(top)}


def _rock_dist(rocks: Sequence[dict[str, Any]]) -> tuple[Callable, tuple[float, ...]]:
    """The surface distance (m) of a set of rocks and their bounding box."""
    xyr = np.array([[o["x"], o["y"], o["radius_m"]] for o in rocks], float)

    def dist(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        d = np.full(np.shape(X), np.inf)
        for x, y, r in xyr:
            d = np.minimum(d, np.hypot(X - x, Y - y) - r)
        return d

    lo = (xyr[:, :2] - xyr[:, 2:]).min(axis=0)
    hi = (xyr[:, :2] + xyr[:, 2:]).max(axis=0)
    return dist, (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _space(base: Base) -> Any:
    from sim.campaign.passage import _Space

    assert base.graph.xy is not None
    half = 0.5 * base.cfg.min_gap_radii * base.radius
    return _Space(base.world, half, np.asarray(base.graph.xy, float))


def _clear(base: Base, d: np.ndarray) -> bool:
    return bool(d.min() >= base.cfg.min_clear_m) if len(d) else True


# ------------------------------------------------------------------------- rock garden


def _fill(
    base: Base, st: Site, a: float, b: float, exact: bool, shore: bool
) -> list[tuple[float, float]] | None:
    """Rocks ``(lateral centre, radius)`` on the line from ``a`` (an opening's edge: the
    first rock's surface there) towards ``b``: ``exact``, the last one's surface at ``b``
    (the other opening's edge); else up to the open end ``b`` or, ``shore``, the shore
    there (a rock there may touch the shore: its centre in water). None when a rock of an
    exact stretch leaves the water."""
    rng, diam = base.rng, 2.0 * base.radius
    lo_g, hi_g = GAP_DIAMETERS[0] * diam, GAP_DIAMETERS[1] * diam
    sign = 1.0 if b > a else -1.0
    pos, out = a, []
    for _ in range(1000):
        remaining = (b - pos) * sign
        g = 0.0 if not out else float(rng.uniform(lo_g, hi_g))
        r = float(rng.uniform(*base.cfg.rock_radius_m))
        last = False
        if exact:
            if remaining <= 1e-6:
                break
            if remaining - g - 2 * r < 2 * MIN_ROCK_M + lo_g:  # room for no other: the last
                g = min(g, max(0.0, remaining - 2 * MIN_ROCK_M))
                r, last = 0.5 * (remaining - g), True
        elif remaining < g + 2 * r:  # the drawn rock passes the end
            if not shore:
                break  # an open end: the line ends here
            r = 0.5 * (remaining - g) - 0.05  # to the shore: a smaller one, closer if need be
            if r < MIN_ROCK_M and out:
                g = lo_g
                r = 0.5 * (remaining - g) - 0.05
            if r < MIN_ROCK_M:
                break
        while True:
            u = pos + sign * (g + r)
            x, y = st.c + u * st.n
            if _in_water(base.world, x, y, r):
                break
            if shore and bool(base.world.is_water(np.array([x]), np.array([y]))[0]):
                break  # a rock on the shoreline (a ragged shore beside the line)
            if exact:
                return None
            r *= 0.7
            if r < MIN_ROCK_M:
                return out
        out.append((u, r))
        pos = u + sign * r
        if last:
            break
    return out


def _garden(base: Base, st: Site) -> tuple[list[dict[str, Any]], dict[str, Any]] | None:
    """The garden across ``st`` (module docstring) and its record; None when it does not
    fit there."""
    rng, cfg, diam = base.rng, base.cfg, 2.0 * base.radius
    wn = float(rng.uniform(*NARROW_DIAMETERS)) * diam
    ww = float(rng.uniform(*WIDE_DIAMETERS)) * diam
    room = {1.0: st.left, -1.0: st.right}
    sides = [sg for sg, ext in room.items() if ext >= WIDE_OFFSET_M[0] + 0.5 * ww + diam]
    if not sides:
        return None
    sg = sides[int(rng.integers(len(sides)))]
    off_hi = min(WIDE_OFFSET_M[1], room[sg] - 0.5 * ww - diam)
    uw = sg * float(rng.uniform(WIDE_OFFSET_M[0], off_hi))
    lo_n = max(-NARROW_OFFSET_M, -st.right + 0.5 * wn + diam)
    hi_n = min(NARROW_OFFSET_M, st.left - 0.5 * wn - diam)
    if lo_n > hi_n:
        return None
    un = float(rng.uniform(lo_n, hi_n))
    openings = sorted([(un, wn, "narrow"), (uw, ww, "wide")])
    (u1, w1, _), (u2, w2, _) = openings
    lo_end, hi_end = -st.right, st.left
    parts = [
        _fill(base, st, u1 - 0.5 * w1, lo_end, False, st.right_shore),
        _fill(base, st, u1 + 0.5 * w1, u2 - 0.5 * w2, True, False),
        _fill(base, st, u2 + 0.5 * w2, hi_end, False, st.left_shore),
    ]
    if any(p is None for p in parts):
        return None
    placed = [q for p in parts for q in p]  # type: ignore[union-attr]
    rocks = []
    for u, r in sorted(placed):
        sub = rng.uniform() < cfg.submerged_fraction
        top = rng.uniform(*(cfg.rock_top_submerged_m if sub else cfg.rock_top_surface_m))
        x, y = st.c + u * st.n
        rocks.append(_rock(x, y, r, top))
    cx, cy = base.clear_of[:, 0], base.clear_of[:, 1]
    for o in rocks:
        if not _clear(base, np.hypot(cx - o["x"], cy - o["y"]) - o["radius_m"]):
            return None
    dist, box = _rock_dist(rocks)
    if not _space(base).add(dist, box):
        return None
    lat = sorted((float((np.array([o["x"], o["y"]]) - st.c) @ st.n), o["radius_m"]) for o in rocks)
    lo_lat, hi_lat = lat[0][0] - lat[0][1], lat[-1][0] + lat[-1][1]
    leg = base.walk[st.leg]
    rec = {
        "case": ROCK_GARDEN,
        "leg": st.leg,
        "leg_start": leg.start,
        "leg_end": leg.end,
        "node": leg.node,
        "s_m": _r2(st.s),
        "clear_m": st.clear,
        "crossing": _xy(st.c),
        "tangent": [round(float(v), 4) for v in st.t],
        "lateral_m": [_r2(lo_lat), _r2(hi_lat)],
        "line": [_xy(st.c + lo_lat * st.n), _xy(st.c + hi_lat * st.n)],
        "ends": {
            "right": "shore" if st.right_shore else "open",
            "left": "shore" if st.left_shore else "open",
        },
        "openings": [
            {"name": name, "offset_m": _r2(u), "width_m": _r2(w), "centre": _xy(st.c + u * st.n)}
            for u, w, name in sorted(openings, key=lambda o: o[2] != "narrow")
        ],
        "rocks": len(rocks),
        "submerged": sum(o["top_m"] < 0 for o in rocks),
        "clearance_radius_m": base.radius,
        "pass_m": PASS_M,
    }
    return rocks, rec


def _pick(base: Base, cands: list[Site]) -> Site:
    width = np.array([s.left + s.right for s in cands])
    near = np.flatnonzero(width <= width.min() + NARROWEST_TOL_M)
    return cands[int(near[int(base.rng.integers(len(near)))])]


def rock_garden(base: Base) -> Placed:
    """The ``rock-garden`` case (module docstring)."""
    diam = 2.0 * base.radius
    need = WIDE_OFFSET_M[0] + 0.5 * WIDE_DIAMETERS[0] * diam + diam
    tried = 0
    for legs in (g for clear in LEG_END_CLEAR_M for g in sites(base, GARDEN_END_M, clear)):
        cands = [s for s in legs if max(s.left, s.right) >= need and min(s.left, s.right) >= 8.0]
        while cands and tried < 4 * base.cfg.tries:
            st = _pick(base, cands)
            tried += 1
            got = _garden(base, st)
            if got is not None:
                rocks, rec = got
                return Placed(rocks, [], light_wind(base.rng, base.cfg), rec)
            cands = [c for c in cands if c is not st]
    raise base.fail(
        ROCK_GARDEN,
        f"no leg of the policy's walk has room for the garden ({tried} site(s) tried): a "
        f"deterministic stretch >= {LEG_END_CLEAR_M[-1]:g} m from its ends, the start and the "
        f"targets, with >= {need:.0f} m of water to one side and 8 m to the other",
    )


# ------------------------------------------------------------------------- log


def _trunk(base: Base, st: Site) -> tuple[list[dict[str, Any]], dict[str, Any]] | None:
    """The trunk across ``st`` (module docstring: the floating log, then its sunken end as
    submerged rocks) and its record; None when it does not fit there."""
    rng, world = base.rng, base.world
    off = float(rng.uniform(-LOG_OFFSET_M, LOG_OFFSET_M))
    dyaw = math.radians(float(rng.uniform(-LOG_YAW_DEG, LOG_YAW_DEG)))
    length = _r2(rng.uniform(*LOG_LENGTH_M))
    r = _r2(rng.uniform(*LOG_RADIUS_M))
    sunk = float(rng.uniform(*LOG_SUNK_M))
    side = 1.0 if rng.uniform() < 0.5 else -1.0
    c, s = math.cos(dyaw), math.sin(dyaw)
    axis = np.array([c * st.n[0] - s * st.n[1], s * st.n[0] + c * st.n[1]])
    mid = st.c + off * st.n
    mx, my = _r2(mid[0]), _r2(mid[1])
    yaw = round(math.degrees(math.atan2(axis[1], axis[0])), 1)
    axis = np.array([math.cos(math.radians(yaw)), math.sin(math.radians(yaw))])
    a, b = np.array([mx, my]) - 0.5 * length * axis, np.array([mx, my]) + 0.5 * length * axis
    tip0 = b if side > 0 else a
    n_sunk = int(math.ceil(sunk / r))
    rocks = []
    for i in range(1, n_sunk + 1):
        p = tip0 + side * (i * r) * axis
        top = LOG_SUNK_TOP_M[0] + (LOG_SUNK_TOP_M[1] - LOG_SUNK_TOP_M[0]) * (i - 1) / max(
            1, n_sunk - 1
        )
        rocks.append(_rock(p[0], p[1], r, top))
    tip = np.array([rocks[-1]["x"], rocks[-1]["y"]])
    root = a if side > 0 else b  # the floating end away from the sunken one
    # In water: the trunk's outline, and every rock of its sunken end.
    t = np.linspace(0.0, 1.0, max(2, int(length / 0.25) + 1))[:, None]
    px = a + t * (b - a)
    nrm = np.array([-axis[1], axis[0]])
    for o in (-r, 0.0, r):
        q = px + o * nrm
        if not world.is_water(q[:, 0], q[:, 1]).all():
            return None
    if not all(_in_water(world, o["x"], o["y"], o["radius_m"]) for o in rocks):
        return None
    from sim.world import _seg_dist

    cx, cy = base.clear_of[:, 0], base.clear_of[:, 1]
    if not _clear(base, _seg_dist(cx, cy, root[0], root[1], tip[0], tip[1]) - r):
        return None
    # The path crosses the floating part.
    leg = base.walk[st.leg]
    if not _crosses(leg.points, a, b):
        return None

    def dist(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        return _seg_dist(X, Y, root[0], root[1], tip[0], tip[1]) - r

    # The trunk and its sunken end as one solid (a capsule) for the passage rule.
    lo, hi = np.minimum(root, tip) - r, np.maximum(root, tip) + r
    if not _space(base).add(dist, (lo[0], lo[1], hi[0], hi[1])):
        return None
    lat = (np.vstack([a, b, tip]) - st.c) @ st.n
    log = {"kind": "log", "x": mx, "y": my, "radius_m": r, "length_m": length, "yaw_deg": yaw}
    rec = {
        "case": LOG,
        "leg": st.leg,
        "leg_start": leg.start,
        "leg_end": leg.end,
        "node": leg.node,
        "s_m": _r2(st.s),
        "clear_m": st.clear,
        "crossing": _xy(st.c),
        "tangent": [round(float(v), 4) for v in st.t],
        "lateral_m": [_r2(lat.min() - r), _r2(lat.max() + r)],
        "log": {"ends": [_xy(a), _xy(b)], "length_m": length, "radius_m": r, "yaw_deg": yaw},
        "sunk": {"from": _xy(tip0), "to": _xy(tip), "rocks": len(rocks), "length_m": _r2(sunk)},
        "span_m": _r2(length + n_sunk * r),
        "pass_m": PASS_M,
    }
    return [log, *rocks], rec


def _crosses(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether the polyline ``points`` crosses the segment ``a``-``b``."""

    def orient(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (
            r[..., 0] - p[..., 0]
        )

    p, q = points[:-1], points[1:]
    d1, d2 = orient(a, b, p), orient(a, b, q)
    d3, d4 = orient(p, q, a[None, :]), orient(p, q, b[None, :])
    return bool(((d1 * d2 < 0) & (d3 * d4 < 0)).any())


def log_case(base: Base) -> Placed:
    """The ``log`` case (module docstring)."""
    tried = 0
    for legs in (g for clear in LEG_END_CLEAR_M for g in sites(base, 20.0, clear)):
        order = [int(i) for i in base.rng.permutation(len(legs))]
        for i in order:
            if tried >= 4 * base.cfg.tries:
                break
            tried += 1
            got = _trunk(base, legs[i])
            if got is not None:
                obstacles, rec = got
                return Placed(obstacles, [], light_wind(base.rng, base.cfg), rec)
    raise base.fail(
        LOG,
        f"no leg of the policy's walk has room for the trunk ({tried} site(s) tried): a "
        f"deterministic stretch >= {LEG_END_CLEAR_M[-1]:g} m from its ends, the start and the "
        "targets, with water for the trunk and a passage left beside it",
    )


# ------------------------------------------------------------------------- weeds


@dataclass(frozen=True)
class SpeedModel:
    """The boat's steady surge in a drag factor ``k`` at the controller's feed-forward
    thrust for ``v0`` (module docstring, weeds): ``k (x_u U + x_uu U^2) = thrust_n``."""

    thrust_n: float
    x_u: float
    x_uu: float

    def speed(self, k: float) -> float:
        f = self.thrust_n / k
        return (-self.x_u + math.sqrt(self.x_u**2 + 4.0 * self.x_uu * f)) / (2.0 * self.x_uu)

    def drag(self, speed: float) -> float:
        return self.thrust_n / (self.x_u * speed + self.x_uu * speed * speed)


def speed_model(vehicle: str, v0: float) -> SpeedModel:
    """The :class:`SpeedModel` of description ``vehicle`` (its thrust gains; the
    simulator's boat) at path speed ``v0`` (m/s)."""
    from services.controller.thrust_model import ThrustGains, load_gains
    from sim.boat import BoatConfig, sim_vehicle, thrust_force

    v = sim_vehicle(vehicle)
    gains = load_gains(v.gains_path) if v.gains_path is not None else ThrustGains()
    boat = BoatConfig(length_m=v.hull.length_m, width_m=v.hull.width_m)
    force = 2.0 * float(thrust_force(gains.k_v * v0 + gains.bias, boat))
    return SpeedModel(force, boat.x_u, boat.x_uu)


def crossing_time(
    points: np.ndarray, patches: Sequence[dict[str, Any]], model: SpeedModel
) -> float:
    """Seconds to drive the polyline ``points`` at the model's steady speed in each
    point's drag (the largest patch drag there, else 1), sampled every 0.25 m."""
    cum = _arc(points)
    s = np.arange(0.125, cum[-1], 0.25)
    xy = np.array([_at(points, cum, v) for v in s]).reshape(-1, 2)
    k = np.ones(len(s))
    for p in patches:
        inside = np.hypot(xy[:, 0] - p["x"], xy[:, 1] - p["y"]) <= p["radius_m"]
        k = np.where(inside, np.maximum(k, p["drag"]), k)
    speeds = {float(v): model.speed(float(v)) for v in np.unique(k)}
    return float(sum(0.25 / speeds[float(v)] for v in k))


def weeds_truth(
    graph: MissionGraph, doc: Mapping[str, Any], truth: dict[int, str]
) -> dict[int, str]:
    """The weeds' truth: the first attempted edge open (module docstring; none attempted:
    unchanged, and the generator refuses the lake)."""
    first = first_attempt(doc)
    return truth if first is None else {**truth, first[0]: "T"}


def weeds(base: Base) -> Placed:
    """The ``weeds`` case (module docstring)."""
    from services.executor.paths import crossing_path
    from services.executor.walker import WalkerParams

    first = first_attempt(base.doc)
    if first is None:
        raise base.fail(
            WEEDS,
            f"the policy attempts no stochastic edge (the graph has {base.graph.k}): no timer "
            "to slow the boat against",
        )
    eid, near = first
    e = base.graph.stochastic_edges[eid]
    far = e.v if near == e.u else e.u
    pts = crossing_path(base.graph, eid, near)
    cum = _arc(pts)
    total = float(cum[-1])
    params = WalkerParams()
    limit = params.timer_limit_s(e.length)
    model = speed_model(base.cfg.vehicle, params.speed_mps)
    sa, sb = WEED_COVER[0] * total, WEED_COVER[1] * total
    R = min(WEED_PATCH_M, 0.5 * (sb - sa))
    n = max(1, int(math.ceil((sb - sa - 2 * R) / R)) + 1)
    centres = np.linspace(sa + R, sb - R, n) if n > 1 else np.array([0.5 * (sa + sb)])
    geo = [_at(pts, cum, float(s)) for s in centres]
    patches = [{"kind": "weed", "x": _r2(p[0]), "y": _r2(p[1]), "radius_m": _r2(R), "drag": 1.0}
               for p in geo]  # fmt: skip
    t_open = crossing_time(pts, [], model)
    t_cov = crossing_time(pts, [{**p, "drag": 2.0} for p in patches], model)
    # time(k) = t_open + covered * (1 / U(k) - 1 / U(1)); covered from the drag-2 run.
    u1, u2 = model.speed(1.0), model.speed(2.0)
    covered = (t_cov - t_open) / (1.0 / u2 - 1.0 / u1)
    want = WEED_FRACTION * limit
    inv = 1.0 / u1 + (want - t_open) / covered
    u_w = max(WEED_MIN_SPEED_MPS, 1.0 / inv)
    drag = _r2(max(WEED_MIN_DRAG, model.drag(u_w)))
    for p in patches:
        p["drag"] = drag
    predicted = crossing_time(pts, patches, model)
    rec = {
        "case": WEEDS,
        "edge_id": eid,
        "near": near,
        "far": far,
        "truth_forced": base.drawn_truth[eid] != "T",
        "length_m": _r2(e.length),
        "path_m": _r2(total),
        "limit_s": _r2(limit),
        "covered_m": [_r2(sa), _r2(sb)],
        "covered_length_m": _r2(covered),
        "patch_radius_m": _r2(R),
        "drag": drag,
        "open_speed_mps": round(u1, 3),
        "weed_speed_mps": round(model.speed(drag), 3),
        "thrust_n": _r2(model.thrust_n),
        "open_s": _r2(t_open),
        "predicted_s": _r2(predicted),
        "fraction": round(predicted / limit, 3),
    }
    return Placed(patches, [], light_wind(base.rng, base.cfg), rec)


# ------------------------------------------------------------------------- canopy, gusts


def canopy(base: Base) -> Placed:
    """The ``canopy`` case (module docstring)."""
    first = first_attempt(base.doc)
    eid: int | None
    if first is None:  # no stochastic edge attempted: the first target the walk samples
        end = next((leg.end for leg in base.walk if leg.samples), None)
        if end is None:
            raise base.fail(CANOPY, "the policy attempts no stochastic edge and samples nothing")
        eid, near, far = None, end, end
    else:
        eid, near = first
        e = base.graph.stochastic_edges[eid]
        far = e.v if near == e.u else e.u
        end = far if base.truth[eid] == "T" else near
    assert base.graph.xy is not None
    p = np.asarray(base.graph.xy, float)[end]
    rng = base.rng
    ang, off = float(rng.uniform(0.0, 2 * math.pi)), float(rng.uniform(0.0, CANOPY_OFFSET_M))
    zone = {
        "x": _r2(p[0] + off * math.cos(ang)),
        "y": _r2(p[1] + off * math.sin(ang)),
        "radius_m": _r2(rng.uniform(*CANOPY_RADIUS_M)),
        "sigma_m": CANOPY_SIGMA_M,
        "hdop": _r2(rng.uniform(*CANOPY_HDOP)),
    }
    rec = {
        "case": CANOPY,
        "edge_id": eid,
        "near": near,
        "far": far,
        "end": end,
        "end_xy": _xy(p),
        "zone": dict(zone),
        "outage_s": OUTAGE_S,
        "outage_every_s": OUTAGE_EVERY_S,
    }
    return Placed([], [zone], light_wind(rng, base.cfg), rec)


def gusts(base: Base) -> Placed:
    """The ``gusts`` case (module docstring): the random scatter in a gale."""
    rng = base.rng
    wind = {
        "speed_mps": _r2(rng.uniform(*GALE_MPS)),
        "from_deg": round(float(rng.uniform(0.0, 360.0)), 1),
        "gust_std_mps": _r2(rng.uniform(*GALE_GUST_MPS)),
        "gust_tau_s": _r2(rng.uniform(*base.cfg.gust_tau_s)),
    }
    return Placed(list(base.obstacles), list(base.zones), wind, {"case": GUSTS, "wind": wind})


# ------------------------------------------------------------------------- success rules


def random_success(spec: Any, rec: Mapping[str, Any]) -> bool:
    """``random``: completed with every target reachable in the drawn world sampled, no
    collision and no intervention."""
    return (
        bool(rec["completed"])
        and rec["targets_sampled"] >= spec.targets_reachable
        and rec["collisions"] == 0
        and rec["interventions"] == 0
    )


def _clean(rec: Mapping[str, Any]) -> bool:
    return rec["collisions"] == 0 and rec["interventions"] == 0


def _decided(rec: Mapping[str, Any], eid: Any) -> str | None:
    return (rec.get("edges") or {}).get(str(eid))


def passed_success(spec: Any, rec: Mapping[str, Any]) -> bool:
    """``rock-garden``, ``log``: past the obstacle (the verdict "passed", or the mission
    completed with every reachable target sampled), no collision, no intervention. A
    mission that came home having given up targets did not get past (campaign
    rock-garden-01007: the executor found the garden's edge blocked twice, replanned and
    went home with 1 of 3)."""
    whole = bool(rec["completed"]) and rec["targets_sampled"] >= spec.targets_reachable
    passed = str(rec.get("stopped") or "").startswith(PASSED) or whole
    return passed and _clean(rec)


def weeds_success(spec: Any, rec: Mapping[str, Any]) -> bool:
    """``weeds``: the weedy edge decided ``T`` (its forced truth), no collision, no
    intervention."""
    eid = (getattr(spec, "hard_case", None) or {}).get("edge_id")
    return eid is not None and _decided(rec, eid) == "T" and _clean(rec)


def canopy_success(spec: Any, rec: Mapping[str, Any]) -> bool:
    """``canopy``: the random rule, and the edge under the canopy decided as its truth (no
    edge: a canopy over the first target, the random rule alone)."""
    h = getattr(spec, "hard_case", None) or {}
    if "edge_id" not in h:
        return False
    eid = h["edge_id"]
    if eid is None:
        return random_success(spec, rec)
    truth = {str(k): v for k, v in spec.truth.items()}.get(str(eid))
    return random_success(spec, rec) and _decided(rec, eid) == truth


# ------------------------------------------------------------------------- verdicts


def _latest(watch: Any) -> tuple[Any, Any]:
    with watch.lock:
        t = watch.truth[-1] if watch.truth else None
        s = watch.states[-1][1] if watch.states else None
    return t, s


def _collision(t: Any) -> str | None:
    if t is not None and t.collisions > 0:
        return f"{VERDICT}collision ({t.collisions}) at ({t.x:.0f}, {t.y:.0f})"
    return None


@dataclass
class CollisionStop:
    """The verdict of every hard case: the first collision fails it; ends the run."""

    def __call__(self, watch: Any) -> str | None:
        return _collision(_latest(watch)[0])


@dataclass
class PastLine:
    """The verdict "passed" of a line across the path (garden, log): the boat seen on the
    near side (``<= -2 m`` along ``tangent`` from ``crossing``) while the executor drives
    the line's leg (policy node ``node``; None: any), within the line's ``lateral`` extent
    widened by :data:`BAND_M`, then ``pass_m`` beyond it within the extent widened by
    :data:`PAST_BAND_M`; or a collision."""

    what: str
    crossing: tuple[float, float]
    tangent: tuple[float, float]
    lateral: tuple[float, float]
    pass_m: float = PASS_M
    node: str | None = None
    near: bool = False

    def __call__(self, watch: Any) -> str | None:
        t, s = _latest(watch)
        if t is None:
            return None
        if why := _collision(t):
            return why
        dx, dy = t.x - self.crossing[0], t.y - self.crossing[1]
        tx, ty = self.tangent
        along, lat = dx * tx + dy * ty, -dx * ty + dy * tx
        band = BAND_M if along < self.pass_m else PAST_BAND_M
        if not self.lateral[0] - band <= lat <= self.lateral[1] + band:
            return None
        if along <= -2.0:
            self.near = (
                self.near or self.node is None or (s is not None and s.policy_node == self.node)
            )
        elif along >= self.pass_m and self.near:
            return f"{PASSED} the {self.what} ({along:.0f} m beyond it, {lat:+.0f} m lateral)"
        return None


@dataclass
class EdgeVerdict:
    """The verdict on stochastic edge ``edge_id`` (truth ``truth``): decided otherwise
    fails; decided right passes when ``stop_right`` (else the run goes on); a collision
    fails."""

    edge_id: int
    truth: str
    what: str
    stop_right: bool = True

    def __call__(self, watch: Any) -> str | None:
        t, s = _latest(watch)
        if why := _collision(t):
            return why
        if s is None or len(s.edges) <= self.edge_id:
            return None
        got = s.edges[self.edge_id]
        if got not in ("T", "U"):
            return None
        if got != self.truth:
            return f"{VERDICT}edge {self.edge_id} decided {got} (truth {self.truth})"
        if self.stop_right:
            return f"{PASSED} the {self.what}: edge {self.edge_id} decided {got}"
        return None


@dataclass
class CanopyOutages:
    """The canopy's run hook: a GPS outage of ``outage_s`` (``sim/fault``) while the boat is
    in the zone, at most one start per ``every_s`` clock s; then ``verdict``'s answer."""

    zone: tuple[float, float, float]
    verdict: Callable[[Any], str | None]
    outage_s: float = OUTAGE_S
    every_s: float = OUTAGE_EVERY_S
    last: float | None = None
    outages: int = 0

    def __call__(self, watch: Any) -> str | None:
        t, _ = _latest(watch)
        if t is not None and math.hypot(t.x - self.zone[0], t.y - self.zone[1]) <= self.zone[2]:
            if self.last is None or t.stamp - self.last >= self.every_s:
                from common.messages import SimFault

                try:
                    ok = watch.query(
                        SimFault.TOPIC, SimFault(kind="gps_outage", duration_s=self.outage_s)
                    )
                except Exception:  # noqa: BLE001 - a lost request is no reason to stop
                    ok = False
                if ok:
                    self.last, self.outages = t.stamp, self.outages + 1
        return self.verdict(watch)


def _past_line(what: str) -> Callable[[Any], Callable[[Any], str | None]]:
    def make(spec: Any) -> Callable[[Any], str | None]:
        h = spec.hard_case
        node = None if h.get("node") is None else str(h["node"])
        return PastLine(
            what,
            (float(h["crossing"][0]), float(h["crossing"][1])),
            (float(h["tangent"][0]), float(h["tangent"][1])),
            (float(h["lateral_m"][0]), float(h["lateral_m"][1])),
            float(h.get("pass_m", PASS_M)),
            node,
        )

    return make


def _weeds_verdict(spec: Any) -> Callable[[Any], str | None]:
    return EdgeVerdict(int(spec.hard_case["edge_id"]), "T", "weeds")


def _canopy_verdict(spec: Any) -> Callable[[Any], str | None]:
    h = spec.hard_case
    z = h["zone"]
    verdict: Callable[[Any], str | None] = CollisionStop()
    if h["edge_id"] is not None:
        eid = int(h["edge_id"])
        truth = {str(k): v for k, v in spec.truth.items()}[str(eid)]
        verdict = EdgeVerdict(eid, truth, "canopy", stop_right=False)
    return CanopyOutages(
        (float(z["x"]), float(z["y"]), float(z["radius_m"])),
        verdict,
        float(h.get("outage_s", OUTAGE_S)),
        float(h.get("outage_every_s", OUTAGE_EVERY_S)),
    )


# ------------------------------------------------------------------------- registry


@dataclass(frozen=True)
class HardCase:
    """A scenario set (module docstring). ``generate``: the drawn base world ->
    :class:`Placed` (None: the random scatter and wind as drawn); ``success(spec, rec)``:
    its rule on the run's record fields (``completed``, ``targets_sampled``,
    ``collisions``, ``interventions``, ``edges`` as decided, ``stopped``); ``verdict(spec)``:
    a run hook like ``runner.StallRule`` (called with the run's ``MissionWatch``, a reason
    ends the run; a ``"verdict: "`` reason is no intervention), None for none;
    ``truth_override(graph, policy, truth)``: the truth the case needs."""

    name: str
    generate: Callable[[Base], Placed] | None
    success: Callable[[Any, Mapping[str, Any]], bool]
    verdict: Callable[[Any], Callable[[Any], str | None]] | None = None
    truth_override: Callable[[Any, Mapping[str, Any], dict[int, str]], dict[int, str]] | None = None


def _collision_verdict(spec: Any) -> Callable[[Any], str | None]:
    return CollisionStop()


SCENARIO_SETS: dict[str, HardCase] = {
    RANDOM: HardCase(RANDOM, None, random_success),
    ROCK_GARDEN: HardCase(ROCK_GARDEN, rock_garden, passed_success, _past_line("rock garden")),
    LOG: HardCase(LOG, log_case, passed_success, _past_line("log")),
    WEEDS: HardCase(WEEDS, weeds, weeds_success, _weeds_verdict, weeds_truth),
    CANOPY: HardCase(CANOPY, canopy, canopy_success, _canopy_verdict),
    GUSTS: HardCase(GUSTS, gusts, random_success, _collision_verdict),
}
"""Every scenario set by name (``asv campaign run --scenario-set``)."""
SET_NAMES = tuple(SCENARIO_SETS)


def success(spec: Any, rec: Mapping[str, Any]) -> bool:
    """The success rule of ``spec``'s scenario set (an unknown set: the random rule)."""
    case = SCENARIO_SETS.get(getattr(spec, "scenario_set", RANDOM), SCENARIO_SETS[RANDOM])
    return bool(case.success(spec, rec))


def is_verdict(reason: str | None) -> bool:
    """Whether a stop reason is a hard case's verdict (not an intervention)."""
    return bool(reason) and str(reason).startswith(VERDICT)
