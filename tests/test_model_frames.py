"""Frames and angles (model-spec section 0)."""

from __future__ import annotations

import math

import numpy as np
import pymap3d
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import PROPERTY, angles

from gcs_occupy.model import (
    enu_to_geodetic,
    enu_to_ned,
    geodetic_to_enu,
    geodetic_to_planning,
    ned_to_enu,
    planning_to_geodetic,
    theta_to_yaw,
    wrap_2pi,
    wrap_pi,
    yaw_to_theta,
)

PI = math.pi
TWO_PI = 2.0 * math.pi
# The paper mission's origin (missions/paper_6_3.toml).
ORIGIN = (47.397742, 8.545594, 488.0)


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (0.0, 0.0),
        (PI / 2, PI / 2),
        (TWO_PI, 0.0),  # the upper end is open: 2 pi -> 0
        (-PI / 2, 3 * PI / 2),  # -pi/2 + 2 pi
        (5 * PI / 2, PI / 2),  # 5 pi/2 - 2 pi
        (-TWO_PI, 0.0),
        (7 * PI, PI),  # 7 pi - 3 * 2 pi
        (-1e-18, 0.0),  # mod rounds 2 pi - 1e-18 up to 2 pi: must still land in [0, 2 pi)
    ],
)
def test_wrap_2pi_values(angle: float, expected: float) -> None:
    assert float(wrap_2pi(angle)) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("angle", "expected"),
    [
        (0.0, 0.0),
        (PI, -PI),  # [-pi, pi): +pi maps to -pi
        (-PI, -PI),
        (3 * PI / 2, -PI / 2),  # 3 pi/2 - 2 pi
        (-3 * PI / 2, PI / 2),  # -3 pi/2 + 2 pi
        (TWO_PI + 0.25, 0.25),
        (-1e-18, -1e-18),  # tiny negatives stay negative, not wrapped to ~2 pi
    ],
)
def test_wrap_pi_values(angle: float, expected: float) -> None:
    assert float(wrap_pi(angle)) == pytest.approx(expected, abs=1e-12)


@PROPERTY
@given(angles)
def test_wrap_ranges_and_congruence(angle: float) -> None:
    w2 = float(wrap_2pi(angle))
    w1 = float(wrap_pi(angle))
    assert 0.0 <= w2 < TWO_PI
    assert -PI <= w1 < PI
    # Same direction as the input: differ by a whole number of turns.
    for w in (w1, w2):
        turns = (angle - w) / TWO_PI
        assert turns == pytest.approx(round(turns), abs=1e-9)
    # Idempotent.
    assert float(wrap_2pi(w2)) == pytest.approx(w2, abs=1e-15)
    assert float(wrap_pi(w1)) == pytest.approx(w1, abs=1e-15)


@PROPERTY
@given(st.lists(angles, min_size=1, max_size=20))
def test_wrap_vectorised_matches_scalar(values: list[float]) -> None:
    arr = np.array(values)
    assert np.array_equal(wrap_2pi(arr), [float(wrap_2pi(v)) for v in values])
    assert np.array_equal(wrap_pi(arr), [float(wrap_pi(v)) for v in values])


# psi = wrap_2pi(pi/2 - theta): east theta=0 -> yaw pi/2 (090), north pi/2 -> 0 (000),
# west pi -> 3 pi/2 (270), south 3 pi/2 -> pi (180).
COMPASS = [(0.0, PI / 2), (PI / 2, 0.0), (PI, 3 * PI / 2), (3 * PI / 2, PI)]


@pytest.mark.parametrize(("theta", "yaw"), COMPASS)
def test_theta_to_yaw_compass_points(theta: float, yaw: float) -> None:
    assert float(theta_to_yaw(theta)) == pytest.approx(yaw, abs=1e-12)
    assert float(yaw_to_theta(yaw)) == pytest.approx(theta, abs=1e-12)


def test_theta_to_yaw_vectorised_and_negative_theta() -> None:
    thetas = np.array([c[0] for c in COMPASS])
    assert np.allclose(theta_to_yaw(thetas), [c[1] for c in COMPASS], atol=1e-12)
    # South written as -pi/2 is the same heading as 3 pi/2.
    assert float(theta_to_yaw(-PI / 2)) == pytest.approx(PI, abs=1e-12)
    # North-east (45 deg math) is compass 045 too.
    assert float(theta_to_yaw(PI / 4)) == pytest.approx(PI / 4, abs=1e-12)


@PROPERTY
@given(angles)
def test_yaw_theta_round_trip(theta: float) -> None:
    back = float(yaw_to_theta(theta_to_yaw(theta)))
    assert 0.0 <= back < TWO_PI
    assert math.cos(back) == pytest.approx(math.cos(theta), abs=1e-9)
    assert math.sin(back) == pytest.approx(math.sin(theta), abs=1e-9)


def test_enu_ned_swap_axes() -> None:
    # ENU (e, n, u) = (1, 2, 3) is NED (n, e, d) = (2, 1, -3).
    assert np.array_equal(enu_to_ned(1.0, 2.0, 3.0), [2.0, 1.0, -3.0])
    assert np.array_equal(ned_to_enu(2.0, 1.0, -3.0), [1.0, 2.0, 3.0])
    pts = np.array([[1.0, -4.0, 7.5], [0.0, 3.0, -2.0]])
    ned = enu_to_ned(pts[:, 0], pts[:, 1], pts[:, 2])
    assert ned.shape == (2, 3)
    assert np.array_equal(ned_to_enu(ned[:, 0], ned[:, 1], ned[:, 2]), pts)


def test_geodetic_origin_is_zero_and_axes_point_the_right_way() -> None:
    e, n, u = geodetic_to_enu(*ORIGIN, *ORIGIN)
    assert (float(e), float(n), float(u)) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
    # 0.01 deg of latitude north is ~1112 m north (1 deg ~ 111.2 km at 47 deg N), ~0 east.
    e, n, u = geodetic_to_enu(ORIGIN[0] + 0.01, ORIGIN[1], ORIGIN[2], *ORIGIN)
    assert float(n) == pytest.approx(1112.0, rel=0.005)
    assert abs(float(e)) < 1e-6
    # 0.01 deg of longitude east is ~ 1113 m * cos(47.4 deg) ~ 754 m east.
    e, n, u = geodetic_to_enu(ORIGIN[0], ORIGIN[1] + 0.01, ORIGIN[2], *ORIGIN)
    expected_east = 111_320.0 * 0.01 * math.cos(math.radians(ORIGIN[0]))
    assert float(e) == pytest.approx(expected_east, rel=0.005)
    assert abs(float(n)) < 1.0


@PROPERTY
@given(
    st.floats(min_value=-100_000.0, max_value=100_000.0, allow_nan=False),
    st.floats(min_value=-100_000.0, max_value=100_000.0, allow_nan=False),
    st.floats(min_value=-500.0, max_value=20_000.0, allow_nan=False),
    st.sampled_from([ORIGIN, (0.0, 0.0, 0.0), (-33.9, 151.2, 50.0), (69.6, -140.0, 10.0)]),
)
def test_enu_geodetic_round_trip_within_1cm_over_100km(
    east: float, north: float, up: float, origin: tuple[float, float, float]
) -> None:
    lat, lon, alt = enu_to_geodetic(east, north, up, *origin)
    e, n, u = geodetic_to_enu(lat, lon, alt, *origin)
    err = math.dist((float(e), float(n), float(u)), (east, north, up))
    assert err < 0.01


def test_geodetic_vectorised_matches_scalar() -> None:
    east = np.array([0.0, 50_000.0, -100_000.0])
    north = np.array([100_000.0, -20_000.0, 3.0])
    up = np.array([1000.0, 0.0, 5000.0])
    lat, lon, alt = enu_to_geodetic(east, north, up, *ORIGIN)
    for i in range(3):
        one = enu_to_geodetic(east[i], north[i], up[i], *ORIGIN)
        assert (lat[i], lon[i], alt[i]) == pytest.approx(tuple(float(v) for v in one), abs=1e-9)


@pytest.mark.parametrize("origin", [(47.397742, 8.545594, 488.0), (-33.9, 151.2, 10.0),
                                    (0.0, 0.0, 0.0), (89.9, -170.0, 3000.0)])
def test_the_cached_planning_frame_is_pymap3d_bit_for_bit(
        origin: tuple[float, float, float]) -> None:
    # planning_to_geodetic / geodetic_to_planning compute pymap3d's own operations with the
    # origin's constants computed once: the results must not differ in a single bit.
    rng = np.random.default_rng(0)
    for n in (1, 3, 17, 254):
        for scale in (1.0, 1e3, 1e5, 1e6):
            x, y, alt = rng.normal(0.0, scale, (3, n))
            lat, lon, _ = pymap3d.enu2geodetic(x, y, np.zeros_like(x), *origin)
            got = planning_to_geodetic(x, y, alt, *origin)
            assert np.array_equal(lat, got[0]) and np.array_equal(lon, got[1])
            assert np.array_equal(got[2], origin[2] + alt)
            _, _, up = pymap3d.geodetic2enu(lat, lon, np.full_like(lat, origin[2]), *origin)
            ex, ey, _ = pymap3d.geodetic2enu(lat, lon, origin[2] - up, *origin)
            back = geodetic_to_planning(lat, lon, got[2], *origin)
            assert np.array_equal(ex, back[0]) and np.array_equal(ey, back[1])
