"""Target tracking filter: an IMM of a constant-velocity and a coordinated-turn model.

Pure numpy, no clocks: times are mission seconds passed in. The track table
(:class:`gcs_occupy.tracks.TrackTable`) keeps one :class:`ImmFilter` per track when it is
given a filter factory (:func:`filter_for`), feeds it every believed report and predicts
with it for the planner, so a noisy, late or thinned report stream becomes a smooth
estimate and a turning (weaving) target is predicted along its turn.

State ``[x_m, y_m, vx_mps, vy_mps, omega_radps]`` in the planning frame (east, north; omega
counter-clockwise). Measurements are a report's position and velocity (its ground track
and speed as a vector), with independent noise ``sigma_m`` per position axis and
``sigma_mps`` per velocity axis.

- **CV**: straight flight, white acceleration noise ``accel_cv_mps2``; its ``omega`` is
  held at 0 (so mixing pulls the turn rate toward 0 as the straight model wins).
- **CT**: a coordinated turn at ``omega`` (the exact rotation of the velocity over the
  step), white acceleration noise ``accel_ct_mps2`` and a random walk of ``omega`` with
  rate ``turn_accel_radps2``, ``omega`` clipped to the target's bank-limited turn rate.
- **IMM** (Blom & Bar-Shalom): mode switches with mean sojourn ``sojourn_s``; per report:
  mix, predict (CT by its Jacobian: an EKF), update, reweigh by the likelihoods.
- A report whose innovation is far outside both models (normalised innovation squared
  above ``gate_nis``: a new contact under an old id, a corrupted report) restarts the
  filter from it, as a table without a filter would simply take it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .mission import Mission
from .model import max_turn_rate
from .model._types import FloatArray

CV, CT = 0, 1
_H = np.hstack([np.eye(4), np.zeros((4, 1))])
_EYE5 = np.eye(5)
_EYE5.flags.writeable = False
_H.flags.writeable = False
_SMALL_OMEGA_RAD = 1e-6
"""Below this turn angle over a step the CT model uses its series limit."""
_OMEGA_FLOOR_VAR = 1e-10
"""The CV model's omega variance (held at 0): keeps its covariance positive definite."""


@dataclass(frozen=True)
class FilterParams:
    """Noise and model constants; the defaults suit an aircraft reported by ADS-B."""

    sigma_m: float = 30.0
    sigma_mps: float = 5.0
    accel_cv_mps2: float = 0.5
    accel_ct_mps2: float = 2.0
    turn_accel_radps2: float = 0.01
    omega_max_radps: float = 0.1
    sojourn_s: float = 20.0
    gate_nis: float = 200.0
    latency_s: float = 0.0
    """How long a report takes from measurement to the table (assumed, not measured): a
    report stamped ``t`` is taken as observed at ``t - latency_s``."""


class ImmFilter:
    """One track's IMM (CV + CT) filter; see the module docstring."""

    def __init__(self, params: FilterParams) -> None:
        self.p = params
        self.t_s: float | None = None
        self.x = np.zeros((2, 5))
        self.P = np.zeros((2, 5, 5))
        self.mu = np.array([0.8, 0.2])
        self.R = np.diag([params.sigma_m ** 2] * 2 + [params.sigma_mps ** 2] * 2)
        self.restarts = 0
        self._last_z: tuple[float, ...] | None = None
        # _predict's matrices of dt alone, per model: (dt, F (CV only), Q)
        self._fixed: dict[int, tuple[float, FloatArray, FloatArray]] = {}

    # -- what comes in ----------------------------------------------------------------
    def update(self, t_s: float, x_m: float, y_m: float, theta_rad: float, v_mps: float
               ) -> None:
        """A report stamped ``t_s`` (observed ``latency_s`` earlier): position, ground track
        and ground speed."""
        t_s -= self.p.latency_s
        z = np.array([x_m, y_m, v_mps * math.cos(theta_rad), v_mps * math.sin(theta_rad)])
        key = (x_m, y_m, theta_rad, v_mps)
        if self.t_s is None:
            self._start(t_s, z, key)
            return
        if key == self._last_z or t_s < self.t_s:
            return  # the same report forwarded again, or one older than the state
        dt = t_s - self.t_s
        x0, P0, c = self._mix(dt)
        xs = np.empty((2, 5))
        Ps = np.empty((2, 5, 5))
        like = np.empty(2)
        nis = np.empty(2)
        for j in (CV, CT):
            xp, Pp = self._predict(j, x0[j], P0[j], dt)
            nu = z - xp[:4]
            S = Pp[:4, :4] + self.R
            S_inv = np.linalg.inv(S)
            K = Pp[:, :4] @ S_inv
            xs[j] = xp + K @ nu
            Ps[j] = (_EYE5 - K @ _H) @ Pp
            nis[j] = float(nu @ S_inv @ nu)
            like[j] = math.exp(-0.5 * min(nis[j], 700.0)) / math.sqrt(
                (2.0 * math.pi) ** 4 * float(np.linalg.det(S)))
        if float(nis.min()) > self.p.gate_nis:
            self.restarts += 1
            self._start(t_s, z, key)
            return
        xs[CV, 4] = 0.0
        xs[CT, 4] = float(np.clip(xs[CT, 4], -self.p.omega_max_radps, self.p.omega_max_radps))
        w = like * c
        total = float(w.sum())
        self.mu = w / total if total > 0.0 and math.isfinite(total) else c
        self.x, self.P, self.t_s, self._last_z = xs, Ps, t_s, key

    def _start(self, t_s: float, z: FloatArray, key: tuple[float, ...]) -> None:
        p = self.p
        x = np.append(z, 0.0)
        P = np.diag([p.sigma_m ** 2] * 2 + [p.sigma_mps ** 2] * 2
                    + [(0.5 * p.omega_max_radps) ** 2])
        self.x = np.stack([x, x])
        self.P = np.stack([P, P])
        self.P[CV, 4, 4] = _OMEGA_FLOOR_VAR
        self.mu = np.array([0.8, 0.2])
        self.t_s, self._last_z = t_s, key

    # -- the IMM steps ------------------------------------------------------------------
    def _mix(self, dt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Each model's mixed initial state and covariance; the predicted mode weights."""
        switch = 1.0 - math.exp(-max(dt, 0.0) / self.p.sojourn_s)
        trans = np.array([[1.0 - switch, switch], [switch, 1.0 - switch]])  # [from, to]
        c = self.mu @ trans
        weights = trans * self.mu[:, None] / np.maximum(c[None, :], 1e-300)  # [from, to]
        x0 = weights.T @ self.x
        P0 = np.empty((2, 5, 5))
        for j in (CV, CT):
            d = self.x - x0[j]
            P0[j] = np.einsum("i,ijk->jk", weights[:, j],
                              self.P + d[:, :, None] * d[:, None, :])
        return x0, P0, c

    def _predict(self, model: int, x: FloatArray, P: FloatArray, dt: float
                 ) -> tuple[FloatArray, FloatArray]:
        p = self.p
        if dt <= 0.0:
            return x.copy(), P.copy()
        # The matrices that depend on dt alone, built once per report interval (read-only).
        fixed = self._fixed.get(model)
        if fixed is None or fixed[0] != dt:
            if model == CV:
                F = np.eye(5)
                F[0, 2] = F[1, 3] = dt
                F[4, 4] = 0.0
                Q = _accel_noise(p.accel_cv_mps2, dt)
                Q[4, 4] = _OMEGA_FLOOR_VAR
            else:
                F = np.empty((0, 0))  # the CT model's is its Jacobian, per state
                Q = _accel_noise(p.accel_ct_mps2, dt)
                Q[4, 4] = p.turn_accel_radps2 ** 2 * dt
            F.flags.writeable = Q.flags.writeable = False
            fixed = self._fixed[model] = (dt, F, Q)
        _, F, Q = fixed
        if model == CV:
            xp = F @ x
        else:
            xp, F = _ct_step(x, dt)
        Pp = F @ P @ F.T + Q
        return xp, 0.5 * (Pp + Pp.T)

    # -- what goes out ------------------------------------------------------------------
    def state(self) -> FloatArray:
        """The combined estimate ``[x, y, vx, vy, omega]`` at the last report's observation."""
        combined: FloatArray = self.mu @ self.x
        return combined

    @property
    def omega_radps(self) -> float:
        """The estimated turn rate (the CT model's, weighted by its probability)."""
        return float(self.mu[CT] * self.x[CT, 4])

    def predict(self, t_s: float) -> tuple[float, float, float, float]:
        """``(x_m, y_m, theta_rad, v_mps)`` predicted to ``t_s`` (the models' means, each
        flown by its own dynamics, weighted by the mode probabilities)."""
        if self.t_s is None:
            raise ValueError("no report yet")
        dt = max(t_s - self.t_s, 0.0)
        # On Python floats: the same IEEE operations as on the state's rows.
        (cx, cy, cvx, cvy, _), ct_row = self.x.tolist()
        cx += dt * cvx
        cy += dt * cvy
        tx, ty, tvx, tvy = _ct_position_velocity(ct_row, dt)
        mu_cv, mu_ct = self.mu.tolist()
        ex, ey = mu_cv * cx + mu_ct * tx, mu_cv * cy + mu_ct * ty
        evx, evy = mu_cv * cvx + mu_ct * tvx, mu_cv * cvy + mu_ct * tvy
        return (ex, ey, math.atan2(evy, evx) % (2.0 * math.pi), math.hypot(evx, evy))


def _accel_noise(accel_mps2: float, dt: float) -> FloatArray:
    """Discrete white-acceleration process noise for ``[x, y, vx, vy, omega]`` (omega 0)."""
    q = accel_mps2 ** 2
    Q = np.zeros((5, 5))
    Q[0, 0] = Q[1, 1] = q * dt ** 3 / 3.0
    Q[0, 2] = Q[2, 0] = Q[1, 3] = Q[3, 1] = q * dt ** 2 / 2.0
    Q[2, 2] = Q[3, 3] = q * dt
    return Q


def _ct_coefficients(w: float, dt: float) -> tuple[float, float, float, float]:
    """``sin(w dt)/w``, ``(1 - cos(w dt))/w`` and their derivatives in ``w``."""
    a = w * dt
    if abs(a) < _SMALL_OMEGA_RAD:
        return dt, 0.5 * w * dt * dt, -w * dt ** 3 / 3.0, 0.5 * dt * dt
    s, c = math.sin(a), math.cos(a)
    return s / w, (1.0 - c) / w, (dt * c * w - s) / (w * w), (dt * s * w - (1.0 - c)) / (w * w)


def _ct_position_velocity(x: list[float], dt: float) -> tuple[float, float, float, float]:
    """:func:`_ct_mean`'s position and velocity, on floats (no Jacobian)."""
    px, py, vx, vy, w = x
    sw, cw, _, _ = _ct_coefficients(w, dt)
    s, c = math.sin(w * dt), math.cos(w * dt)
    return (px + sw * vx - cw * vy, py + cw * vx + sw * vy, c * vx - s * vy, s * vx + c * vy)


def _ct_step(x: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """The coordinated turn over ``dt``: the new state and its Jacobian."""
    px, py, vx, vy, w = (float(v) for v in x)
    sw, cw, dsw, dcw = _ct_coefficients(w, dt)
    s, c = math.sin(w * dt), math.cos(w * dt)
    new = np.array([px + sw * vx - cw * vy, py + cw * vx + sw * vy,
                    c * vx - s * vy, s * vx + c * vy, w])
    F = np.array([
        [1.0, 0.0, sw, -cw, dsw * vx - dcw * vy],
        [0.0, 1.0, cw, sw, dcw * vx + dsw * vy],
        [0.0, 0.0, c, -s, -dt * (s * vx + c * vy)],
        [0.0, 0.0, s, c, dt * (c * vx - s * vy)],
        [0.0, 0.0, 0.0, 0.0, 1.0],
    ])
    return new, F


def params_for(mission: Mission) -> FilterParams:
    """The filter for a mission's target: the report noise it assumes (``[planner]
    track_sigma_m``, ``track_sigma_mps``) and the enemy's bank-limited turn rate."""
    e, p = mission.enemy, mission.planner
    return FilterParams(sigma_m=p.track_sigma_m, sigma_mps=p.track_sigma_mps,
                        omega_max_radps=float(max_turn_rate(e.speed_mps, e.bank_max_rad)),
                        latency_s=p.track_latency_s)


def filter_for(mission: Mission) -> Callable[[], ImmFilter] | None:
    """A factory of one track's filter, or None when the mission's ``[planner]
    track_filter`` is ``none`` (the table then extrapolates the last report)."""
    if mission.planner.track_filter == "none":
        return None
    params = params_for(mission)
    return lambda: ImmFilter(params)
