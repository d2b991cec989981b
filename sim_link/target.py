"""The enemy aircraft: the mission's scripted motion as a pure ``step(dt, uav_xy)``.

Motions (``mission.enemy.motion``):

- ``straight``: constant heading and speed (the paper's example).
- ``turn``: a steady turn at ``turn_rate_deg_s`` (clipped to the bank limit).
- ``weave``: a sinusoidal turn rate of amplitude ``turn_rate_deg_s`` (or the bank limit
  when that is 0) and period ``weave_period_s``.
- ``pursue``: turns at up to its bank limit toward the nearest live UAV.

How the vehicles see it: :class:`TargetReport` (ground track and ground speed, as ADS-B
reports them). Exact, every physics step, unless the mission's realism asks for a
:class:`TargetSensor`: measurements at ``target_rate_hz`` with Gaussian position and
velocity noise, each lost with ``target_dropout`` probability, and reported
``target_latency_s`` after it was taken.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from gcs_occupy.mission import Enemy, Realism
from gcs_occupy.model import max_turn_rate, unicycle_step, wrap_pi

from .physics import UnicycleRow


@dataclass
class Target:
    """The target's state in the planning frame (ENU metres, math heading)."""

    name: str
    icao_address: int
    motion: str
    x_m: float
    y_m: float
    theta_rad: float
    v_mps: float
    alt_m: float
    bank_max_rad: float
    turn_rate_radps: float
    weave_period_s: float
    alive: bool = True
    t_s: float = 0.0
    u_radps: float = 0.0

    @classmethod
    def from_enemy(cls, e: Enemy) -> Target:
        return cls(
            name=e.name, icao_address=e.icao_address, motion=e.motion, x_m=e.x_m, y_m=e.y_m,
            theta_rad=e.theta_rad, v_mps=e.speed_mps, alt_m=e.alt_m, bank_max_rad=e.bank_max_rad,
            turn_rate_radps=e.turn_rate_radps, weave_period_s=e.weave_period_s,
        )

    @property
    def u_max_radps(self) -> float:
        key = (self.v_mps, self.bank_max_rad)
        if getattr(self, "_u_max_key", None) != key:
            self._u_max_key = key
            self._u_max = float(max_turn_rate(self.v_mps, self.bank_max_rad))
        return self._u_max

    def turn_command(self, uav_xy: np.ndarray) -> float:
        """Turn-rate command of the scripted motion at the current time, rad/s."""
        u_max = self.u_max_radps
        if self.motion == "turn":
            return float(np.clip(self.turn_rate_radps, -u_max, u_max))
        if self.motion == "weave":
            amplitude = abs(self.turn_rate_radps) or u_max
            amplitude = min(amplitude, u_max)
            return amplitude * math.sin(2.0 * math.pi * self.t_s / self.weave_period_s)
        if self.motion == "pursue" and uav_xy.size:
            d = np.hypot(uav_xy[:, 0] - self.x_m, uav_xy[:, 1] - self.y_m)
            j = int(np.argmin(d))
            xi = math.atan2(uav_xy[j, 1] - self.y_m, uav_xy[j, 0] - self.x_m)
            error = float(wrap_pi(xi - self.theta_rad))
            return u_max * max(-1.0, min(1.0, error / 0.2))
        return 0.0

    def unicycle_row(self, uav_xy: np.ndarray) -> UnicycleRow | None:
        """This step's unicycle inputs, to integrate with the fleet; None when destroyed."""
        if not self.alive:
            return None
        self.u_radps = self.turn_command(uav_xy) if self.motion != "straight" else 0.0
        return UnicycleRow((self.x_m, self.y_m, self.theta_rad, self.v_mps),
                           self.v_mps, self.u_radps, self.v_mps, self.v_mps, 1.0,
                           self.u_max_radps)

    def apply(self, row: tuple[float, float, float, float] | None, dt_s: float) -> None:
        """Take the new ``(x, y, theta, v)`` integrated by the fleet's step."""
        if row is not None and self.alive:
            self.x_m, self.y_m, self.theta_rad, self.v_mps = (float(c) for c in row)
        self.t_s += dt_s

    def step(self, dt_s: float, uav_xy: np.ndarray) -> None:
        """Advance by ``dt_s``; ``uav_xy`` (k, 2) are the live UAVs (for ``pursue``)."""
        if not self.alive or dt_s <= 0.0:
            self.t_s += max(dt_s, 0.0)
            return
        u = self.turn_command(uav_xy)
        new = unicycle_step(
            np.array([self.x_m, self.y_m, self.theta_rad, self.v_mps]), self.v_mps, u, dt_s,
            self.v_mps, self.v_mps, 1.0, self.u_max_radps,
        )
        self.x_m, self.y_m, self.theta_rad, self.v_mps = (float(c) for c in new)
        self.u_radps = u
        self.t_s += dt_s


@dataclass(frozen=True)
class TargetReport:
    """The target as the vehicles report it: position, ground track (math heading of the
    ground velocity) and ground speed at ``t_obs_s``. ``seq`` grows with every new report,
    so a forwarder sends each one once."""

    seq: int
    t_obs_s: float
    x_m: float
    y_m: float
    alt_m: float
    theta_rad: float
    v_mps: float


def report_of(seq: int, t_s: float, x_m: float, y_m: float, alt_m: float, vx_mps: float,
              vy_mps: float) -> TargetReport:
    """A report from a ground velocity ``(east, north)``."""
    theta = math.atan2(vy_mps, vx_mps) % (2.0 * math.pi)
    return TargetReport(seq, t_s, x_m, y_m, alt_m, theta, math.hypot(vx_mps, vy_mps))


class TargetSensor:
    """The target measured at a rate, with noise, dropouts and latency; seeded.

    :meth:`step` after each physics step: a measurement is due every ``1 / target_rate_hz``
    (the first at the first step); each draws its dropout and its four noise values (east,
    north position; east, north velocity) whether or not it is lost, so the draws do not
    depend on the dropout rate. A kept measurement becomes :attr:`current`
    ``target_latency_s`` later.
    """

    def __init__(self, realism: Realism, rng: np.random.Generator) -> None:
        self.interval_s = 1.0 / realism.target_rate_hz
        self.sigma_m = realism.target_sigma_m
        self.sigma_mps = realism.target_sigma_mps
        self.latency_s = realism.target_latency_s
        self.dropout = realism.target_dropout
        self.rng = rng
        self.next_s = 0.0
        self.taken = 0
        self.dropped = 0
        self.current: TargetReport | None = None
        self._pending: deque[tuple[float, TargetReport]] = deque()

    def step(self, t_s: float, target: Target, v_ground_xy_mps: tuple[float, float]) -> None:
        """Measure the target if one is due at ``t_s``; deliver what is ``latency_s`` old."""
        if target.alive and t_s + 1e-9 >= self.next_s:
            self.next_s = max(self.next_s + self.interval_s, t_s)
            self.taken += 1
            lost = float(self.rng.random()) < self.dropout
            n = self.rng.standard_normal(4)
            if lost:
                self.dropped += 1
            else:
                sp, sv = self.sigma_m, self.sigma_mps
                self._pending.append((t_s + self.latency_s, report_of(
                    self.taken, t_s, target.x_m + sp * float(n[0]),
                    target.y_m + sp * float(n[1]), target.alt_m,
                    v_ground_xy_mps[0] + sv * float(n[2]),
                    v_ground_xy_mps[1] + sv * float(n[3]))))
        pending = self._pending
        while pending and pending[0][0] <= t_s + 1e-9:
            self.current = pending.popleft()[1]
