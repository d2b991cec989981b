"""The planner's phase machine, release gating, HOLD, leader promotion and determinism.

Synthetic states in the paper mission's geometry; every test builds its own Planner.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.model import formation_slot, radar_sector
from gcs_occupy.planner import Decision, Phase, Planner, TrackState, VehicleState

MISSION_PATH = Path(__file__).resolve().parents[1] / "missions" / "paper_6_3.toml"


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION_PATH)


def initial_vehicles(mission: Mission, **overrides: object) -> list[VehicleState]:
    return [
        VehicleState(u.sysid, u.x_m, u.y_m, u.alt_m, u.theta_rad, u.speed_mps,
                     missiles_left=mission.ours.missiles, **overrides)  # type: ignore[arg-type]
        for u in mission.uavs
    ]


def initial_track(mission: Mission, **overrides: object) -> TrackState:
    e = mission.enemy
    fields: dict[str, object] = dict(track_id=7, x_m=e.x_m, y_m=e.y_m, alt_m=e.alt_m,
                                     theta_rad=e.theta_rad, v_mps=e.speed_mps)
    fields.update(overrides)
    return TrackState(**fields)  # type: ignore[arg-type]


def in_slots(mission: Mission, leader: VehicleState, missiles: int = 2) -> list[VehicleState]:
    """The leader where given and every wingman exactly in its slot, same heading and speed."""
    out = []
    for u in mission.uavs:
        if u.sysid == leader.sysid:
            out.append(leader)
            continue
        slot = formation_slot(np.array([leader.x_m, leader.y_m]), leader.theta_rad,
                              np.array(u.formation_offset_m))
        out.append(dataclasses.replace(leader, sysid=u.sysid, x_m=float(slot[0]),
                                       y_m=float(slot[1]), missiles_left=missiles))
    return out


def planner_in_track(mission: Mission) -> Planner:
    """A planner that has connected, skipped take-off and formed up (wingmen in slots)."""
    planner = Planner(mission)
    leader = initial_vehicles(mission)[1]
    d = planner.plan(in_slots(mission, leader), [initial_track(mission)], 0.0)
    assert d.phase is Phase.TRACK, d.events
    return planner


def abeam(mission: Mission, range_m: float, sysid: int = 2, missiles: int = 2,
          heading_off_rad: float = 0.0) -> tuple[list[VehicleState], TrackState]:
    """The leader beside the target's track (its left), heading at the target; wingmen far
    behind the leader, well out of the fight."""
    track = initial_track(mission, x_m=0.0, y_m=0.0, theta_rad=0.0)
    leader = VehicleState(sysid, 0.0, range_m, 1000.0, -math.pi / 2 + heading_off_rad, 450.0,
                          missiles_left=missiles)
    others = [VehicleState(u.sysid, -30_000.0 - 3000.0 * i, 20_000.0, 1000.0, 0.0, 450.0,
                           missiles_left=missiles)
              for i, u in enumerate(mission.uavs) if u.sysid != sysid]
    return [leader, *others], track


# -- phases ------------------------------------------------------------------------------

def test_connect_waits_for_every_uav_then_airborne_mission_skips_to_form_up(mission):
    planner = Planner(mission)
    vehicles = initial_vehicles(mission)
    d = planner.plan(vehicles[:2], [initial_track(mission)], 0.0)
    assert d.phase is Phase.CONNECT
    d = planner.plan(vehicles, [initial_track(mission)], 0.1)
    assert d.phase is Phase.FORM_UP
    assert "phase CONNECT->ARM_TAKEOFF" in d.events
    assert "phase ARM_TAKEOFF->FORM_UP" in d.events
    assert {s.sysid for s in d.setpoints} == {1, 2, 3}
    assert d.leader_sysid == mission.leader.sysid


def test_vehicles_on_the_ground_stay_in_arm_takeoff_until_airborne(mission):
    planner = Planner(mission)
    grounded = initial_vehicles(mission, armed=False, airborne=False)
    d = planner.plan(grounded, [initial_track(mission)], 0.0)
    assert d.phase is Phase.ARM_TAKEOFF
    assert {s.task for s in d.setpoints} == {"takeoff"}
    d = planner.plan(initial_vehicles(mission), [initial_track(mission)], 1.0)
    assert d.phase is Phase.FORM_UP


def test_form_up_ends_when_wingmen_are_in_their_slots(mission):
    planner = Planner(mission)
    leader = initial_vehicles(mission)[1]
    d = planner.plan(in_slots(mission, leader), [initial_track(mission)], 0.0)
    assert d.phase is Phase.TRACK
    assert any("formed up" in e for e in d.events)
    tasks = {s.sysid: s.task for s in d.setpoints}
    assert tasks[2] == "track" and tasks[1] == tasks[3] == "slot"


def test_form_up_times_out_when_wingmen_are_far(mission):
    planner = Planner(mission)
    vehicles = initial_vehicles(mission)  # UAV1 and UAV3 are km from their slots
    assert planner.plan(vehicles, [initial_track(mission)], 0.0).phase is Phase.FORM_UP
    timeout = mission.planner.form_up_timeout_s
    assert planner.plan(vehicles, [initial_track(mission)], timeout - 0.1).phase is Phase.FORM_UP
    d = planner.plan(vehicles, [initial_track(mission)], timeout)
    assert d.phase is Phase.TRACK
    assert any("form-up timeout" in e for e in d.events)


def test_a_wingman_without_gps_keeps_its_course_instead_of_flying_to_its_slot(mission):
    """Issue 8 item 7: a slot is a point it cannot find without a fix, so it holds its course
    and speed; it does not hold up the form-up; the wingman with GPS still flies its slot."""
    planner = Planner(mission)
    leader = initial_vehicles(mission)[1]
    vehicles = in_slots(mission, leader)
    # UAV1 km off its slot with a failed GPS, heading away from it; UAV3 in its slot.
    vehicles[0] = dataclasses.replace(vehicles[0], x_m=vehicles[0].x_m - 6000.0,
                                      theta_rad=2.5, gps_ok=False)
    d = planner.plan(vehicles, [initial_track(mission)], 0.0)
    assert d.phase is Phase.TRACK and any("formed up" in e for e in d.events)
    sp = d.setpoint(1)
    assert sp.task == "course" and sp.aim_xy_m is None and not sp.loiter
    assert sp.course_rad == pytest.approx(2.5) and sp.speed_mps == pytest.approx(450.0)
    assert d.setpoint(3).task == "slot"
    # Form-up without a track: the same (no slot while the GPS is out), and back once it is.
    planner = Planner(mission)
    d = planner.plan(vehicles, [], 0.0)
    assert d.phase is Phase.TRACK  # formed up: UAV3 is in its slot, UAV1 does not count
    planner = Planner(mission)
    far = [dataclasses.replace(v, x_m=v.x_m - 6000.0) if v.sysid == 3 else v for v in vehicles]
    d = planner.plan(far, [], 0.0)
    assert d.phase is Phase.FORM_UP
    assert d.setpoint(1).task == "course" and d.setpoint(3).task == "slot"
    d = planner.plan([dataclasses.replace(v, gps_ok=True) for v in far], [], 0.1)
    assert d.setpoint(1).task == "slot" and d.setpoint(1).aim_xy_m is not None


def test_leader_with_a_clear_run_in_moves_track_to_occupy_and_attack(mission):
    planner = planner_in_track(mission)
    vehicles, track = abeam(mission, 2500.0)
    d = planner.plan(vehicles, [track], 1.0)
    assert d.phase is Phase.ATTACK
    assert "phase TRACK->OCCUPY (leader 2 run-in clear)" in d.events
    leader = d.uav(2)
    assert leader.task == "occupy" and leader.placeholder_xy_m is not None
    assert leader.placeholder_P >= mission.planner.p_release


def test_target_destroyed_leads_to_egress_flying_away(mission):
    planner = planner_in_track(mission)
    vehicles, track = abeam(mission, 2500.0)
    planner.plan(vehicles, [track], 1.0)
    d = planner.plan(vehicles, [dataclasses.replace(track, destroyed=True)], 1.1)
    assert d.phase is Phase.EGRESS and d.releases == ()
    sp = d.setpoint(2)
    # Away from the target: the course points from the target to the UAV (north here).
    assert abs(math.remainder(sp.course_rad - math.pi / 2, 2 * math.pi)) < 1e-9
    assert sp.speed_mps == mission.airframe.v_max_mps


def test_no_missiles_left_leads_to_egress(mission):
    planner = planner_in_track(mission)
    vehicles, track = abeam(mission, 2500.0)
    planner.plan(vehicles, [track], 1.0)
    empty = [dataclasses.replace(v, missiles_left=0) for v in vehicles]
    assert planner.plan(empty, [track], 1.1).phase is Phase.EGRESS


# -- HOLD, pause, abort ----------------------------------------------------------------------

def test_hold_on_no_track_loiters_and_returns_when_the_track_is_back(mission):
    planner = planner_in_track(mission)
    leader = initial_vehicles(mission)[1]
    vehicles = in_slots(mission, leader)
    d = planner.plan(vehicles, [], 0.1)
    assert d.phase is Phase.HOLD
    assert all(s.loiter and s.loiter_radius_m > 0 for s in d.setpoints)
    assert all(s.lead_xy_m == (v.x_m, v.y_m) for s, v in zip(d.setpoints, vehicles, strict=True))
    stale = initial_track(mission, age_s=mission.planner.track_timeout_s + 1.0)
    assert planner.plan(vehicles, [stale], 0.2).phase is Phase.HOLD
    d = planner.plan(vehicles, [initial_track(mission)], 0.3)
    assert d.phase is Phase.TRACK
    assert not any(s.loiter for s in d.setpoints)


def test_pause_holds_and_resume_returns(mission):
    planner = planner_in_track(mission)
    leader = initial_vehicles(mission)[1]
    vehicles = in_slots(mission, leader)
    planner.pause()
    d = planner.plan(vehicles, [initial_track(mission)], 0.1)
    assert d.phase is Phase.HOLD and "operator pause" in d.events
    planner.resume()
    assert planner.plan(vehicles, [initial_track(mission)], 0.2).phase is Phase.TRACK


def test_abort_is_final_and_never_releases(mission):
    planner = planner_in_track(mission)
    vehicles, track = abeam(mission, 2500.0)
    planner.abort()
    for k in range(3):
        d = planner.plan(vehicles, [track], 1.0 + k)
        assert d.phase is Phase.ABORT and d.releases == ()
        assert {s.task for s in d.setpoints} == {"egress"}
    planner.resume()
    assert planner.plan(vehicles, [track], 5.0).phase is Phase.ABORT


# -- release gating --------------------------------------------------------------------------

def test_release_when_in_range_outside_the_sector_with_p_above_threshold(mission):
    planner = planner_in_track(mission)
    vehicles, track = abeam(mission, 2500.0)
    d = planner.plan(vehicles, [track], 1.0)
    assert len(d.releases) == 1
    rel = d.releases[0]
    assert rel.sysid == 2 and rel.track_id == track.track_id
    assert rel.range_m == pytest.approx(2500.0)
    p_release = rel.P
    assert rel.m == 0.0 and p_release >= mission.planner.p_release
    assert p_release == pytest.approx(d.uav(2).P)


def test_no_release_beyond_missile_range(mission):
    planner = planner_in_track(mission)
    vehicles, track = abeam(mission, mission.ours.missile_range_m + 300.0)
    for k in range(5):
        assert planner.plan(vehicles, [track], 1.0 + k).releases == ()


def test_no_release_when_p_is_below_p_release(mission):
    strict = dataclasses.replace(
        mission, planner=dataclasses.replace(mission.planner, p_release=0.99))
    planner = planner_in_track(strict)
    vehicles, track = abeam(strict, 2500.0)
    d = planner.plan(vehicles, [track], 1.0)
    assert d.uav(2).P < 0.99
    assert d.releases == ()
    # The same geometry with the mission's threshold releases.
    assert planner_in_track(mission).plan(vehicles, [track], 1.0).releases != ()


def test_no_release_from_inside_the_enemy_sector(mission):
    planner = planner_in_track(mission)
    # Ahead of the target, 2.5 km, 10 deg off its nose: in range but inside its sector.
    track = initial_track(mission, x_m=0.0, y_m=0.0, theta_rad=0.0)
    bearing = math.radians(10.0)
    x, y = 2500.0 * math.cos(bearing), 2500.0 * math.sin(bearing)
    vehicles = [VehicleState(2, x, y, 1000.0, math.pi + bearing, 450.0, missiles_left=2)] + [
        VehicleState(s, -40_000.0, 3000.0 * s, 1000.0, 0.0, 450.0, missiles_left=2)
        for s in (1, 3)]
    assert radar_sector(np.array([x, y]), np.zeros(2), 0.0, mission.enemy.radar_width_rad) != 0
    d = planner.plan(vehicles, [track], 1.0)
    assert d.uav(2).m != 0.0 and d.uav(2).distance_m <= mission.ours.missile_range_m
    assert d.releases == ()


def test_no_release_without_missiles_and_one_release_per_interval(mission):
    planner = planner_in_track(mission)
    vehicles, track = abeam(mission, 2500.0, missiles=0)
    assert planner.plan(vehicles, [track], 1.0).releases == ()

    planner = planner_in_track(mission)
    vehicles, track = abeam(mission, 2500.0)
    assert len(planner.plan(vehicles, [track], 1.0).releases) == 1
    assert planner.plan(vehicles, [track], 1.1).releases == ()
    later = 1.0 + mission.planner.release_interval_s
    assert len(planner.plan(vehicles, [track], later).releases) == 1


def test_a_wingman_with_a_good_shot_fires_while_the_leader_runs_in(mission):
    planner = planner_in_track(mission)
    track = initial_track(mission, x_m=0.0, y_m=0.0, theta_rad=0.0)
    # Wingman UAV1 abeam at 2.5 km; the leader 5.4 km away outside the sector, running in
    # (converging on the target's track), not yet in range.
    vehicles = [
        VehicleState(1, 0.0, 2500.0, 1000.0, -math.pi / 2, 450.0, missiles_left=2),
        VehicleState(2, 2000.0, 5000.0, 1000.0, -math.pi / 4, 450.0, missiles_left=2),
        VehicleState(3, -40_000.0, 9000.0, 1000.0, 0.0, 450.0, missiles_left=2),
    ]
    d = planner.plan(vehicles, [track], 1.0)
    assert d.uav(2).task == "occupy"
    assert d.uav(1).distance_m <= mission.ours.missile_range_m and d.uav(1).m == 0.0
    p_wingman = d.uav(1).P
    assert p_wingman >= mission.planner.p_release
    # The leader's priority is no reason for a good shot to wait.
    assert [r.sysid for r in d.releases] == [1]


def test_equally_good_shots_go_to_the_leader(mission):
    planner = planner_in_track(mission)
    track = initial_track(mission, x_m=0.0, y_m=0.0, theta_rad=0.0)
    # Mirror images about the target's track: the same range, P and geometry.
    vehicles = [
        VehicleState(1, 0.0, 2500.0, 1000.0, -math.pi / 2, 450.0, missiles_left=2),
        VehicleState(2, 0.0, -2500.0, 1000.0, math.pi / 2, 450.0, missiles_left=2),
    ]
    d = planner.plan(vehicles, [track], 1.0)
    p_1, p_2 = d.uav(1).P, d.uav(2).P
    assert p_1 == pytest.approx(p_2) and p_1 >= mission.planner.p_release
    assert [r.sysid for r in d.releases] == [2]


# -- leader loss and determinism ---------------------------------------------------------

def test_leader_lost_promotes_the_next_uav_and_keeps_it(mission):
    planner = planner_in_track(mission)
    leader = initial_vehicles(mission)[1]
    vehicles = in_slots(mission, leader)
    without_2 = [v for v in vehicles if v.sysid != 2]
    d = planner.plan(without_2, [initial_track(mission)], 0.1)
    assert d.leader_sysid == 1
    assert "lost 2" in d.events and "leader 2->1" in d.events
    assert {u.sysid for u in d.uavs} == {1, 3}
    assert d.uav(1).role == "leader" and d.uav(1).task == "track"
    # A link failure counts as lost too; UAV2 back keeps UAV1 as leader.
    d = planner.plan(vehicles, [initial_track(mission)], 0.2)
    assert "back 2" in d.events and d.leader_sysid == 1
    assert d.uav(2).role == "wingman"
    no_link_1 = [dataclasses.replace(v, link_ok=False) if v.sysid == 1 else v for v in vehicles]
    d = planner.plan(no_link_1, [initial_track(mission)], 0.3)
    assert d.leader_sysid == 2 and "leader 1->2" in d.events


def test_every_uav_lost_gives_an_empty_decision(mission):
    planner = planner_in_track(mission)
    d = planner.plan([], [initial_track(mission)], 0.1)
    assert d.setpoints == () and d.uavs == () and d.leader_sysid is None


def _sequence(mission: Mission) -> list[Decision]:
    planner = Planner(mission)
    track = initial_track(mission)
    out = []
    vehicles = initial_vehicles(mission)
    for k in range(5):
        t = 0.1 * k
        moved = [dataclasses.replace(v, x_m=v.x_m + 45.0 * k, y_m=v.y_m + 45.0 * k)
                 for v in vehicles]
        out.append(planner.plan(moved, [dataclasses.replace(track, x_m=track.x_m - 37.5 * k)], t))
    out.append(planner.plan(abeam(mission, 2500.0)[0], [abeam(mission, 2500.0)[1]], 40.0))
    return out


def test_same_inputs_give_the_same_decisions(mission):
    first, second = _sequence(mission), _sequence(mission)
    # repr: NaN fields compare equal as text, not as floats.
    assert [repr(d) for d in first] == [repr(d) for d in second]


# -- setpoints and weights ---------------------------------------------------------------

def test_setpoints_are_flyable_and_the_carrot_is_on_the_course(mission):
    planner = Planner(mission)
    d = planner.plan(initial_vehicles(mission), [initial_track(mission)], 0.0)
    af = mission.airframe
    for sp, v in zip(d.setpoints, initial_vehicles(mission), strict=True):
        assert af.v_min_mps <= sp.speed_mps <= af.v_max_mps
        assert 0.0 <= sp.course_rad < 2 * math.pi
        dx, dy = sp.lead_xy_m[0] - v.x_m, sp.lead_xy_m[1] - v.y_m
        assert math.hypot(dx, dy) == pytest.approx(mission.planner.carrot_time_s * sp.speed_mps)
        assert math.atan2(dy, dx) % (2 * math.pi) == pytest.approx(sp.course_rad)
        assert sp.alt_m == mission.uav_by_sysid(v.sysid).alt_m
        # The commanded course is never more than u_max * course_lead away from the heading.
        u_max = af.u_max_radps(v.v_mps)
        assert abs(math.remainder(sp.course_rad - v.theta_rad, 2 * math.pi)) <= (
            u_max * mission.planner.course_lead_s + 1e-9)


def test_indices_are_reported_per_uav_and_p_is_low_at_the_start(mission):
    planner = Planner(mission)
    d = planner.plan(initial_vehicles(mission), [initial_track(mission)], 0.0)
    assert [u.sysid for u in d.uavs] == [1, 2, 3]
    for u in d.uavs:
        assert 0.0 <= u.P <= 1.0 and u.P < 0.5
        assert 0.0 <= u.Ta <= 1.0 and 0.0 <= u.Tsd <= 1.0
        assert u.distance_m > 60_000.0
        assert u.m != 0.0  # the formation starts inside the enemy's (wide) sector


def test_set_weights_changes_the_objective_and_rejects_bad_values(mission):
    planner = Planner(mission)
    planner.set_weights(eta3=0.0, b1=0.3)
    assert planner.params.eta3 == 0.0 and planner.params.b1 == 0.3
    assert planner.params.eta1 == mission.weights.eta1
    with pytest.raises(ValueError, match="eta1"):
        planner.set_weights(eta1=-1.0)
    d = planner.plan(initial_vehicles(mission), [initial_track(mission)], 0.0)
    assert any(e.startswith("weights ") for e in d.events)


def test_set_weights_refuses_switching_off_the_release_gate_or_the_objective(mission):
    """b1 = b2 = 0 makes W 0 and P 1 everywhere; eta1 = eta2 = eta3 = 0 makes F 0: refused
    whether the zeros come in one call or on top of weights set before, nothing changed."""
    planner = Planner(mission)
    planner.set_weights(b1=0.0)
    before = planner.params
    with pytest.raises(ValueError, match="b1 and b2 cannot both be 0"):
        planner.set_weights(b2=0.0)
    with pytest.raises(ValueError, match="eta1, eta2 and eta3 cannot all be 0"):
        planner.set_weights(eta1=0.0, eta2=0.0, eta3=0.0)
    assert planner.params == before


def test_uav_decision_fields_follow_the_score_columns() -> None:
    """The planner builds UavDecision positionally: the scores' columns sit between task and
    pseudo_xy_m, in their order."""
    import dataclasses

    from gcs_occupy.planner import _UAV_COLUMNS, UavDecision
    names = [f.name for f in dataclasses.fields(UavDecision)]
    assert names[:3] == ["sysid", "role", "task"]
    assert names[3:3 + len(_UAV_COLUMNS)] == list(_UAV_COLUMNS)
    assert names[3 + len(_UAV_COLUMNS):] == ["pseudo_xy_m", "best_xy_m", "placeholder_xy_m",
                                             "placeholder_P"]


def test_positional_maker_builds_the_dataclass_instance() -> None:
    """The planner's records built by positional_maker are the constructors' instances:
    equal, the same repr and hash, defaults filled, still frozen; wrong counts and
    dataclasses it cannot stand in for are refused."""
    from gcs_occupy.model._types import positional_maker
    from gcs_occupy.planner import Setpoint, UavDecision

    setpoint: tuple[Any, ...] = (3, 1.25, 480.0, 1000.0, (1.0, -2.0), None, "track")
    cases: list[tuple[type[Any], tuple[Any, ...]]] = [
        (Setpoint, setpoint), (Setpoint, (*setpoint, True, 900.0)),
        (VehicleState, (2, 1.0, 2.0, 900.0, 0.5, 450.0, True, False, True, True, 2, False)),
        (VehicleState, (2, 1.0, 2.0, 900.0, 0.5, 450.0)),
        (UavDecision, (1, "leader", "occupy", *[0.5 * k for k in range(13)], (1.0, 2.0),
                       (3.0, 4.0), None, math.nan))]
    for cls, values in cases:
        made, want = positional_maker(cls)(*values), cls(*values)
        assert type(made) is cls and repr(made) == repr(want)
        if cls is not UavDecision:  # (NaN != NaN: compared by repr only)
            assert made == want and hash(made) == hash(want)
        with pytest.raises(dataclasses.FrozenInstanceError):
            made.sysid = 9
    with pytest.raises(TypeError):
        positional_maker(Setpoint)(1, 2.0)  # too few: no default for alt_m
    with pytest.raises(TypeError):
        positional_maker(Setpoint)(*setpoint, False, 0.0, "extra")

    @dataclasses.dataclass
    class Mutable:
        x: int

    @dataclasses.dataclass(frozen=True)
    class Checked:
        x: int

        def __post_init__(self) -> None:
            assert self.x > 0

    for bad in (Mutable, Checked):
        with pytest.raises(TypeError):
            positional_maker(bad)
