"""The link's one-point-at-a-time frame conversions (link.convert.ScalarFrame) agree with the
vectorised planning frame (gcs_occupy.model.frames) to the last few bits."""

from __future__ import annotations

import random

import numpy as np
from runs import PAPER_MISSION

from gcs_occupy.link.convert import (
    SCALAR_POINTS,
    Fix,
    geodetic_latlon,
    planning_xy,
    positions_from_fixes,
    scalar_frame,
)
from gcs_occupy.mission import Origin, load_mission
from gcs_occupy.model import geodetic_to_planning, planning_to_geodetic

ORIGINS = [load_mission(PAPER_MISSION).origin, Origin(-33.9, 151.2, 40.0),
           Origin(69.65, 18.96, 12.0)]


def _points(count: int, span_m: float = 300e3) -> list[tuple[float, float]]:
    rng = random.Random(7)
    return [(rng.uniform(-span_m, span_m), rng.uniform(-span_m, span_m)) for _ in range(count)]


def test_one_point_conversions_agree_with_the_vectorised_frame() -> None:
    for origin in ORIGINS:
        frame = scalar_frame(origin)
        points = [*_points(2000), (0.0, 0.0), (1e-3, -1e-3)]
        xs, ys = np.array([p[0] for p in points]), np.array([p[1] for p in points])
        lat, lon, _ = planning_to_geodetic(xs, ys, 0.0, origin.lat_deg, origin.lon_deg,
                                           origin.alt_m)
        ex, ey, _ = geodetic_to_planning(lat, lon, origin.alt_m, origin.lat_deg,
                                         origin.lon_deg, origin.alt_m)
        identical = 0
        for k, (x, y) in enumerate(points):
            ll = frame.latlon(x, y)
            assert ll is not None
            assert abs(ll[0] - lat[k]) < 1e-12 and abs(ll[1] - lon[k]) < 1e-12
            px, py = frame.xy(float(lat[k]), float(lon[k]))
            assert abs(px - ex[k]) < 1e-8 and abs(py - ey[k]) < 1e-8
            identical += (ll[0], ll[1], px, py) == (lat[k], lon[k], ex[k], ey[k])
        assert identical > 0.75 * len(points)  # mostly bit for bit


def test_few_points_go_one_by_one_and_many_together_with_the_same_result() -> None:
    origin = ORIGINS[0]
    points = _points(SCALAR_POINTS + 1, 100e3)
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    together = geodetic_latlon(xs, ys, origin)  # more than SCALAR_POINTS: numpy
    one_by_one = [ll for k in range(len(xs)) for ll in geodetic_latlon(xs[k:k + 1],
                                                                       ys[k:k + 1], origin)]
    assert np.allclose(together, one_by_one, rtol=0.0, atol=1e-12)
    lats, lons = [p[0] for p in together], [p[1] for p in together]
    back = planning_xy(lats, lons, origin)
    assert np.allclose(back, points, rtol=0.0, atol=0.01)  # the round trip, to a centimetre
    fixes = [Fix(1.0, la, lo, origin.alt_m + 900.0, 100.0, 300.0, -2.0, None)
             for la, lo in together]
    many = positions_from_fixes(fixes, origin)
    few = [positions_from_fixes([f], origin)[0] for f in fixes]
    for a, b in zip(many, few, strict=True):
        assert a is not None and b is not None
        assert abs(a.x_m - b.x_m) < 1e-8 and abs(a.y_m - b.y_m) < 1e-8
        assert a.alt_m == b.alt_m == 900.0 and a.climb_mps == 2.0
