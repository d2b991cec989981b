"""Candidate placements, the objective ``F`` and ``P`` for a fleet (model-spec 4).

Shapes: ``n`` UAVs, ``k`` targets, ``c`` candidates. A fleet state is (n, 5) with columns
``(x_m, y_m, theta_rad, v_mps, alt_m)``; targets are (k, 5) or one (5,) row. Results carry a
leading target axis of length k (dropped when one (5,) target row was given).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np

from ._types import ArrayLike, BoolArray, FloatArray, IntArray, as_float, positional_maker
from .capability import cooperative_indices, relative_capability, total_advantage
from .formation import normalise
from .frames import wrap_pi, wrap_pi_float
from .indices import (
    DISTANCE_TAIL,
    HEIGHT_SCALE_M,
    Situation,
    angle_advantage,
    aspect_angles,
    distance_advantage,
    range_advantage,
    situation_from_geometry,
)
from .tracking import _pseudo_from_los, _sector_side

X, Y, THETA, V, ALT = range(5)


@dataclass(frozen=True)
class ScoringParams:
    """Everything one scoring cycle needs, in SI units."""

    ours_missile_range_m: float
    ours_radar_range_m: float
    enemy_missile_range_m: float
    enemy_radar_range_m: float
    enemy_radar_width_rad: float
    ours_capability_E: float
    enemy_capability_E: float
    situation_weights: tuple[float, float, float, float]
    enemy_situation_weights: tuple[float, float, float, float]
    b1: float = 0.5
    b2: float = 0.5
    eta1: float = 0.5
    eta2: float = 0.5
    eta3: float = 0.0
    count_exponent_x: float = 1.0
    optimal_spacing_m: float = 2000.0
    defense_spread_K: float = 0.5
    safe_distance_m: float = 300.0
    sector_margin_beta: float = 1.2
    pseudo_range_factor_K: float = 1.0
    candidate_ranges: int = 64
    candidate_bearings: int = 64
    horizon_s: float = 600.0
    p_release: float = 0.55
    p_best_min: float = 0.5

    def __post_init__(self) -> None:
        # Frozen and hashable (the candidate grid is cached per parameter set): weights
        # given as lists or arrays are stored as tuples.
        for name in ("situation_weights", "enemy_situation_weights"):
            object.__setattr__(self, name, tuple(float(w) for w in getattr(self, name)))

    @property
    def candidate_count(self) -> int:
        return self.candidate_ranges * self.candidate_bearings


@dataclass(frozen=True)
class CycleScores:
    """One scoring cycle's per-UAV values: arrays (k, n), or (n,) for one target row (the
    ``*_xy`` ones with a last axis of 2). What a planner reads each cycle; :class:`FleetScores`
    adds the candidate arrays."""

    m: FloatArray
    distance_m: FloatArray
    Ta: FloatArray
    Tr: FloatArray
    Tv: FloatArray
    Tsd: FloatArray
    S: FloatArray
    threat: FloatArray
    T: FloatArray
    W: FloatArray
    P: FloatArray
    F: FloatArray
    defense: FloatArray
    pseudo_xy: FloatArray
    best_xy: FloatArray
    best_P: FloatArray
    best_F: FloatArray
    best_index: FloatArray
    W_lo: FloatArray
    """The smallest W over the candidates and where the UAV is now: P's normalisation
    ``P = (W - W_lo) / (W_hi - W_lo)`` (non-finite W ignored)."""
    W_hi: FloatArray


_new_cycle_scores = positional_maker(CycleScores)


@dataclass(frozen=True)
class FleetScores(CycleScores):
    """One scoring cycle. Per-UAV arrays are (k, n); candidate arrays (k, n, c) or (k, c, 2)."""

    candidate_xy: FloatArray = field(repr=False)
    candidate_W: FloatArray = field(repr=False)
    candidate_P: FloatArray = field(repr=False)
    candidate_F: FloatArray = field(repr=False)
    candidate_feasible: BoolArray = field(repr=False)


@dataclass(frozen=True)
class _Grid:
    """The candidate grid in the target's frame (target at the origin, heading 0).

    The indices are invariant under rotation and translation of the whole scene, so the
    parts that depend only on the grid's geometry are computed once per parameter set:
    ``ours_geometric = l1 Ta + l2 Tr`` of a UAV at the candidate heading at the target, and
    ``enemy_geometric`` the same for the target's threat to it. Speed (Tv) and altitude
    (Tsd) are added per cycle.
    """

    range_m: FloatArray  # (c,)
    cos_b: FloatArray  # (c,) bearing of the candidate from the target, off its heading
    sin_b: FloatArray
    ours_geometric: FloatArray  # (c,)
    enemy_geometric: FloatArray  # (c,)
    tsd_rows: dict[tuple[float, float, float, tuple[float, ...]], FloatArray] = field(
        default_factory=dict, compare=False, hash=False)
    """Weighted Tsd over the grid per (ranges, weight, heights): altitudes rarely change."""
    rotated: dict[float, FloatArray] = field(default_factory=dict, compare=False, hash=False)
    """The grid's offsets (2, c) from a target at each heading: a target rarely turns."""
    cycle_rows: dict[tuple[tuple[float, ...], float], _CycleRows] = field(
        default_factory=dict, compare=False, hash=False)
    """:func:`score_cycle`'s constant rows per (the UAVs' heights, the target's height)."""


@dataclass(frozen=True)
class _CycleRows:
    """What :func:`score_cycle` needs of the grid at some heights, computed once.

    ``w_rows`` (h, c): ``b2 S`` of a UAV at each candidate without its speed index (one row
    per UAV height, or one for all); ``f_rows`` (h, c): ``eta1 w_rows - eta3 X`` without the
    speed index of the target's threat; the extremes of ``w_rows`` (W is monotonic in them);
    ``along_m``, ``across_m`` (c,): the candidates in the target's frame (x along its
    heading, y to its left).
    """

    w_rows: FloatArray
    f_rows: FloatArray
    w_min: list[float]
    w_max: list[float]
    along_m: FloatArray
    across_m: FloatArray
    along_min: float
    order: IntArray
    """The candidates by ``w_rows[0]`` (stable: equal W keep the grid's order); the
    ``*_sorted`` rows are ``w_rows[0]``, ``f_rows[0]``, ``along_m``, ``across_m`` in it."""
    w_sorted: FloatArray
    f_sorted: FloatArray
    along_sorted: FloatArray
    across_sorted: FloatArray


@lru_cache(maxsize=16)
def _grid(params: ScoringParams) -> _Grid:
    ranges = np.linspace(
        0.5 * params.ours_missile_range_m, 1.5 * params.enemy_radar_range_m,
        params.candidate_ranges,
    )
    bearings = np.arange(params.candidate_bearings) * (2.0 * np.pi / params.candidate_bearings)
    r, b = np.meshgrid(ranges, bearings, indexing="ij")
    r, b = r.ravel(), b.ravel()
    cos_b, sin_b = np.cos(b), np.sin(b)
    # Each candidate heads at the target; unit speeds: the speed index is added per cycle.
    cand = np.stack([r * cos_b, r * sin_b, b + np.pi, np.ones_like(r)], axis=-1)
    target = np.array([0.0, 0.0, 0.0, 1.0])
    geometric = []
    for attacker, defender, weights, ranges_m in (
        (cand, target, params.situation_weights,
         (params.ours_missile_range_m, params.ours_radar_range_m)),
        (target, cand, params.enemy_situation_weights,
         (params.enemy_missile_range_m, params.enemy_radar_range_m)),
    ):
        q, phi = aspect_angles(attacker, defender)
        geometric.append(
            weights[0] * angle_advantage(q, phi) + weights[1] * range_advantage(r, *ranges_m)
        )
    return _Grid(r, cos_b, sin_b, geometric[0], geometric[1])


def _distance_term(
    grid: _Grid, missile_range_m: float, radar_range_m: float, height_m: FloatArray,
    weight: float = 1.0,
) -> FloatArray:
    """``weight * Tsd`` over the grid for each height, broadcastable to (*height.shape, c)
    (one row for all when every height is the same), computed (and weighted) once per
    height."""
    heights = np.ravel(height_m).tolist()
    one = bool(heights) and heights.count(heights[0]) == len(heights)  # the usual case
    key = (missile_range_m, radar_range_m, weight, (heights[0],) if one else tuple(heights))
    tsd = grid.tsd_rows.get(key)
    if tsd is None:
        unique = np.array(key[3]) if one else np.unique(height_m)
        tsd = distance_advantage(grid.range_m, missile_range_m, radar_range_m, unique[:, None])
        if weight != 1.0:
            tsd = weight * tsd
        if not one:  # one row per height, in the heights' order
            tsd = tsd[np.unique(height_m, return_inverse=True)[1].reshape(np.shape(height_m))]
        tsd.flags.writeable = False  # shared by every cycle at these heights
        if len(grid.tsd_rows) >= 64:
            grid.tsd_rows.clear()
        grid.tsd_rows[key] = tsd
    if one:
        row: FloatArray = tsd[0].reshape((1,) * np.ndim(height_m) + tsd.shape[-1:])
        return row
    return tsd


@lru_cache(maxsize=16)
def _pair_constants(params: ScoringParams) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Missile and radar ranges (2, 1, 1) and weights (4, 2, 1, 1) of the two directions
    (ours over the target, the target's over us), as ``situation_from_geometry`` takes them."""
    rm = np.array([params.ours_missile_range_m, params.enemy_missile_range_m]).reshape(2, 1, 1)
    rr = np.array([params.ours_radar_range_m, params.enemy_radar_range_m]).reshape(2, 1, 1)
    w = np.array([params.situation_weights, params.enemy_situation_weights]).T.reshape(4, 2, 1, 1)
    for a in (rm, rr, w):
        a.flags.writeable = False
    return rm, rr, w


@lru_cache(maxsize=64)
def _relative_T(ours_E: float, n: int, enemy_E: float, k: int, exponent_x: float) -> FloatArray:
    """``T`` of ``n`` UAVs against ``k`` targets: constant for the fleet sizes."""
    f_r, f_b = cooperative_indices(ours_E, n, enemy_E, k, exponent_x)
    t = relative_capability(f_r, f_b)
    t.flags.writeable = False
    return t


def candidate_points(targets: ArrayLike, params: ScoringParams) -> FloatArray:
    """Polar grid (k, c, 2) fixed in each target's frame: ranges 0.5 D_M .. 1.5 D_Rmax."""
    return np.moveaxis(_candidate_planes(np.atleast_2d(as_float(targets)), params), 0, -1)


def _candidate_planes(t: FloatArray, params: ScoringParams) -> FloatArray:
    """:func:`candidate_points` as x and y planes (2, k, c), each contiguous."""
    g = _grid(params)
    out = np.empty((2, t.shape[0], g.range_m.size))
    for j, (x_m, y_m, theta) in enumerate(t[:, :3].tolist()):
        rotated = _rotated(g, theta)
        np.add(rotated[0], x_m, out=out[0, j])
        np.add(rotated[1], y_m, out=out[1, j])
    return out


def _rotated(g: _Grid, theta: float) -> FloatArray:
    """The grid's offsets (2, c) from a target heading ``theta``, kept while it holds it."""
    rotated = g.rotated.get(theta)
    if rotated is None:
        ct, st = np.cos(theta), np.sin(theta)
        rotated = np.empty((2, g.range_m.size))
        x, y, tmp = rotated[0], rotated[1], np.empty(g.range_m.size)
        np.multiply(g.cos_b, ct, out=x)
        np.multiply(g.sin_b, st, out=tmp)
        x -= tmp
        x *= g.range_m
        np.multiply(g.sin_b, ct, out=y)
        np.multiply(g.cos_b, st, out=tmp)
        y += tmp
        y *= g.range_m
        rotated.flags.writeable = False
        if len(g.rotated) >= 64:
            g.rotated.clear()
        g.rotated[theta] = rotated
    return rotated


def _spacing_weight_inplace(dist_m: FloatArray, params: ScoringParams) -> FloatArray:
    """``exp(-((D - D_p) / (K D_p))^2)`` of distances, written over ``dist_m`` (its buffer is
    reused; the scoring passes build it for this alone): each term of :func:`defense_index`."""
    dp = params.optimal_spacing_m
    g = dist_m
    g -= dp
    g *= 1.0 / (params.defense_spread_K * dp)
    np.square(g, out=g)
    # exp of a large negative number takes a slow underflow path; e^-700 is already 0 here.
    np.minimum(g, 700.0, out=g)
    np.negative(g, out=g)
    np.exp(g, out=g)
    return g


def _neighbour_terms(
    points_xy: FloatArray, fleet_xy: FloatArray, params: ScoringParams,
    delta_planes: FloatArray | None = None,
) -> tuple[FloatArray, BoolArray]:
    """Defense_i and the separation check for UAV i placed at each point: both (k, n, c).

    The others stay where they are. Defense uses the sum over all UAVs minus the self term,
    so it costs O(k c n), not O(k c n^2); the same distances serve the D_safe check.
    ``delta_planes`` (2, k, n, c), when given, is ``points - fleet`` already computed.
    """
    n = fleet_xy.shape[0]
    # dist[k, j, c]: from point c to UAV j; laid out so sums over j run along rows.
    if delta_planes is None:
        dx = points_xy[:, None, :, 0] - fleet_xy[None, :, 0, None]
        dy = points_xy[:, None, :, 1] - fleet_xy[None, :, 1, None]
        dx *= dx
        dy *= dy
    else:
        dx = np.multiply(delta_planes[0], delta_planes[0])
        dy = np.multiply(delta_planes[1], delta_planes[1])
    dx += dy
    close = dx < params.safe_distance_m**2
    dist = np.sqrt(dx, out=dx)  # np.hypot is several times slower here
    # UAV i's own current position does not count against it.
    n_close = np.add.reduce(close, axis=1, dtype=np.int16, keepdims=True)
    separated = n_close == close
    if n < 2:
        return np.zeros(dist.shape), separated
    g = _spacing_weight_inplace(dist, params)
    defense = (g.sum(axis=1, keepdims=True) - g) * (1.0 / (n - 1))
    return defense, separated


def _defense_now(uav: FloatArray, params: ScoringParams) -> FloatArray:
    """Defense_i (n,) of each UAV where it is now: the diagonal of :func:`_neighbour_terms`
    with the fleet's own positions as the points, by the same operations in the same order
    (the sum over the others runs along rows there too), without its separation check."""
    n = uav.shape[0]
    if n < 2:
        return np.zeros(n)
    x, y = uav[:, X], uav[:, Y]
    dx = np.subtract(x[None, :], x[:, None])  # [j, c]: point c minus UAV j
    dy = np.subtract(y[None, :], y[:, None])
    dx *= dx
    dy *= dy
    dx += dy
    g = _spacing_weight_inplace(np.sqrt(dx, out=dx), params)
    defense: FloatArray = np.subtract(np.add.reduce(g, axis=0), np.diagonal(g))
    defense *= 1.0 / (n - 1)
    return defense


def _candidate_terms(
    planes: FloatArray, params: ScoringParams, v_reach: FloatArray, tgt: FloatArray,
) -> tuple[FloatArray, BoolArray]:
    """Defense_c and feasibility (separated and reachable) of the candidates: (k, n, c).

    ``planes`` (2, k, n, c) is ``candidate - UAV`` (candidate point minus UAV j's position,
    which for the defence is also the distance from candidate c to UAV j, as in
    :func:`_neighbour_terms`). The same operations as :func:`_neighbour_terms` and
    :func:`reachable_within`, in the same order (so the same numbers), but the squared
    distances are computed once for both and every temporary is reused in place.
    """
    n = planes.shape[2]
    sq = np.multiply(planes[0], planes[0])
    tmp = np.multiply(planes[1], planes[1])
    sq += tmp  # |candidate - UAV j|^2, (k, n, c)
    close = sq < params.safe_distance_m**2
    n_close = np.add.reduce(close, axis=1, dtype=np.int16, keepdims=True)
    separated = n_close == close

    # reachable_within(delta, v_reach, V_T, theta_T, horizon), written out.
    vt = tgt[:, None, None, V]
    th = tgt[:, None, None, THETA]
    a = vt * vt - (v_reach * v_reach)[None, :, None]  # (k, n, 1)
    b = np.multiply(planes[0], np.cos(th))
    np.multiply(planes[1], np.sin(th), out=tmp)
    b += tmp
    b *= 2.0 * vt
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_2a = np.where(a > 0.0, -0.5 / a, 0.0)
    vertex = np.multiply(b, inv_2a, out=tmp)
    np.maximum(vertex, 0.0, out=vertex)
    np.minimum(vertex, params.horizon_s, out=vertex)
    if not (a > 0.0).all():
        vertex = np.where(a > 0.0, vertex, params.horizon_s)
    f = np.multiply(vertex, a)
    f += b
    f *= vertex
    f += sq
    feasible: BoolArray = f <= 0.0
    feasible &= separated

    if n < 2:
        return np.zeros(sq.shape), feasible
    # the distances (np.hypot is several times slower here), then their weights
    g = _spacing_weight_inplace(np.sqrt(sq, out=sq), params)
    defense = np.subtract(g.sum(axis=1, keepdims=True), g, out=g)
    defense *= 1.0 / (n - 1)
    return defense, feasible


def score_fleet(
    fleet: ArrayLike,
    targets: ArrayLike,
    params: ScoringParams,
    v_max_mps: ArrayLike | None = None,
) -> FleetScores:
    """Indices at the current geometry, and F, P and the best placeholder point per UAV.

    fleet (n, 5), targets (k, 5) or (5,): rows ``(x_m, y_m, theta_rad, v_mps, alt_m)``.
    ``v_max_mps`` (n,) is the speed used to judge whether a candidate is reachable within
    ``params.horizon_s`` (default: the current speed). Candidates are evaluated with the UAV
    heading at the target at its current speed; the UAV's current position is appended as
    the last candidate, so ``P`` of where it is now is always reported.
    """
    uav = as_float(fleet).reshape(-1, 5)
    tgt_in = as_float(targets)
    single = tgt_in.ndim == 1
    tgt = tgt_in.reshape(-1, 5)
    n, k = uav.shape[0], tgt.shape[0]
    v_reach = uav[:, V] if v_max_mps is None else np.full(n, as_float(v_max_mps))
    ours_w, enemy_w = params.situation_weights, params.enemy_situation_weights
    ours_r = (params.ours_missile_range_m, params.ours_radar_range_m)
    enemy_r = (params.enemy_missile_range_m, params.enemy_radar_range_m)

    # Where we are now, both ways (our indices over the target, its threat to us), and the
    # pseudo point, from one line of sight per (target, UAV): the same numbers as
    # situation_index both ways and pseudo_point, at a fraction of the calls.
    ux, uy, uth, uv = (uav[None, :, col] for col in (X, Y, THETA, V))  # (1, n)
    tx, ty, tth, tv = (tgt[:, None, col] for col in (X, Y, THETA, V))  # (k, 1)
    dx, dy = tx - ux, ty - uy
    distance_now = np.hypot(dx, dy)  # (k, n)
    shape_kn = distance_now.shape
    rise, run = np.empty((2, *shape_kn)), np.empty((2, *shape_kn))
    rise[0], run[0] = dy, dx
    np.negative(dy, out=rise[1])
    np.negative(dx, out=run[1])
    los = np.arctan2(rise, run)  # UAV -> target, and the UAV's bearing from the target
    ang = np.empty((6, *shape_kn))
    np.subtract(uth, los[0], out=ang[0])  # q, ours
    np.subtract(tth, los[1], out=ang[1])  # q, the target's
    np.subtract(tth, los[0], out=ang[2])  # phi, ours
    np.subtract(uth, los[1], out=ang[3])  # phi, the target's
    np.subtract(los[1], tth, out=ang[4])  # the UAV off the target's radar axis
    np.subtract(uth, tth, out=ang[5])  # our heading off the target's
    ang = wrap_pi(ang)
    aspect = np.abs(ang[:4])
    ratio, height = np.empty((2, *shape_kn)), np.empty((2, *shape_kn))
    with np.errstate(divide="ignore", invalid="ignore"):  # a UAV or target at 0 m/s
        np.divide(tv, uv, out=ratio[0])
        np.divide(uv, tv, out=ratio[1])
    height[0], height[1] = uav[None, :, ALT], tgt[:, None, ALT]
    pair_rm, pair_rr, pair_w = _pair_constants(params)
    both = situation_from_geometry(distance_now, aspect[:2], aspect[2:], ratio, pair_rm,
                                   pair_rr, pair_w, height)
    now, threat_now = (Situation(both.Ta[j], both.Tr[j], both.Tv[j], both.Tsd[j], both.S[j])
                       for j in (0, 1))
    m = _sector_side(ang[4], params.enemy_radar_width_rad)
    px, py = _pseudo_from_los(
        ux, uy, tx, ty, tth, m, distance_now, los[0], np.abs(ang[5]),
        params.enemy_radar_width_rad, params.sector_margin_beta,
        params.pseudo_range_factor_K, params.enemy_radar_range_m, params.ours_missile_range_m,
    )
    relative_T = _relative_T(params.ours_capability_E, n, params.enemy_capability_E, k,
                             params.count_exponent_x)

    # Candidates (k, c, 2). S and the exposure X at each: the cached geometric part (c,)
    # plus the speed index (k, n, 1) and the distance index per altitude.
    grid = _grid(params)
    cand_planes = _candidate_planes(tgt, params)  # (2, k, c)
    c = cand_planes.shape[-1]
    # Full-size (k, n, c) arrays are built in place: each new one is a fresh mapping of
    # memory (page faults) at 50 UAVs x 1536 candidates.
    s_c = np.add(grid.ours_geometric, ours_w[2] * now.Tv[..., None])  # Tv of V_T / V_i
    s_c += _distance_term(grid, *ours_r, uav[:, ALT], ours_w[3])

    uav_xy = uav[:, :2]
    # delta (k, n, c, 2) = candidate - UAV, stored as planes so each component is
    # contiguous (subtracting from contiguous candidate planes is several times faster
    # than from the interleaved (k, c, 2) array); the neighbour terms reuse it.
    planes = np.empty((2, k, n, c))
    for axis in (0, 1):
        np.subtract(cand_planes[axis, :, None, :], uav_xy[None, :, axis, None],
                    out=planes[axis])
    defense_c, feasible = _candidate_terms(planes, params, as_float(v_reach), tgt)
    del planes
    defense_now = _defense_now(uav, params)[None, :]  # (1, n): the same for every target
    if k > 1:
        defense_now = np.broadcast_to(defense_now, (k, n))

    # W = b1 T + b2 S (total_advantage, in place; the sum is the same either way round),
    # written straight into the candidate columns of "candidates + where we are now".
    w_now = total_advantage(relative_T, now.S, params.b1, params.b2)
    w_all = np.empty((k, n, c + 1))
    w_c = w_all[..., :-1]
    np.multiply(s_c, params.b2, out=w_c)
    w_c += params.b1 * as_float(relative_T)
    w_all[..., -1] = w_now
    del s_c
    # F = eta1 W + eta2 Defense - eta3 X, accumulated in place (the arrays are (k, n, c)).
    f_c = params.eta1 * w_c
    defense_c *= params.eta2
    f_c += defense_c
    del defense_c
    x_c = np.add(grid.enemy_geometric, enemy_w[2] * threat_now.Tv[..., None])
    x_c += _distance_term(grid, *enemy_r, tgt[:, ALT], enemy_w[3])[:, None, :]
    x_c *= params.eta3
    f_c -= x_c
    del x_c
    f_now = params.eta1 * w_now + params.eta2 * defense_now - params.eta3 * threat_now.S

    # P over the candidate set plus "where we are now" (the last column): normalise, with
    # its span kept (the planner scores its run-in hit points against it).
    w_lo = w_all.min(axis=-1, keepdims=True)
    w_hi = w_all.max(axis=-1, keepdims=True)
    if np.isfinite(w_lo).all() and np.isfinite(w_hi).all():  # then so is every value
        span = w_hi - w_lo
        flat = ~(span > 0.0)
        span[flat] = 1.0  # max = min: every value is the extreme, P = 1
        p_all = w_all - w_lo
        p_all /= span
        if flat.any():
            p_all = np.where(flat, 1.0, p_all)
    else:
        p_all = normalise(w_all, axis=-1)
        finite = np.isfinite(w_all)
        w_lo = np.where(finite, w_all, np.inf).min(axis=-1, keepdims=True)
        w_hi = np.where(finite, w_all, -np.inf).max(axis=-1, keepdims=True)
    p_c, p_now = p_all[..., :-1], p_all[..., -1]
    w_c = np.ascontiguousarray(w_c)  # reported; the (k, n, c) copy callers had before

    eligible: BoolArray = p_c > params.p_best_min
    eligible &= feasible
    masked = np.where(eligible, f_c, -np.inf).reshape(k * n, c)
    best = np.argmax(masked, axis=-1)  # (k n,)
    rows = np.arange(k * n)
    has_best = eligible.reshape(k * n, c)[rows, best]
    nan = np.where(has_best, 0.0, np.nan)  # NaN where no candidate qualifies
    best_f = (masked[rows, best] + nan).reshape(k, n)
    best_p = (p_c.reshape(k * n, c)[rows, best] + nan).reshape(k, n)
    k_of = rows // n
    best_xy = np.empty((k, n, 2))
    np.add(cand_planes[0, k_of, best].reshape(k, n), nan.reshape(k, n), out=best_xy[..., 0])
    np.add(cand_planes[1, k_of, best].reshape(k, n), nan.reshape(k, n), out=best_xy[..., 1])
    best_index = np.where(has_best, best, -1).astype(np.float64).reshape(k, n)

    def out(a: Any) -> Any:
        return a[0] if single else a

    pseudo_xy = np.empty((*shape_kn, 2))
    pseudo_xy[..., 0], pseudo_xy[..., 1] = px, py
    return FleetScores(
        m=out(m), distance_m=out(distance_now),
        Ta=out(now.Ta), Tr=out(now.Tr), Tv=out(now.Tv), Tsd=out(now.Tsd), S=out(now.S),
        threat=out(threat_now.S),
        T=out(np.full(shape_kn, relative_T)),
        W=out(w_now), P=out(p_now), F=out(f_now), defense=out(defense_now),
        pseudo_xy=out(pseudo_xy),
        best_xy=out(best_xy), best_P=out(best_p), best_F=out(best_f),
        best_index=out(best_index), W_lo=out(w_lo[..., 0]), W_hi=out(w_hi[..., 0]),
        candidate_xy=out(np.moveaxis(cand_planes, 0, -1)), candidate_W=out(w_c),
        candidate_P=out(p_c), candidate_F=out(f_c), candidate_feasible=out(feasible),
    )


# -- one target, a small fleet: the planner's cycle -------------------------------------------

#: Up to this many UAVs :func:`score_cycle` works on Python floats per UAV (numpy's per-call
#: cost is most of a small fleet's cycle); larger fleets go to :func:`score_fleet`.
SMALL_FLEET = 16
_TWO_PI = 2.0 * math.pi
_TAIL = float(DISTANCE_TAIL)


def _speed_f(v: float) -> float:
    if v <= 0.6:
        return 1.0 - 0.1 * v
    if v < 1.5:
        return 0.94 * math.exp((0.6 - v) / 0.4)
    return math.exp(1.5 - v) * 0.1


def _range_f(d: float, rm: float, rr: float) -> float:
    if d < rm:
        return 1.0 - 0.05 * d / rm
    if d > rr:
        return 0.5 * math.exp(-(d - rr) / rr)
    return 0.95 - 0.45 * (d - rm) / (rr - rm)


def _distance_f(d: float, rm: float, rr: float, h: float) -> float:
    rmh = min(max(rm * ((h + HEIGHT_SCALE_M) / HEIGHT_SCALE_M), 0.0), rr)
    if d < rmh:
        return 1.0
    if not d < rr:
        return _TAIL * math.exp(-(d - rr) / rr)
    return 0.5 * math.exp(-(d - rmh) / (rr - rmh))


def _cycle_rows(g: _Grid, params: ScoringParams, heights: tuple[float, ...],
                target_alt_m: float) -> _CycleRows:
    key = (heights, target_alt_m)
    rows = g.cycle_rows.get(key)
    if rows is None:
        ours_w, enemy_w = params.situation_weights, params.enemy_situation_weights
        tsd = _distance_term(g, params.ours_missile_range_m, params.ours_radar_range_m,
                             np.array(heights), ours_w[3])
        w_rows = params.b2 * (g.ours_geometric + tsd.reshape(-1, g.range_m.size))
        x_row = g.enemy_geometric + _distance_term(
            g, params.enemy_missile_range_m, params.enemy_radar_range_m,
            np.array([target_alt_m]), enemy_w[3]).reshape(-1)
        f_rows = params.eta1 * w_rows - params.eta3 * x_row
        along, across = g.range_m * g.cos_b, g.range_m * g.sin_b
        order = np.argsort(w_rows[0], kind="stable")
        extra = (order, w_rows[0][order], f_rows[0][order], along[order], across[order])
        for a in (w_rows, f_rows, along, across, *extra):
            a.flags.writeable = False
        rows = _CycleRows(w_rows, f_rows, w_rows.min(-1).tolist(), w_rows.max(-1).tolist(),
                          along, across, float(along.min()), *extra)
        if len(g.cycle_rows) >= 64:
            g.cycle_rows.clear()
        g.cycle_rows[key] = rows
    return rows


def _best_candidates(pr: ScoringParams, n: int, col: FloatArray, along: FloatArray,
                     across: FloatArray, w_rows: FloatArray, f_rows: FloatArray,
                     simple_reach: bool, separated: bool, tv: float,
                     grid_index: IntArray | None) -> tuple[list[int], list[float]]:
    """:func:`score_cycle`'s best candidate per UAV among the columns given (candidates in
    the target's frame, their W rows without the speed term and F rows without the per-UAV
    constant; ``grid_index``: their indices in the grid, None: the whole grid; ``col``
    (6, n, 1): per UAV its x and y in the target's frame, a / V_T^2, the W threshold, a and
    -1 / 2a of the reach test): its grid index (the first of equal F) and ``F - cf`` there
    (-inf: none)."""
    dx_c = np.subtract(along, col[0])  # candidate - UAV, (n, c)
    dy_c = np.subtract(across, col[1])
    sq = np.multiply(dx_c, dx_c)
    np.multiply(dy_c, dy_c, out=dy_c)
    sq += dy_c
    if simple_reach:
        lead = np.minimum(dx_c, 0.0, out=dy_c)
        np.multiply(lead, lead, out=lead)
        feasible: BoolArray = lead >= np.multiply(sq, col[2], out=dx_c)
    else:  # reachable_within as _candidate_terms writes it
        # (col[5] is np.where(a > 0, -0.5 / a, 0), taken per UAV on floats: the same values)
        a_col, b = col[4], np.multiply(dx_c, 2.0 * tv, out=dx_c)
        vertex = np.minimum(np.maximum(b * col[5], 0.0), pr.horizon_s)
        if not (a_col > 0.0).all():
            vertex = np.where(a_col > 0.0, vertex, pr.horizon_s)
        feasible = (vertex * a_col + b) * vertex + sq <= 0.0
    safe = pr.safe_distance_m
    if n > 1 and not separated:
        close = sq < safe * safe
        feasible &= np.add.reduce(close, axis=0, dtype=np.int16) == close
    feasible &= w_rows > col[3]  # and P > p_best_min
    if n > 1:
        dp = pr.optimal_spacing_m
        gx = np.sqrt(sq, out=sq)
        gx -= dp
        np.square(gx, out=gx)
        # exp of a large negative number takes a slow underflow path; e^-700 is already 0.
        gx *= -1.0 / (pr.defense_spread_K * dp) ** 2
        np.maximum(gx, -700.0, out=gx)
        np.exp(gx, out=gx)
        defense = np.subtract(np.add.reduce(gx, axis=0), gx, out=gx)
        defense *= pr.eta2 / (n - 1)
        f_c = np.add(defense, f_rows, out=defense)
    else:
        f_c = np.array(np.broadcast_to(f_rows, (n, f_rows.shape[-1])))
    np.putmask(f_c, ~feasible, -np.inf)
    if grid_index is None:
        best = f_c.argmax(-1)  # the first of equal F in the grid's order
        return best.tolist(), f_c[np.arange(n), best].tolist()
    top = f_c.max(-1)
    # the first of equal F in the grid's order, as over the whole grid
    first = np.where(f_c == top[:, None], grid_index, grid_index.size + 2**31).min(-1)
    return first.tolist(), top.tolist()


def score_cycle(fleet: ArrayLike, target: ArrayLike, params: ScoringParams,
                v_max_mps: ArrayLike | None = None) -> CycleScores:
    """:func:`score_fleet`'s per-UAV values for one target (5,), without the candidate arrays.

    The same definitions; the values agree with :func:`score_fleet`'s to rounding (sums are
    taken in another order, ``math`` instead of numpy per UAV). The planner's cycle: a small
    fleet's indices where the UAVs are now and its pseudo points are computed on Python
    floats, the candidates with a few numpy passes over (n, c) that use what does not change
    from cycle to cycle (W is the same row per height plus a per-UAV speed term, so its
    extremes over the grid need no pass at all). Anything else (several targets, a large
    fleet, a zero speed, a non-finite value) is scored by :func:`score_fleet`.
    """
    uav = as_float(fleet).reshape(-1, 5)
    tgt = as_float(target)
    n = uav.shape[0]
    pr = params
    if (tgt.shape != (5,) or not 1 <= n <= SMALL_FLEET or pr.b2 < 0.0
            or not (pr.ours_radar_range_m > pr.ours_missile_range_m
                    and pr.enemy_radar_range_m > pr.enemy_missile_range_m)):
        return score_fleet(fleet, target, params, v_max_mps)
    rows_in: list[list[float]] = uav.tolist()
    tx, ty, tth, tv, talt = tgt.tolist()
    if v_max_mps is None:
        v_reach = [r[V] for r in rows_in]
    elif isinstance(v_max_mps, (float, int)):
        v_reach = [float(v_max_mps)] * n
    else:
        v_reach = np.broadcast_to(as_float(v_max_mps), (n,)).tolist()
    total = sum(map(sum, rows_in)) + tx + ty + tth + tv + talt + sum(v_reach)
    if (not math.isfinite(total) or not tv > 0.0
            or not all(r[V] > 0.0 for r in rows_in)):
        return score_fleet(fleet, target, params, v_max_mps)

    ow, ew = pr.situation_weights, pr.enemy_situation_weights
    orm, orr = pr.ours_missile_range_m, pr.ours_radar_range_m
    erm, err = pr.enemy_missile_range_m, pr.enemy_radar_range_m
    alpha = pr.enemy_radar_width_rad
    half = alpha / 2.0
    pseudo_turn = pr.sector_margin_beta * alpha / 2.0
    relative_t = float(_relative_T(pr.ours_capability_E, n, pr.enemy_capability_E, 1,
                                   pr.count_exponent_x))
    t_part = pr.b1 * relative_t
    two_pi = _TWO_PI
    # Per UAV: the indices both ways where it is now, the sector side and the pseudo point.
    cols: list[list[float]] = []
    for ux, uy, uth, uv, ualt in rows_in:
        dx, dy = tx - ux, ty - uy
        dist = math.hypot(dx, dy)
        los, back = math.atan2(dy, dx), math.atan2(-dy, -dx)
        ta = 1.0 - (abs(wrap_pi_float(uth - los)) + abs(wrap_pi_float(tth - los))) / two_pi
        ta_e = 1.0 - (abs(wrap_pi_float(tth - back)) + abs(wrap_pi_float(uth - back))) / two_pi
        tr, tr_e = _range_f(dist, orm, orr), _range_f(dist, erm, err)
        tvi, tv_e = _speed_f(tv / uv), _speed_f(uv / tv)
        tsd, tsd_e = _distance_f(dist, orm, orr, ualt), _distance_f(dist, erm, err, talt)
        s = ow[0] * ta + ow[1] * tr + ow[2] * tvi + ow[3] * tsd
        s_e = ew[0] * ta_e + ew[1] * tr_e + ew[2] * tv_e + ew[3] * tsd_e
        off = wrap_pi_float(back - tth)
        m = (1.0 if off > 0.0 else -1.0) if abs(off) < half else 0.0
        if m != 0.0:
            bearing = (tth + m * pseudo_turn) % two_pi
            if bearing >= two_pi:
                bearing = 0.0
            radius = err if dist > err else pr.pseudo_range_factor_K * dist
            px, py = tx + radius * math.cos(bearing), ty + radius * math.sin(bearing)
        elif abs(wrap_pi_float(uth - tth)) >= math.pi / 2.0:
            px, py = tx, ty
        else:
            standoff = dist - orm
            px, py = ux + standoff * math.cos(los), uy + standoff * math.sin(los)
        cols.append([m, dist, ta, tr, tvi, tsd, s, s_e, px, py, tv_e])

    # Defense_i where the UAVs are now (the sum over all, less its own term, as score_fleet).
    defense_now = [0.0] * n
    if n > 1:
        dp = pr.optimal_spacing_m
        scale = 1.0 / (pr.defense_spread_K * dp)
        g_self = math.exp(-min(((0.0 - dp) * scale) ** 2, 700.0))
        for i, (xi, yi) in enumerate((r[X], r[Y]) for r in rows_in):
            acc = 0.0
            for r in rows_in:
                ex, ey = r[X] - xi, r[Y] - yi
                acc += math.exp(-min(((math.sqrt(ex * ex + ey * ey) - dp) * scale) ** 2,
                                     700.0))
            defense_now[i] = (acc - g_self) * (1.0 / (n - 1))

    # The candidates, in the target's frame (target at the origin, heading 0; the indices
    # and the reach are invariant). W of UAV i at candidate c is w_rows[c] + cw_i, F is
    # f_rows[c] + cf_i + eta2 Defense_i[c]: the per-UAV constants do not move the argmax.
    g = _grid(pr)
    heights = tuple(r[ALT] for r in rows_in)
    if heights.count(heights[0]) == n:
        heights, row_of = heights[:1], [0] * n
    else:
        row_of = list(range(n))
    cr = _cycle_rows(g, pr, heights, talt)
    ct, st = math.cos(tth), math.sin(tth)
    tv2 = tv * tv
    per: list[list[float]] = []
    w_now, p_now, f_now, w_lo, w_hi, cf = [], [], [], [], [], []
    simple_reach = True  # the closed form of the reach test holds for every UAV
    separated = True  # no UAV is within the safe distance of any candidate
    r_lo, r_hi = float(g.range_m[0]), float(g.range_m[-1])
    safe = pr.safe_distance_m
    for i, c in enumerate(cols):
        rx, ry = rows_in[i][X] - tx, rows_in[i][Y] - ty
        ux_t, uy_t = rx * ct + ry * st, ry * ct - rx * st
        cw = pr.b2 * (ow[2] * c[4]) + t_part
        wn = t_part + pr.b2 * c[6]
        lo = min(cr.w_min[row_of[i]] + cw, wn)
        hi = max(cr.w_max[row_of[i]] + cw, wn)
        span = hi - lo
        w_now.append(wn)
        w_lo.append(lo)
        w_hi.append(hi)
        if span > 0.0:
            p_now.append((wn - lo) / span)
            # P > p_best_min <=> W - W_lo > p_best_min span
            thr = lo + pr.p_best_min * span - cw
        else:  # max = min: every value is the extreme, P = 1
            p_now.append(1.0)
            thr = -math.inf if pr.p_best_min < 1.0 else math.inf
        f_now.append(pr.eta1 * wn + pr.eta2 * defense_now[i] - pr.eta3 * c[7])
        cf.append(pr.eta1 * cw - pr.eta3 * (ew[2] * c[10]))
        a = tv2 - v_reach[i] * v_reach[i]
        # reachable_within: a t^2 + b t + |delta|^2 <= 0 for some t in [0, horizon], here
        # b = 2 V_T (candidate - UAV)_x; with a > 0 and the vertex -b / 2a within the
        # horizon for every candidate: min(delta_x, 0)^2 V_T^2 >= a |delta|^2.
        if not (a > 0.0 and tv * (ux_t - cr.along_min) < a * pr.horizon_s):
            simple_reach = False
        if r_lo - safe <= c[1] <= r_hi + safe:
            separated = False
        # the vertex factor of the reach test, -1 / 2a (0 when a <= 0: no vertex)
        per.append([ux_t, uy_t, a / tv2 if a > 0.0 else 0.0, thr, a,
                    -0.5 / a if a > 0.0 else 0.0])
    col = np.array(per).T[:, :, None]  # (6, n, 1)
    # Only candidates with P > p_best_min can be the best: with one W row for the fleet,
    # those of W above the lowest threshold are a tail of the row sorted by W (kept), so
    # the passes below run on that tail alone (in the usual scene, a quarter of the grid).
    if cr.w_rows.shape[0] == 1:
        start = int(np.searchsorted(cr.w_sorted, min(q[3] for q in per), side="right"))
        keep: slice | None = slice(start, None)
        along, across = cr.along_sorted[keep], cr.across_sorted[keep]
        w_rows, f_rows = cr.w_sorted[keep], cr.f_sorted[keep]
    else:
        keep = None
        along, across, w_rows, f_rows = cr.along_m, cr.across_m, cr.w_rows, cr.f_rows
    if along.shape[-1] == 0:  # no candidate is P-eligible
        best_l, best_f, w_b = [-1] * n, [-math.inf] * n, [math.nan] * n
    else:
        best_l, best_f = _best_candidates(pr, n, col, along, across, w_rows, f_rows,
                                          simple_reach, separated, tv,
                                          None if keep is None else cr.order[keep])
        w_b = cr.w_rows[row_of, best_l].tolist()
    has = [math.isfinite(f) for f in best_f]
    gx_b, gy_b = cr.along_m[best_l].tolist(), cr.across_m[best_l].tolist()
    nan = math.nan
    for i, c in enumerate(cols):
        if has[i]:
            j = best_l[i]
            span = w_hi[i] - w_lo[i]
            wb = w_b[i] + (pr.b2 * (ow[2] * c[4]) + t_part)
            c += [relative_t, w_now[i], p_now[i], f_now[i], defense_now[i],
                  (wb - w_lo[i]) / span if span > 0.0 else 1.0, best_f[i] + cf[i], float(j),
                  w_lo[i], w_hi[i], tx + gx_b[i] * ct - gy_b[i] * st,
                  ty + gx_b[i] * st + gy_b[i] * ct]
        else:
            c += [relative_t, w_now[i], p_now[i], f_now[i], defense_now[i], nan, nan, -1.0,
                  w_lo[i], w_hi[i], nan, nan]
    table = np.array(cols).T.copy()  # (23, n): one row per value
    xy = np.empty((2, n, 2))
    xy[0] = table[8:10].T
    xy[1] = table[21:23].T
    # CycleScores(m, distance_m, Ta, Tr, Tv, Tsd, S, threat, T, W, P, F, defense, pseudo_xy,
    # best_xy, best_P, best_F, best_index, W_lo, W_hi), positionally
    return _new_cycle_scores(*table[:8], *table[11:16], xy[0], xy[1], *table[16:21])
