"""The scene: fleet physics, target motions, referee and faults without MAVLink (issue 11)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from gcs_occupy.protocol import Judgement as Kind
from gcs_occupy.protocol import LossCause
from sim_link.faults import make_fault
from sim_link.scene import FaultNotice, Notice, Scene
from sim_link.testing import mission_variant
from sim_link.world import World


def headings(scene: Scene, seconds: float) -> np.ndarray:
    out = []
    for _ in range(round(seconds / scene.dt_s)):
        scene.step()
        out.append(scene.target.theta_rad)
    return np.unwrap(out)


@pytest.mark.parametrize("motion", ["straight", "turn", "weave", "pursue"])
def test_the_four_target_motions(motion: str) -> None:
    m = mission_variant(enemy={"motion": motion, "turn_rate_deg_s": 2.0, "weave_period_s": 20})
    scene = Scene(m)
    theta0 = scene.target.theta_rad
    h = headings(scene, 20.0)
    assert scene.target.v_mps == m.enemy.speed_mps
    if motion == "straight":
        assert np.ptp(h) == 0.0
        assert scene.target.x_m == pytest.approx(
            m.enemy.x_m + 20.0 * m.enemy.speed_mps * math.cos(theta0), rel=1e-9)
    elif motion == "turn":
        assert h[-1] - theta0 == pytest.approx(math.radians(2.0) * 20.0, rel=0.01)
    elif motion == "weave":
        # Left then right: back near the start heading after one whole period.
        assert np.ptp(h) > math.radians(10.0)
        assert abs(h[-1] - theta0) < 0.05 * np.ptp(h)
    else:
        # The fleet is south-west of the target flying south-west: it turns toward it.
        s = scene.state
        nearest = int(np.argmin(np.hypot(s.x_m - scene.target.x_m, s.y_m - scene.target.y_m)))
        bearing = math.atan2(s.y_m[nearest] - scene.target.y_m,
                             s.x_m[nearest] - scene.target.x_m)
        before = abs(math.remainder(bearing - theta0, 2 * math.pi))
        after = abs(math.remainder(bearing - scene.target.theta_rad, 2 * math.pi))
        assert after < before


def run(seed: int, motion: str = "weave") -> tuple[list[float], list[Any]]:
    scene = Scene(mission_variant(enemy={"motion": motion, "kill_probability": 0.5}), seed=seed)
    draws = []
    for k in range(500):
        scene.step()
        if k % 100 == 0:  # out of range: no draw, so move the target next to UAV 0 first
            s, tg = scene.state, scene.target
            tg.x_m = float(s.x_m[0] + 1000.0 * math.cos(s.theta_rad[0]))
            tg.y_m = float(s.y_m[0] + 1000.0 * math.sin(s.theta_rad[0]))
            tg.alt_m = float(s.alt_m[0])
            j = scene.release(0)
            draws.append(j.fields.get("draw"))
            tg.alive = True
    s = scene.state
    return [float(s.x_m.sum()), float(s.y_m.sum()), scene.target.x_m, scene.target.y_m], draws


def test_a_scene_is_deterministic_for_a_seed() -> None:
    a, draws_a = run(4)
    b, draws_b = run(4)
    assert a == b and draws_a == draws_b
    assert None not in draws_a[:2]  # two missiles: two draws, then refused
    _, draws_c = run(5)
    assert draws_c != draws_a


def test_the_scene_draws_what_the_fleet_draws() -> None:
    # The bundled fleet's World wraps a Scene seeded the same way: same steps, same release,
    # same state and the same random draw in-process and in the fleet.
    m = mission_variant(ours={"kill_probability": 0.5})
    scene, world = Scene(m, seed=9), World(m, seed=9)
    for _ in range(50):
        scene.step()
        world.step()
    for sc in (scene, world.scene):
        s, tg = sc.state, sc.target
        tg.x_m, tg.y_m = float(s.x_m[1] + 2000.0), float(s.y_m[1] + 2000.0)
        tg.alt_m = float(s.alt_m[1])
    j = scene.release(1)
    world.release(1)
    np.testing.assert_array_equal(scene.state.x_m, world.state.x_m)
    record = next(e for e in world.events if e["event"] == j.kind.value)
    assert record["draw"] == j.fields["draw"] and record["sysid"] == m.uavs[1].sysid


def test_truth_counts_exposure_every_physics_step() -> None:
    m = mission_variant()
    scene = Scene(m)
    s, tg = scene.state, scene.target
    # Put UAV 0 5 km ahead of the target on its nose and keep it there (same velocity).
    tg.x_m = float(s.x_m[0] - 5000.0 * math.cos(tg.theta_rad))
    tg.y_m = float(s.y_m[0] - 5000.0 * math.sin(tg.theta_rad))
    tg.alt_m = float(s.alt_m[0])
    for _ in range(10):
        scene.step()
    by_uav = scene.truth.exposure_by_sysid()
    assert by_uav[m.uavs[0].sysid] == pytest.approx(10 * scene.dt_s)
    assert scene.truth.max_continuous_sector_exposure_s == pytest.approx(10 * scene.dt_s)


def test_failures_and_gps_faults_are_notices_and_failures_are_losses() -> None:
    m = mission_variant()
    sid = m.uavs[1].sysid
    scene = Scene(m, faults=[make_fault("vehicle_failure", sid, 0.5),
                             make_fault("gps_fault", m.uavs[0].sysid, 0.2, 0.4)])
    seen: list[Notice] = []
    scene.on_notice = seen.append
    returned: list[Notice] = []
    for _ in range(40):
        returned += scene.step()
    assert seen == returned
    kinds = [(n.kind, n.index) for n in seen if isinstance(n, FaultNotice)]
    assert kinds == [("gps_fault", 0), ("gps_recovered", 0), (Kind.VEHICLE_FAILURE.value, 1)]
    assert not scene.state.alive[1] and not scene.gps_bad[0]
    (loss,) = scene.truth.losses
    assert loss.sysid == sid and loss.cause is LossCause.FAILURE
    assert loss.t_s == pytest.approx(0.5, abs=scene.dt_s)


def test_small_fleet_radar_track_on_floats_is_the_array_track(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The referee's radar track of a small fleet on Python floats: the same timers, tracks,
    locks, shots and judgements as the array step, step by step, while the target flies
    through the formation (sector entries and exits, locks, lock losses, enemy fire)."""
    import sim_link.referee as referee_module

    def fly(small: int) -> list[Any]:
        with monkeypatch.context() as mp:
            mp.setattr(referee_module, "_SMALL_FLEET", small)
            scene = Scene(mission_variant(enemy={"motion": "weave", "weave_period_s": 30}))
            s, tg = scene.state, scene.target
            # The target 12 km out, heading at the formation: it sweeps its sector over it.
            tg.x_m = float(s.x_m[1] + 12_000.0)
            tg.y_m = float(s.y_m[1] + 2_000.0)
            tg.theta_rad = math.pi
            tg.alt_m = float(s.alt_m[1])
            trail = []
            for _ in range(round(40.0 / scene.dt_s)):
                notices = scene.step()
                r = scene.referee
                trail.append((r.track_s.tolist(), r.locked.tolist(), r.tracked.tolist(),
                              s.alive.tolist(), [str(n) for n in notices]))
            return trail

    floats, arrays = fly(16), fly(0)
    assert floats == arrays
    assert any(any(step[1]) for step in floats)  # somebody was locked
    assert not all(floats[-1][3])  # and shot down
    assert any(any(step[2]) for step in floats) and not all(all(step[2]) for step in floats)
