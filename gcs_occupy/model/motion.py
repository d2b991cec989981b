"""Predicting a target's path from its track's heading history: straight, turning or weaving.

Pure numpy, no state. The planner keeps the history (times and unwrapped headings of one
track) and asks :func:`fit_heading` for a model each cycle, then :func:`predict_path` for the
path over its run-in horizon.

The model is ``theta(t) = c0 + c1 t + a sin(w t) + b cos(w t)`` with ``t`` relative to the
latest sample: ``c1`` a steady turn rate (0 for a straight target), the sinusoid a weave of
period ``2 pi / w`` (a sinusoidal turn rate integrates to a sinusoidal heading). For each trial
period the four coefficients are a linear least-squares fit, all periods solved in one
batched call; the weave is kept only when it explains the history much better than the
steady turn (else the straight/turn model is returned, so a straight target is predicted
straight exactly, not as a tiny fitted wiggle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._types import FloatArray

#: Trial weave periods (s): the shortest a fighter flies to the longest worth modelling.
WEAVE_PERIODS_S = np.geomspace(15.0, 150.0, 40)
#: A weave must cut the steady-turn fit's RMS heading residual by this factor and have this
#: amplitude at least, else the target is taken as straight or in a steady turn.
_WEAVE_GAIN = 4.0
_WEAVE_MIN_AMPLITUDE_RAD = np.radians(2.0)
#: The steady turn rate is taken from the last few seconds only (a turn may just have begun).
_TURN_WINDOW_S = 6.0
_TURN_MIN_RATE_RADPS = np.radians(0.2)
#: A history this close to its best line (RMS) cannot fit a weave that is kept: a sinusoid
#: of _WEAVE_MIN_AMPLITUDE_RAD leaves at least 0.44 of it (RMS) about the best line over a
#: whole period, and the fitted amplitude is bounded by a small multiple of the residual. So
#: the batched fits are skipped below it (an eighth of the amplitude): the same answer.
_NO_WEAVE_RMS_RAD = _WEAVE_MIN_AMPLITUDE_RAD / 8.0


@dataclass(frozen=True)
class HeadingFit:
    """``theta(t) = heading_rad + turn_rate_radps t + a sin(w t) + b cos(w t) - b`` for
    ``t >= 0`` after the latest sample (the ``- b`` makes ``theta(0)`` the latest heading).
    ``mean_heading_rad`` is the heading the weave swings about, now (``heading_rad`` when
    there is no weave)."""

    heading_rad: float
    turn_rate_radps: float
    weave_a_rad: float = 0.0
    weave_b_rad: float = 0.0
    weave_w_radps: float = 0.0

    @property
    def weaving(self) -> bool:
        return self.weave_w_radps > 0.0

    @property
    def straight(self) -> bool:
        return not self.weaving and self.turn_rate_radps == 0.0

    @property
    def mean_heading_rad(self) -> float:
        return self.heading_rad - self.weave_b_rad

    def advanced(self, age_s: float, heading_rad: float) -> HeadingFit:
        """The same motion ``age_s`` after the latest sample, anchored at ``heading_rad`` (the
        track's heading now): the weave's phase moves on, the turn rate stays."""
        if not self.weaving:
            return HeadingFit(heading_rad, self.turn_rate_radps)
        c, s = np.cos(self.weave_w_radps * age_s), np.sin(self.weave_w_radps * age_s)
        a, b = self.weave_a_rad, self.weave_b_rad
        return HeadingFit(heading_rad, self.turn_rate_radps, float(a * c - b * s),
                          float(a * s + b * c), self.weave_w_radps)

    def heading_at(self, t_s: FloatArray) -> FloatArray:
        """Predicted heading (rad, unwrapped) at ``t_s`` (any shape) after the latest sample."""
        wt = self.weave_w_radps * t_s
        return np.asarray(self.heading_rad + self.turn_rate_radps * t_s
                          + self.weave_a_rad * np.sin(wt)
                          + self.weave_b_rad * (np.cos(wt) - 1.0))


def fit_heading(t_s: FloatArray, theta_rad: FloatArray) -> HeadingFit:
    """Fit the heading model to a history: ``t_s`` (N,) increasing, ``theta_rad`` (N,)
    unwrapped. Fewer than 3 samples: straight at the latest heading."""
    t = np.asarray(t_s, dtype=float)
    th = np.asarray(theta_rad, dtype=float)
    last = float(th[-1]) if th.size else 0.0
    if th.size < 3:
        return HeadingFit(last, 0.0)
    tau = t - t[-1]  # <= 0
    recent = tau >= -_TURN_WINDOW_S
    rate = 0.0
    if int(recent.sum()) >= 3:
        rate = float(np.polyfit(tau[recent], th[recent], 1)[0])
        if abs(rate) < _TURN_MIN_RATE_RADPS:
            rate = 0.0
    steady = HeadingFit(last, rate)
    span = float(-tau[0])
    periods = WEAVE_PERIODS_S[span >= WEAVE_PERIODS_S]  # at least one whole period seen
    if periods.size == 0:
        return steady
    # Steady-turn residual over the whole history (line fit), the weave's benchmark.
    line = np.polyfit(tau, th, 1)
    rms_line = float(np.sqrt(np.mean((np.polyval(line, tau) - th) ** 2)))
    if rms_line < _NO_WEAVE_RMS_RAD:
        return steady
    coef, resid = _weave_fits(tau, th, 2.0 * np.pi / periods)
    best = int(np.argmin(resid))
    # Refine between the neighbours of the best trial period (the grid is ~6 % apart; a
    # period off by 3 % puts the predicted heading 10 degrees off within one period).
    lo, hi = periods[max(best - 1, 0)], periods[min(best + 1, periods.size - 1)]
    fine = 2.0 * np.pi / np.linspace(lo, hi, 25)
    coef, resid = _weave_fits(tau, th, fine)
    best = int(np.argmin(resid))
    w_best = float(fine[best])
    _, c1, a, b = (float(c) for c in coef[best])
    if not (np.hypot(a, b) >= _WEAVE_MIN_AMPLITUDE_RAD
            and resid[best] * _WEAVE_GAIN <= rms_line):
        return steady
    # Anchor at the latest sample: theta(0) = last.
    return HeadingFit(last, c1, a, b, w_best)


def _weave_fits(tau: FloatArray, th: FloatArray, w: FloatArray) -> tuple[FloatArray,
                                                                          FloatArray]:
    """Least-squares ``(c0, c1, a, b)`` (P, 4) and the RMS residual (P,) for each trial
    angular frequency ``w`` (P,), one batched solve."""
    wt = w[:, None] * tau[None, :]  # (P, N)
    design = np.stack([np.ones_like(wt), np.broadcast_to(tau, wt.shape), np.sin(wt),
                       np.cos(wt)], -1)  # (P, N, 4)
    gram = design.transpose(0, 2, 1) @ design  # (P, 4, 4)
    rhs = design.transpose(0, 2, 1) @ th  # (P, 4)
    coef = np.linalg.solve(gram + 1e-9 * np.eye(4), rhs[..., None])[..., 0]
    resid = np.sqrt(np.mean(((design @ coef[..., None])[..., 0] - th) ** 2, axis=-1))
    return coef, resid


def predict_path(fit: HeadingFit, v_mps: float, t_s: FloatArray) -> tuple[FloatArray, FloatArray,
                                                                          FloatArray]:
    """The target's predicted ``(x, y, dtheta)`` (each (K,)) at ``t_s`` (K,), from ``0``
    evenly spaced, in its frame now (at the origin, heading 0): its heading turns by
    ``dtheta``, its position integrates ``v_mps`` along the heading at the midpoints."""
    t = np.asarray(t_s, dtype=float)
    dth = fit.heading_at(t) - fit.heading_rad
    mid = fit.heading_at(0.5 * (t[1:] + t[:-1])) - fit.heading_rad
    step = v_mps * np.diff(t)
    x = np.concatenate([[0.0], np.cumsum(step * np.cos(mid))])
    y = np.concatenate([[0.0], np.cumsum(step * np.sin(mid))])
    return x, y, dth
