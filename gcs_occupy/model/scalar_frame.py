"""The planning frame for one point at a time, in plain floats and ``math``.

:class:`gcs_occupy.model.frames.PlanningFrame` converts arrays with numpy, whose cost per
call dominates a handful of points (the few vehicles of one planning cycle, one setpoint as
it arrives). :class:`ScalarFrame` is the same formulas in the same order on Python floats:
it agrees with the vectorised frame to the last few bits (tests/test_station_frames.py) and
is several times faster for one point.
"""

from __future__ import annotations

import functools
import math

from .frames import _FrameOrigin


class ScalarFrame(_FrameOrigin):
    """``PlanningFrame``'s :meth:`xy` and :meth:`latlon` for one point (see the module)."""

    def __init__(self, lat0_deg: float, lon0_deg: float, alt0_m: float) -> None:
        super().__init__(lat0_deg, lon0_deg, alt0_m)
        self.alt0 = float(alt0_m)

    def xy(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """``PlanningFrame.xy`` of one point."""
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        cos_lat, sin_lat, cos_lon, sin_lon = math.cos(lat), math.sin(lat), math.cos(lon), \
            math.sin(lon)
        n = self.a ** 2 / math.hypot(self.a * cos_lat, self.b * sin_lat)
        _, _, up = self._enu(cos_lat, sin_lat, cos_lon, sin_lon, n, self.alt0)
        x, y, _ = self._enu(cos_lat, sin_lat, cos_lon, sin_lon, n, self.alt0 - up)
        return x, y

    def latlon(self, east: float, north: float) -> tuple[float, float] | None:
        """``PlanningFrame.latlon`` of one point; None where that one hands over to pymap3d
        (on the polar axis, at the Earth's centre)."""
        x, y, z = self._ecef_of_tangent(east, north)
        a, b, big_e, e_sq = self.a, self.b, self.E, self.E_sq
        r = math.sqrt(x ** 2 + y ** 2 + z ** 2)
        uu = math.sqrt(0.5 * (r ** 2 - e_sq) + 0.5 * math.hypot(r ** 2 - e_sq, self.two_E * z))
        hxy = math.hypot(x, y)
        if abs(uu) <= 1e-8 or abs(hxy) <= 1e-8:
            return None
        hu_e = math.hypot(uu, big_e)
        beta = math.atan(hu_e / uu * z / hxy)
        cos_beta = math.cos(beta)
        beta = beta + ((b * uu - a * hu_e + e_sq) * math.sin(beta)) / (
            a * hu_e * 1 / cos_beta - e_sq * cos_beta)
        lat = math.atan(self.a_over_b * math.tan(beta))
        if beta >= self.lim_pi2:
            lat = math.pi / 2
        elif beta <= -self.lim_pi2:
            lat = -math.pi / 2
        return math.degrees(lat), math.degrees(math.atan2(y, x))


@functools.lru_cache(maxsize=16)
def scalar_planning_frame(lat0_deg: float, lon0_deg: float, alt0_m: float) -> ScalarFrame:
    """The :class:`ScalarFrame` of an origin (kept: a run has one origin)."""
    return ScalarFrame(float(lat0_deg), float(lon0_deg), float(alt0_m))
