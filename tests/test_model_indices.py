"""Situation (advantage) indices (model-spec 2)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from strategies import PROPERTY, heights, move_state, rigid_motions, states

from gcs_occupy.model import (
    angle_advantage,
    aspect_angles,
    distance_advantage,
    effective_missile_range,
    height_coefficient,
    range_advantage,
    situation_from_geometry,
    situation_index,
    situation_pair,
    situation_pair_at_target,
    speed_advantage,
)

PI = math.pi
E = math.e
RM, RR = 3000.0, 6000.0  # our missile and radar ranges in the paper mission

# Non-negative weights summing to 1 (the AHP guarantees this).
weights4 = st.lists(st.floats(min_value=0.0, max_value=1.0), min_size=4, max_size=4).filter(
    lambda w: sum(w) > 1e-3
).map(lambda w: tuple(x / sum(w) for x in w))


@st.composite
def range_pairs(draw: st.DrawFn) -> tuple[float, float]:
    """(r_m, r_r) with the radar outranging the missile, as every airframe does."""
    rm = draw(st.floats(min_value=100.0, max_value=50_000.0))
    rr = rm * draw(st.floats(min_value=1.01, max_value=10.0))
    return rm, rr


distances = st.floats(min_value=0.0, max_value=500_000.0)
ratios = st.floats(min_value=0.0, max_value=10.0)


# --- aspect and angle advantage -----------------------------------------------------------


def test_aspect_angles_values() -> None:
    # Chasing a defender that flies straight away: q = phi = 0, Ta = 1.
    q, phi = aspect_angles([0.0, 0.0, 0.0], [1000.0, 0.0, 0.0])
    assert (float(q), float(phi)) == (0.0, 0.0)
    # Head-on: phi = |wrap_pi(pi - 0)| = pi.
    q, phi = aspect_angles([0.0, 0.0, 0.0], [1000.0, 0.0, PI])
    assert (float(q), float(phi)) == pytest.approx((0.0, PI))
    # Attacker heading north, defender north-east heading -45 deg: xi = 45 deg,
    # q = |90 - 45| = 45 deg, phi = |-45 - 45| = 90 deg.
    q, phi = aspect_angles([0.0, 0.0, PI / 2], [1000.0, 1000.0, -PI / 4])
    assert (float(q), float(phi)) == pytest.approx((PI / 4, PI / 2))


@pytest.mark.parametrize(
    ("q", "phi", "expected"),
    [
        (0.0, 0.0, 1.0),
        (PI, PI, 0.0),  # 1 - 2 pi / 2 pi
        (PI / 2, 0.0, 0.75),  # 1 - (pi/2) / (2 pi)
        (PI / 4, PI / 2, 0.625),  # 1 - (3 pi/4) / (2 pi) = 1 - 3/8
        (-PI / 4, -PI / 2, 0.625),  # |q| and |phi|
    ],
)
def test_angle_advantage_values(q: float, phi: float, expected: float) -> None:
    assert float(angle_advantage(q, phi)) == pytest.approx(expected, abs=1e-15)


# --- speed advantage ----------------------------------------------------------------------

SPEED_LEFT_OF_1_5 = 0.94 * math.exp((0.6 - 1.5) / 0.4)  # 0.94 e^-2.25 = 0.0990753


@pytest.mark.parametrize(
    ("v", "expected"),
    [
        (0.0, 1.0),
        (0.3, 0.97),  # -0.1 * 0.3 + 1
        (0.6, 0.94),  # first piece at its closed end: -0.06 + 1
        (1.0, 0.94 * math.exp(-1.0)),  # 0.94 exp((0.6 - 1)/0.4) = 0.345807
        (1.5, 0.1),  # third piece at its closed end: 0.1 exp(0)
        (2.5, 0.1 * math.exp(-1.0)),  # 0.0367879
    ],
)
def test_speed_advantage_values(v: float, expected: float) -> None:
    assert float(speed_advantage(v)) == pytest.approx(expected, rel=1e-12)


def test_speed_advantage_boundaries() -> None:
    # Continuous at 0.6: both pieces give 0.94.
    eps = 1e-9
    assert float(speed_advantage(0.6 - eps)) == pytest.approx(0.94, abs=1e-8)
    assert float(speed_advantage(0.6 + eps)) == pytest.approx(0.94, abs=1e-8)
    # Only within 1 % at 1.5: 0.94 e^-2.25 = 0.0990753 just below, 0.1 at 1.5. The curve
    # rises there by 0.1 - 0.0990753 = 0.000925: less than 0.001 and less than 1 %.
    below = float(speed_advantage(1.5 - eps))
    at = float(speed_advantage(1.5))
    assert below == pytest.approx(SPEED_LEFT_OF_1_5, abs=1e-8)
    assert at == 0.1
    assert 0.0 < at - below < 0.001
    assert (at - below) / at < 0.01


@PROPERTY
@given(ratios, ratios)
def test_speed_advantage_non_increasing_except_the_1_5_step(v1: float, v2: float) -> None:
    lo, hi = min(v1, v2), max(v1, v2)
    f_lo, f_hi = float(speed_advantage(lo)), float(speed_advantage(hi))
    assert 0.0 <= f_hi <= 1.0 and 0.0 <= f_lo <= 1.0
    # Across 1.5 it may rise by at most 0.1 - 0.94 e^-2.25 = 0.000925 (spec: "within 1 %").
    allowance = (0.1 - SPEED_LEFT_OF_1_5) if lo < 1.5 <= hi else 0.0
    assert f_hi <= f_lo + allowance + 1e-15


@PROPERTY
@given(st.floats(min_value=0.0, max_value=10.0), st.floats(min_value=0.0, max_value=1e-3))
def test_speed_advantage_continuous_except_at_1_5(v: float, h: float) -> None:
    assume(not (v < 1.5 <= v + h))
    # Steepest slope: 0.94 / 0.4 = 2.35 just above 0.6.
    assert abs(float(speed_advantage(v + h)) - float(speed_advantage(v))) <= 2.35 * h + 1e-12


# --- range advantage ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("d", "expected"),
    [
        (0.0, 1.0),
        (1500.0, 0.975),  # 1 - 0.05 * 1500/3000
        (3000.0, 0.95),  # middle piece at r_m: 0.95 - 0
        (4500.0, 0.725),  # 0.95 - 0.45 * 1500/3000
        (6000.0, 0.5),  # middle piece at r_r: 0.95 - 0.45
        (12_000.0, 0.5 * math.exp(-1.0)),  # 0.5 exp(-(12000 - 6000)/6000) = 0.18394
    ],
)
def test_range_advantage_values(d: float, expected: float) -> None:
    assert float(range_advantage(d, RM, RR)) == pytest.approx(expected, rel=1e-12)


def test_range_advantage_continuous_at_both_joints() -> None:
    eps = 1e-6
    # At r_m: 1 - 0.05 = 0.95 from the left, 0.95 from the right.
    assert float(range_advantage(RM - eps, RM, RR)) == pytest.approx(0.95, abs=1e-8)
    # At r_r: 0.95 - 0.45 = 0.5 from the left, 0.5 exp(0) from the right.
    assert float(range_advantage(RR + eps, RM, RR)) == pytest.approx(0.5, abs=1e-8)


@PROPERTY
@given(range_pairs(), distances, distances)
def test_range_advantage_in_unit_interval_and_non_increasing(
    ranges: tuple[float, float], d1: float, d2: float
) -> None:
    rm, rr = ranges
    lo, hi = min(d1, d2), max(d1, d2)
    f_lo, f_hi = float(range_advantage(lo, rm, rr)), float(range_advantage(hi, rm, rr))
    assert 0.0 <= f_hi <= f_lo <= 1.0


@PROPERTY
@given(range_pairs(), st.floats(min_value=0.0, max_value=1.0), st.floats(0.0, 1.0))
def test_range_advantage_continuous(
    ranges: tuple[float, float], frac: float, h_frac: float
) -> None:
    # Lipschitz with the steepest piece's slope: max(0.05/r_m, 0.45/(r_r - r_m), 0.5/r_r).
    rm, rr = ranges
    d = frac * 2 * rr
    h = h_frac * 1e-3 * rm
    slope = max(0.05 / rm, 0.45 / (rr - rm), 0.5 / rr)
    jump = abs(float(range_advantage(d + h, rm, rr)) - float(range_advantage(d, rm, rr)))
    assert jump <= slope * h * (1 + 1e-9) + 1e-12


# --- height coefficient and distance advantage --------------------------------------------


@pytest.mark.parametrize(
    ("h", "expected"), [(0.0, 1.0), (6500.0, 2.0), (1000.0, 7500 / 6500), (-6500.0, 0.0)]
)
def test_height_coefficient_values(h: float, expected: float) -> None:
    assert float(height_coefficient(h)) == pytest.approx(expected, rel=1e-15, abs=1e-15)


def test_effective_missile_range_values() -> None:
    # r_mh = min(r_m (H + 6500)/6500, r_r): 3000 * 7500/6500 = 3461.538 at 1000 m.
    assert float(effective_missile_range(RM, RR, 1000.0)) == pytest.approx(3461.5384615)
    assert float(effective_missile_range(RM, RR, 20_000.0)) == RR  # capped at the radar
    assert float(effective_missile_range(RM, RR, -10_000.0)) == 0.0  # never negative


RMH_1000 = 3000 * 7500 / 6500  # 3461.538 m: the effective missile range at 1000 m


@pytest.mark.parametrize(
    ("d", "expected"),
    [
        (0.0, 1.0),
        (3000.0, 1.0),  # inside r_mh
        (RMH_1000, 0.5),  # at r_mh: 0.5 exp(0), the by-design jump from 1
        ((RMH_1000 + RR) / 2, 0.5 * math.exp(-0.5)),  # half-way: 0.303265
        (RR, 0.5 / E),  # at r_r: tail 0.5 e^-1 exp(0) = 0.18394
        (2 * RR, 0.5 / E**2),  # 0.5 e^-1 exp(-(12000 - 6000)/6000) = 0.067668
    ],
)
def test_distance_advantage_values(d: float, expected: float) -> None:
    assert float(distance_advantage(d, RM, RR, 1000.0)) == pytest.approx(expected, rel=1e-12)


def test_distance_advantage_joints() -> None:
    eps = 1e-6
    # Jumps from 1 to 0.5 at the effective missile range, by design.
    assert float(distance_advantage(RMH_1000 - eps, RM, RR, 1000.0)) == 1.0
    assert float(distance_advantage(RMH_1000 + eps, RM, RR, 1000.0)) == pytest.approx(0.5, abs=1e-6)
    # Continuous at r_r: 0.5 exp(-1) from the left = 0.5 e^-1 from the right.
    left = float(distance_advantage(RR - eps, RM, RR, 1000.0))
    right = float(distance_advantage(RR + eps, RM, RR, 1000.0))
    assert left == pytest.approx(0.5 / E, abs=1e-8)
    assert right == pytest.approx(0.5 / E, abs=1e-8)
    # High enough that r_mh reaches r_r: 1 right up to r_r, then the tail.
    assert float(distance_advantage(RR - eps, RM, RR, 6500.0)) == 1.0
    assert float(distance_advantage(RR, RM, RR, 6500.0)) == pytest.approx(0.5 / E)


@PROPERTY
@given(range_pairs(), heights, distances, distances)
def test_distance_advantage_in_unit_interval_and_non_increasing(
    ranges: tuple[float, float], h: float, d1: float, d2: float
) -> None:
    rm, rr = ranges
    lo, hi = min(d1, d2), max(d1, d2)
    f_lo, f_hi = (float(distance_advantage(d, rm, rr, h)) for d in (lo, hi))
    assert 0.0 <= f_hi <= f_lo <= 1.0


@PROPERTY
@given(range_pairs(), heights, st.floats(0.0, 1.0), st.floats(0.0, 1.0))
def test_distance_advantage_continuous_away_from_r_mh(
    ranges: tuple[float, float], h: float, frac: float, h_frac: float
) -> None:
    rm, rr = ranges
    rmh = float(effective_missile_range(rm, rr, h))
    assume(rmh < rr * (1 - 1e-6))
    d = frac * 2 * rr
    step = h_frac * 1e-3 * rm
    assume(not (d < rmh <= d + step))  # the one designed jump
    slope = max(0.5 / (rr - rmh), 0.5 / E / rr)
    jump = abs(
        float(distance_advantage(d + step, rm, rr, h)) - float(distance_advantage(d, rm, rr, h))
    )
    assert jump <= slope * step * (1 + 1e-9) + 1e-12


# --- situation index ----------------------------------------------------------------------


def test_situation_index_values() -> None:
    # Attacker chasing at 2 km, same speed, at 1000 m: q = phi = 0 -> Ta = 1;
    # Tr = 1 - 0.05 * 2000/3000 = 0.966667; v = 1 -> Tv = 0.94 e^-1 = 0.345807;
    # Tsd = 1 (2000 < r_mh = 3461.5).
    # S = 0.4 * 1 + 0.3 * 0.966667 + 0.2 * 0.345807 + 0.1 * 1 = 0.859161.
    s = situation_index([0.0, 0.0, 0.0, 450.0], [2000.0, 0.0, 0.0, 450.0], RM, RR,
                        (0.4, 0.3, 0.2, 0.1), 1000.0)
    assert float(s.Ta) == 1.0
    assert float(s.Tr) == pytest.approx(1 - 0.05 * 2000 / 3000)
    assert float(s.Tv) == pytest.approx(0.94 / E)
    assert float(s.Tsd) == 1.0
    assert float(s.S) == pytest.approx(0.4 + 0.3 * (1 - 0.1 / 3) + 0.2 * 0.94 / E + 0.1)
    assert float(s.S) == pytest.approx(0.859161, abs=1e-6)


def _safe_from_joints(a: np.ndarray, d: np.ndarray, rm: float, rr: float, h: float) -> bool:
    """False when the geometry sits on a piecewise joint, where a rounding step could jump."""
    dist = math.dist(a[:2], d[:2])
    rmh = float(effective_missile_range(rm, rr, h))
    return abs(dist - rmh) > 1e-6 * max(rmh, 1.0) and dist > 1.0


@PROPERTY
@given(states(), states(), range_pairs(), heights, weights4)
def test_situation_index_in_unit_interval(
    a: np.ndarray, d: np.ndarray, ranges: tuple[float, float], h: float, w: tuple[float, ...]
) -> None:
    s = situation_index(a, d, *ranges, w, h)
    for value in (s.Ta, s.Tr, s.Tv, s.Tsd, s.S):
        assert 0.0 <= float(value) <= 1.0 + 1e-12


@PROPERTY
@given(states(), states(), range_pairs(), heights, weights4, rigid_motions())
def test_situation_index_invariant_under_rigid_motion(
    a: np.ndarray, d: np.ndarray, ranges: tuple[float, float], h: float,
    w: tuple[float, ...], motion: tuple[float, float, float],
) -> None:
    assume(_safe_from_joints(a, d, *ranges, h))
    s0 = situation_index(a, d, *ranges, w, h)
    s1 = situation_index(move_state(a, motion), move_state(d, motion), *ranges, w, h)
    for name in ("Ta", "Tr", "Tv", "Tsd", "S"):
        assert float(getattr(s1, name)) == pytest.approx(float(getattr(s0, name)), abs=1e-7)
    q0, p0 = aspect_angles(a, d)
    q1, p1 = aspect_angles(move_state(a, motion), move_state(d, motion))
    # |wrap_pi| is continuous, so q and phi move only by rounding.
    assert float(q1) == pytest.approx(float(q0), abs=1e-7)
    assert float(p1) == pytest.approx(float(p0), abs=1e-7)


@PROPERTY
@given(st.lists(st.tuples(states(), states(), heights), min_size=1, max_size=8), weights4)
def test_indices_vectorised_match_scalar(
    rows: list[tuple[np.ndarray, np.ndarray, float]], w: tuple[float, ...]
) -> None:
    a = np.array([r[0] for r in rows])
    d = np.array([r[1] for r in rows])
    h = np.array([r[2] for r in rows])
    vec = situation_index(a, d, RM, RR, w, h)
    dist = np.hypot(d[:, 0] - a[:, 0], d[:, 1] - a[:, 1])
    v_ratio = d[:, 3] / a[:, 3]
    q, phi = aspect_angles(a, d)
    elementwise = {
        "Tv": speed_advantage(v_ratio),
        "Tr": range_advantage(dist, RM, RR),
        "Tsd": distance_advantage(dist, RM, RR, h),
        "Ta": angle_advantage(q, phi),
    }
    for i, (ai, di, hi) in enumerate(rows):
        one = situation_index(ai, di, RM, RR, w, hi)
        for name in ("Ta", "Tr", "Tv", "Tsd", "S"):
            assert getattr(vec, name)[i] == float(getattr(one, name))
        assert elementwise["Tv"][i] == float(speed_advantage(v_ratio[i]))
        assert elementwise["Tr"][i] == float(range_advantage(dist[i], RM, RR))
        assert elementwise["Tsd"][i] == float(distance_advantage(dist[i], RM, RR, hi))
        assert elementwise["Ta"][i] == float(angle_advantage(q[i], phi[i]))
        assert float(height_coefficient(hi)) == height_coefficient(h)[i]


def test_situation_index_broadcasts_fleet_against_targets() -> None:
    # (1, n, 4) UAVs against (k, 1, 4) targets -> (k, n) indices.
    uavs = np.array(
        [[[0.0, 0.0, 0.0, 450.0], [0.0, 5000.0, 0.0, 450.0], [7000.0, 0.0, 1.0, 450.0]]]
    )
    tgts = np.array([[[50_000.0, 50_000.0, 3.9, 530.0]], [[10_000.0, 0.0, PI, 530.0]]])
    s = situation_index(uavs, tgts, RM, RR, (0.25, 0.25, 0.25, 0.25), 1000.0)
    assert s.S.shape == (2, 3)
    assert s.Ta.shape == s.Tr.shape == s.Tv.shape == s.Tsd.shape == (2, 3)
    one = situation_index(uavs[0, 1], tgts[1, 0], RM, RR, (0.25, 0.25, 0.25, 0.25), 1000.0)
    assert s.S[1, 1] == pytest.approx(float(one.S), rel=1e-15)


@PROPERTY
@given(states(), states(), range_pairs(), heights, weights4)
def test_situation_from_geometry_matches_situation_index(
    a: np.ndarray, d: np.ndarray, ranges: tuple[float, float], h: float, w: tuple[float, ...]
) -> None:
    q, phi = aspect_angles(a, d)
    dist = math.dist(a[:2], d[:2])
    g = situation_from_geometry(dist, q, phi, d[3] / a[3], *ranges, w, h)
    s = situation_index(a, d, *ranges, w, h)
    for name in ("Ta", "Tr", "Tv", "Tsd", "S"):
        assert float(getattr(g, name)) == pytest.approx(float(getattr(s, name)), abs=1e-12)


@PROPERTY
@given(st.lists(st.tuples(states(), heights), min_size=1, max_size=6), states(), heights,
       range_pairs(), range_pairs(), weights4, weights4)
def test_situation_pair_is_two_situation_index_calls(
    rows: list[tuple[np.ndarray, float]], d: np.ndarray, hd: float,
    ranges: tuple[float, float], defender_ranges: tuple[float, float],
    w: tuple[float, ...], wd: tuple[float, ...],
) -> None:
    # Fleet rows (n, 4) against one defender (4,): both directions in one pass, the same
    # numbers as the two calls, bit for bit (the planner's decisions rest on them).
    a = np.array([r[0] for r in rows])
    h = np.array([r[1] for r in rows])
    ours, theirs = situation_pair(a, d, ranges, defender_ranges, w, wd, h, hd)
    want_ours = situation_index(a, d, *ranges, w, h)
    want_theirs = situation_index(d, a, *defender_ranges, wd, hd)
    for got, want in ((ours, want_ours), (theirs, want_theirs)):
        for name in ("Ta", "Tr", "Tv", "Tsd", "S"):
            assert np.array_equal(getattr(got, name), getattr(want, name)), name
            assert getattr(got, name).shape == (len(rows),)


@pytest.mark.parametrize("target_v", [530.0, 400.0, 0.0])
def test_situation_pair_at_target_is_situation_pair_bit_for_bit(target_v: float) -> None:
    rng = np.random.default_rng(int(target_v))
    ranges, target_ranges = (3000.0, 6000.0), (4000.0, 8000.0)
    w, wt = (0.3, 0.2, 0.1, 0.4), (0.25, 0.25, 0.25, 0.25)
    for n in (1, 2, 7, 60, 131):
        x, y = rng.uniform(-12_000, 12_000, n), rng.uniform(-12_000, 12_000, n)
        y[: n // 3] = 0.0  # on the target's axis, either side
        x[0] = y[0] = 0.0  # on top of the target
        psi = rng.uniform(-math.pi, math.pi, n)
        att = np.column_stack([x, y, psi, np.full(n, 500.0)])
        with np.errstate(divide="ignore", invalid="ignore"):
            ours, theirs = situation_pair(att, np.array([0.0, 0.0, 0.0, target_v]), ranges,
                                          target_ranges, w, wt)
            s, threat = situation_pair_at_target(x, y, psi, 500.0, target_v, ranges,
                                                 target_ranges, w, wt)
        assert np.array_equal(s, ours.S, equal_nan=True)
        assert np.array_equal(threat, theirs.S, equal_nan=True)
