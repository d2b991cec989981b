"""The scorecard on hand-made geometry: every figure of model-spec 6.1, one definition each."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_occupy.protocol import Judgement, LossCause, Outcome
from gcs_occupy.scorecard import (
    EGRESS_S,
    ExitState,
    RunScore,
    decide_outcome,
    escaped,
    exposed,
    min_separation_m,
    occupying,
    off_boresight_rad,
)

RADAR_M = 8000.0
WIDTH = math.radians(120.0)
# The target at the origin, heading east (its radar looks east), at 1000 m.
TARGET = (0.0, 0.0, 0.0, 1000.0)
IN_SECTOR = (5000.0, 0.0, 1000.0)
BEHIND = (-5000.0, 0.0, 1000.0)


def score(n: int = 2) -> RunScore:
    return RunScore(tuple(range(1, n + 1)), RADAR_M, WIDTH, 3000.0, math.radians(90.0), 0.55)


def xyz(*rows: tuple[float, float, float]) -> np.ndarray:
    return np.array(rows, dtype=float)


def test_exposure_counts_time_in_the_sector_and_the_longest_unbroken_stretch() -> None:
    s = score()
    alive = np.array([True, True])
    inside, outside = xyz(IN_SECTOR, BEHIND), xyz((3000.0, 6000.0, 1000.0), BEHIND)  # 63 deg off
    for pos in (inside, inside, inside, outside, inside, inside):
        s.update(0.5, pos, alive, TARGET)
    assert s.exposure_by_sysid() == {1: pytest.approx(2.5), 2: 0.0}
    assert s.max_stretch_by_sysid()[1] == pytest.approx(1.5)  # broken after three samples
    assert s.sector_exposure_s == pytest.approx(2.5)
    assert s.max_continuous_sector_exposure_s == pytest.approx(1.5)
    d = s.as_dict()
    assert d["sector_exposure_s"] == 2.5 and d["max_continuous_sector_exposure_s"] == 1.5
    assert d["sector_exposure_by_uav_s"] == {"1": 2.5, "2": 0.0}


def test_exposure_needs_radar_range_in_three_dimensions_a_live_uav_and_a_live_target() -> None:
    alive = np.array([True, True])
    beyond = xyz((RADAR_M + 100.0, 0.0, 1000.0), IN_SECTOR)
    assert exposed(beyond, alive, TARGET, RADAR_M, WIDTH).tolist() == [False, True]
    # 7 km ahead but 5 km above: 8.6 km slant range, out of radar range.
    high = xyz((7000.0, 0.0, 6000.0), (7000.0, 0.0, 1000.0))
    assert exposed(high, alive, TARGET, RADAR_M, WIDTH).tolist() == [False, True]
    dead = np.array([False, True])
    assert exposed(xyz(IN_SECTOR, IN_SECTOR), dead, TARGET, RADAR_M, WIDTH).tolist() == [
        False, True]
    s = score()
    s.update(1.0, xyz(IN_SECTOR, IN_SECTOR), alive, None)  # target destroyed
    assert s.sector_exposure_s == 0.0


def test_min_separation_counts_live_uavs_only_in_three_dimensions() -> None:
    pos = xyz((0.0, 0.0, 1000.0), (30.0, 40.0, 1000.0), (0.0, 0.0, 1600.0))
    assert min_separation_m(pos, np.array([True, True, True])) == pytest.approx(50.0)
    assert min_separation_m(pos, np.array([True, False, True])) == pytest.approx(600.0)
    assert min_separation_m(pos, np.array([True, False, False])) == math.inf
    many = np.random.default_rng(2).normal(0.0, 3000.0, (12, 3))  # the numpy path
    alive = np.ones(12, bool)
    alive[:2] = False
    brute = min(math.dist(many[a], many[b]) for a in range(2, 12) for b in range(a + 1, 12))
    assert min_separation_m(many, alive) == pytest.approx(brute)
    s = score(3)
    s.update(0.1, pos, np.array([True, False, True]), TARGET)
    s.update(0.1, pos + 1000.0, np.array([True, False, True]), TARGET)
    assert s.as_dict()["min_separation_m"] == 600.0


def test_outcome_checks_fire_in_order() -> None:
    base = ExitState(t_s=100.0, duration_s=600.0, uavs=3, missiles_left=4)
    assert decide_outcome(base) is None
    killed = ExitState(t_s=100.0, duration_s=600.0, uavs=3, missiles_left=3,
                       kill_t_s=100.0 - EGRESS_S)
    assert decide_outcome(killed) is Outcome.TARGET_DESTROYED
    # The egress is flown first: a kill ends the run only EGRESS_S later.
    just = ExitState(t_s=100.0, duration_s=600.0, uavs=3, missiles_left=3, kill_t_s=99.0)
    assert decide_outcome(just) is None
    # Abort beats a kill; an interruption beats everything.
    aborted = ExitState(t_s=100.0, duration_s=600.0, uavs=3, aborted=True, kill_t_s=90.0)
    assert decide_outcome(aborted) is Outcome.ABORTED
    interrupted = ExitState(t_s=700.0, duration_s=600.0, uavs=3, lost=3, aborted=True,
                            interrupted=True)
    assert decide_outcome(interrupted) is Outcome.INTERRUPTED
    # A kill beats the loss of the fleet; the loss beats spent missiles and the clock.
    lost_after_kill = ExitState(t_s=100.0, duration_s=600.0, uavs=3, lost=3, kill_t_s=90.0)
    assert decide_outcome(lost_after_kill) is Outcome.TARGET_DESTROYED
    lost = ExitState(t_s=600.0, duration_s=600.0, uavs=3, lost=3, missiles_left=0)
    assert decide_outcome(lost) is Outcome.FLEET_LOST
    spent = ExitState(t_s=600.0, duration_s=600.0, uavs=3, missiles_left=0, escaped=True)
    assert decide_outcome(spent) is Outcome.MISSILES_SPENT
    fled = ExitState(t_s=600.0, duration_s=600.0, uavs=3, escaped=True)
    assert decide_outcome(fled) is Outcome.TARGET_ESCAPED
    assert decide_outcome(ExitState(t_s=600.0, duration_s=600.0, uavs=3)) is Outcome.TIMEOUT
    late_kill = ExitState(t_s=600.0, duration_s=600.0, uavs=3, kill_t_s=598.0)
    assert decide_outcome(late_kill) is Outcome.TARGET_DESTROYED


def test_time_to_occupy_needs_each_condition() -> None:
    ok = dict(distance_m=2500.0, m=0.0, off_boresight=0.3, P=0.8)

    def occ(**change: float) -> bool:
        v = {k: np.array([x]) for k, x in {**ok, **change}.items()}
        return bool(occupying(v["distance_m"], v["m"], v["off_boresight"], v["P"], 3000.0,
                              math.radians(90.0), 0.55)[0])

    assert occ()
    assert not occ(distance_m=3100.0)  # out of missile range
    assert not occ(m=1.0)  # inside the enemy's sector
    assert not occ(off_boresight=math.radians(100.0))  # beyond our missile's limit
    assert not occ(P=0.5)  # below p_release
    s = score()
    s.cycle(10.0, np.array([3100.0, 2500.0]), np.array([0.0, -1.0]), np.array([0.1, 0.1]),
            np.array([0.9, 0.9]))
    assert s.time_to_occupy_s is None  # each UAV fails one condition
    s.cycle(10.1, np.array([2900.0, 2500.0]), np.array([0.0, -1.0]), np.array([0.1, 0.1]),
            np.array([0.9, 0.9]))
    s.cycle(10.2, np.array([2900.0, 2500.0]), np.array([0.0, 0.0]), np.array([0.1, 0.1]),
            np.array([0.9, 0.9]))
    assert s.time_to_occupy_s == 10.1  # the first time only


def test_off_boresight_is_the_angle_off_the_heading() -> None:
    uav_xy = np.array([[0.0, 0.0], [0.0, 0.0], [1000.0, 1000.0]])
    theta = np.array([0.0, math.pi / 2.0, math.pi])
    off = off_boresight_rad(uav_xy, theta, np.array([1000.0, 0.0]))
    assert off == pytest.approx([0.0, math.pi / 2.0, math.pi / 2.0])


def test_judgements_become_releases_losses_and_the_kill() -> None:
    s = score(3)
    s.judged(Judgement.RELEASE_MISSED, 1, 50.0, 2900.0)
    s.judged(Judgement.RELEASE_EMPTY, 1, 51.0, None)  # refused: no missile fired
    s.judged(Judgement.TARGET_DESTROYED, 2, 52.0, 2800.0)
    s.judged(Judgement.ENEMY_LOCK, 3, 53.0, 6000.0)
    s.judged(Judgement.UAV_DESTROYED, 3, 54.0, 3000.0)
    s.judged(Judgement.UAV_DESTROYED, 3, 55.0, 3000.0)  # once per UAV
    s.judged(Judgement.VEHICLE_FAILURE, 1, 56.0, None)
    d = s.as_dict()
    assert d["releases"] == [{"sysid": 1, "t_s": 50.0, "range_m": 2900.0, "hit": False},
                             {"sysid": 2, "t_s": 52.0, "range_m": 2800.0, "hit": True}]
    assert d["kill_t_s"] == 52.0
    assert d["losses"] == [{"sysid": 3, "t_s": 54.0, "cause": LossCause.SHOT_DOWN.value},
                           {"sysid": 1, "t_s": 56.0, "cause": LossCause.FAILURE.value}]


def test_escape_rules() -> None:
    fleet = np.array([[-20_000.0, 0.0], [-15_000.0, 3000.0]])  # behind the target's beam
    fast, slow = (0.0, 0.0, 0.0, 530.0), (0.0, 0.0, 0.0, 400.0)
    assert escaped(fleet, fast, 500.0, 200_000.0)
    assert escaped(fleet, fast, 500.0, 200_000.0, "weave")
    assert not escaped(fleet, fast, 500.0, 200_000.0, "turn")  # it comes back around
    assert not escaped(fleet, slow, 500.0, 200_000.0)  # we are faster: it can be caught
    ahead = np.array([[-20_000.0, 0.0], [-5_000.0, 0.0]])  # one UAV still near the beam
    assert not escaped(ahead, fast, 500.0, 200_000.0)
    assert escaped(fleet, slow, 500.0, 10_000.0, "pursue")  # beyond surveillance range
    assert not escaped(fleet[:0], fast, 500.0, 200_000.0)  # no live UAV: fleet_lost instead
