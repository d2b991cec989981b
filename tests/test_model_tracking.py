"""Pseudo-point tracking, guidance and the vehicle model (model-spec 1, 4 and 5.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from strategies import PROPERTY, angle_diff, move_state, move_xy, rigid_motions, speeds, states

from gcs_occupy.model import (
    GRAVITY_MPS2,
    max_turn_rate,
    pseudo_point,
    radar_sector,
    reachable_within,
    relative_motion,
    time_to_reach,
    unicycle_step,
    vsg_turn_rate,
    wrap_pi,
)

PI = math.pi
DEG = PI / 180.0
ALPHA = 120 * DEG  # the paper mission's enemy radar width


# --- radar_sector (spec 1.1) -------------------------------------------------------------


@pytest.mark.parametrize(
    ("uav_xy", "target_theta", "expected"),
    [
        ((10_000.0, 10_000.0), 0.0, 1.0),  # off = +45 deg < 60: left of the axis
        ((10_000.0, -10_000.0), 0.0, -1.0),  # off = -45 deg: right of the axis
        ((10_000.0, 0.0), 0.0, -1.0),  # on the axis, off = 0 <= 0: counted as right
        ((-10_000.0, 0.0), 0.0, 0.0),  # behind: off = -pi
        ((0.0, -10_000.0), 0.0, 0.0),  # abeam: |off| = 90 deg > 60
        ((0.0, 10_000.0), PI / 2, -1.0),  # target heading north, UAV dead ahead
        ((-10_000.0, 10_000.0), PI / 2, 1.0),  # off = 135 - 90 = +45 deg
        ((10_000.0, 10_000.0), PI / 2, -1.0),  # off = 45 - 90 = -45 deg
        # Heading 315 deg: off must be wrapped. UAV due south: wrap_pi(-90 - 315) = -45 deg,
        # right (-1); UAV due east: wrap_pi(0 - 315) = +45 deg, left (+1).
        ((0.0, -10_000.0), 7 * PI / 4, -1.0),
        ((10_000.0, 0.0), 7 * PI / 4, 1.0),
    ],
)
def test_radar_sector_values(
    uav_xy: tuple[float, float], target_theta: float, expected: float
) -> None:
    assert float(radar_sector(uav_xy, (0.0, 0.0), target_theta, ALPHA)) == expected


@pytest.mark.parametrize(
    ("bearing_deg", "expected"),
    [(59.9, 1.0), (60.1, 0.0), (-59.9, -1.0), (-60.1, 0.0), (0.1, 1.0), (-0.1, -1.0)],
)
def test_radar_sector_edges(bearing_deg: float, expected: float) -> None:
    # |off| < alpha/2 = 60 deg is inside (strictly); the sign of off picks the side.
    target = (2000.0, -3000.0)
    theta_t = 200 * DEG
    b = theta_t + bearing_deg * DEG
    uav = (target[0] + 5000 * math.cos(b), target[1] + 5000 * math.sin(b))
    assert float(radar_sector(uav, target, theta_t, ALPHA)) == expected


def _sector_off(uav_xy: np.ndarray, target: np.ndarray) -> float:
    lam = math.atan2(uav_xy[1] - target[1], uav_xy[0] - target[0])
    return float(angle_diff(lam, target[2]))


@PROPERTY
@given(states(), states(), st.floats(min_value=0.1, max_value=6.0), rigid_motions())
def test_radar_sector_invariant_under_rigid_motion(
    uav: np.ndarray, target: np.ndarray, alpha: float, motion: tuple[float, float, float]
) -> None:
    assume(math.dist(uav[:2], target[:2]) > 1.0)
    off = _sector_off(uav[:2], target)
    # Stay away from the two places m is discontinuous: the sector edge and the axis.
    assume(abs(abs(off) - alpha / 2) > 1e-6 and abs(off) > 1e-6)
    m0 = radar_sector(uav[:2], target[:2], target[2], alpha)
    u2, t2 = move_state(uav, motion), move_state(target, motion)
    assert float(radar_sector(u2[:2], t2[:2], t2[2], alpha)) == float(m0)


@PROPERTY
@given(st.lists(st.tuples(states(), states()), min_size=1, max_size=8))
def test_radar_sector_vectorised_matches_scalar(pairs: list[tuple[np.ndarray, np.ndarray]]) -> None:
    u = np.array([p[0] for p in pairs])
    t = np.array([p[1] for p in pairs])
    vec = radar_sector(u[:, :2], t[:, :2], t[:, 2], ALPHA)
    one = [float(radar_sector(p[0][:2], p[1][:2], p[1][2], ALPHA)) for p in pairs]
    assert np.array_equal(vec, one)


# --- relative_motion (spec 1.2) ----------------------------------------------------------


def test_relative_motion_values() -> None:
    # UAV at the origin heading east at 100 m/s; target at (3000, 4000) heading west at 200.
    # D = hypot(3000, 4000) = 5000; xi = atan2(4000, 3000): cos xi = 0.6, sin xi = 0.8.
    # D_dot = 200 cos(xi - pi) - 100 cos(xi) = -200*0.6 - 100*0.6 = -180.
    # omega = [100 sin(xi) - 200 sin(xi - pi)] / 5000 = (80 + 160) / 5000 = 0.048.
    d, xi, d_dot, omega = relative_motion([0.0, 0.0, 0.0, 100.0], [3000.0, 4000.0, PI, 200.0])
    assert float(d) == pytest.approx(5000.0)
    assert float(xi) == pytest.approx(math.atan2(4000, 3000))
    assert float(d_dot) == pytest.approx(-180.0)
    assert float(omega) == pytest.approx(0.048)


def test_relative_motion_coincident_points_have_zero_rate() -> None:
    d, _, _, omega = relative_motion([5.0, 5.0, 0.0, 100.0], [5.0, 5.0, 1.0, 100.0])
    assert float(d) == 0.0
    assert float(omega) == 0.0


def _advance(state: np.ndarray, dt: float) -> np.ndarray:
    x, y, th, v = state
    return np.array([x + v * math.cos(th) * dt, y + v * math.sin(th) * dt, th, v])


@PROPERTY
@given(states(), states())
def test_relative_motion_rates_are_time_derivatives(uav: np.ndarray, target: np.ndarray) -> None:
    # D_dot and omega must be the derivatives of D and xi for straight-line motion:
    # compare with a central difference.
    d, _, d_dot, omega = relative_motion(uav, target)
    assume(float(d) > 1000.0)
    h = 1e-3
    d_p, xi_p, _, _ = relative_motion(_advance(uav, h), _advance(target, h))
    d_m, xi_m, _, _ = relative_motion(_advance(uav, -h), _advance(target, -h))
    assert float(d_dot) == pytest.approx((float(d_p) - float(d_m)) / (2 * h), abs=1e-3)
    lam_rate = float(angle_diff(xi_p, xi_m)) / (2 * h)
    assert float(omega) == pytest.approx(lam_rate, abs=1e-6)


@PROPERTY
@given(states(), states(), rigid_motions())
def test_relative_motion_invariant_under_rigid_motion(
    uav: np.ndarray, target: np.ndarray, motion: tuple[float, float, float]
) -> None:
    d, xi, d_dot, omega = relative_motion(uav, target)
    assume(float(d) > 1.0)
    d2, xi2, d_dot2, omega2 = relative_motion(move_state(uav, motion), move_state(target, motion))
    assert float(d2) == pytest.approx(float(d), rel=1e-9, abs=1e-6)
    assert float(angle_diff(xi2, xi + motion[0])) == pytest.approx(0.0, abs=1e-6)
    assert float(d_dot2) == pytest.approx(float(d_dot), abs=1e-6)
    # Relative as well, as for d: moving both by 32 km rounds their positions by ~7e-12 m,
    # which at 1.1 m apart and 423 m/s (omega ~ 200 rad/s) is ~1e-9 rad/s of omega.
    assert float(omega2) == pytest.approx(float(omega), rel=1e-9, abs=1e-9)


@PROPERTY
@given(st.lists(st.tuples(states(), states()), min_size=1, max_size=8))
def test_relative_motion_vectorised_matches_scalar(
    pairs: list[tuple[np.ndarray, np.ndarray]],
) -> None:
    u = np.array([p[0] for p in pairs])
    t = np.array([p[1] for p in pairs])
    vec = relative_motion(u, t)
    for i, (a, b) in enumerate(pairs):
        one = relative_motion(a, b)
        for k in range(4):
            assert vec[k][i] == float(one[k])


# --- pseudo_point (spec 1.3) -------------------------------------------------------------

D_RMAX, D_M = 8000.0, 3000.0


def test_pseudo_point_in_sector_beyond_radar_range() -> None:
    # Target at the origin heading east; UAV at (10000, 5000): off = atan(0.5) = 26.6 deg,
    # m = +1. theta' = 0 + 1.2 * 60 deg = 72 deg. D = 11180 > D_Rmax, so D' = 8000:
    # x' = 8000 cos 72 = 2472.136, y' = 8000 sin 72 = 7608.452.
    x, y, m = pseudo_point([10_000.0, 5000.0, 1.0, 400.0], [0.0, 0.0, 0.0, 500.0],
                           ALPHA, 1.2, 1.0, D_RMAX, D_M)
    assert float(m) == 1.0
    assert (float(x), float(y)) == pytest.approx((2472.136, 7608.452), abs=1e-3)


def test_pseudo_point_in_sector_inside_radar_range() -> None:
    # UAV at (3000, -4000): D = 5000 <= D_Rmax, off = -53.1 deg, m = -1.
    # theta' = wrap_2pi(0 - 1.2 * 60 deg) = 288 deg; D' = K D = 0.9 * 5000 = 4500:
    # x' = 4500 cos(-72) = 1390.576, y' = 4500 sin(-72) = -4279.754.
    x, y, m = pseudo_point([3000.0, -4000.0, 1.0, 400.0], [0.0, 0.0, 0.0, 500.0],
                           ALPHA, 1.2, 0.9, D_RMAX, D_M)
    assert float(m) == -1.0
    assert (float(x), float(y)) == pytest.approx((1390.576, -4279.754), abs=1e-3)


def test_pseudo_point_exactly_at_radar_range_uses_k_d() -> None:
    # D > D_Rmax picks D_Rmax; D == D_Rmax is the K D branch: with K = 0.5, D' = 4000.
    x, y, m = pseudo_point([8000.0, 0.0, PI, 400.0], [0.0, 0.0, 0.0, 500.0],
                           ALPHA, 1.5, 0.5, D_RMAX, D_M)
    assert float(m) == -1.0  # on the axis
    # theta' = -1.5 * 60 deg = -90 deg: straight south of the target, 4000 m.
    assert (float(x), float(y)) == pytest.approx((0.0, -4000.0), abs=1e-6)


def test_pseudo_point_out_of_sector_opposed_is_the_target() -> None:
    # UAV abeam (off = -90 deg, m = 0) heading 100 deg against the target's 0:
    # |wrap_pi(100 deg)| >= 90 deg, a crossing pass, so the point is the target itself.
    x, y, m = pseudo_point([1000.0, -10_000.0, 100 * DEG, 400.0], [1000.0, 0.0, 0.0, 500.0],
                           ALPHA, 1.2, 1.0, D_RMAX, D_M)
    assert float(m) == 0.0
    assert (float(x), float(y)) == (1000.0, 0.0)


def test_pseudo_point_out_of_sector_chase_is_the_standoff_point() -> None:
    # UAV behind the target, both heading east: a chase. D = 10000, xi = 0, so the point is
    # D - D_M = 7000 m along the line of sight: (-10000 + 7000, 0) = (-3000, 0).
    x, y, m = pseudo_point([-10_000.0, 0.0, 0.0, 400.0], [0.0, 0.0, 0.0, 500.0],
                           ALPHA, 1.2, 1.0, D_RMAX, D_M)
    assert float(m) == 0.0
    assert (float(x), float(y)) == pytest.approx((-3000.0, 0.0), abs=1e-9)
    # Diagonal: UAV at (-6000, -8000) heading 30 deg, target at the origin heading 45 deg
    # (off = -171.9 deg: out; heading difference -15 deg: chase). xi = atan2(8000, 6000):
    # cos 0.6, sin 0.8; point = (-6000 + 7000*0.6, -8000 + 7000*0.8) = (-1800, -2400).
    x, y, m = pseudo_point([-6000.0, -8000.0, 30 * DEG, 400.0], [0.0, 0.0, 45 * DEG, 500.0],
                           ALPHA, 1.2, 1.0, D_RMAX, D_M)
    assert float(m) == 0.0
    assert (float(x), float(y)) == pytest.approx((-1800.0, -2400.0), abs=1e-9)


@st.composite
def uav_in_sector(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(uav, target, alpha, beta) with the UAV strictly inside the radar sector, beta > 1."""
    alpha = draw(st.floats(min_value=5 * DEG, max_value=180 * DEG))
    # beta alpha / 2 <= pi: the point's bearing must not wrap round past the back of the
    # target into the sector's other edge (physical sectors and margins satisfy this).
    beta = draw(st.floats(min_value=1.01, max_value=min(3.0, 2 * PI / alpha)))
    frac = draw(st.floats(min_value=-0.99, max_value=0.99))
    target = draw(states())
    dist = draw(st.floats(min_value=50.0, max_value=30_000.0))
    bearing = target[2] + frac * alpha / 2
    uav = draw(states())
    uav[0] = target[0] + dist * math.cos(bearing)
    uav[1] = target[1] + dist * math.sin(bearing)
    return uav, target, alpha, beta


@PROPERTY
@given(uav_in_sector(), st.floats(min_value=0.3, max_value=2.0))
def test_pseudo_point_is_outside_the_sector(
    case: tuple[np.ndarray, np.ndarray, float, float], k: float
) -> None:
    uav, target, alpha, beta = case
    assume(abs(float(radar_sector(uav[:2], target[:2], target[2], alpha))) == 1.0)
    x, y, m = pseudo_point(uav, target, alpha, beta, k, D_RMAX, D_M)
    assert abs(float(m)) == 1.0
    # A UAV standing at the pseudo point is outside the sector ...
    assert float(radar_sector([float(x), float(y)], target[:2], target[2], alpha)) == 0.0
    # ... on the UAV's side of the axis, at D_Rmax or K D from the target.
    side = _sector_off(np.array([float(x), float(y)]), target)
    assert math.copysign(1.0, side) == float(m) or abs(abs(side) - PI) < 1e-9
    d = math.dist(uav[:2], target[:2])
    expected_r = D_RMAX if d > D_RMAX else k * d
    assert math.dist((float(x), float(y)), target[:2]) == pytest.approx(expected_r, rel=1e-9)


@PROPERTY
@given(states(), states(), rigid_motions())
def test_pseudo_point_moves_with_the_scene(
    uav: np.ndarray, target: np.ndarray, motion: tuple[float, float, float]
) -> None:
    off = _sector_off(uav[:2], target)
    assume(math.dist(uav[:2], target[:2]) > 1.0)
    assume(abs(abs(off) - ALPHA / 2) > 1e-6 and abs(off) > 1e-6)
    assume(abs(abs(float(wrap_pi(uav[2] - target[2]))) - PI / 2) > 1e-6)
    assume(abs(math.dist(uav[:2], target[:2]) - D_RMAX) > 1e-3)
    x, y, m = pseudo_point(uav, target, ALPHA, 1.2, 1.0, D_RMAX, D_M)
    x2, y2, m2 = pseudo_point(move_state(uav, motion), move_state(target, motion),
                              ALPHA, 1.2, 1.0, D_RMAX, D_M)
    assert float(m2) == float(m)
    expected = move_xy(np.array([float(x), float(y)]), motion)
    assert (float(x2), float(y2)) == pytest.approx(tuple(expected), abs=1e-5)


@PROPERTY
@given(st.lists(st.tuples(states(), states()), min_size=1, max_size=8))
def test_pseudo_point_vectorised_matches_scalar(
    pairs: list[tuple[np.ndarray, np.ndarray]],
) -> None:
    u = np.array([p[0] for p in pairs])
    t = np.array([p[1] for p in pairs])
    vec = pseudo_point(u, t, ALPHA, 1.2, 1.0, D_RMAX, D_M)
    for i, (a, b) in enumerate(pairs):
        one = pseudo_point(a, b, ALPHA, 1.2, 1.0, D_RMAX, D_M)
        for k in range(3):
            assert vec[k][i] == float(one[k])


# --- max_turn_rate and vsg_turn_rate (spec 1.4) ------------------------------------------


def test_max_turn_rate_value() -> None:
    # u_max = g tan(75 deg) / V = 9.80665 * 3.7320508 / 450 = 0.0813309 rad/s, a turn radius
    # V / u_max of ~5533 m: the spec's "about 5.5 km".
    u = float(max_turn_rate(450.0, 75 * DEG))
    assert u == pytest.approx(9.80665 * 3.7320508 / 450, rel=1e-7)
    assert 450.0 / u == pytest.approx(5533.0, abs=1.0)
    assert GRAVITY_MPS2 == 9.80665
    assert np.allclose(max_turn_rate([225.0, 450.0], 75 * DEG), [2 * u, u])


def test_vsg_on_course_is_zero() -> None:
    # Point dead ahead, stationary: xi = theta, e = 0, omega = 0 -> u = 0.
    assert float(vsg_turn_rate([0.0, 0.0, 0.0, 200.0], [1000.0, 0.0], [0.0, 0.0], 0.5)) == 0.0


def test_vsg_inside_boundary_layer() -> None:
    # Point at (1000, 100): xi = e = atan(0.1) = 0.0996687 rad; D^2 = 1010000.
    # omega = V sin(xi) / D = 200 * (100 / D) / D = 20000 / 1010000 = 2/101 = 0.0198020.
    # u = N omega + k sat(e / phi) = 3 * 0.0198020 + 0.5 * (0.0996687 / 0.2)
    #   = 0.0594059 + 0.2491716 = 0.3085776 (inside +-u_max = 0.5).
    u = vsg_turn_rate([0.0, 0.0, 0.0, 200.0], [1000.0, 100.0], [0.0, 0.0], 0.5)
    assert float(u) == pytest.approx(3 * 2 / 101 + 0.5 * math.atan(0.1) / 0.2, rel=1e-12)
    assert float(u) == pytest.approx(0.3085776, abs=1e-7)
    # Mirror image: the command flips sign.
    u_m = vsg_turn_rate([0.0, 0.0, 0.0, 200.0], [1000.0, -100.0], [0.0, 0.0], 0.5)
    assert float(u_m) == pytest.approx(-float(u), rel=1e-12)


def test_vsg_saturates_and_uses_point_velocity() -> None:
    # Point abeam left: e = pi/2, sat = 1, omega = 200/1000 = 0.2 -> 0.6 + 0.5 clipped to 0.5.
    assert float(vsg_turn_rate([0.0, 0.0, 0.0, 200.0], [0.0, 1000.0], [0.0, 0.0], 0.5)) == 0.5
    # Point dead ahead moving north at 200 m/s: e = 0 but omega = -V_T sin(0 - pi/2) / D
    # = 200 / 1000 = 0.2, so u = N omega = 0.6 (u_max = 1 does not clip).
    u = vsg_turn_rate([0.0, 0.0, 0.0, 200.0], [1000.0, 0.0], [0.0, 200.0], 1.0)
    assert float(u) == pytest.approx(0.6, rel=1e-12)
    # Custom gains: N = 1, k = 0.1: u = 0.2 + 0 = 0.2.
    u = vsg_turn_rate([0.0, 0.0, 0.0, 200.0], [1000.0, 0.0], [0.0, 200.0], 1.0,
                      nav_gain=1.0, switch_gain_radps=0.1)
    assert float(u) == pytest.approx(0.2, rel=1e-12)
    # Boundary layer phi = 0.1: e = atan(0.1) = 0.0997 < phi, k sat = 0.5 * 0.996687.
    u = vsg_turn_rate([0.0, 0.0, 0.0, 200.0], [1000.0, 100.0], [0.0, 0.0], 0.5,
                      nav_gain=0.0, boundary_layer_rad=0.1)
    assert float(u) == pytest.approx(0.5 * math.atan(0.1) / 0.1, rel=1e-12)


@PROPERTY
@given(states(), states(), st.floats(min_value=0.01, max_value=1.0))
def test_vsg_is_bounded_and_matches_relative_motion(
    uav: np.ndarray, point: np.ndarray, u_max: float
) -> None:
    assume(math.dist(uav[:2], point[:2]) > 10.0)
    pv = point[3] * np.array([math.cos(point[2]), math.sin(point[2])])
    u = float(vsg_turn_rate(uav, point[:2], pv, u_max))
    assert -u_max <= u <= u_max
    # Unclipped law with omega* from relative_motion (spec 1.2) and e = wrap_pi(xi - theta).
    _, xi, _, omega = relative_motion(uav, point)
    e = float(wrap_pi(xi - uav[2]))
    expected = min(max(3 * float(omega) + u_max * min(max(e / 0.2, -1.0), 1.0), -u_max), u_max)
    assert u == pytest.approx(expected, abs=1e-9)


@PROPERTY
@given(st.lists(st.tuples(states(), states()), min_size=1, max_size=8))
def test_vsg_vectorised_matches_scalar(pairs: list[tuple[np.ndarray, np.ndarray]]) -> None:
    u = np.array([p[0] for p in pairs])
    p = np.array([q[1][:2] for q in pairs])
    pv = np.array([[q[1][3], -q[1][3]] for q in pairs])
    vec = vsg_turn_rate(u, p, pv, 0.3)
    for i in range(len(pairs)):
        assert vec[i] == float(vsg_turn_rate(u[i], p[i], pv[i], 0.3))


# --- time_to_reach (spec 4) --------------------------------------------------------------


@pytest.mark.parametrize(
    ("delta", "v", "vt", "theta_t", "expected"),
    [
        # Stationary point: a = -V^2, b = 0: t = |delta| / V = 5000 / 100 = 50.
        ((3000.0, 4000.0), 100.0, 0.0, 0.0, 50.0),
        # Equal speeds, point coming: a = 0, b = 2*100*(1000 cos pi) = -2e5, c = 1e6:
        # linear, t = -c / b = 5 (point at 500, UAV flown 500).
        ((1000.0, 0.0), 100.0, 100.0, PI, 5.0),
        # Equal speeds, point going away: b > 0, never.
        ((1000.0, 0.0), 100.0, 100.0, 0.0, math.inf),
        # Slower UAV, point coming: a = 4e4 - 1e4 = 3e4, b = -4e5, c = 1e6;
        # disc = 1.6e11 - 1.2e11 = 4e10; t = (4e5 -+ 2e5) / 6e4 = 3.333 or 10: smallest.
        ((1000.0, 0.0), 100.0, 200.0, PI, 10.0 / 3.0),
        # Slower UAV, point going away: both roots negative.
        ((1000.0, 0.0), 100.0, 200.0, 0.0, math.inf),
        # Slower UAV, point crossing: b = 0, a > 0, c > 0 -> disc = -4ac < 0.
        ((0.0, 1000.0), 100.0, 200.0, 0.0, math.inf),
        # Faster UAV, crossing: a = 1e4 - 4e4 = -3e4, b = 0: t = sqrt(1e6 / 3e4) = 5.7735
        # (|(1000, 577.35)| = 1154.7 = 200 * 5.7735).
        ((1000.0, 0.0), 200.0, 100.0, PI / 2, math.sqrt(1e6 / 3e4)),
        # Already there.
        ((0.0, 0.0), 100.0, 300.0, 1.0, 0.0),
    ],
)
def test_time_to_reach_values(
    delta: tuple[float, float], v: float, vt: float, theta_t: float, expected: float
) -> None:
    t = float(time_to_reach(delta, v, vt, theta_t))
    if math.isinf(expected):
        assert t == math.inf
    else:
        assert t == pytest.approx(expected, rel=1e-12)


def _reference_roots(delta: np.ndarray, v: float, vt: float, theta_t: float) -> list[float]:
    """Real non-negative roots of (V_T^2 - V^2) t^2 + 2 (delta . V_T h) t + |delta|^2 = 0."""
    a = vt * vt - v * v
    b = 2 * vt * (delta[0] * math.cos(theta_t) + delta[1] * math.sin(theta_t))
    c = float(delta @ delta)
    roots = np.roots([a, b, c]) if a != 0 else np.roots([b, c])
    real = (r for r in roots if abs(r.imag) < 1e-9 * max(1.0, abs(r)) and r.real >= 0)
    return sorted(float(r.real) for r in real)


@PROPERTY
@given(
    st.floats(min_value=-50_000.0, max_value=50_000.0),
    st.floats(min_value=-50_000.0, max_value=50_000.0),
    speeds, speeds, st.floats(min_value=-PI, max_value=PI),
)
def test_time_to_reach_solves_the_meeting_equation(
    dx: float, dy: float, v: float, vt: float, theta_t: float
) -> None:
    delta = np.array([dx, dy])
    assume(math.hypot(dx, dy) > 1.0)
    # Skip near-tangent geometry (double root), where "one root" and "none" are a rounding
    # decision rather than a property.
    a = vt * vt - v * v
    b = 2 * vt * (dx * math.cos(theta_t) + dy * math.sin(theta_t))
    c = dx * dx + dy * dy
    assume(abs(b * b - 4 * a * c) > 1e-6 * max(b * b, abs(4 * a * c)))
    assume(abs(a) > 1e-6 * v * v)
    t = float(time_to_reach(delta, v, vt, theta_t))
    ref = _reference_roots(delta, v, vt, theta_t)
    if math.isfinite(t):
        assert t >= 0.0
        meet = delta + vt * np.array([math.cos(theta_t), math.sin(theta_t)]) * t
        assert float(np.hypot(*meet)) == pytest.approx(v * t, rel=1e-6)
        # Smallest such t: the reference's first non-negative root.
        assert ref
        assert t == pytest.approx(ref[0], rel=1e-6)
    else:
        assert not ref


@PROPERTY
@given(
    st.floats(min_value=-50_000.0, max_value=50_000.0),
    st.floats(min_value=-50_000.0, max_value=50_000.0),
    speeds, st.floats(min_value=-PI, max_value=PI),
    st.sampled_from([0.0, 1e-9, -1e-9, 1e-6]),
)
def test_time_to_reach_equal_and_nearly_equal_speeds(
    dx: float, dy: float, v: float, theta_t: float, rel: float
) -> None:
    # a = V_T^2 - V^2 at or near 0: the equation is (nearly) linear, b t + c = 0; with equal
    # speeds t = -c / b exists only while the point comes toward the UAV (b < 0).
    assume(math.hypot(dx, dy) > 1.0)
    vt = v * (1.0 + rel)
    along = dx * math.cos(theta_t) + dy * math.sin(theta_t)
    assume(abs(along) > 1e-3 * math.hypot(dx, dy))  # not (nearly) abeam
    t = float(time_to_reach((dx, dy), v, vt, theta_t))
    if along > 0.0 and rel >= 0.0:
        assert t == math.inf  # receding at our speed or faster: never
        return
    # Coming toward us, or receding a hair slower than we fly (then t is huge but finite).
    assert math.isfinite(t)
    if rel == 0.0:
        assert t == pytest.approx((dx * dx + dy * dy) / (-2.0 * vt * along), rel=1e-9)
    meet = np.array([dx, dy]) + vt * np.array([math.cos(theta_t), math.sin(theta_t)]) * t
    assert float(np.hypot(*meet)) == pytest.approx(v * t, rel=1e-6)


@PROPERTY
@given(
    st.lists(
        st.tuples(st.floats(-20_000.0, 20_000.0), st.floats(-20_000.0, 20_000.0), speeds, speeds,
                  st.floats(-PI, PI)),
        min_size=1, max_size=10,
    )
)
def test_time_to_reach_vectorised_matches_scalar(
    rows: list[tuple[float, float, float, float, float]],
) -> None:
    arr = np.array(rows)
    vec = time_to_reach(arr[:, :2], arr[:, 2], arr[:, 3], arr[:, 4])
    one = [float(time_to_reach(r[:2], r[2], r[3], r[4])) for r in rows]
    assert np.array_equal(vec, one)


def test_time_to_reach_broadcasts_every_argument() -> None:
    # Scalars give a 0-d result; any argument may carry the leading shape.
    assert np.shape(time_to_reach((1000.0, 0.0), 100.0, 100.0, PI)) == ()
    assert np.shape(reachable_within((1000.0, 0.0), 100.0, 100.0, PI, 10.0)) == ()
    # t = 5 s (the linear case above): inside a 10 s horizon, outside a 4 s one.
    assert bool(reachable_within((1000.0, 0.0), 100.0, 100.0, PI, 10.0))
    assert not bool(reachable_within((1000.0, 0.0), 100.0, 100.0, PI, 4.0))
    vec = time_to_reach((1000.0, 0.0), np.array([100.0, 200.0]), 100.0, PI)
    assert vec.shape == (2,)
    # V = 200 against a 100 m/s point coming head-on: 1000 / (200 + 100) = 3.333 s.
    assert vec.tolist() == pytest.approx([5.0, 1000.0 / 300.0], rel=1e-12)
    vec = time_to_reach(np.zeros((3, 2)), 100.0, np.array([0.0, 100.0, 300.0]), 0.0)
    assert vec.tolist() == [0.0, 0.0, 0.0]
    grid = time_to_reach(np.array([[[1000.0, 0.0]]]), np.array([100.0, 200.0])[:, None], 100.0,
                         np.array([PI, 0.0]))
    assert grid.shape == (2, 2)  # (1, 1) delta, (2, 1) speeds, (2,) headings
    assert grid[0, 1] == math.inf  # equal speeds, point receding
    assert grid[1, 1] == pytest.approx(10.0)  # 1000 / (200 - 100)


@PROPERTY
@given(
    st.floats(min_value=-50_000.0, max_value=50_000.0),
    st.floats(min_value=-50_000.0, max_value=50_000.0),
    speeds, speeds, st.floats(min_value=-PI, max_value=PI), st.floats(1.0, 1000.0),
)
def test_reachable_within_agrees_with_time_to_reach(
    dx: float, dy: float, v: float, vt: float, theta_t: float, horizon: float
) -> None:
    # Below a metre |delta|^2 can underflow to 0 (time_to_reach then says 0, "already there").
    assume(math.hypot(dx, dy) > 1.0)
    t = float(time_to_reach((dx, dy), v, vt, theta_t))
    assume(not math.isfinite(t) or abs(t - horizon) > 1e-6 * horizon)
    assert bool(reachable_within((dx, dy), v, vt, theta_t, horizon)) == (t <= horizon)


# --- unicycle_step (spec 5.1) ------------------------------------------------------------


def test_unicycle_step_values() -> None:
    # x += dt V cos(theta) = 0.1 * 100 = 10; theta += dt u with u clipped 0.5 -> 0.2: 0.02;
    # V moves toward 150 by at most a_max dt = 10 * 0.1 = 1: 101.
    s = unicycle_step([0.0, 0.0, 0.0, 100.0], 150.0, 0.5, 0.1, 50.0, 200.0, 10.0, 0.2)
    assert s == pytest.approx([10.0, 0.0, 0.02, 101.0])
    # Heading north at 100: y += 10; decelerating toward 20 by 1 -> 99; u = -0.1 is
    # within u_max: theta = pi/2 - 0.01.
    s = unicycle_step([5.0, 5.0, PI / 2, 100.0], 20.0, -0.1, 0.1, 50.0, 200.0, 10.0, 0.2)
    assert s == pytest.approx([5.0, 15.0, PI / 2 - 0.01, 99.0])


def test_unicycle_step_limits() -> None:
    # Speed clamps to V_max (199 + 2 -> 200) and V_min (51 - 2 -> 50); heading wraps past 2 pi.
    s = unicycle_step([0.0, 0.0, 2 * PI - 0.01, 199.0], 300.0, 0.2, 0.1, 50.0, 200.0, 20.0, 0.2)
    assert s[3] == 200.0
    assert s[2] == pytest.approx(0.01)
    s = unicycle_step([0.0, 0.0, 0.0, 51.0], 0.0, 0.0, 0.1, 50.0, 200.0, 20.0, 0.2)
    assert s[3] == 50.0


@PROPERTY
@given(st.lists(st.tuples(states(), speeds, st.floats(-1.0, 1.0)), min_size=1, max_size=8))
def test_unicycle_step_vectorised_matches_scalar(
    rows: list[tuple[np.ndarray, float, float]],
) -> None:
    st_arr = np.array([r[0] for r in rows])
    v_cmd = np.array([r[1] for r in rows])
    u_cmd = np.array([r[2] for r in rows])
    vec = unicycle_step(st_arr, v_cmd, u_cmd, 0.05, 100.0, 500.0, 15.0, 0.08)
    assert vec.shape == (len(rows), 4)
    for i, r in enumerate(rows):
        one = unicycle_step(r[0], r[1], r[2], 0.05, 100.0, 500.0, 15.0, 0.08)
        assert np.array_equal(vec[i], one)
