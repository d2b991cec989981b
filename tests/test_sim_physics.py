"""The fleet's fixed-wing model (model-spec 5.1) and the target's motions, without sockets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_occupy.model import max_turn_rate, wrap_pi
from sim_link import physics as ph
from sim_link.target import Target
from sim_link.testing import mission_variant
from sim_link.world import World


def _fleet(**airframe: float) -> ph.FleetState:
    m = mission_variant(airframe=airframe) if airframe else mission_variant()
    return ph.FleetState.from_mission(m)


def test_airborne_start_matches_the_mission() -> None:
    m = mission_variant()
    s = ph.FleetState.from_mission(m)
    for i, u in enumerate(m.uavs):
        assert (s.x_m[i], s.y_m[i], s.alt_m[i]) == (u.x_m, u.y_m, u.alt_m)
        assert s.v_mps[i] == u.speed_mps and s.theta_rad[i] == pytest.approx(u.theta_rad)
        assert not s.on_ground[i]


def test_velocity_target_turns_at_the_turn_rate_limit_and_holds_course() -> None:
    s = _fleet()
    s.command_course(0, math.pi)  # west, from 45 deg: a long turn
    dt = 0.02
    u_max = float(max_turn_rate(s.v_mps[0], s.bank_max_rad[0]))
    previous = float(s.theta_rad[0])
    for _ in range(200):
        s.step(dt)
        turned = abs(float(wrap_pi(s.theta_rad[0] - previous)))
        assert turned <= u_max * dt * (1 + 1e-9)
        previous = float(s.theta_rad[0])
    for _ in range(3000):
        s.step(dt)
    assert float(wrap_pi(s.theta_rad[0] - math.pi)) == pytest.approx(0.0, abs=1e-3)


def test_speed_changes_at_the_acceleration_limit_within_the_speed_range() -> None:
    s = _fleet()
    s.cmd_speed_mps[:] = 10_000.0  # beyond v_max: clipped by the model
    for _ in range(100):
        before = s.v_mps.copy()
        s.step(0.02)
        assert np.all(s.v_mps - before <= 15.0 * 0.02 + 1e-9)
    for _ in range(1000):
        s.step(0.02)
    assert np.allclose(s.v_mps, 500.0)


def test_position_target_is_flown_to_and_then_loitered_around() -> None:
    s = _fleet()
    cx, cy = 60_000.0, 0.0
    s.command_point(1, cx, cy, radius_m=8000.0)
    distances = []
    for _ in range(int(600 / 0.05)):
        s.step(0.05)
        distances.append(math.hypot(s.x_m[1] - cx, s.y_m[1] - cy))
    late = np.array(distances[-2000:])
    assert min(distances) < 9000.0
    # Circling: within a band around the loiter radius, not flying away.
    assert late.max() < 12_000.0 and late.min() > 4_000.0


def test_loiter_radius_is_never_below_the_turn_radius() -> None:
    s = _fleet()
    s.command_point(0, 0.0, 20_000.0, radius_m=10.0)  # too tight for 450 m/s
    for _ in range(int(900 / 0.05)):
        s.step(0.05)
    turn_radius = s.turn_radius_m(0)
    late = []
    for _ in range(2000):
        s.step(0.05)
        late.append(math.hypot(s.x_m[0], s.y_m[0] - 20_000.0))
    assert min(late) > 0.8 * turn_radius


def test_ground_start_needs_take_off_which_climbs_at_the_limit() -> None:
    m = mission_variant(uavs=[{"start": "ground"}])
    s = ph.FleetState.from_mission(m)
    assert s.on_ground[0] and s.v_mps[0] == 0.0
    s.step(1.0)
    assert s.v_mps[0] == 0.0 and s.x_m[0] == 0.0  # idle: nothing moves
    s.mode[0] = ph.TAKEOFF
    s.cmd_alt_m[0] = 400.0
    alts = []
    for _ in range(int(60 / 0.02)):
        s.step(0.02)
        alts.append(float(s.alt_m[0]))
    climb = np.diff(alts) / 0.02
    assert climb.max() <= m.airframe.climb_rate_max_mps + 1e-6
    lift_off = next(k for k, a in enumerate(alts) if a > 0.0) * 0.02
    # Ground roll to v_min at the acceleration limit: 300 / 15 = 20 s.
    assert lift_off == pytest.approx(20.0, abs=0.1)
    assert alts[-1] == pytest.approx(400.0, abs=2.0)


def test_landing_sinks_touches_down_and_rolls_to_a_stop() -> None:
    s = _fleet()
    s.mode[2] = ph.LAND
    for _ in range(int(120 / 0.02)):
        s.step(0.02)
    assert s.on_ground[2] and s.alt_m[2] == 0.0 and s.v_mps[2] == 0.0
    assert s.mode[2] == ph.IDLE


def test_dead_vehicles_are_frozen() -> None:
    s = _fleet()
    s.alive[1] = False
    before = (s.x_m[1], s.y_m[1])
    s.step(1.0)
    assert (s.x_m[1], s.y_m[1]) == before


@settings(max_examples=60, deadline=None)
@given(course=st.floats(-math.pi, math.pi), speed=st.floats(0.0, 2000.0),
       alt=st.floats(-5000.0, 50_000.0))
def test_any_command_keeps_the_state_within_the_airframe_limits(
        course: float, speed: float, alt: float) -> None:
    s = _fleet()
    s.command_course(0, course)
    s.command_speed(0, speed)
    s.command_alt(0, alt)
    for _ in range(50):
        s.step(0.1)
    assert 300.0 - 1e-9 <= s.v_mps[0] <= 500.0 + 1e-9
    assert abs(s.climb_mps[0]) <= 50.0 + 1e-9
    assert np.all(np.isfinite([s.x_m[0], s.y_m[0], s.alt_m[0], s.theta_rad[0]]))


@pytest.mark.parametrize("motion", ["straight", "turn", "weave", "pursue"])
def test_target_motions(motion: str) -> None:
    m = mission_variant(enemy={"motion": motion, "turn_rate_deg_s": 1.0, "weave_period_s": 20})
    t = Target.from_enemy(m.enemy)
    uav_xy = np.array([[0.0, 50_000.0]])  # west of the target: pursuit must turn
    headings = []
    for _ in range(600):
        t.step(0.1, uav_xy)
        headings.append(t.theta_rad)
        assert t.v_mps == m.enemy.speed_mps
        assert abs(t.u_radps) <= t.u_max_radps + 1e-12
    spread = np.ptp(np.unwrap(headings))
    if motion == "straight":
        assert spread == 0.0
        assert t.x_m == pytest.approx(m.enemy.x_m + 60 * 530 * math.cos(m.enemy.theta_rad))
    elif motion == "turn":
        assert spread == pytest.approx(math.radians(1.0) * 59.9, rel=0.02)
    else:
        assert spread > 0.01


def test_pursuing_target_turns_toward_the_nearest_uav() -> None:
    m = mission_variant(enemy={"motion": "pursue", "heading_deg": 0})  # flying east at (50,50)km
    t = Target.from_enemy(m.enemy)
    for _ in range(200):
        t.step(0.1, np.array([[50_000.0, 0.0], [0.0, 200_000.0]]))  # nearest is due south
    assert math.sin(t.theta_rad) < -0.3


def test_world_step_is_deterministic() -> None:
    def run() -> tuple[float, float]:
        w = World(mission_variant(enemy={"motion": "weave"}), seed=7)
        w.run_for(20.0)
        return float(w.state.x_m.sum()), w.target.y_m
    assert run() == run()


_STATE = ("x_m", "y_m", "theta_rad", "v_mps", "alt_m", "climb_mps", "turn_rate_radps",
          "on_ground", "alive", "mode", "arrived", "distance_m")


@pytest.mark.parametrize("seed", range(4))
def test_small_fleet_float_step_is_the_array_step_bit_for_bit(seed: int,
                                                              monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    """The Python-float step of a small airborne fleet (carrot and course targets) gives
    exactly the numbers of the array step, through turns, speed and altitude changes, a
    descent to the ground (handed to the array step) and a target row."""
    rng = np.random.default_rng(seed)
    fast, slow = _fleet(), _fleet()
    n = fast.n
    row = ph.UnicycleRow((0.0, 0.0, 1.0, 200.0), 250.0, 0.01, 100.0, 300.0, 5.0, 0.2)
    rows: dict[str, list[object]] = {"fast": [], "slow": []}
    used = {"floats": 0}
    real = ph.FleetState._step_floats

    def counted(self: ph.FleetState, *a: object) -> object:
        done = real(self, *a)  # type: ignore[arg-type]
        used["floats"] += bool(done[0])
        return done

    monkeypatch.setattr(ph.FleetState, "_step_floats", counted)
    for k in range(600):
        if k % 50 == 0:
            for i in range(n):
                course, speed = float(rng.uniform(-4.0, 4.0)), float(rng.uniform(0.0, 80.0))
                alt = float(rng.choice([0.0, 50.0, 300.0]))
                carrot = rng.random() < 0.7
                dx, dy, capture = rng.uniform(-3e3, 3e3), rng.uniform(-3e3, 3e3), rng.uniform(
                    1.0, 2e3)
                for s in (fast, slow):
                    if carrot:
                        s.command_carrot(i, float(s.x_m[i] + dx), float(s.y_m[i] + dy),
                                         course, float(capture))
                    else:
                        s.command_course(i, course)
                    s.command_speed(i, speed)
                    s.command_alt(i, alt)
        rows["fast"].append(fast.step(0.05, ph.UnicycleRow(*vars(row).values())))
        with monkeypatch.context() as m:
            m.setattr(ph.FleetState, "_step_floats", lambda self, *a: (False, None))
            rows["slow"].append(slow.step(0.05, ph.UnicycleRow(*vars(row).values())))
        for name in _STATE:
            assert np.array_equal(getattr(fast, name), getattr(slow, name)), (k, name)
    assert rows["fast"] == rows["slow"]
    assert used["floats"] > 300
