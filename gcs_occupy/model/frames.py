"""Frames and angles (model-spec section 0).

Planning frame: local ENU in metres (x east, y north) about the mission origin;
``theta`` is mathematical (radians, counter-clockwise from east). MAVLink yaw and
compass headings ``psi`` are clockwise from north.
"""

from __future__ import annotations

import functools
import math
from typing import TypeVar

import numpy as np
import pymap3d
from pymap3d.ellipsoid import Ellipsoid

from ._types import ArrayLike, FloatArray, as_float

TWO_PI = 2.0 * np.pi
_TWO_PI_FLOAT = 2.0 * math.pi
_Num = TypeVar("_Num", float, FloatArray)


def wrap_2pi(angle_rad: ArrayLike) -> FloatArray:
    """Principal value in [0, 2*pi): the paper's ``MC(x)``."""
    wrapped = np.mod(as_float(angle_rad), TWO_PI)
    # np.mod of a tiny negative number can round up to exactly 2*pi.
    if isinstance(wrapped, np.ndarray) and wrapped.ndim:  # a fresh array: in place
        np.copyto(wrapped, 0.0, where=wrapped >= TWO_PI)
        return wrapped
    return np.where(wrapped >= TWO_PI, 0.0, wrapped)


def wrap_pi(angle_rad: ArrayLike) -> FloatArray:
    """Angle mapped to [-pi, pi)."""
    return wrap_2pi(as_float(angle_rad) + np.pi) - np.pi


def wrap_pi_inplace(angle_rad: FloatArray) -> FloatArray:
    """:func:`wrap_pi` of a fresh float64 array (n-d), written into it and returned: the
    same values without the temporaries (for small arrays in a hot loop)."""
    angle_rad += np.pi
    np.mod(angle_rad, TWO_PI, out=angle_rad)
    np.copyto(angle_rad, 0.0, where=angle_rad >= TWO_PI)
    angle_rad -= np.pi
    return angle_rad


def wrap_pi_float(angle_rad: float) -> float:
    """:func:`wrap_pi` of one Python float, the same value bit for bit (Python's ``%`` is
    numpy's mod for floats) without numpy's per-call cost."""
    w = (angle_rad + math.pi) % _TWO_PI_FLOAT
    return (0.0 if w >= _TWO_PI_FLOAT else w) - math.pi


def theta_to_yaw(theta_rad: ArrayLike) -> FloatArray:
    """Math heading (CCW from east) -> MAVLink yaw / compass heading (CW from north), [0, 2pi)."""
    return wrap_2pi(np.pi / 2.0 - as_float(theta_rad))


def yaw_to_theta(yaw_rad: ArrayLike) -> FloatArray:
    """MAVLink yaw / compass heading (CW from north) -> math heading (CCW from east), [0, 2pi)."""
    return wrap_2pi(np.pi / 2.0 - as_float(yaw_rad))


def geodetic_to_enu(
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    alt_m: ArrayLike,
    origin_lat_deg: float,
    origin_lon_deg: float,
    origin_alt_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """WGS-84 geodetic -> local ENU (east_m, north_m, up_m) about the origin."""
    east, north, up = pymap3d.geodetic2enu(
        as_float(lat_deg), as_float(lon_deg), as_float(alt_m),
        origin_lat_deg, origin_lon_deg, origin_alt_m,
    )
    return as_float(east), as_float(north), as_float(up)


def enu_to_geodetic(
    east_m: ArrayLike,
    north_m: ArrayLike,
    up_m: ArrayLike,
    origin_lat_deg: float,
    origin_lon_deg: float,
    origin_alt_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Local ENU about the origin -> WGS-84 geodetic (lat_deg, lon_deg, alt_m)."""
    lat, lon, alt = pymap3d.enu2geodetic(
        as_float(east_m), as_float(north_m), as_float(up_m),
        origin_lat_deg, origin_lon_deg, origin_alt_m,
    )
    return as_float(lat), as_float(lon), as_float(alt)


def enu_to_ned(east_m: ArrayLike, north_m: ArrayLike, up_m: ArrayLike) -> FloatArray:
    """ENU -> MAVLink LOCAL_NED, stacked on the last axis as (north, east, down)."""
    return np.stack([as_float(north_m), as_float(east_m), -as_float(up_m)], axis=-1)


def ned_to_enu(north_m: ArrayLike, east_m: ArrayLike, down_m: ArrayLike) -> FloatArray:
    """MAVLink LOCAL_NED -> ENU, stacked on the last axis as (east, north, up)."""
    return np.stack([as_float(east_m), as_float(north_m), -as_float(down_m)], axis=-1)


def planning_to_geodetic(
    x_m: ArrayLike, y_m: ArrayLike, alt_m: ArrayLike,
    origin_lat_deg: float, origin_lon_deg: float, origin_alt_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Planning frame -> (lat_deg, lon_deg, alt_amsl_m).

    ``x_m, y_m`` are east/north on the origin's tangent plane; ``alt_m`` is height above the
    origin's altitude, as autopilots report it (AMSL minus the origin's AMSL), not the ENU
    "up", which drops away with the Earth's curvature (about 500 m at 80 km). What
    ``pymap3d.enu2geodetic`` with zero "up" returns, bit for bit (:class:`PlanningFrame`).
    """
    x = as_float(x_m)
    lat, lon = planning_frame(origin_lat_deg, origin_lon_deg, origin_alt_m).latlon(
        x, as_float(y_m))
    return as_float(lat), as_float(lon), origin_alt_m + as_float(alt_m)


def geodetic_to_planning(
    lat_deg: ArrayLike, lon_deg: ArrayLike, alt_amsl_m: ArrayLike,
    origin_lat_deg: float, origin_lon_deg: float, origin_alt_m: float,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(lat_deg, lon_deg, alt_amsl_m) -> planning frame ``(x_m, y_m, alt_m)``; inverse of
    :func:`planning_to_geodetic`.

    The horizontal position is that of the tangent-plane point above (lat, lon): one
    re-projection from its height makes the round trip good to a few millimetres over 100 km.
    What two ``pymap3d.geodetic2enu`` calls return, bit for bit (:class:`PlanningFrame`).
    """
    x, y = planning_frame(origin_lat_deg, origin_lon_deg, origin_alt_m).xy(
        as_float(lat_deg), as_float(lon_deg))
    return as_float(x), as_float(y), as_float(alt_amsl_m) - origin_alt_m


class _FrameOrigin:
    """An origin's constants (Python floats) and the plain arithmetic of the geodetic <->
    tangent-plane steps, shared by the vectorised :class:`PlanningFrame` and the one-point
    :class:`~gcs_occupy.model.scalar_frame.ScalarFrame`: the same operations serve arrays
    and floats, so the two frames cannot drift apart."""

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float) -> None:
        ell = Ellipsoid.from_name("wgs84")
        self.ell = ell
        self.a, self.b = float(ell.semimajor_axis), float(ell.semiminor_axis)
        x0, y0, z0 = pymap3d.geodetic2ecef(lat0_deg, lon0_deg, alt0_m, ell)
        self.x0, self.y0, self.z0 = float(x0), float(y0), float(z0)
        lat0, lon0 = np.radians(lat0_deg), np.radians(lon0_deg)
        self.cos_lat0, self.sin_lat0 = float(np.cos(lat0)), float(np.sin(lat0))
        self.cos_lon0, self.sin_lon0 = float(np.cos(lon0)), float(np.sin(lon0))
        E = np.sqrt(self.a**2 - self.b**2)
        self.E, self.E_sq, self.two_E = float(E), float(E**2), float(2 * E)
        self.a_over_b = self.a / self.b
        self.b_over_a_sq = (self.b / self.a) ** 2
        self.lim_pi2 = math.pi / 2 - float(np.finfo(np.float64).eps)

    def _enu(self, cos_lat: _Num, sin_lat: _Num, cos_lon: _Num, sin_lon: _Num, n: _Num,
             alt: _Num | float) -> tuple[_Num, _Num, _Num]:
        # geodetic2ecef, then uvw2enu of the difference to the origin (pymap3d's order)
        x1 = (n + alt) * cos_lat * cos_lon
        y1 = (n + alt) * cos_lat * sin_lon
        z1 = (n * self.b_over_a_sq + alt) * sin_lat
        u, v, w = x1 - self.x0, y1 - self.y0, z1 - self.z0
        t = self.cos_lon0 * u + self.sin_lon0 * v
        east = -self.sin_lon0 * u + self.cos_lon0 * v
        up = self.cos_lat0 * t + self.sin_lat0 * w
        north = -self.sin_lat0 * t + self.cos_lat0 * w
        return east, north, up

    def _ecef_of_tangent(self, east: _Num, north: _Num) -> tuple[_Num, _Num, _Num]:
        """enu2uvw with up = 0 (cos(lat0) * 0 is +0.0: t = 0 - sin(lat0) north), plus the
        origin: the ECEF position of a tangent-plane point."""
        t = 0.0 - self.sin_lat0 * north
        w = 0.0 + self.cos_lat0 * north
        u = self.cos_lon0 * t - self.sin_lon0 * east
        v = self.sin_lon0 * t + self.cos_lon0 * east
        return self.x0 + u, self.y0 + v, self.z0 + w


class PlanningFrame(_FrameOrigin):
    """The planning frame about one origin, its constants computed once.

    pymap3d recomputes the origin's ECEF position and trigonometry on every call, which
    dominates a per-message conversion; these are the same numpy operations in the same
    order (WGS-84), so the results are pymap3d's bit for bit (tests/test_model_frames.py and
    the simulator's regression test check it). Degenerate points (on the polar axis, at the
    Earth's centre) are left to pymap3d.
    """

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float) -> None:
        super().__init__(lat0_deg, lon0_deg, alt0_m)
        self.origin = (lat0_deg, lon0_deg, alt0_m)

    def __call__(self, x_m: FloatArray, y_m: FloatArray, alt_m: FloatArray
                 ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(lat_deg, lon_deg, alt_amsl_m) of 1-d float arrays ``x_m, y_m, alt_m``."""
        lat, lon = self.latlon(x_m, y_m)
        return lat, lon, self.origin[2] + alt_m

    def latlon(self, east: FloatArray, north: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(lat_deg, lon_deg) of tangent-plane points: ``pymap3d.enu2geodetic``, up = 0."""
        x, y, z = self._ecef_of_tangent(east, north)
        # ecef2geodetic (You 2000), latitude and longitude only.
        a, b, E, E_sq = self.a, self.b, self.E, self.E_sq
        r = np.sqrt(x**2 + y**2 + z**2)
        uu = np.sqrt(0.5 * (r**2 - E_sq) + 0.5 * np.hypot(r**2 - E_sq, self.two_E * z))
        hxy = np.hypot(x, y)
        if bool((np.abs(uu) <= 1e-8).any() or (np.abs(hxy) <= 1e-8).any()):
            lat_s, lon_s, _ = pymap3d.enu2geodetic(east, north, np.zeros_like(east),
                                                   *self.origin)
            return as_float(lat_s), as_float(lon_s)
        huE = np.hypot(uu, E)
        beta = np.arctan(huE / uu * z / hxy)
        cos_beta = np.cos(beta)
        beta = beta + ((b * uu - a * huE + E_sq) * np.sin(beta)) / (
            a * huE * 1 / cos_beta - E_sq * cos_beta)
        lat = np.arctan(self.a_over_b * np.tan(beta))
        lim = self.lim_pi2
        lat = np.where(beta >= lim, math.pi / 2, lat)
        lat = np.where(beta <= -lim, -math.pi / 2, lat)
        lon = np.arctan2(y, x)
        return np.degrees(lat), np.degrees(lon)

    def xy(self, lat_deg: FloatArray, lon_deg: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Tangent-plane (x, y) above (lat, lon): :func:`geodetic_to_planning`'s two steps."""
        lat, lon = np.radians(lat_deg), np.radians(lon_deg)
        cos_lat, sin_lat, cos_lon, sin_lon = np.cos(lat), np.sin(lat), np.cos(lon), np.sin(lon)
        n = self.a**2 / np.hypot(self.a * cos_lat, self.b * sin_lat)
        alt0 = np.full_like(lat, self.origin[2])
        _, _, up = self._enu(cos_lat, sin_lat, cos_lon, sin_lon, n, alt0)
        x, y, _ = self._enu(cos_lat, sin_lat, cos_lon, sin_lon, n, self.origin[2] - up)
        return x, y


@functools.lru_cache(maxsize=16)
def planning_frame(lat0_deg: float, lon0_deg: float, alt0_m: float) -> PlanningFrame:
    """The :class:`PlanningFrame` of an origin (kept: a run has one origin)."""
    return PlanningFrame(float(lat0_deg), float(lon0_deg), float(alt0_m))
