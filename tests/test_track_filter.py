"""The IMM track filter's prediction (gcs_occupy.track_filter): on floats, the numbers of the
state arrays' formula bit for bit."""

from __future__ import annotations

import math

import numpy as np

from gcs_occupy.track_filter import CT, CV, FilterParams, ImmFilter, _ct_step


def _predict_on_arrays(f: ImmFilter, t_s: float) -> tuple[float, float, float, float]:
    """The prediction as the filter's rows give it (numpy), the reference."""
    assert f.t_s is not None
    dt = max(t_s - f.t_s, 0.0)
    cv = f.x[CV].copy()
    cv[0] += dt * cv[2]
    cv[1] += dt * cv[3]
    ct = _ct_step(f.x[CT], dt)[0]
    est = f.mu[CV] * cv + f.mu[CT] * ct
    return (float(est[0]), float(est[1]),
            math.atan2(float(est[3]), float(est[2])) % (2.0 * math.pi),
            math.hypot(float(est[2]), float(est[3])))


def test_prediction_is_the_array_formula_bit_for_bit() -> None:
    rng = np.random.default_rng(4)
    f = ImmFilter(FilterParams())
    t, x, y, theta, v, turned = 0.0, 0.0, 0.0, 0.3, 300.0, 0
    for k in range(300):
        t += float(rng.uniform(0.2, 1.5))
        theta += 0.05 if k % 40 < 20 else -0.03  # a weave: the CT model's turn rate moves
        x += v * math.cos(theta) + float(rng.normal(0.0, 20.0))
        y += v * math.sin(theta) + float(rng.normal(0.0, 20.0))
        f.update(t, x, y, theta, v + float(rng.normal(0.0, 3.0)))
        turned += abs(float(f.x[CT, 4])) > 1e-3
        for ahead in (0.0, 0.05, 0.7, 4.0):
            assert f.predict(t + ahead) == _predict_on_arrays(f, t + ahead)
    assert turned > 100
