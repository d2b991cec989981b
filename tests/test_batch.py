"""``occupy batch`` and the baselines (issue 10): a small seeded batch on a short geometry.

The batch flies the paper's fleet against a target starting 28 km away (engagements of at
most 45 mission seconds, a 5 Hz planner and 25 Hz physics: about 0.3 s each), so the file
stays short; the machinery is the one a 10^5-run batch uses.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import re
from pathlib import Path
from typing import Any

import pytest

from gcs_occupy import batch
from gcs_occupy.baselines import (
    METHODS,
    NaiveOccupy,
    ProportionalNavigation,
    PurePursuit,
    make_planner,
)
from gcs_occupy.cli import main as occupy_main
from gcs_occupy.engagement import run_engagement
from gcs_occupy.mission import Mission, MissionError, load_mission, parse_mission
from gcs_occupy.planner import Decision, Phase, Planner, TrackState, VehicleState
from sim_link.testing import PAPER_MISSION, mission_document

RUNS = 8
SHORT_BATCH = {"runs": RUNS, "seed": 7, "target_speed_mps": [450, 600],
               "heading_spread_deg": 30, "start_offset_km": [2, 2]}


def short_document(**batch_table: Any) -> dict[str, Any]:
    doc = mission_document(PAPER_MISSION)
    doc["mission"]["duration_s"] = 45
    doc["enemy"]["position_km"] = [20, 20]
    doc["planner"].update(rate_hz=5, candidate_ranges=16, candidate_bearings=24)
    doc.setdefault("sim", {})["physics_rate_hz"] = 25
    doc["batch"] = {**SHORT_BATCH, **batch_table}
    return doc


def write_mission(folder: Path, doc: dict[str, Any], name: str = "short.toml") -> Path:
    path = folder / name
    path.write_text(batch.toml_text(doc))
    return path


@dataclasses.dataclass
class Flown:
    mission: Path
    out: Path
    stdout: str
    code: int
    document: dict[str, Any]
    rows: list[batch.Row]


@pytest.fixture(scope="module")
def flown(tmp_path_factory: pytest.TempPathFactory) -> Flown:
    """One batch through the command line: 8 scenarios x the 4 methods, one worker."""
    folder = tmp_path_factory.mktemp("batch")
    mission = write_mission(folder, short_document())
    out = folder / "out"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = occupy_main(["batch", str(mission), "--out", str(out), "--quiet"])
    return Flown(mission, out, buf.getvalue(), code,
                 json.loads((out / "batch.json").read_text()),
                 batch.read_csv(out / "batch.csv"))


def spec_of(path: Path, **flags: Any) -> tuple[batch.BatchSpec, int]:
    return batch.load_batch_spec(path, **flags)


# -- the batch and its files ---------------------------------------------------------------
def test_batch_writes_every_field_and_its_intervals_contain_the_rates(flown: Flown) -> None:
    assert flown.code == 0, flown.stdout
    doc = flown.document
    assert doc["complete"] is True and doc["engagements_done"] == RUNS * len(METHODS)
    assert doc["methods"] == list(METHODS) and doc["seed"] == 7 and doc["runs"] == RUNS
    motions = {r["motion"] for r in flown.rows}
    assert len(motions) >= 2, "the seeded batch should mix motions"
    assert set(doc["results"]) == set(METHODS)
    for method, cats in doc["results"].items():
        assert list(cats) == ["all", *[m for m in ("straight", "turn", "weave", "pursue")
                                       if m in motions]]
        assert cats["all"]["engagements"] == RUNS
        assert sum(c["engagements"] for k, c in cats.items() if k != "all") == RUNS
        for cat, f in cats.items():
            for key in ("kill_rate", "loss_rate"):
                lo, hi = f[f"{key}_ci95"]
                assert 0.0 <= lo <= f[key] <= hi <= 1.0, (method, cat, key, f)
                assert hi - lo > 0.0  # eight engagements cannot pin a rate down
            lock = f["lock_exposed"]
            assert lock["ci95"][0] <= lock["rate"] <= lock["ci95"][1]
            for key in ("time_to_kill_s", "sector_exposure_s",
                        "max_continuous_sector_exposure_s", "missiles_used"):
                assert set(f[key]) == {"n", "mean", "median", "max"}, key
            assert f["time_to_kill_s"]["n"] == f["kills"]
            assert f["uavs_flown"] == 3 * f["engagements"]
            assert sum(f["outcomes"].values()) == f["engagements"]
            assert "closer_than_safe_distance" in f and "min_separation_m" in f
    # The figures are the rows' figures: the JSON is the CSV summarised.
    assert doc["results"] == batch.summarise(flown.rows, METHODS, 500.0)
    assert set(doc["timing"]) >= {"wall_s", "workers", "chunk_engagements", "overhead_share",
                                  "engagement_s_mean"}
    for name in ("rates.png", "kill_vs_target.png"):
        assert (flown.out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "kill rate [95% CI]" in flown.stdout and "pursuit" in flown.stdout


def test_csv_has_one_row_per_engagement_and_method_with_the_scenario(flown: Flown) -> None:
    rows = flown.rows
    assert [(r["scenario"], r["method"]) for r in rows] == [
        (k, m) for k in range(RUNS) for m in METHODS]
    spec, _ = spec_of(flown.mission)
    for r in rows:
        s = batch.draw_scenario(spec, r["scenario"])
        assert {k: r[k] for k in batch.SCENARIO_COLUMNS} == dataclasses.asdict(s)
        assert 450 <= r["target_speed_mps"] <= 600 and abs(r["heading_offset_deg"]) <= 30
        assert r["lock_exposed"] == (r["max_continuous_sector_exposure_s"] >= r["lock_time_s"])
        assert r["uavs_lost"] == len(r["losses"].split())
        assert (r["kill_t_s"] is not None) == (r["outcome"] == "target_destroyed")
    # Every method flew the same scenario: the scenario columns agree within a scenario.
    for k in range(RUNS):
        same = {tuple(r[c] for c in batch.SCENARIO_COLUMNS) for r in rows if r["scenario"] == k}
        assert len(same) == 1
    # Baselines have no P: never an occupying moment by the P test.
    assert all(r["time_to_occupy_s"] is None for r in rows if r["method"] != "occupy")


def test_a_row_re_flies_alone(flown: Flown, tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    """The chosen rows (a kill if there is one, and an occupy row) re-fly from the results
    folder alone: ``--emit K`` writes the scenario's mission file and flies it."""
    kills = [r for r in flown.rows if r["outcome"] == "target_destroyed"]
    chosen = [kills[0] if kills else flown.rows[1],
              next(r for r in flown.rows if r["method"] == "occupy" and r["scenario"] == 5)]
    for row in chosen:
        k, method = row["scenario"], row["method"]
        code = occupy_main(["batch", str(flown.out / "batch_mission.toml"), "--emit", str(k),
                            "--methods", method, "--out", str(tmp_path)])
        assert code == 0
        lines = capsys.readouterr().out.splitlines()
        assert lines[0] == f"scenario {k}: {tmp_path / f'scenario-{k}.toml'}"
        again = json.loads(lines[1])
        for c in ("method", *batch.RESULT_COLUMNS):
            assert again[c] == row[c], (c, again, row)
        # The emitted file is an ordinary mission: run_engagement (and occupy run) fly it.
        mission = load_mission(tmp_path / f"scenario-{k}.toml")
        r = run_engagement(mission, planner=make_planner(method, mission))
        assert r.outcome.value == row["outcome"] and r.seed == row["seed"]
        assert (None if r.kill_t_s is None else round(r.kill_t_s, 2)) == row["kill_t_s"]


def test_results_are_identical_with_two_workers_and_on_dask(flown: Flown) -> None:
    from distributed import LocalCluster

    spec, runs = spec_of(flown.mission)
    subset = 3  # the first scenarios of the flown batch: enough to split over 2 workers
    assert subset < runs
    expected_rows = [r for r in flown.rows if r["scenario"] < subset]

    def same(result: batch.BatchResult) -> dict[str, Any]:
        assert result.complete
        assert result.timing["code"] == batch.code_fingerprint()
        assert result.timing["chunks_flown_by_other_code"] == 0, "the tree changed meanwhile"
        assert batch.rows_equal(result.rows, expected_rows)
        return {k: v for k, v in result.document().items() if k != "timing"}

    pooled = batch.run_batch(spec, subset, workers=2)
    assert pooled.timing["workers"] == 2 and "pool" in pooled.timing["where"]
    on_pool = same(pooled)
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                      dashboard_address=None) as cluster:
        on_dask = batch.run_batch(spec, subset, dask=cluster.scheduler_address)
    assert on_dask.timing["workers"] == 2 and "dask" in on_dask.timing["where"]
    assert same(on_dask) == on_pool


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_keeps_what_finished(tmp_path: Path, workers: int) -> None:
    spec, _ = spec_of(write_mission(tmp_path, short_document(methods=["pursuit", "pn"])))
    calls = []

    def stop(done: int) -> None:
        calls.append(done)
        raise KeyboardInterrupt

    out = tmp_path / "out"
    result = batch.run_batch(spec, 6, out, workers=workers, on_chunk=stop)
    assert calls == [1] and not result.complete
    assert 1 <= len(result.rows) < 12
    doc = json.loads((out / "batch.json").read_text())
    assert doc["complete"] is False and doc["engagements_done"] == len(result.rows)
    kept = batch.read_csv(out / "batch.csv")
    assert batch.rows_equal(kept, result.rows)
    # What was kept is what the whole batch gives for those engagements.
    for row in kept:
        s = batch.draw_scenario(spec, row["scenario"])
        assert batch.rows_equal([batch.fly(spec, s, row["method"])], [row])


def test_fly_over_mavlink_agrees(tmp_path: Path) -> None:
    """``--over-mavlink 1``: one scenario through ``occupy run`` lockstepped, compared."""
    spec, _ = spec_of(write_mission(tmp_path, short_document(methods=["occupy"])))
    result = batch.run_batch(spec, 2, tmp_path / "out", over_mavlink_m=1)
    om = result.over_mavlink
    assert om is not None and om["flown"] == 1 and om["scenarios"] == [0]
    run = om["runs"][0]
    assert run["over_mavlink"] is not None, run
    assert run["in_process"] == result.rows[0]["outcome"]
    assert run["agrees"], run
    assert (tmp_path / "out" / "mavlink" / "scenario-0.toml").exists()
    saved = json.loads((tmp_path / "out" / "batch.json").read_text())
    assert saved["over_mavlink"]["agrees"]["count"] == 1


# -- scenarios -----------------------------------------------------------------------------
def test_scenario_k_is_a_pure_function_of_seed_and_k(tmp_path: Path) -> None:
    spec, _ = spec_of(write_mission(tmp_path, short_document(
        motion_mix={"straight": 1, "weave": 3}, uavs=[2, 5], lock_time_s=[3, 5])))
    forward = [batch.draw_scenario(spec, k) for k in range(60)]
    backward = [batch.draw_scenario(spec, k) for k in reversed(range(60))][::-1]
    assert forward == backward
    assert len({s.seed for s in forward}) == 60
    other = dataclasses.replace(spec, seed=8)
    assert all(batch.draw_scenario(other, k) != forward[k] for k in range(60))
    motions = [s.motion for s in forward]
    assert set(motions) == {"straight", "weave"} and motions.count("weave") > motions.count(
        "straight")
    assert {s.uavs for s in forward} == {2, 3, 4, 5}
    assert all(3 <= s.lock_time_s <= 5 and 450 <= s.target_speed_mps <= 600 for s in forward)
    assert all(18 <= s.target_x_km <= 22 and 18 <= s.target_y_km <= 22 for s in forward)
    assert all(2 <= s.turn_rate_deg_s <= 4 for s in forward if s.motion == "weave")


def test_scenario_missions_fly_what_the_row_says(tmp_path: Path) -> None:
    spec, _ = spec_of(write_mission(tmp_path, short_document(uavs=[2, 5])))
    seen = set()
    for k in range(30):
        s = batch.draw_scenario(spec, k)
        m = batch.scenario_mission(spec, s)
        seen.add(s.uavs)
        assert len(m.uavs) == s.uavs and m.leader.name == "UAV2"
        assert len({u.sysid for u in m.uavs}) == s.uavs
        assert m.sim.seed == s.seed and m.duration_s == 45
        e = m.enemy
        assert e.motion == s.motion and e.speed_mps == s.target_speed_mps
        assert math.isclose(math.degrees(e.theta_rad), s.target_heading_deg)
        assert (e.x_m, e.y_m) == pytest.approx((1000 * s.target_x_km, 1000 * s.target_y_km))
        assert e.lock_time_s == s.lock_time_s
        # The written file reads back as the same mission.
        path = batch.write_scenario(spec, k, tmp_path / "scenarios")
        assert dataclasses.replace(load_mission(path), source=m.source) == m
    assert seen == {2, 3, 4, 5}


def test_bad_batch_tables_name_the_field(tmp_path: Path) -> None:
    for table, field in (({"motion_mix": {"loop": 1}}, "batch.motion_mix"),
                         ({"target_speed_mps": [600, 400]}, "batch.target_speed_mps"),
                         ({"ours_missile_range_km": [2, 7]}, "batch.ours_missile_range_km"),
                         ({"colour": "red"}, "batch: unknown key 'colour'"),
                         ({"runs": 0}, "batch.runs")):
        path = write_mission(tmp_path, short_document(**table), "bad.toml")
        with pytest.raises(MissionError, match=re.escape(field)):
            spec_of(path)
    path = write_mission(tmp_path, short_document())
    with pytest.raises(MissionError, match=r"batch\.methods"):
        spec_of(path, methods="occupy,loop")
    assert occupy_main(["batch", str(path), "--runs", "0"]) == 2


def test_flags_override_the_batch_table(tmp_path: Path) -> None:
    path = write_mission(tmp_path, short_document())
    spec, runs = spec_of(path, runs=3, seed=11, target_speed_mps=500.0,
                         motion_mix={"pursue": 1.0}, methods="pn,naive")
    assert runs == 3 and spec.seed == 11 and spec.methods == ("pn", "naive")
    assert spec.distribution.target_speed_mps == batch.Span(500.0, 500.0)
    assert {batch.draw_scenario(spec, k).motion for k in range(10)} == {"pursue"}


def test_wilson_interval() -> None:
    lo, hi = batch.wilson(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert batch.wilson(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert batch.wilson(10, 10)[1] == 1.0 and batch.wilson(0, 10)[0] == 0.0
    assert batch.wilson(0, 0) == (0.0, 1.0)
    for k in range(0, 31):
        lo, hi = batch.wilson(k, 30)
        assert lo <= k / 30 <= hi


def test_chunks_keep_the_scheduler_small() -> None:
    assert batch.chunk_size(40, 2) == 1
    assert batch.chunk_size(4000, 2) == 16
    assert batch.chunk_size(4000, 8) == 16 and batch.chunk_size(800, 8) == 5


# -- the baselines on hand-made geometry ---------------------------------------------------
@pytest.fixture(scope="module")
def paper() -> Mission:
    return load_mission(PAPER_MISSION)


def one_uav(mission: Mission, planner: Planner, x: float, y: float, theta: float, v: float,
            target: TrackState, missiles: int = 2, t_s: float = 1.0) -> Decision:
    """Plan with UAV 2 at the given state; the other two reported but off-link."""
    vehicles = [VehicleState(u.sysid, x if u.sysid == 2 else 0.0, y, 1000.0,
                             theta, v, link_ok=u.sysid == 2, missiles_left=missiles)
                for u in mission.uavs]
    return planner.plan(vehicles, [target], t_s)


def test_pursuit_points_each_uav_at_the_target(paper: Mission) -> None:
    p = PurePursuit(paper)
    for tx, ty in ((30_000.0, 10_000.0), (-5_000.0, 12_000.0), (2_000.0, -40_000.0)):
        target = TrackState(1, tx, ty, 1000.0, 1.0, 530.0)
        d = one_uav(paper, p, 1000.0, 2000.0, 0.3, 450.0, target)
        sp = d.setpoint(2)
        los = math.atan2(ty - 2000.0, tx - 1000.0)
        assert math.isclose(sp.course_rad, los % (2 * math.pi), abs_tol=1e-12)
        assert sp.speed_mps == paper.airframe.v_max_mps
        # the carrot lies on the line of sight
        lead = math.atan2(sp.lead_xy_m[1] - 2000.0, sp.lead_xy_m[0] - 1000.0)
        assert math.isclose(lead, los, abs_tol=1e-9)
        assert d.phase is Phase.TRACK


@pytest.mark.parametrize("gain", [3.0, 4.0])
def test_pn_turns_at_n_times_the_line_of_sight_rate(paper: Mission, gain: float) -> None:
    p = ProportionalNavigation(paper, gain)
    x, y, theta, v = 0.0, 0.0, math.radians(40.0), 450.0
    for tx, ty, tth, tv in ((30_000.0, 20_000.0, math.radians(200.0), 530.0),
                            (25_000.0, 15_000.0, math.radians(120.0), 400.0)):
        d = one_uav(paper, p, x, y, theta, v, TrackState(1, tx, ty, 1000.0, tth, tv))
        # The line-of-sight rate by hand: (V sin(xi - theta) - V_T sin(xi - theta_T)) / D.
        dist = math.hypot(tx - x, ty - y)
        xi = math.atan2(ty - y, tx - x)
        omega = (v * math.sin(xi - theta) - tv * math.sin(xi - tth)) / dist
        u = (d.setpoint(2).course_rad - theta) / paper.planner.course_lead_s
        assert abs(gain * omega) < paper.airframe.u_max_radps(v)  # not at the turn limit
        assert u == pytest.approx(gain * omega, rel=1e-9, abs=1e-12)
    # Target behind the beam: the turn limit toward it.
    d = one_uav(paper, p, x, y, 0.0, v, TrackState(1, -20_000.0, 3_000.0, 1000.0, 0.0, 500.0))
    u = math.remainder(d.setpoint(2).course_rad, 2 * math.pi) / paper.planner.course_lead_s
    assert u == pytest.approx(paper.airframe.u_max_radps(v))


def test_naive_occupy_flies_the_pseudo_point_then_beside_the_track(paper: Mission) -> None:
    p = NaiveOccupy(paper)
    target = TrackState(1, 0.0, 0.0, 1000.0, 0.0, 500.0)  # flying east
    # In the sector (ahead, slightly left), beyond radar range: the pseudo point at radar
    # range on the sector edge (beta * alpha / 2 off the nose), on the UAV's side.
    d = one_uav(paper, p, 20_000.0, 1_000.0, math.pi, 450.0, target)
    edge = paper.planner.sector_margin_beta * paper.enemy.radar_width_rad / 2.0
    r = paper.enemy.side.radar_range_m
    assert d.setpoint(2).aim_xy_m == pytest.approx((r * math.cos(edge), r * math.sin(edge)))
    assert d.setpoint(2).task == "track" and d.phase is Phase.TRACK
    assert d.uav(2).m == 1.0
    # Out of the sector within radar range, left of the track: abeam, half D_M out, at top
    # speed, and the UAV stays on it.
    for t_s in (2.0, 3.0):
        d = one_uav(paper, p, -2_000.0, 4_000.0, 0.0, 450.0, target, t_s=t_s)
        sp = d.setpoint(2)
        assert sp.aim_xy_m == pytest.approx((0.0, 0.5 * paper.ours.missile_range_m))
        assert sp.task == "occupy" and sp.speed_mps == paper.airframe.v_max_mps
        assert d.phase is Phase.OCCUPY and d.uav(2).placeholder_xy_m == sp.aim_xy_m


def test_baselines_release_by_the_planners_rule_without_p(paper: Mission) -> None:
    target = TrackState(1, 0.0, 0.0, 1000.0, 0.0, 500.0)
    cases = [  # (x, y, heading) of UAV 2, released?
        ((-1_500.0, 1_500.0, -math.pi / 4), True),   # behind-left, in range, target ahead
        ((2_000.0, 500.0, math.pi), False),          # in range but inside the sector
        ((-1_500.0, 1_500.0, 3 * math.pi / 4), False),  # target behind the UAV
        ((-4_000.0, 3_000.0, -math.pi / 4), False),  # out of range
    ]
    for method in ("pursuit", "pn", "naive"):
        for (x, y, th), released in cases:
            p = make_planner(method, paper)
            d = one_uav(paper, p, x, y, th, 450.0, target)
            assert bool(d.releases) is released, (method, x, y, th)
            if released:
                assert d.releases[0].sysid == 2 and d.phase is Phase.ATTACK
                # one per release interval, and none without missiles
                assert not one_uav(paper, p, x, y, th, 450.0, target, t_s=1.5).releases
                assert one_uav(paper, p, x, y, th, 450.0, target, t_s=2.1).releases
                assert not one_uav(paper, p, x, y, th, 450.0, target, missiles=0,
                                   t_s=5.0).releases


def test_baselines_fly_an_engagement_and_release_only_by_the_rule() -> None:
    doc = short_document()
    del doc["batch"]
    doc["enemy"].update(motion="pursue")
    mission = parse_mission(doc, "short")
    released = 0
    for method in ("pursuit", "pn"):
        r = run_engagement(mission, planner=make_planner(method, mission))
        for rel in r.releases:
            assert rel.range_m <= mission.ours.missile_range_m and rel.m == 0.0
            assert math.isnan(rel.P)
        released += len(r.releases)
        assert r.time_to_occupy_s is None
    assert released > 0


def test_make_planner_knows_the_methods(paper: Mission) -> None:
    assert type(make_planner("occupy", paper)) is Planner
    kinds = [type(make_planner(m, paper)) for m in METHODS[1:]]
    assert kinds == [PurePursuit, ProportionalNavigation, NaiveOccupy]
    with pytest.raises(ValueError, match="unknown method"):
        make_planner("loop", paper)
    with pytest.raises(ValueError, match="gain"):
        ProportionalNavigation(paper, 0.0)
