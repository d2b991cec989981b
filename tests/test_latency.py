"""Latency compensation (gcs_occupy.latency): fixes flown on along their turn, reports dated
when measured, one lead time for the fleet. The closed loop through a 150 ms link is
tests/test_station_link.py::test_the_paper_mission_through_twenty_percent_loss_and_150_ms_latency.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_occupy import latency
from gcs_occupy.latency import TurnRates, fleet_lead_s, measured_at, predict
from gcs_occupy.model import max_turn_rate


def test_a_straight_fix_flies_on_along_its_heading_and_climbs() -> None:
    theta = math.radians(30.0)
    x, y, alt, th = predict(100.0, -50.0, 1000.0, theta, 450.0, 10.0, 0.0, 0.2)
    assert (x, y) == pytest.approx((100.0 + 90.0 * math.cos(theta), -50.0 + 90.0 * math.sin(theta)))
    assert alt == pytest.approx(1002.0) and th == theta


def test_a_turning_fix_flies_on_along_its_arc() -> None:
    """The prediction stays on the turn's circle, its heading advanced by rate x age, and it
    is where many small steps of the same turn end up (the straight prediction is not)."""
    x0, y0, theta0, v, rate, age = 500.0, 800.0, math.radians(80.0), 450.0, -0.08, 0.45
    x, y, _, th = predict(x0, y0, 0.0, theta0, v, 0.0, rate, age)
    r = v / rate
    cx, cy = x0 - r * math.sin(theta0), y0 + r * math.cos(theta0)  # the turn's centre
    assert math.hypot(x - cx, y - cy) == pytest.approx(abs(r))
    assert th == pytest.approx(theta0 + rate * age)
    n = 10_000
    dt = age / n
    headings = theta0 + rate * dt * (np.arange(n) + 0.5)
    stepped = (x0 + v * dt * np.cos(headings).sum(), y0 + v * dt * np.sin(headings).sum())
    assert math.hypot(x - stepped[0], y - stepped[1]) < 1e-3
    xs, ys, _, _ = predict(x0, y0, 0.0, theta0, v, 0.0, 0.0, age)
    assert math.hypot(xs - stepped[0], ys - stepped[1]) > 3.0  # 0.45 s of a turn matters


def test_the_heading_stays_within_pi() -> None:
    _, _, _, th = predict(0.0, 0.0, 0.0, math.pi - 0.01, 300.0, 0.0, 0.1, 1.0)
    assert th == pytest.approx(-math.pi + 0.09)


@pytest.mark.parametrize("age_s", [math.inf, math.nan, -0.5, 0.0])
def test_an_unknown_or_negative_age_moves_nothing(age_s: float) -> None:
    assert predict(1.0, 2.0, 3.0, 0.4, 450.0, 5.0, 0.05, age_s) == (1.0, 2.0, 3.0, 0.4)


def test_a_stale_fix_is_flown_on_no_further_than_the_limit() -> None:
    far = predict(0.0, 0.0, 0.0, 0.0, 400.0, 0.0, 0.0, 30.0)
    assert far[0] == pytest.approx(400.0 * latency.MAX_PREDICTION_S)


def test_turn_rate_from_the_fixes_own_times() -> None:
    turns = TurnRates()
    limit = 0.2
    assert turns.rate(1, 10.0, 0.5, limit) == 0.0  # one fix: no turn known
    assert turns.rate(1, 10.1, 0.49, limit) == pytest.approx(-0.1)
    assert turns.rate(1, 10.1, 0.49, limit) == pytest.approx(-0.1)  # the same fix again
    # across +-pi: a small left turn, not a turn of almost a whole circle
    turns.rate(2, 5.0, math.pi - 0.005, limit)
    assert turns.rate(2, 5.1, -math.pi + 0.005, limit) == pytest.approx(0.1)
    # faster than the airframe can turn (a noisy heading): held to the limit
    assert turns.rate(1, 10.2, 0.89, limit) == pytest.approx(limit)
    # a gap in the telemetry says nothing of the present turn, nor a clock going back
    assert turns.rate(1, 12.0, 1.5, limit) == 0.0
    assert turns.rate(1, 11.0, 1.6, limit) == 0.0
    assert turns.rate(3, 0.0, 0.0, limit) == 0.0


def test_the_turn_limit_is_the_models() -> None:
    for v, bank in ((450.0, math.radians(75.0)), (300.0, math.radians(30.0))):
        assert latency.max_turn_rate_rps(v, bank) == pytest.approx(float(max_turn_rate(v, bank)))


def test_one_lead_for_the_fleet_the_median_of_the_measured_latencies() -> None:
    assert fleet_lead_s([]) == 0.0 and fleet_lead_s([None, None]) == 0.0
    assert fleet_lead_s([0.15, None, 0.2]) == pytest.approx(0.175)
    assert fleet_lead_s([0.15, 0.16, 9.0]) == pytest.approx(0.16)  # one bad link
    assert fleet_lead_s([math.nan, -1.0, 0.1]) == pytest.approx(0.1)
    assert fleet_lead_s([30.0]) == latency.MAX_PREDICTION_S


def test_a_report_is_dated_when_it_was_measured() -> None:
    assert measured_at(12.0, 0.15) == pytest.approx(11.85)
    assert measured_at(12.0, None) == 12.0 and measured_at(12.0, math.nan) == 12.0
    assert measured_at(12.0, 0.0) == 12.0
    assert measured_at(12.0, 60.0) == pytest.approx(12.0 - latency.MAX_PREDICTION_S)
