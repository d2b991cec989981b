"""score_fleet through the public API (model-spec 4): P, F, feasibility and the best point.

The per-candidate arrays are checked against the spec's formulas rebuilt from the other
public model functions, so an optimised scoring path must still agree with the plain maths.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from strategies import PROPERTY, angle_diff, move_state, move_xy, rigid_motions

from gcs_occupy.mission import load_mission
from gcs_occupy.model import (
    CycleScores,
    FleetScores,
    ScoringParams,
    cooperative_indices,
    defense_index,
    effective_missile_range,
    normalise,
    relative_capability,
    score_cycle,
    score_fleet,
    situation_index,
    time_to_reach,
    total_advantage,
)

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper_6_3.toml"
PI = math.pi


@pytest.fixture(scope="module")
def paper() -> tuple[np.ndarray, np.ndarray, ScoringParams]:
    mission = load_mission(MISSION)
    return mission.fleet_array(), mission.target_array(), mission.scoring_params()


# A small grid keeps the property tests fast; every other field as the spec's defaults.
SMALL = ScoringParams(
    ours_missile_range_m=3000.0,
    ours_radar_range_m=6000.0,
    enemy_missile_range_m=4000.0,
    enemy_radar_range_m=8000.0,
    enemy_radar_width_rad=120 * PI / 180,
    ours_capability_E=18.0,
    enemy_capability_E=25.0,
    situation_weights=(0.3, 0.2, 0.1, 0.4),
    enemy_situation_weights=(0.25, 0.25, 0.25, 0.25),
    eta3=0.5,
    optimal_spacing_m=3000.0,
    safe_distance_m=500.0,
    candidate_ranges=12,
    candidate_bearings=16,
    horizon_s=300.0,
)

# The paper's opening geometry (spec 7) closed up to 20 km so some candidates are out of
# reach in 300 s and the best point is a real choice.
CLOSE_FLEET = np.array([
    [0.0, 5000.0, PI / 4, 450.0, 1000.0],
    [0.0, 0.0, PI / 4, 450.0, 1000.0],
    [7000.0, 0.0, PI / 4, 450.0, 1000.0],
])
CLOSE_TARGET = np.array([16_000.0, 16_000.0, 5 * PI / 4, 530.0, 1000.0])
# A faster target crossing ahead of the formation, northbound: a slower UAV can reach only
# the candidates the target is still bringing toward it.
CROSSING_TARGET = np.array([15_000.0, -5000.0, PI / 2, 530.0, 1000.0])


def reference(
    fleet: np.ndarray, target: np.ndarray, params: ScoringParams, k: int = 1,
    cand: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """W, F, feasibility per (UAV, candidate) from the spec, given the returned candidates.

    ``k`` is the live enemy count (it enters T); ``cand`` (c, 2) defaults to the candidates
    score_fleet returns for this one target (their positions are checked separately).
    """
    n = fleet.shape[0]
    if cand is None:
        cand = score_fleet(fleet, target, params).candidate_xy
    f_r, f_b = cooperative_indices(params.ours_capability_E, n, params.enemy_capability_E, k,
                                   params.count_exponent_x)
    t_rel = relative_capability(f_r, f_b)
    out: dict[str, list[np.ndarray]] = {"W": [], "F": [], "feasible": [], "reach_t": []}
    for i in range(n):
        heading = np.arctan2(target[1] - cand[:, 1], target[0] - cand[:, 0])
        uav_c = np.stack([cand[:, 0], cand[:, 1], heading, np.full(len(cand), fleet[i, 3])], -1)
        s = situation_index(uav_c, target[:4], params.ours_missile_range_m,
                            params.ours_radar_range_m, params.situation_weights, fleet[i, 4]).S
        x = situation_index(target[:4], uav_c, params.enemy_missile_range_m,
                            params.enemy_radar_range_m, params.enemy_situation_weights,
                            target[4]).S
        others = np.delete(fleet[:, :2], i, axis=0)
        dist = np.hypot(cand[:, None, 0] - others[None, :, 0],
                        cand[:, None, 1] - others[None, :, 1])
        defense = defense_index(dist, params.optimal_spacing_m, params.defense_spread_K)
        w = total_advantage(t_rel, s, params.b1, params.b2)
        t = time_to_reach(cand - fleet[i, :2], fleet[i, 3], target[3], target[2])
        separated = np.all(dist >= params.safe_distance_m, axis=-1)
        out["W"].append(w)
        out["F"].append(params.eta1 * w + params.eta2 * defense - params.eta3 * x)
        out["feasible"].append(separated & (t <= params.horizon_s))
        out["reach_t"].append(t)
    return {key: np.array(v) for key, v in out.items()}


def check_cycle(fleet: np.ndarray, target: np.ndarray, params: ScoringParams) -> None:
    """Every public promise of one scoring cycle, for a single (5,) target."""
    r = score_fleet(fleet, target, params)
    n, c = fleet.shape[0], params.candidate_count
    assert r.P.shape == r.W.shape == r.best_P.shape == (n,)
    assert r.candidate_xy.shape == (c, 2)
    assert r.candidate_P.shape == r.candidate_F.shape == r.candidate_W.shape == (n, c)

    # Candidates: a polar grid about the target, 0.5 D_M .. 1.5 D_Rmax.
    rng = np.hypot(r.candidate_xy[:, 0] - target[0], r.candidate_xy[:, 1] - target[1])
    assert rng.min() == pytest.approx(0.5 * params.ours_missile_range_m)
    assert rng.max() == pytest.approx(1.5 * params.enemy_radar_range_m)

    # P in [0, 1]; P of the current position is the normalised W over candidates + now.
    assert np.all((r.candidate_P >= 0) & (r.candidate_P <= 1))
    assert np.all((r.P >= 0) & (r.P <= 1))
    all_w = np.concatenate([r.candidate_W, r.W[:, None]], axis=-1)
    p_all = normalise(all_w, axis=-1)
    p_now = r.P  # "where we are now" is the last column of the normalisation
    assert p_now == pytest.approx(p_all[:, -1], abs=1e-12)
    assert r.candidate_P == pytest.approx(p_all[:, :-1], abs=1e-12)

    # W, F and feasibility per candidate agree with the spec's formulas. Skip the few
    # candidates that sit on a piecewise joint (Tsd's jump at r_mh) or on the horizon.
    ref = reference(fleet, target, params)
    joints = []
    for rm, rr, h in ((params.ours_missile_range_m, params.ours_radar_range_m, fleet[:, 4]),
                      (params.enemy_missile_range_m, params.enemy_radar_range_m,
                       np.full(n, target[4]))):
        rmh = effective_missile_range(rm, rr, h)
        joints.append(np.abs(rng[None, :] - np.asarray(rmh)[:, None]) < 1e-6 * rr)
    clean = ~(joints[0] | joints[1])
    assert r.candidate_W[clean] == pytest.approx(ref["W"][clean], abs=1e-9)
    assert r.candidate_F[clean] == pytest.approx(ref["F"][clean], abs=1e-9)
    decided = np.abs(ref["reach_t"] - params.horizon_s) > 1e-6 * params.horizon_s
    assert np.array_equal(r.candidate_feasible.astype(bool)[decided], ref["feasible"][decided])

    # Best point: the highest F among feasible candidates with P > 0.5.
    eligible = r.candidate_feasible.astype(bool) & (r.candidate_P > params.p_best_min)
    for i in range(n):
        if not eligible[i].any():
            assert r.best_index[i] == -1
            assert np.isnan(r.best_P[i]) and np.isnan(r.best_F[i])
            assert np.all(np.isnan(r.best_xy[i]))
            continue
        j = int(r.best_index[i])
        assert eligible[i, j]
        assert r.best_F[i] == np.max(r.candidate_F[i][eligible[i]])
        assert r.best_F[i] == r.candidate_F[i, j]
        assert r.best_P[i] == r.candidate_P[i, j]
        assert r.best_P[i] > 0.5
        assert np.array_equal(r.best_xy[i], r.candidate_xy[j])
        # Feasible by the definitions: reachable within the horizon, clear of the others.
        t = float(time_to_reach(r.best_xy[i] - fleet[i, :2], fleet[i, 3], target[3], target[2]))
        assert t <= params.horizon_s * (1 + 1e-9)
        others = np.delete(fleet[:, :2], i, axis=0)
        if len(others):
            gap = np.hypot(*(others - r.best_xy[i]).T)
            assert np.all(gap >= params.safe_distance_m)


def test_paper_opening_cycle(paper: tuple[np.ndarray, np.ndarray, ScoringParams]) -> None:
    fleet, target, params = paper
    check_cycle(fleet, target, params)
    r = score_fleet(fleet, target, params)
    # 70 km out the UAVs stand at the worst place in play (spec 7: P < 0.5 approaching).
    assert np.all(r.P < 0.5)
    assert np.all(r.best_P > 0.5)
    # The radar looks along 225 deg, straight at the formation: bearings from the target
    # are 222.0 (UAV1), 225 (UAV2, on the axis) and 229.3 deg (UAV3), so m = -1, -1, +1.
    assert r.m.tolist() == [-1.0, -1.0, 1.0]


def test_paper_closing_cycle(paper: tuple[np.ndarray, np.ndarray, ScoringParams]) -> None:
    _, _, params = paper
    check_cycle(CLOSE_FLEET, CLOSE_TARGET, params)


def test_crossing_cycle_has_unreachable_candidates() -> None:
    check_cycle(CLOSE_FLEET, CLOSE_TARGET, SMALL)
    check_cycle(CLOSE_FLEET, CROSSING_TARGET, SMALL)
    r = score_fleet(CLOSE_FLEET, CROSSING_TARGET, SMALL)
    feasible = r.candidate_feasible.astype(bool)
    assert feasible.any() and not feasible.all()  # the check above was not vacuous


def test_slower_uav_cannot_reach_points_behind_a_receding_target() -> None:
    # Target 20 km ahead flying away at 530 m/s from a 450 m/s UAV. Every candidate lies
    # within 1.5 D_Rmax = 12 km of the target, so ahead of the UAV and receding: nothing is
    # reachable and there is no best point.
    fleet = np.array([[0.0, 0.0, 0.0, 450.0, 1000.0]])
    target = np.array([20_000.0, 0.0, 0.0, 530.0, 1000.0])
    r = score_fleet(fleet, target, SMALL)
    assert not r.candidate_feasible.astype(bool).any()
    assert r.best_index.tolist() == [-1.0]
    assert np.isnan(r.best_F[0])
    # With a faster airframe limit the same candidates become reachable.
    r = score_fleet(fleet, target, SMALL, v_max_mps=[800.0])
    assert r.candidate_feasible.astype(bool).any()
    assert r.best_index[0] >= 0


# score_fleet divides by the speeds without an errstate guard; the results are still right
# (V_T / 0 = inf -> Tv = 0), so only the RuntimeWarning is silenced here.
@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning")
def test_zero_speeds_keep_every_promise() -> None:
    # A UAV still on the ground (V = 0): it can reach nothing, and V_T / V = inf gives
    # Tv = 0.1 exp(-inf) = 0. A stationary target: every point reachable at our speed.
    grounded = CLOSE_FLEET.copy()
    grounded[0, 3] = 0.0
    check_cycle(grounded, CLOSE_TARGET, SMALL)
    r = score_fleet(grounded, CLOSE_TARGET, SMALL)
    assert r.Tv[0] == 0.0
    assert r.best_index[0] == -1
    parked = CLOSE_TARGET.copy()
    parked[3] = 0.0
    check_cycle(CLOSE_FLEET, parked, SMALL)
    r = score_fleet(CLOSE_FLEET, parked, SMALL)
    assert np.all(r.Tv == 1.0)  # v = 0 / 450: -0.1 * 0 + 1
    assert np.all(np.isfinite(r.candidate_F))


@pytest.mark.parametrize("fleet, target", [(CLOSE_FLEET, CLOSE_TARGET),
                                           (CLOSE_FLEET, CROSSING_TARGET)])
def test_w_span_is_the_normalisation_of_p(fleet: np.ndarray, target: np.ndarray) -> None:
    # W_lo, W_hi: the min and max of W over the candidates and where each UAV is now, the
    # span P is normalised by (the planner scores its run-in hit points against it).
    r = score_fleet(fleet, target, SMALL)
    all_w = np.concatenate([r.candidate_W, r.W[:, None]], axis=-1)
    assert np.array_equal(r.W_lo, all_w.min(axis=-1))
    assert np.array_equal(r.W_hi, all_w.max(axis=-1))
    assert np.all(r.W_hi > r.W_lo)
    span = r.W_hi - r.W_lo
    np.testing.assert_allclose(r.P, (r.W - r.W_lo) / span, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.candidate_P, (r.candidate_W - r.W_lo[:, None]) / span[:, None],
                               rtol=0, atol=1e-12)
    # Per target with two of them (two live enemies change T, so W, but not the rule).
    two = score_fleet(fleet, np.array([target, CLOSE_TARGET]), SMALL)
    assert two.W_lo.shape == two.W_hi.shape == (2, fleet.shape[0])
    for j in range(2):
        all_w = np.concatenate([two.candidate_W[j], two.W[j][:, None]], axis=-1)
        assert np.array_equal(two.W_lo[j], all_w.min(axis=-1))
        assert np.array_equal(two.W_hi[j], all_w.max(axis=-1))


def test_safe_distance_excludes_candidates_near_other_uavs() -> None:
    # Park UAV2 on a candidate of UAV1: every candidate within 500 m of it is infeasible for
    # UAV1 and the best point keeps clear.
    base = score_fleet(CLOSE_FLEET[:1], CLOSE_TARGET, SMALL)
    spot = base.candidate_xy[base.candidate_P[0].argmax()]
    fleet = np.vstack([CLOSE_FLEET[:1], [spot[0], spot[1], 0.0, 450.0, 1000.0]])
    r = score_fleet(fleet, CLOSE_TARGET, SMALL)
    near = np.hypot(*(r.candidate_xy - spot).T) < SMALL.safe_distance_m
    assert near.any()
    assert not r.candidate_feasible.astype(bool)[0, near].any()
    check_cycle(fleet, CLOSE_TARGET, SMALL)


def test_result_shapes(paper: tuple[np.ndarray, np.ndarray, ScoringParams]) -> None:
    fleet, target, _ = paper
    n, c = fleet.shape[0], SMALL.candidate_count
    one = score_fleet(fleet, target, SMALL)
    for name in ("m", "distance_m", "Ta", "Tr", "Tv", "Tsd", "S", "threat", "T", "W", "P", "F",
                 "defense", "best_P", "best_F", "best_index"):
        assert getattr(one, name).shape == (n,), name
    assert one.pseudo_xy.shape == one.best_xy.shape == (n, 2)
    assert one.candidate_xy.shape == (c, 2)
    for name in ("candidate_W", "candidate_P", "candidate_F", "candidate_feasible"):
        assert getattr(one, name).shape == (n, c), name

    targets = np.array([target, CLOSE_TARGET])
    two = score_fleet(fleet, targets, SMALL)
    for name in ("m", "distance_m", "S", "threat", "W", "P", "F", "best_P", "best_index"):
        assert getattr(two, name).shape == (2, n), name
    assert two.pseudo_xy.shape == two.best_xy.shape == (2, n, 2)
    assert two.candidate_xy.shape == (2, c, 2)
    assert two.candidate_F.shape == (2, n, c)
    # Geometry per target does not depend on the other target being there.
    for j, tgt in enumerate(targets):
        alone = score_fleet(fleet, tgt, SMALL)
        for name in ("m", "distance_m", "Ta", "Tr", "Tv", "Tsd", "S", "threat", "pseudo_xy",
                     "candidate_xy"):
            assert getattr(two, name)[j] == pytest.approx(getattr(alone, name), abs=1e-9), name
    # A (1, 5) target keeps its axis; the (5,) form drops it.
    kept = score_fleet(fleet, target[None, :], SMALL)
    assert kept.P.shape == (1, n)
    assert kept.candidate_F[0] == pytest.approx(one.candidate_F, abs=1e-12)
    assert kept.best_index[0].tolist() == one.best_index.tolist()


def test_two_targets_at_different_altitudes_match_the_formulas() -> None:
    # k = 2 targets at different altitudes and UAVs at three altitudes: each target's
    # candidate arrays must match the spec with two live enemies.
    fleet = CLOSE_FLEET.copy()
    fleet[:, 4] = [500.0, 1000.0, 4000.0]
    targets = np.array([CLOSE_TARGET, CROSSING_TARGET])
    targets[1, 4] = 7000.0
    r = score_fleet(fleet, targets, SMALL)
    for j in range(2):
        ref = reference(fleet, targets[j], SMALL, k=2, cand=r.candidate_xy[j])
        assert r.candidate_W[j] == pytest.approx(ref["W"], abs=1e-9)
        assert r.candidate_F[j] == pytest.approx(ref["F"], abs=1e-9)
        assert np.array_equal(r.candidate_feasible[j].astype(bool), ref["feasible"])
        alone = score_fleet(fleet, targets[j], SMALL)
        assert r.candidate_xy[j] == pytest.approx(alone.candidate_xy, abs=1e-9)


def test_two_targets_count_in_relative_capability() -> None:
    # k = 2 live enemies: F_B = 25 * 2 / 2.5 = 20, F_R = 18 * 3 / 2.5 = 21.6,
    # T = (21.6 - 20) / 21.6 = 0.074074 (one enemy: (27 - 12.5)/27 = 0.537037).
    two = score_fleet(CLOSE_FLEET, np.array([CLOSE_TARGET, CLOSE_TARGET + 1000.0]), SMALL)
    assert np.allclose(two.T, 1.6 / 21.6, rtol=1e-12, atol=0.0)
    assert two.T.shape == (2, 3)
    one = score_fleet(CLOSE_FLEET, CLOSE_TARGET, SMALL)
    assert np.allclose(one.T, 14.5 / 27, rtol=1e-12, atol=0.0)
    assert one.T.shape == (3,)


@st.composite
def scenes(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(1, 4))
    pos = st.floats(-20_000.0, 20_000.0)
    fleet = np.array([
        [draw(pos), draw(pos), draw(st.floats(-PI, PI)), draw(st.floats(300.0, 500.0)),
         draw(st.floats(0.0, 5000.0))]
        for _ in range(n)
    ])
    target = np.array([draw(pos), draw(pos), draw(st.floats(-PI, PI)),
                       draw(st.floats(200.0, 600.0)), draw(st.floats(0.0, 5000.0))])
    # A UAV on top of the target has no line of sight, so no aspect angles to compare.
    assume(np.all(np.hypot(*(fleet[:, :2] - target[:2]).T) > 10.0))
    return fleet, target


@PROPERTY
@given(scenes())
def test_random_cycles_keep_every_promise(scene: tuple[np.ndarray, np.ndarray]) -> None:
    check_cycle(*scene, SMALL)


def _assert_moved(r0: FleetScores, r1: FleetScores, motion: tuple[float, float, float]) -> None:
    assert r1.candidate_xy == pytest.approx(move_xy(r0.candidate_xy, motion), abs=1e-6)
    for name in ("P", "W", "F", "S", "threat", "defense", "m"):
        assert getattr(r1, name) == pytest.approx(getattr(r0, name), abs=1e-9), name
    assert r1.candidate_F == pytest.approx(r0.candidate_F, abs=1e-9)
    has = r0.best_index >= 0
    assert np.array_equal(r1.best_index >= 0, has)
    assert r1.best_F[has] == pytest.approx(r0.best_F[has], abs=1e-9)
    # The best point moves with the scene (up to exact ties in F).
    for i in np.flatnonzero(has):
        moved = move_xy(r0.best_xy[i], motion)
        if not np.allclose(r1.best_xy[i], moved, atol=1e-6):
            j1, j0 = int(r1.best_index[i]), int(r0.best_index[i])
            assert r0.candidate_F[i, j1] == pytest.approx(r0.candidate_F[i, j0], abs=1e-9)


def test_best_point_moves_with_the_scene(
    paper: tuple[np.ndarray, np.ndarray, ScoringParams],
) -> None:
    _, _, params = paper
    for target in (CLOSE_TARGET, CROSSING_TARGET):
        r0 = score_fleet(CLOSE_FLEET, target, params)
        for motion in ((0.0, 12_345.0, -6789.0), (PI / 3, 0.0, 0.0), (-2.0, -40_000.0, 25_000.0)):
            r1 = score_fleet(move_state(CLOSE_FLEET, motion), move_state(target, motion), params)
            _assert_moved(r0, r1, motion)
            assert r1.best_xy == pytest.approx(move_xy(r0.best_xy, motion), abs=1e-6)


@PROPERTY
@given(scenes(), rigid_motions())
def test_random_scene_rigid_motion(
    scene: tuple[np.ndarray, np.ndarray], motion: tuple[float, float, float]
) -> None:
    fleet, target = scene
    # m flips on the radar axis (off = 0 counts as right) and at the sector edge: a rounding
    # step there is not a change of geometry.
    lam = np.arctan2(fleet[:, 1] - target[1], fleet[:, 0] - target[0])
    off = np.abs(angle_diff(lam, target[2]))
    assume(np.all((off > 1e-6) & (np.abs(off - SMALL.enemy_radar_width_rad / 2) > 1e-6)))
    r0 = score_fleet(fleet, target, SMALL)
    r1 = score_fleet(move_state(fleet, motion), move_state(target, motion), SMALL)
    # Feasibility can flip only on the horizon or the safe-distance boundary; skip those.
    ref = reference(fleet, target, SMALL)
    if np.any(np.abs(ref["reach_t"] - SMALL.horizon_s) < 1e-6 * SMALL.horizon_s):
        return
    _assert_moved(r0, r1, motion)


def test_params_are_hashable_and_grid_follows_them() -> None:
    # The grid size comes from the parameters, so a changed grid is honoured.
    bigger = dataclasses.replace(SMALL, candidate_ranges=5, candidate_bearings=7)
    r = score_fleet(CLOSE_FLEET, CLOSE_TARGET, bigger)
    assert r.candidate_xy.shape == (35, 2)
    check_cycle(CLOSE_FLEET, CLOSE_TARGET, bigger)


# -- score_cycle: the planner's one-target fast path ------------------------------------------

_PER_UAV = ("m", "distance_m", "Ta", "Tr", "Tv", "Tsd", "S", "threat", "T", "W", "P", "F",
            "defense", "pseudo_xy", "W_lo", "W_hi")


def assert_cycle_agrees(fleet: np.ndarray, target: np.ndarray, params: ScoringParams,
                        v_max: float | None = None) -> CycleScores:
    """score_cycle gives score_fleet's per-UAV values to rounding, and its best point (or one
    whose F ties with it to rounding)."""
    want = score_fleet(fleet, target, params, v_max)
    got = score_cycle(fleet, target, params, v_max)
    for name in _PER_UAV:
        assert np.shape(getattr(got, name)) == np.shape(getattr(want, name)), name
        assert getattr(got, name) == pytest.approx(getattr(want, name), rel=1e-12,
                                                   abs=1e-12, nan_ok=True), name
    has = want.best_index >= 0
    assert np.array_equal(got.best_index >= 0, has)
    assert got.best_F[has] == pytest.approx(want.best_F[has], abs=1e-12)
    for i in np.flatnonzero(has):
        j_got, j_want = int(got.best_index[i]), int(want.best_index[i])
        if j_got != j_want:  # a tie to rounding: the other point has the same F
            assert want.candidate_F[i, j_got] == pytest.approx(want.candidate_F[i, j_want],
                                                               abs=1e-12)
        assert got.best_xy[i] == pytest.approx(want.candidate_xy[j_got], abs=1e-6)
        assert got.best_P[i] == pytest.approx(want.candidate_P[i, j_got], abs=1e-12)
    assert np.isnan(got.best_xy[~has]).all() and np.isnan(got.best_P[~has]).all()
    return got


@PROPERTY
@given(scenes())
def test_score_cycle_agrees_with_score_fleet(scene: tuple[np.ndarray, np.ndarray]) -> None:
    assert_cycle_agrees(*scene, SMALL)
    assert_cycle_agrees(*scene, SMALL, 480.0)


def test_score_cycle_agrees_on_the_paper_grid(
    paper: tuple[np.ndarray, np.ndarray, ScoringParams],
) -> None:
    fleet, target, params = paper
    rng = np.random.default_rng(11)
    chosen = 0
    for trial in range(60):
        n = int(rng.integers(1, 6))
        f = np.column_stack([rng.uniform(-30_000, 30_000, (n, 2)), rng.uniform(-PI, PI, n),
                             rng.uniform(300.0, 500.0, n),
                             np.full(n, 1000.0) if trial % 2 else rng.uniform(0, 3000, n)])
        t = np.array([*rng.uniform(-8000, 8000, 2), rng.uniform(-PI, PI),
                      rng.uniform(300.0, 600.0), 1000.0])
        # some UAVs within the safe distance of the candidates, a slower target (the reach
        # test's general form), a far one (its vertex past the horizon)
        if trial % 5 == 0:
            f[0, :2] = t[:2] + 3000.0
        got = assert_cycle_agrees(f, t, params, 500.0)
        chosen += int((got.best_index >= 0).sum())
    assert chosen > 30
    got = assert_cycle_agrees(fleet, target, params, 500.0)  # the opening cycle: 70 km out
    assert got.P.shape == (3,)


def test_score_cycle_falls_back_to_score_fleet() -> None:
    grounded = CLOSE_FLEET.copy()
    grounded[1, 3] = 0.0  # a zero speed: score_fleet's own conventions
    got = score_cycle(grounded, CLOSE_TARGET, SMALL)
    assert isinstance(got, FleetScores)
    two = score_cycle(CLOSE_FLEET, np.array([CLOSE_TARGET, CLOSE_TARGET]), SMALL)
    assert isinstance(two, FleetScores) and two.P.shape == (2, 3)
    fast = score_cycle(CLOSE_FLEET, CLOSE_TARGET, SMALL)
    assert isinstance(fast, CycleScores) and not isinstance(fast, FleetScores)
