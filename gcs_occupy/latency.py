"""What the planner sees of a delayed link: every fix and report brought to when it acts.

Over a link with latency the ground station plans late twice: its telemetry and ADS-B are a
link's latency old when they arrive, and its setpoints are a link's latency late when the
vehicle flies them. The planner's course setpoints are increments on the heading it is given
(``course = theta + turn rate x lead``), so on a stale heading a turning vehicle is commanded
where it already was and turns slower than planned; over a 150 ms link the paper mission's
run-in was lost and the target escaped. So before each cycle the ground station predicts:

- each vehicle's fix flown on from when it was measured (``VehicleSnapshot.fix_age_s``)
  to the planning time plus the uplink's latency (:func:`fleet_lead_s`), along the arc of
  its present turn (:class:`TurnRates`, from its last two fixes' own time stamps);
- the target's reports dated when they were measured (:func:`measured_at`: our vehicle
  relays ADS-B a link's latency late), and the track table asked for the same time.

Pure functions of plain numbers and one small per-vehicle memory; nothing here knows a link
or a clock. With no latency measured and fresh fixes nothing moves.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable

GRAVITY_MPS2 = 9.80665
MAX_PREDICTION_S = 2.0
"""A fix is flown on at most this long: older, it says where the vehicle was, and a guess
further on would be worse than the stale fix (the link's health says it is stale)."""
MAX_TURN_SAMPLE_S = 1.0
"""Two fixes further apart than this (a gap in the telemetry) say nothing of the present
turn."""


def prediction_s(age_s: float) -> float:
    """How far (s) to fly a fix of age ``age_s`` on: 0 for unknown or negative ages, at most
    :data:`MAX_PREDICTION_S`."""
    if not math.isfinite(age_s) or age_s <= 0.0:
        return 0.0
    return min(age_s, MAX_PREDICTION_S)


def predict(x_m: float, y_m: float, alt_m: float, theta_rad: float, v_mps: float,
            climb_mps: float, turn_rate_rps: float, age_s: float
            ) -> tuple[float, float, float, float]:
    """``(x_m, y_m, alt_m, theta_rad)`` of a fix of age ``age_s`` flown on to now (planning
    frame, ``theta_rad`` counter-clockwise from east): along the arc of ``turn_rate_rps`` at
    ``v_mps``, climbing at ``climb_mps`` (see :func:`prediction_s` for how far)."""
    dt = prediction_s(age_s)
    if dt == 0.0:
        return x_m, y_m, alt_m, theta_rad
    alt = alt_m + dt * climb_mps if math.isfinite(climb_mps) else alt_m
    turn = turn_rate_rps * dt
    if abs(turn) < 1e-6:  # straight (the arc's formula divides by the rate)
        return (x_m + dt * v_mps * math.cos(theta_rad), y_m + dt * v_mps * math.sin(theta_rad),
                alt, theta_rad)
    r = v_mps / turn_rate_rps
    theta = theta_rad + turn
    return (x_m + r * (math.sin(theta) - math.sin(theta_rad)),
            y_m - r * (math.cos(theta) - math.cos(theta_rad)), alt,
            math.atan2(math.sin(theta), math.cos(theta)))


def max_turn_rate_rps(v_mps: float, bank_max_rad: float) -> float:
    """The coordinated-turn limit ``g tan(bank) / V`` (the model's ``max_turn_rate``)."""
    return GRAVITY_MPS2 * math.tan(bank_max_rad) / max(v_mps, 1.0)


class TurnRates:
    """Each vehicle's turn rate from its last two fixes, dated by the vehicle's own clock
    (``Position.t_boot_s``), so neither the link's jitter nor a lost frame between them
    bends it."""

    __slots__ = ("_last", "_rate")

    def __init__(self) -> None:
        self._last: dict[int, tuple[float, float]] = {}  # sysid -> (t_boot_s, theta_rad)
        self._rate: dict[int, float] = {}

    def rate(self, sysid: int, t_boot_s: float, theta_rad: float, limit_rps: float) -> float:
        """The turn rate (rad/s, counter-clockwise positive) with this fix, within
        ``limit_rps``; the same fix again gives the same rate."""
        last = self._last.get(sysid)
        if last is not None and last[0] == t_boot_s:
            return self._rate.get(sysid, 0.0)
        self._last[sysid] = (t_boot_s, theta_rad)
        rate = 0.0
        if last is not None and 0.0 < t_boot_s - last[0] <= MAX_TURN_SAMPLE_S:
            turned = math.remainder(theta_rad - last[1], math.tau)
            rate = max(-limit_rps, min(limit_rps, turned / (t_boot_s - last[0])))
        self._rate[sysid] = rate
        return rate


def fleet_lead_s(latencies_s: Iterable[float | None]) -> float:
    """How long after planning the fleet flies what was planned: the median one-way latency
    of the vehicles that have one measured (0 when none has), at most
    :data:`MAX_PREDICTION_S`. One time for the whole fleet and the target, so the geometry
    the planner judges is of one instant; the median, so one bad link does not move the rest."""
    known = [lat for lat in latencies_s if lat is not None and math.isfinite(lat) and lat > 0.0]
    if not known:
        return 0.0
    return min(statistics.median(known), MAX_PREDICTION_S)


def measured_at(arrival_s: float, latency_s: float | None) -> float:
    """When a report that arrived at ``arrival_s`` over a link of one-way ``latency_s`` was
    measured (its arrival when the latency is not known)."""
    if latency_s is None or not math.isfinite(latency_s) or latency_s <= 0.0:
        return arrival_s
    return arrival_s - min(latency_s, MAX_PREDICTION_S)
