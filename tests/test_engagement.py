"""The planner in the in-process closed loop on the bundled fleet's scene (issues #4, #11).

The runner flies :class:`sim_link.scene.Scene`: the fleet's physics, target motions and
referee. Kill draws use the mission's kill probability (0.8) with the scene's seeded RNG;
with the mission's seed (1) the leader's first missile hits.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from gcs_occupy.engagement import EngagementResult, fly_setpoint, run_engagement
from gcs_occupy.link.encode import setpoint_messages
from gcs_occupy.link.flavour import PX4
from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.planner import Planner, Setpoint
from gcs_occupy.protocol import LossCause, Outcome
from gcs_occupy.scorecard import EGRESS_S
from sim_link import physics as ph
from sim_link.faults import make_fault
from sim_link.scene import Scene
from sim_link.testing import gcs_message, mission_variant
from sim_link.world import World

MISSION_PATH = Path(__file__).resolve().parents[1] / "missions" / "paper_6_3.toml"
HONEST = {Outcome.TARGET_DESTROYED, Outcome.TARGET_ESCAPED, Outcome.MISSILES_SPENT,
          Outcome.TIMEOUT}


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION_PATH)


@pytest.fixture(scope="module")
def paper(mission: Mission) -> EngagementResult:
    return run_engagement(mission)  # the mission's seed, 1


def leader_p(result: EngagementResult) -> np.ndarray:
    return np.array([result.P[int(s)][k] for k, s in enumerate(result.leader)])


def leader_distance(result: EngagementResult) -> np.ndarray:
    return np.array([result.distance_m[int(s)][k] for k, s in enumerate(result.leader)])


def assert_safe(result: EngagementResult, mission: Mission) -> None:
    """The acceptance properties that must hold whatever the kill draws."""
    assert not [loss for loss in result.losses if loss.cause is LossCause.SHOT_DOWN]
    assert result.min_separation_m >= mission.planner.safe_distance_m
    assert result.max_exposure_s < mission.enemy.lock_time_s
    for rel in result.releases:
        assert rel.m == 0.0  # released from outside the enemy's radar sector
        assert rel.P >= mission.planner.p_release > 0.5
        assert rel.range_m <= mission.ours.missile_range_m


def test_paper_mission_ends_target_destroyed_with_no_uav_lost(paper, mission):
    assert paper.outcome is Outcome.TARGET_DESTROYED, paper.summary()
    assert paper.losses == []
    assert paper.releases and paper.releases[-1].hit
    # The run ends EGRESS_S after the kill, as occupy run does; the truth agrees.
    assert paper.kill_t_s == pytest.approx(paper.releases[-1].t_s)
    assert paper.end_s == pytest.approx(paper.kill_t_s + EGRESS_S)
    assert paper.truth["releases"] == [{"sysid": r.sysid, "t_s": round(r.t_s, 2),
                                        "range_m": paper.truth["releases"][0]["range_m"],
                                        "hit": r.hit} for r in paper.releases]
    assert paper.truth["releases"][0]["range_m"] <= mission.ours.missile_range_m
    assert paper.phase_times_s["TRACK"] < paper.phase_times_s["OCCUPY"] < paper.phase_times_s[
        "ATTACK"]
    assert paper.time_to_occupy_s is not None and paper.time_to_occupy_s <= paper.end_s


def test_paper_mission_acceptance_properties(paper, mission):
    assert_safe(paper, mission)
    # Every UAV's continuous (and total) time in the enemy's sector within its radar range
    # stays below the 4 s lock time.
    assert all(v < mission.enemy.lock_time_s for v in paper.exposure_max_s.values())
    assert sum(paper.exposure_total_s.values()) < mission.enemy.lock_time_s


def test_paper_mission_leader_p_low_on_the_approach_high_at_release(paper, mission):
    p = leader_p(paper)
    d = leader_distance(paper)
    approach = d > mission.enemy.side.radar_range_m  # before the leader is anywhere near
    assert approach[:10].all()
    assert (p[approach] < 0.5).all()
    first = paper.releases[0]
    k = int(np.argmin(np.abs(paper.t_s - first.t_s)))
    assert first.sysid == int(paper.leader[k])  # the leader shoots first
    assert p[k] > 0.5 and first.P > 0.5


def test_same_seed_same_run(paper, mission):
    again = run_engagement(mission, seed=mission.sim.seed)
    assert again.summary() == paper.summary()
    assert again.releases == paper.releases
    np.testing.assert_array_equal(again.xy_m[2], paper.xy_m[2])


@pytest.mark.parametrize("failed", [2, 3])
def test_one_uav_failed_mid_approach_the_others_reform_and_finish_honestly(mission, failed):
    result = run_engagement(mission, failures={failed: 40.0})
    assert result.outcome in HONEST, result.summary()
    assert [(loss.sysid, loss.cause) for loss in result.losses] == [(failed, LossCause.FAILURE)]
    assert 40.0 <= result.losses[0].t_s <= 40.1
    assert_safe(result, mission)
    end = result.kill_t_s if result.kill_t_s is not None else result.end_s
    after = (result.t_s > 40.0) & (result.t_s <= end)
    # The failed UAV reports nothing after its failure; the others keep being scored (until
    # the kill: egress has no target to score against).
    assert np.isnan(result.P[failed][after]).all()
    assert all(np.isfinite(result.P[s][after]).all() for s in (1, 2, 3) if s != failed)
    events = [e for _, e in result.events]
    assert f"lost {failed}" in events
    if failed == 2:  # the leader: UAV1 is promoted and leads for the rest of the run
        assert "leader 2->1" in events
        assert set(result.leader[after]) == {1.0}
    # With the mission's seed the two that are left still destroy the target.
    assert result.outcome is Outcome.TARGET_DESTROYED


def test_a_gps_fault_in_the_scene_reaches_the_planner_and_takes_the_wingman_off_its_slot(
        mission):
    """The runner reports GPS health from the scene's gps_fault windows (issue 8 item 7):
    while UAV1's GPS is out it keeps its course instead of flying its slot, then rejoins."""
    seen: list[tuple[float, bool, str]] = []

    class Spy(Planner):
        def plan(self, vehicles, tracks, t_s):  # type: ignore[no-untyped-def]
            vs = list(vehicles)
            d = super().plan(vs, tracks, t_s)
            if d.setpoints:
                seen.append((t_s, next(v.gps_ok for v in vs if v.sysid == 1),
                             d.setpoint(1).task))
            return d

    faulty = dataclasses.replace(mission, faults=(make_fault("gps_fault", 1, 5.0, 15.0),))
    run_engagement(faulty, duration_s=25.0, planner=Spy(faulty))
    out = {task for t, ok, task in seen if not ok}
    assert all(not ok for t, ok, _ in seen if 5.2 <= t < 15.0)  # a telemetry sample late
    assert all(ok for t, ok, _ in seen if t < 5.0 or t >= 15.2)
    assert out == {"course"}
    assert {task for t, ok, task in seen if t < 5.0 or t >= 15.2} == {"slot"}


def test_abort_from_the_operator_ends_the_run(mission):
    def abort_at_5(t_s: float, planner: Planner) -> None:
        if t_s >= 5.0:
            planner.abort()

    result = run_engagement(mission, on_step=abort_at_5)
    assert result.outcome is Outcome.ABORTED and result.releases == []
    assert result.end_s == pytest.approx(5.0)


def test_pause_holds_the_fleet_and_resume_continues(mission):
    def pause_between_5_and_8(t_s: float, planner: Planner) -> None:
        if t_s >= 8.0:
            planner.resume()
        elif t_s >= 5.0:
            planner.pause()

    result = run_engagement(mission, duration_s=10.0, on_step=pause_between_5_and_8)
    assert result.outcome is Outcome.TIMEOUT
    assert "HOLD" in result.phase_times_s
    events = [e for _, e in result.events]
    assert "operator pause" in events and "operator resume" in events


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 3, 4, 5])
def test_other_seeds_are_safe_and_honest(mission, seed):
    result = run_engagement(mission, seed=seed)
    assert result.outcome in HONEST
    assert_safe(result, mission)


@pytest.mark.parametrize("motion", ["weave", "pursue"])
def test_weaving_and_pursuing_targets_are_flown_to_an_outcome(motion):
    m = mission_variant(enemy={"motion": motion, "turn_rate_deg_s": 3.0})
    result = run_engagement(m)
    assert result.outcome in HONEST | {Outcome.FLEET_LOST}, result.summary()
    assert result.end_s < m.duration_s or result.outcome is Outcome.TIMEOUT
    # The target really moved as scripted: its heading changed along the way.
    xy = result.target_xy_m
    course = np.unwrap(np.arctan2(np.diff(xy[:, 1]), np.diff(xy[:, 0])))
    assert float(np.ptp(course)) > 0.1
    assert all(np.isfinite(v).any() for v in result.P.values())


def test_a_faster_target_gone_past_the_fleet_has_escaped(mission):
    # Head the target away from the fleet from the start: it is faster than our top speed.
    e = mission.enemy
    fled = mission_variant(enemy={"heading_deg": 45.0})
    result = run_engagement(fled)
    assert e.speed_mps > mission.airframe.v_max_mps
    assert result.outcome is Outcome.TARGET_ESCAPED, result.summary()
    assert result.releases == []


@pytest.mark.parametrize("loiter", [False, True])
def test_a_setpoint_is_flown_as_the_px4_autopilot_flies_its_message(mission, loiter):
    """The runner and the bundled fleet's PX4 emulation read a setpoint through the same
    FleetState.command_target: the wire's SET_POSITION_TARGET_GLOBAL_INT (lat/lon 1e-7 deg,
    float32 velocity) lands on the same guidance commands as the planner's Setpoint."""
    world, scene = World(mission), Scene(mission)
    i, sysid = 1, mission.uavs[1].sysid
    x, y = float(scene.state.x_m[i]), float(scene.state.y_m[i])
    sp = Setpoint(sysid, 0.7, 480.0, 1200.0, (x + 4800.0 * math.cos(0.7),
                                             y + 4800.0 * math.sin(0.7)), None, "track",
                  loiter=loiter, loiter_radius_m=6000.0 if loiter else 0.0)
    (out,) = setpoint_messages(PX4, sysid, sp, mission.origin)
    ap = world.autopilots[i]
    flown = ap.parse_global_setpoint(gcs_message(out.name, **out.fields))
    assert flown is not None
    ap.fly_target(flown)
    fly_setpoint(scene, i, sp)
    a, b = world.state, scene.state
    assert a.mode[i] == b.mode[i] == (ph.POINT if loiter else ph.CARROT)
    assert a.cmd_x_m[i] == pytest.approx(b.cmd_x_m[i], abs=0.05)
    assert a.cmd_y_m[i] == pytest.approx(b.cmd_y_m[i], abs=0.05)
    assert a.cmd_alt_m[i] == pytest.approx(b.cmd_alt_m[i], abs=0.01)
    assert a.cmd_radius_m[i] == b.cmd_radius_m[i] and a.cmd_dir[i] == b.cmd_dir[i]
    assert a.cmd_speed_mps[i] == pytest.approx(b.cmd_speed_mps[i], rel=1e-6)
    if not loiter:
        assert a.cmd_course_rad[i] == pytest.approx(b.cmd_course_rad[i], abs=1e-6)
        assert b.cmd_speed_mps[i] == pytest.approx(480.0)
