"""The planner away from the paper's one geometry (issue 10 item 5), in the in-process runner.

Each variant used to fail: a 480 m/s target never left TRACK (timeout); headings 200 and 250
degrees escaped; a weaving target shot a UAV down; a pursuing target held one in its radar's
sector for 15.6 s. Each engagement costs one in-process run (about 2 s), so the variants are
few: the extremes of the batch's speed range, the heading spread, and the motions.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from gcs_occupy.batch import draw_scenario, load_batch_spec, scenario_mission
from gcs_occupy.engagement import run_engagement
from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.model.motion import fit_heading, predict_path
from gcs_occupy.planner import Planner
from gcs_occupy.protocol import Outcome

MISSION_PATH = Path(__file__).resolve().parents[1] / "missions" / "paper_6_3.toml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION_PATH)


def _enemy(mission: Mission, **changes: object) -> Mission:
    return dataclasses.replace(mission, enemy=dataclasses.replace(mission.enemy, **changes))


VARIANTS = {
    "speed 480 m/s": {"speed_mps": 480.0},
    "speed 600 m/s": {"speed_mps": 600.0},
    "heading +25 deg": {"delta_heading_deg": 25.0},
    "heading -25 deg": {"delta_heading_deg": -25.0},
    "weave 3 deg/s": {"motion": "weave", "turn_rate_radps": math.radians(3.0)},
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_variant_destroyed_with_no_loss_no_lock_and_safe_separation(mission, name):
    changes = dict(VARIANTS[name])
    delta = changes.pop("delta_heading_deg", 0.0)
    assert isinstance(delta, float)
    variant = _enemy(mission, theta_rad=mission.enemy.theta_rad + math.radians(delta),
                     **changes)
    r = run_engagement(variant, seed=1)
    assert r.outcome is Outcome.TARGET_DESTROYED, (name, r.summary())
    assert r.losses == [], (name, r.summary())
    assert r.max_exposure_s < variant.enemy.lock_time_s, (name, r.summary())
    assert r.min_separation_m >= variant.planner.safe_distance_m, (name, r.summary())
    for rel in r.releases:
        assert rel.m == 0.0 and rel.range_m <= variant.ours.missile_range_m
        assert variant.planner.p_release <= rel.P


def test_pursuing_target_destroyed_with_no_loss(mission):
    # What holds today against a pursuer; its sector exposure (13 s) is still above the lock
    # time: the open part of issue 10 item 5 (the UAV it pursues cannot leave a nose that
    # follows it once inside its radar range; a tactic that keeps it out is still to come).
    variant = _enemy(mission, motion="pursue", turn_rate_radps=math.radians(3.0))
    r = run_engagement(variant, seed=1)
    assert r.outcome is Outcome.TARGET_DESTROYED, r.summary()
    assert r.losses == [], r.summary()
    assert r.min_separation_m >= variant.planner.safe_distance_m, r.summary()


@pytest.mark.parametrize("scenario", [4, 31])
def test_batch_scenario_keeps_the_safe_distance(scenario):
    # Scenarios of `occupy batch missions/paper_6_3.toml --seed 1` where two UAVs came within
    # 211 m (a wingman for its slot crossing a leader turning onto its lane, then UAVs on
    # converging turns): the deconfliction predicted straight lines along the commanded
    # courses, which a 5.5 km turn radius takes some 25 s to reach.
    spec, _ = load_batch_spec(MISSION_PATH, seed=1)
    s = draw_scenario(spec, scenario)
    m = scenario_mission(spec, s)
    r = run_engagement(m, planner=Planner(m))
    assert r.outcome is Outcome.TARGET_DESTROYED, r.summary()
    assert r.min_separation_m >= m.planner.safe_distance_m, r.summary()


def test_lane_is_sized_from_the_speeds_and_turn_radius(mission):
    planner = Planner(mission)
    lanes = [planner._lane_offset_m(v) for v in (350.0, 480.0, 530.0, 600.0)]
    # Wider for a faster target (the run-in must lead it more), always beyond the sector's
    # edge at radar range plus one cruise turn radius.
    assert lanes == sorted(lanes)
    af, e = mission.airframe, mission.enemy
    cruise = mission.uavs[0].speed_mps
    radius = cruise / af.u_max_radps(cruise)
    edge = e.side.radar_range_m * math.sin(e.radar_width_rad / 2.0)
    assert all(edge + radius < lane < edge * 1.2 + 2.0 * radius + 1.0 for lane in lanes)
    # A slower-turning fleet (smaller bank limit) flies a wider lane.
    gentle = dataclasses.replace(mission, airframe=dataclasses.replace(
        af, bank_max_rad=math.radians(60.0)))
    assert Planner(gentle)._lane_offset_m(530.0) > lanes[2] + 1000.0


def test_heading_fit_tells_straight_turn_and_weave():
    t = np.arange(0.0, 90.0, 1.0)
    straight = fit_heading(t, np.full_like(t, 1.0))
    assert straight.straight and straight.heading_rad == 1.0
    turn = fit_heading(t, 1.0 + math.radians(2.0) * t)
    assert not turn.weaving and turn.turn_rate_radps == pytest.approx(math.radians(2.0))
    # A sinusoidal turn rate (the scene's weave: 3 deg/s, 60 s) is a sinusoidal heading.
    amp = math.radians(3.0) * 60.0 / (2.0 * math.pi)
    truth = lambda s: 3.9 - amp * np.cos(2.0 * np.pi * s / 60.0)  # noqa: E731
    weave = fit_heading(t, truth(t))
    assert weave.weaving
    assert 2.0 * math.pi / weave.weave_w_radps == pytest.approx(60.0, rel=0.02)
    ahead = np.arange(0.0, 45.0, 1.0)
    error = weave.heading_at(ahead) - truth(t[-1] + ahead)
    assert np.abs(error).max() < math.radians(2.0)
    # Its path: the heading integrated at its speed, starting where it is.
    x, y, dth = predict_path(weave, 530.0, ahead)
    assert x[0] == y[0] == dth[0] == 0.0
    steps = np.hypot(np.diff(x), np.diff(y))
    assert steps == pytest.approx(np.full(steps.size, 530.0))
