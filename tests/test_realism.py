"""Realism knobs of the bundled fleet (issue 9, item 3) and the ground station's track filter.

Each knob on a hand-made case: the bank lag's time constant, the heading loop's, wind drift
and the autopilot's wind correction, the gusts' statistics, the target reported with noise,
dropouts, latency and rate, a GPS fault that degrades the reported position; the IMM filter
predicting a weaving target; and the paper mission flown with realism on (:data:`REALISM`)
in-process and over MAVLink, destroying the target with no loss.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from runs import PAPER_MISSION, occupy_run

from gcs_occupy.engagement import EngagementResult, run_engagement
from gcs_occupy.link.convert import Track
from gcs_occupy.mission import (
    REALISM_KEYS,
    Mission,
    MissionError,
    Realism,
    load_mission,
    with_realism,
)
from gcs_occupy.model import GRAVITY_MPS2, geodetic_to_planning
from gcs_occupy.planner import Decision, Planner
from gcs_occupy.protocol import Outcome
from gcs_occupy.track_filter import FilterParams, ImmFilter, filter_for
from gcs_occupy.tracks import TrackTable
from sim_link import cli as sim_cli
from sim_link import physics as ph
from sim_link.faults import make_fault
from sim_link.physics import FleetState, WindField
from sim_link.scene import Scene
from sim_link.target import Target, TargetReport, TargetSensor
from sim_link.testing import fleet_process, free_udp_ports, mission_variant
from sim_link.world import World

AGREE_S = 2.0
REALISM: dict[str, Any] = {
    "bank_tau_s": 0.5,  # PX4's FW_R_TC is 0.4 s, ArduPlane's RLL2SRV_TCONST 0.5 s
    "nav_tau_s": 1.2,  # 20 % slower than the planner's course_lead_s (1 s)
    "wind_speed_mps": 10.0, "wind_from_deg": 0.0,
    "gust_sigma_mps": 2.0, "gust_tau_s": 10.0,
    "target_sigma_m": 30.0, "target_sigma_mps": 5.0,  # ADS-B NACp 9 / NACv 2 class
    "target_rate_hz": 1.0, "target_dropout": 0.1, "target_latency_s": 0.5,
}
"""The documented "realism on" values (README: Realism)."""
GCS_REALISM: dict[str, Any] = {"track_latency_s": 0.5}
"""The ground station's one assumption about it: its ADS-B chain's latency."""


def realism_text(base: Path = PAPER_MISSION) -> str:
    """The paper's mission file with :data:`REALISM` in ``[sim]`` (its last table) and
    :data:`GCS_REALISM` in ``[planner]``."""
    text = base.read_text()
    anchor = "horizon_s = 600\n"
    assert text.count(anchor) == 1 and text.rstrip().splitlines()[-3] == "[sim]"
    text = text.replace(anchor, anchor + "".join(f"{k} = {v}\n" for k, v in GCS_REALISM.items()))
    return text.rstrip() + "\n" + "".join(f"{k} = {v}\n" for k, v in REALISM.items())


@pytest.fixture(scope="module")
def realism_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("realism") / "paper_realism.toml"
    path.write_text(realism_text())
    return path


@pytest.fixture(scope="module")
def realism_inproc(realism_path: Path) -> EngagementResult:
    return run_engagement(load_mission(realism_path))


# -- the mission keys and the flags ---------------------------------------------------------

def test_realism_is_off_by_default() -> None:
    m = load_mission(PAPER_MISSION)
    r = m.sim.realism
    assert r == Realism() and r.changed() == {} and not r.windy and not r.target_sensor
    assert r.nav_tau_s == ph.HEADING_TIME_CONSTANT_S == m.planner.course_lead_s
    scene = Scene(m)
    assert scene.wind is None and scene.sensor is None and scene.gps_error_xy_m is None
    assert set(REALISM_KEYS) == {f for f in Realism.__dataclass_fields__}


@pytest.mark.parametrize("key, value, message", [
    ("wind_speed_mps", "-1", "must be >= 0, got -1"),
    ("target_dropout", "1", "must be < 1, got 1"),
    ("nav_tau_s", "0", "must be > 0, got 0"),
    ("bank_tau_s", '"1"', "must be a number, got '1'"),
    ("gps_fault_mode", '"off"', "must be one of drift, noise, frozen, status; got 'off'"),
    ("wind_speed_mps", "300", "wind + 3 x gusts (300 m/s) must be below the airframe's "
                              "v_min_mps (300)"),
    ("gust_sigma_mps", "120", "wind + 3 x gusts (360 m/s) must be below the airframe's "
                              "v_min_mps (300)"),
    ("wind_speed", "3", "unknown key 'wind_speed'"),
])
def test_a_bad_realism_key_is_one_line_naming_file_and_field(
        tmp_path: Path, key: str, value: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(PAPER_MISSION.read_text().rstrip() + f"\n{key} = {value}\n")
    with pytest.raises(MissionError) as err:
        load_mission(path)
    field = "" if key == "wind_speed" else f".{key}"
    assert str(err.value) == f"{path}: sim{field}: {message}"


def test_occupy_sim_flags_set_and_validate_the_same_keys(capsys: pytest.CaptureFixture[str]
                                                          ) -> None:
    args = sim_cli.build_parser().parse_args(
        ["paper_6_3", "--bank-tau-s", "1", "--wind-from-deg", "90", "--gps-fault-mode", "noise"])
    assert (args.sim_bank_tau_s, args.sim_wind_from_deg, args.sim_gps_fault_mode) == (
        1.0, 90.0, "noise")
    m = with_realism(load_mission(PAPER_MISSION), {"bank_tau_s": 1.0, "gps_fault_mode": "noise"},
                     "flags")
    assert m.sim.realism.changed() == {"bank_tau_s": 1.0, "gps_fault_mode": "noise"}
    assert sim_cli.main(["paper_6_3", "--target-dropout", "1.5"]) == 2
    assert capsys.readouterr().err == (
        "occupy sim: paper_6_3 (flags): sim.target_dropout: must be < 1, got 1.5\n")


def test_the_fleet_says_which_realism_it_flies() -> None:
    port = free_udp_ports(1)[0]
    with fleet_process("paper_6_3", "--shared", "--ports", str(port), "--wind-speed-mps",
                       "10", "--target-sigma-m", "30", "--speedup", "max") as fleet:
        assert "realism: wind_speed_mps=10 target_sigma_m=30" in fleet.lines


# -- roll dynamics and the heading loop ------------------------------------------------------

def test_bank_lag_slows_the_turn_rate_response_with_its_time_constant() -> None:
    tau = 1.0
    lagged = FleetState.from_mission(mission_variant(sim={"bank_tau_s": tau}))
    prompt = FleetState.from_mission(mission_variant())
    for s in (lagged, prompt):
        s.command_course(0, float(s.theta_rad[0]) + 2.0)  # a long left turn: a saturated command
    dt = 0.02
    v, bank_max = float(lagged.v_mps[0]), float(lagged.bank_max_rad[0])
    u_max = GRAVITY_MPS2 * math.tan(bank_max) / v
    banks, rates = [], []
    for _ in range(round(3 * tau / dt)):
        lagged.step(dt)
        prompt.step(dt)
        banks.append(float(lagged.bank_angle_rad[0]))
        rates.append(float(lagged.turn_rate_radps[0]))
        assert prompt.turn_rate_radps[0] == pytest.approx(u_max, rel=1e-12)
    t = dt * np.arange(1, len(banks) + 1)
    # The bank angle's first-order step response, and the turn rate that bank flies.
    assert np.allclose(banks, bank_max * (1.0 - np.exp(-t / tau)), rtol=1e-9, atol=1e-12)
    assert np.allclose(rates, GRAVITY_MPS2 * np.tan(banks) / v, rtol=1e-12)
    k_tau = round(tau / dt) - 1
    assert banks[k_tau] == pytest.approx((1.0 - math.exp(-1.0)) * bank_max, rel=1e-9)
    assert rates[k_tau] < 0.5 * u_max < rates[-1] < u_max
    # The reported attitude is the lagged bank.
    assert lagged.bank_rad()[0] == pytest.approx(banks[-1], rel=1e-9)


@pytest.mark.parametrize("tau", [1.0, 1.5])
def test_the_heading_loop_time_constant_is_the_missions(tau: float) -> None:
    s = FleetState.from_mission(mission_variant(sim={"nav_tau_s": tau}))
    assert s.nav_tau_s == tau
    e, dt = 0.01, 0.02
    target = float(s.theta_rad[0]) + e
    s.command_course(0, target)
    s.step(dt)
    assert s.turn_rate_radps[0] == pytest.approx(e / tau, rel=1e-9)
    steps = round(tau / dt)
    for _ in range(steps - 1):
        s.step(dt)
    # A heading error decays as (1 - dt / tau)^k: to about 1/e after tau.
    left = float(target - s.theta_rad[0])
    assert left == pytest.approx(e * (1.0 - dt / tau) ** steps, rel=1e-6)


# -- wind ------------------------------------------------------------------------------------

def test_wind_drifts_a_vehicle_holding_its_heading_by_wind_times_time() -> None:
    scene = Scene(mission_variant(sim={"wind_speed_mps": 20.0, "wind_from_deg": 270.0}))
    assert scene.realism.wind_xy_mps == pytest.approx((20.0, 0.0))  # from the west: east
    s, tg = scene.state, scene.target
    s.mode[:] = ph.IDLE  # airborne and idle: wings level, the heading held
    start = np.stack([s.x_m, s.y_m, s.theta_rad, s.v_mps], -1).copy()
    t_start = (tg.x_m, tg.y_m, tg.theta_rad, tg.v_mps)
    seconds = 10.0
    for _ in range(round(seconds / scene.dt_s)):
        scene.step()
    x0, y0, th, v = start.T
    assert np.allclose(s.theta_rad, th) and np.allclose(s.v_mps, v)
    assert np.allclose(s.x_m, x0 + seconds * (v * np.cos(th) + 20.0), atol=1e-6)
    assert np.allclose(s.y_m, y0 + seconds * v * np.sin(th), atol=1e-6)
    tx, ty, tth, tv = t_start  # the target drifts too
    assert tg.x_m == pytest.approx(tx + seconds * (tv * math.cos(tth) + 20.0), abs=1e-6)
    assert tg.y_m == pytest.approx(ty + seconds * tv * math.sin(tth), abs=1e-6)
    # What the vehicles report: velocity over the ground, the heading and the airspeed apart.
    gv = scene.ground_velocity()
    assert gv is not None and np.allclose(gv[0], v * np.cos(th) + 20.0)
    rep = scene.target_report()
    assert rep is not None and rep.v_mps == pytest.approx(math.hypot(
        tv * math.cos(tth) + 20.0, tv * math.sin(tth)))


def test_telemetry_reports_ground_velocity_and_airspeed_in_wind() -> None:
    w = World(mission_variant(sim={"wind_speed_mps": 20.0, "wind_from_deg": 180.0}),
              wall_epoch_s=1.7e9)  # from the south: north
    w.state.mode[:] = ph.IDLE
    got: dict[str, Any] = {}
    for _ in range(100):
        w.step()
        got.update({name: f for i, name, f in w.drain() if i == 0})
    s = w.state
    th, v = float(s.theta_rad[0]), float(s.v_mps[0])
    lp, hud = got["LOCAL_POSITION_NED"], got["VFR_HUD"]
    assert lp["vx"] == pytest.approx(v * math.sin(th) + 20.0) and lp["vy"] == pytest.approx(
        v * math.cos(th))
    assert hud["airspeed"] == pytest.approx(v)
    assert hud["groundspeed"] == pytest.approx(math.hypot(v * math.cos(th),
                                                          v * math.sin(th) + 20.0))


def test_the_autopilot_flies_its_course_over_the_ground_in_a_steady_crosswind() -> None:
    scene = Scene(mission_variant(sim={"wind_speed_mps": 30.0, "wind_from_deg": 0.0}))
    s = scene.state
    s.command_course(0, 0.0)  # east, the wind from the north
    for _ in range(round(30.0 / scene.dt_s)):
        scene.step()
    gv = scene.ground_velocity()
    assert gv is not None
    assert math.atan2(gv[1][0], gv[0][0]) == pytest.approx(0.0, abs=1e-4)
    # It crabs into the wind: nose north of east by asin(w / V).
    assert float(s.theta_rad[0]) == pytest.approx(math.asin(30.0 / float(s.v_mps[0])), abs=1e-4)


def test_gusts_are_gauss_markov_with_their_sigma_and_correlation_time() -> None:
    sigma, tau, dt = 2.0, 10.0, 0.1
    field = WindField((3.0, -4.0), sigma, tau, 3, np.random.default_rng(11))
    steps = 20_000
    g = np.empty((steps, 4, 2))
    for k in range(steps):
        g[k] = field.step(dt) - np.array([3.0, -4.0])
    series = g.reshape(steps, -1)
    assert np.std(series, axis=0).mean() == pytest.approx(sigma, rel=0.1)
    assert abs(float(series.mean())) < 0.2 * sigma
    lag = round(tau / dt)
    z = series - series.mean(axis=0)
    rho = float((z[lag:] * z[:-lag]).mean() / (z * z).mean())
    assert rho == pytest.approx(math.exp(-1.0), abs=0.1)


# -- the target as reported ----------------------------------------------------------------

def _sensed(realism: Realism, seconds: float, dt: float = 0.05
            ) -> tuple[TargetSensor, list[tuple[float, TargetReport, tuple[float, ...]]]]:
    """A straight target (530 m/s, heading 30 deg) measured by a seeded sensor: every new
    report with the time it became current and the truth at its observation time."""
    sensor = TargetSensor(realism, np.random.default_rng(5))
    tg = Target("T", 1, "straight", 0.0, 0.0, math.radians(30.0), 530.0, 1000.0, 1.3, 0.0,
                60.0)
    vx, vy = 530.0 * math.cos(tg.theta_rad), 530.0 * math.sin(tg.theta_rad)
    out: list[tuple[float, TargetReport, tuple[float, ...]]] = []
    last = -1
    for k in range(1, round(seconds / dt) + 1):
        t = k * dt
        tg.x_m, tg.y_m = vx * t, vy * t
        sensor.step(t, tg, (vx, vy))
        rep = sensor.current
        if rep is not None and rep.seq != last:
            last = rep.seq
            to = rep.t_obs_s
            out.append((t, rep, (vx * to, vy * to, vx, vy)))
    return sensor, out


def test_target_reports_have_the_stated_noise_rate_latency_and_dropouts() -> None:
    r = Realism(target_sigma_m=30.0, target_sigma_mps=5.0, target_rate_hz=2.0,
                target_latency_s=0.5, target_dropout=0.1)
    sensor, reports = _sensed(r, 2000.0)
    n = len(reports)
    assert sensor.taken == pytest.approx(2000.0 * 2.0, abs=1)
    # Dropouts: 10 % of the measurements (4 binomial sigmas), never reported.
    p = sensor.dropped / sensor.taken
    assert abs(p - 0.1) < 4.0 * math.sqrt(0.1 * 0.9 / sensor.taken)
    assert sensor.taken - sensor.dropped - 1 <= n <= sensor.taken - sensor.dropped  # 1 in flight
    dx = np.array([(rep.x_m - x, rep.y_m - y) for _, rep, (x, y, _, _) in reports])
    dv = np.array([(rep.v_mps * math.cos(rep.theta_rad) - vx,
                    rep.v_mps * math.sin(rep.theta_rad) - vy)
                   for _, rep, (_, _, vx, vy) in reports])
    for err, sigma in ((dx, 30.0), (dv, 5.0)):
        assert np.std(err, axis=0) == pytest.approx([sigma, sigma], rel=0.05)
        assert np.all(np.abs(err.mean(axis=0)) < 4.0 * sigma / math.sqrt(n))
    # Latency: current from latency_s after the measurement (within the step it arrives).
    delay = np.array([t - rep.t_obs_s for t, rep, _ in reports])
    assert np.all(delay >= 0.5 - 1e-9) and np.all(delay < 0.5 + 0.05 + 1e-9)
    # Rate: measurements every 0.5 s after the first step's (the kept ones at multiples of it).
    t_obs = np.array([rep.t_obs_s for _, rep, _ in reports])[1:]
    assert np.allclose(np.round(t_obs / 0.5) * 0.5, t_obs, atol=1e-6)
    assert np.min(np.diff(t_obs)) == pytest.approx(0.5, abs=1e-6)


def test_each_report_is_forwarded_once_per_vehicle_as_adsb() -> None:
    m = mission_variant(sim={"target_sigma_m": 30.0, "target_rate_hz": 1.0,
                             "target_latency_s": 0.5, "target_dropout": 0.2})
    w = World(m, wall_epoch_s=1.7e9)
    o = m.origin
    per_vehicle: dict[int, list[tuple[int, int]]] = {0: [], 1: [], 2: []}
    truth: dict[float, tuple[float, float]] = {}
    errors: dict[int, tuple[float, float]] = {}
    for _ in range(round(60.0 / w.dt_s)):
        w.step()
        truth[round(w.t_s, 3)] = (w.target.x_m, w.target.y_m)
        for i, name, f in w.drain():
            if name == "ADSB_VEHICLE":
                per_vehicle[i].append((f["lat"], f["lon"]))
                rep = w.scene.target_report()
                assert rep is not None
                x, y, _ = geodetic_to_planning(f["lat"] / 1e7, f["lon"] / 1e7, 0.0,
                                               o.lat_deg, o.lon_deg, o.alt_m)
                assert (float(x), float(y)) == pytest.approx((rep.x_m, rep.y_m), abs=0.05)
                tx, ty = truth[round(rep.t_obs_s, 3)]
                errors[rep.seq] = (rep.x_m - tx, rep.y_m - ty)
    sensor = w.scene.sensor
    assert sensor is not None
    kept = sensor.taken - sensor.dropped
    for sent in per_vehicle.values():
        assert len(sent) == len(set(sent))  # no report twice
        assert kept - 2 <= len(sent) <= kept  # the last ones may still be in flight
    # The noisy measurement, not the truth (about 30 m per axis over some 45 reports).
    assert 15.0 < float(np.std(np.array(list(errors.values())))) < 45.0


def test_the_fleet_and_the_in_process_scene_draw_the_same() -> None:
    m = mission_variant(sim={**REALISM, "seed": 3},
                        edit=lambda d: d.setdefault("fault", []).append(
                            {"kind": "gps_fault", "sysid": 2, "start_s": 1.0, "end_s": 3.0}))
    w, scene = World(m), Scene(m)
    seen_w: list[tuple[Any, ...]] = []
    seen_s: list[tuple[Any, ...]] = []
    for _ in range(250):
        w.step()
        scene.step()
        for sc, seen in ((w.scene, seen_w), (scene, seen_s)):
            err = sc.gps_error_xy_m
            assert err is not None and sc.state.wind_xy_mps is not None
            seen.append((sc.target_report(), err.tolist(), sc.state.wind_xy_mps.tolist()))
    assert seen_w == seen_s and seen_s[-1][0] is not None
    assert any(any(err[1]) for _, err, _ in seen_s)  # the GPS fault's drift was drawn


# -- a GPS fault -----------------------------------------------------------------------------

def _gps_scene(mode: str) -> Scene:
    m = mission_variant(sim={"gps_fault_mode": mode, "gps_fault_sigma_m": 50.0,
                             "gps_fault_drift_mps": 5.0})
    return Scene(m, faults=[make_fault("gps_fault", m.uavs[0].sysid, 2.0, 6.0)])


def _gps_errors(scene: Scene, seconds: float) -> tuple[np.ndarray, np.ndarray]:
    """Per step: the time, and UAV 0's reported-minus-true position."""
    t, err = [], []
    for _ in range(round(seconds / scene.dt_s)):
        scene.step()
        x, y = scene.reported_xy()
        t.append(scene.t_s)
        err.append((x[0] - scene.state.x_m[0], y[0] - scene.state.y_m[0]))
    return np.array(t), np.array(err)


@pytest.mark.parametrize("mode", ["drift", "noise", "frozen", "status"])
def test_a_gps_fault_degrades_the_reported_position(mode: str) -> None:
    scene = _gps_scene(mode)
    t, err = _gps_errors(scene, 8.0)
    during = (t >= 2.0 + 1e-6) & (t < 6.0 - 1e-6)
    outside = (t < 2.0 - 1e-6) | (t >= 6.0 + 1e-6)
    assert np.all(err[outside] == 0.0)
    size = np.hypot(err[:, 0], err[:, 1])
    if mode == "drift":  # 5 m/s in a fixed (seeded) direction
        assert np.allclose(size[during], 5.0 * (t[during] - 2.0), atol=5.0 * 0.03)
        heading = np.arctan2(err[during, 1], err[during, 0])
        assert np.ptp(heading[5:]) < 1e-6
    elif mode == "noise":
        assert np.std(err[during]) == pytest.approx(50.0, rel=0.15)
        assert len({tuple(e) for e in err[during]}) == int(during.sum())
    elif mode == "frozen":
        # The reported position stood still while the vehicle flew on at 450 m/s.
        assert np.allclose(size[during], 450.0 * (t[during] - t[during][0]) + size[during][0],
                           rtol=0.02, atol=15.0)
    else:
        assert np.all(size == 0.0)


def test_telemetry_carries_the_degraded_position() -> None:
    m = mission_variant(sim={"gps_fault_mode": "frozen"})
    w = World(m, faults=[make_fault("gps_fault", m.uavs[0].sysid, 1.0, 9.0)],
              wall_epoch_s=1.7e9)
    o = m.origin
    fixes = []
    for _ in range(round(4.0 / w.dt_s)):
        w.step()
        for i, name, f in w.drain():
            if i == 0 and name == "GLOBAL_POSITION_INT":
                east, north, _ = geodetic_to_planning(f["lat"] / 1e7, f["lon"] / 1e7, 0.0,
                                                      o.lat_deg, o.lon_deg, o.alt_m)
                fixes.append((w.t_s, float(east), float(north), float(w.state.x_m[0]),
                              float(w.state.y_m[0])))
    frozen = [(fx, fy) for t, fx, fy, _, _ in fixes if t > 1.1]
    assert len(frozen) > 20 and np.ptp(np.array(frozen), axis=0).max() < 0.05
    _, fx, fy, true_x, true_y = fixes[-1]
    assert math.hypot(true_x - fx, true_y - fy) > 1000.0  # 3 s at 450 m/s from where it says


# -- the track filter ------------------------------------------------------------------------

def _weave(seconds: float, motion: str, dt: float = 0.01) -> np.ndarray:
    """Hand-made truth rows ``t, x, y, theta, v``: 530 m/s, 3 deg/s peak turn rate, a
    weave period of 40 s (``weave``), a steady turn (``turn``) or straight."""
    amp, period, v = math.radians(3.0), 40.0, 530.0
    x = y = 0.0
    th = 0.3
    rows = []
    for k in range(round(seconds / dt) + 1):
        t = k * dt
        rows.append((t, x, y, th, v))
        u = {"weave": amp * math.sin(2.0 * math.pi * t / period), "turn": amp}.get(motion, 0.0)
        x += dt * v * math.cos(th)
        y += dt * v * math.sin(th)
        th += dt * u
    return np.array(rows)


def _filter_errors(motion: str, ahead_s: tuple[float, ...] = (0.0, 1.0, 5.0)
                   ) -> dict[float, tuple[float, float]]:
    """RMS position error of the IMM's prediction ``ahead_s`` after each report and of the
    report flown straight on (the table without a filter), after a 30 s warm-up: reports
    at 1 Hz, 30 m / 5 m/s noise, 10 % lost, seeded."""
    truth = _weave(300.0, motion)
    rng = np.random.default_rng(2)
    f = ImmFilter(FilterParams(sigma_m=30.0, sigma_mps=5.0, omega_max_radps=0.069))
    errs: dict[float, list[tuple[float, float]]] = {a: [] for a in ahead_s}
    for k in range(0, len(truth) - 600, 100):
        t, x, y, th, v = truth[k]
        lost, n = rng.random() < 0.1, rng.standard_normal(4)
        if lost:
            continue
        zx, zy = x + 30.0 * n[0], y + 30.0 * n[1]
        vx, vy = v * math.cos(th) + 5.0 * n[2], v * math.sin(th) + 5.0 * n[3]
        zth, zv = math.atan2(vy, vx), math.hypot(vx, vy)
        f.update(t, zx, zy, zth, zv)
        if t < 30.0:
            continue
        for a in ahead_s:
            _, tx, ty, _, _ = truth[k + round(a / 0.01)]
            px, py, _, _ = f.predict(t + a)
            errs[a].append((math.hypot(px - tx, py - ty),
                            math.hypot(zx + a * vx - tx, zy + a * vy - ty)))
    assert f.restarts == 0
    rms = {a: np.sqrt(np.mean(np.square(np.array(v)), axis=0)) for a, v in errs.items()}
    return {a: (float(r[0]), float(r[1])) for a, r in rms.items()}


def test_the_filter_predicts_a_weaving_target_within_the_stated_error() -> None:
    """Stated: a 530 m/s target weaving at up to 3 deg/s (period 40 s), reported at 1 Hz
    with 30 m / 5 m/s noise and 10 % dropouts, is placed within 30 m RMS now, 35 m RMS one
    second on and 180 m RMS five seconds on (half of what flying its last report straight
    on gives: the turn is predicted)."""
    e = _filter_errors("weave")
    assert e[0.0][0] <= 30.0 and e[0.0][0] < 0.6 * e[0.0][1]
    assert e[1.0][0] <= 35.0 and e[1.0][0] < 0.6 * e[1.0][1]
    assert e[5.0][0] <= 180.0 and e[5.0][0] < 0.6 * e[5.0][1]


def test_the_filter_predicts_a_steady_turn_and_a_straight_flight() -> None:
    turn, straight = _filter_errors("turn", (5.0,)), _filter_errors("straight", (5.0,))
    assert turn[5.0][0] <= 100.0 and turn[5.0][0] < 0.3 * turn[5.0][1]
    assert straight[5.0][0] <= 40.0 and straight[5.0][0] < 0.6 * straight[5.0][1]


def _track(x: float, y: float, theta: float, v: float = 530.0) -> Track:
    return Track(0xE0C001, x, y, 1000.0, theta, v, 47.0, 8.0, "T", "adsb")


def test_the_track_table_predicts_with_its_filter() -> None:
    mission = load_mission(PAPER_MISSION)
    factory = filter_for(mission)
    assert factory is not None
    assert filter_for(mission_variant(planner={"track_filter": "none"})) is None
    plain, filtered = TrackTable(2.0, 10.0), TrackTable(2.0, 10.0, track_filter=factory)
    truth = _weave(60.0, "turn")
    for k in range(0, 5001, 50):  # 2 Hz, exact, each report from three vehicles
        t, x, y, th, v = truth[k]
        for _ in range(3):
            plain.update(_track(x, y, th, v), t)
            filtered.update(_track(x, y, th, v), t)
    t, x, y, _, _ = truth[5000 + 200]  # 2 s after the last report, still turning
    (p,), (f,) = plain.estimates(t), filtered.estimates(t)
    assert p.age_s == f.age_s == pytest.approx(2.0)
    assert math.hypot(f.track.x_m - x, f.track.y_m - y) < 0.2 * math.hypot(
        p.track.x_m - x, p.track.y_m - y)
    # A report far off every model (a new contact under the id) restarts the filter there.
    filtered.update(_track(x + 5000.0, y, 0.0), t)
    (g,) = filtered.estimates(t)
    assert (g.track.x_m, g.track.theta_rad) == pytest.approx((x + 5000.0, 0.0))


def test_a_full_table_keeps_no_filter_of_an_evicted_track() -> None:
    table = TrackTable(2.0, 10.0, cap=3, track_filter=lambda: ImmFilter(FilterParams()))
    for k in range(10):
        table.update(replace_id(_track(1000.0 * k, 0.0, 0.0), 0x100 + k), 0.0)
    assert len(table) == 2 and table.evicted == 8
    assert len(table._filters) == 2  # one per held track


def replace_id(track: Track, track_id: int) -> Track:
    return replace(track, track_id=track_id)


# -- realism on: the paper mission -----------------------------------------------------------

def assert_destroyed_safely(outcome: Any, losses: list[Any], exposure_max_s: float,
                            mission: Mission) -> None:
    assert outcome == Outcome.TARGET_DESTROYED
    assert losses == []
    assert exposure_max_s < mission.enemy.lock_time_s


def test_realism_on_the_paper_mission_in_process(realism_path: Path,
                                                 realism_inproc: EngagementResult) -> None:
    mission = load_mission(realism_path)
    assert {k: getattr(mission.sim.realism, k) for k in REALISM} == REALISM
    r = realism_inproc
    assert_destroyed_safely(r.outcome, r.losses, r.max_exposure_s, mission)
    assert r.releases and r.releases[-1].hit and r.kill_t_s is not None
    assert r.min_separation_m >= mission.planner.safe_distance_m


def test_a_run_in_flown_is_kept_through_tracking_noise(realism_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """With the target's track noisy, a UAV on its run-in keeps it (the keep margins): before,
    the run-in on the margin's edge was dropped and taken again 6 to 15 times per UAV in
    this mission, and the UAVs dithered between run-in and lane."""
    tasks: dict[int, list[str]] = {}
    plan = Planner.plan

    def spy(self: Planner, *args: Any, **kwargs: Any) -> Decision:
        decision = plan(self, *args, **kwargs)
        for sp in decision.setpoints:
            tasks.setdefault(sp.sysid, []).append(sp.task)
        return decision

    monkeypatch.setattr(Planner, "plan", spy)
    result = run_engagement(load_mission(realism_path))
    assert result.outcome == Outcome.TARGET_DESTROYED
    for sysid, seq in tasks.items():
        dropped = sum(a == "occupy" and b == "track" for a, b in itertools.pairwise(seq))
        assert "occupy" in seq and dropped <= 2, (sysid, dropped)


@pytest.mark.slow
def test_realism_on_the_paper_mission_over_mavlink(tmp_path: Path, realism_path: Path,
                                                   realism_inproc: EngagementResult) -> None:
    run = occupy_run(realism_path, tmp_path / "run", "--duration", "300", speedup="max",
                     timeout_s=240.0)
    report = run.report
    assert report is not None and not run.timed_out and run.returncode == 0, run.describe()
    assert report["lockstep"] is True
    mission = load_mission(realism_path)
    exposure = report["referee"]["max_continuous_sector_exposure_s"]
    assert_destroyed_safely(report["outcome"], report["losses"], exposure, mission)
    assert report["outcome"] == realism_inproc.outcome
    assert realism_inproc.kill_t_s is not None
    assert abs(report["kill_t_s"] - realism_inproc.kill_t_s) <= AGREE_S, run.describe()
