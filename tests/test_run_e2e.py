"""End to end: ``occupy run`` flies the paper's engagement over real MAVLink/UDP (issue #4).

Every run here is ``python -m gcs_occupy run ...`` in its own process, with the bundled
SITL fleet (itself a subprocess) or a fleet started separately. Mission runs fly in
lockstep as fast as both sides can (``--speedup max``): the outcome is then the same on a
loaded machine as on a quiet one. Two runs fly free (``--no-lockstep``, or MAVSDK, which
keeps its own wall-clock timers) at 2x, PX4 and ArduPlane, over a shorter geometry (the
target starts at 30 km instead of 50 km) to keep the suite short, and one checks that a
free run whose cycles fall behind lowers the fleet's SIM_SPEEDUP. The paper's run, the
ArduPlane run and the fault run are each made once (module-scoped fixtures) and shared.

``--duration 300`` bounds every run: the paper's kill comes at about 130 mission seconds,
so a healthy run is never cut short by it, and a broken one ends ``timeout`` quickly
instead of flying the mission's full 600 s.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from runs import (
    FREE_SPEEDUP,
    PAPER_MISSION,
    REPO,
    Run,
    kill_group,
    load_run,
    mission_with_faults,
    occupy_run,
    read_jsonl,
    tlog_messages,
)

from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.model import planning_to_geodetic
from sim_link.testing import fleet_process, free_udp_ports

pytestmark = pytest.mark.slow

SPEEDUP = math.inf  # lockstep, as fast as both sides can
DURATION = ["--duration", "300"]
RUN_TIMEOUT_S = 120.0  # a lockstepped run takes 10-30 s by the machine's load; generous
GCS_SYSID = 255
CMD_DO_REPOSITION = 192
LEAD_MATCH_M = 5.0  # "within a few metres": leads are logged to 0.1 m, lat/lon_int ~1 cm
FAILED_OUTCOMES = ("timeout", "aborted", "fleet_lost")


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(PAPER_MISSION)


@pytest.fixture(scope="module")
def paper_run(paper_lockstep_run: Run) -> Run:
    return paper_lockstep_run  # flown once per session (conftest)


@pytest.fixture(scope="module")
def ardupilot_run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    out = tmp_path_factory.mktemp("ardupilot") / "run"
    return occupy_run(PAPER_MISSION, out, "--flavour", "ardupilot", *DURATION, speedup=SPEEDUP,
                      timeout_s=RUN_TIMEOUT_S)


# -- what a good engagement looks like ------------------------------------------------------
def _no_traceback(run: Run) -> None:
    assert "Traceback" not in run.stderr, run.describe()


def _fleet_truth(run: Run) -> list[dict[str, Any]]:
    """The bundled fleet's own event log: the referee's ground truth, not the GCS's view."""
    return read_jsonl(run.folder / "fleet_events.jsonl")


def _leader_rows(run: Run) -> list[tuple[int, dict[str, Any], dict[str, Any]]]:
    """(index, cycle, the leader's uav row) for every cycle that names a leader."""
    rows = []
    for i, c in enumerate(run.cycles):
        leader = c.get("leader")
        if leader is not None and str(leader) in c["uavs"]:
            rows.append((i, c, c["uavs"][str(leader)]))
    return rows


def assert_target_destroyed(run: Run) -> None:
    assert not run.timed_out, "occupy run did not exit in time" + run.describe()
    _no_traceback(run)
    assert run.report is not None, run.describe()
    assert run.report["outcome"] == "target_destroyed", run.describe()
    assert run.returncode == 0, run.describe()
    assert any(r["hit"] for r in run.report["releases"]), run.describe()


def assert_no_losses(run: Run) -> None:
    assert run.report is not None
    assert run.report["losses"] == [], run.describe()
    truth = _fleet_truth(run)
    assert not [e for e in truth if e["event"] == "uav_destroyed"], truth


def assert_releases_outside_sector(run: Run, mission: Mission) -> None:
    """Every release: m == 0 in the report and in its cycle, P >= p_release, and, from
    the logged geometry (the UAV's position against the tracked target's position and
    heading), a bearing off the enemy radar's axis of at least half its width."""
    assert run.report is not None
    releases = run.report["releases"]
    assert releases, run.describe()
    p_release = mission.planner.p_release
    for r in releases:
        assert r["m"] == 0, r
        assert r["P"] >= p_release, r
    in_cycles = [(c, r) for c in run.cycles for r in c["releases"]]
    assert len(in_cycles) == len(releases), (in_cycles, releases)
    half_width = mission.enemy.radar_width_rad / 2.0
    for c, r in in_cycles:
        assert r["m"] == 0 and c["uavs"][str(r["sysid"])]["m"] == 0, c
        assert r["P"] >= p_release, r
        x, y = c["vehicles"][str(r["sysid"])][:2]
        tx, ty, theta = c["target"][:3]
        off = (math.atan2(y - ty, x - tx) - theta + math.pi) % (2 * math.pi) - math.pi
        assert abs(off) >= half_width, (math.degrees(off), c["t_s"], r)


def assert_leader_p_shape(run: Run, mission: Mission) -> None:
    """P of the leader's position below 0.5 on the way in and above 0.5 at its release.

    "During the approach" is checked two ways, both must hold:
    - every cycle before the phase first becomes OCCUPY (form-up and tracking, the
      formation 20+ km out): the strict reading of "P below 0.5 while approaching";
    - every cycle up to the leader's release in which the leader is further than twice
      the enemy radar range (16 km) from the target, which extends the check into the
      OCCUPY run-in. Closer than that the leader is moving onto the occupied point
      itself, and P must rise through 0.5 there (spec 7: "above 0.5 at the occupied
      point"), so demanding P < 0.5 in every OCCUPY cycle would contradict the release
      condition; the range bound keeps the check meaningful without that contradiction.
    """
    rows = _leader_rows(run)
    occupy_at = next((i for i, c in enumerate(run.cycles) if c["phase"] == "OCCUPY"), None)
    assert occupy_at is not None, "the planner never reached OCCUPY" + run.describe()
    before = [(c["t_s"], u["P"]) for i, c, u in rows if i < occupy_at]
    assert before, "no cycle with a leader before OCCUPY"
    high = [(t, p) for t, p in before if not p < 0.5]
    assert not high, f"leader P >= 0.5 before OCCUPY: {high[:10]}"

    release_at = None
    for i, c, _ in rows:
        if any(r["sysid"] == c["leader"] for r in c["releases"]):
            release_at = i
            break
    assert release_at is not None, "the leader never released" + run.describe()
    far = 2.0 * mission.enemy.side.radar_range_m
    high_far = [(c["t_s"], u["distance_m"], u["P"]) for i, c, u in rows
                if i < release_at and u["distance_m"] > far and not u["P"] < 0.5]
    assert not high_far, f"leader P >= 0.5 beyond {far:.0f} m: {high_far[:10]}"

    c = run.cycles[release_at]
    leader_row = c["uavs"][str(c["leader"])]
    release = next(r for r in c["releases"] if r["sysid"] == c["leader"])
    assert leader_row["P"] > 0.5, (c["t_s"], leader_row)
    assert release["P"] > 0.5 and release["m"] == 0, release


def assert_separation_and_exposure(run: Run, mission: Mission) -> None:
    assert run.report is not None
    d_safe = mission.planner.safe_distance_m
    sep = run.report["min_separation_m"]
    assert sep is not None and sep >= d_safe, run.describe()
    # the same from the logged positions of every cycle
    logged = math.inf
    for c in run.cycles:
        pos = [v[:2] for v in c["vehicles"].values()]
        for i, a in enumerate(pos):
            for b in pos[i + 1:]:
                logged = min(logged, math.hypot(a[0] - b[0], a[1] - b[1]))
    assert logged >= d_safe, logged
    # spec 7: every UAV's continuous time in the sector within radar range below the lock
    lock = mission.enemy.lock_time_s
    assert run.report["max_continuous_sector_exposure_s"] < lock, run.describe()
    locks = [e for e in _fleet_truth(run) if e["event"] == "enemy_lock"]
    assert not locks, locks


def assert_paper_engagement(run: Run, mission: Mission) -> None:
    assert_target_destroyed(run)
    assert_no_losses(run)
    assert_releases_outside_sector(run, mission)
    assert_leader_p_shape(run, mission)
    assert_separation_and_exposure(run, mission)


# -- the tlog -------------------------------------------------------------------------------
def _lead_points(run: Run, mission: Mission) -> dict[int, np.ndarray]:
    """Every lead point of cycles.jsonl, per target sysid, as (lat_deg, lon_deg) rows."""
    o = mission.origin
    per: dict[int, list[tuple[float, float]]] = {}
    for c in run.cycles:
        for sid, sp in c["setpoints"].items():
            if sp.get("lead") is not None:
                per.setdefault(int(sid), []).append((sp["lead"][0], sp["lead"][1]))
    out = {}
    for sid, xy in per.items():
        a = np.array(xy)
        lat, lon, _ = planning_to_geodetic(a[:, 0], a[:, 1], np.zeros(len(a)), o.lat_deg,
                                           o.lon_deg, o.alt_m)
        out[sid] = np.column_stack([lat, lon])
    return out


def assert_tlog_holds_setpoints(run: Run, mission: Mission, message: str) -> None:
    tlog = run.folder / "flight.tlog"
    assert tlog.exists() and tlog.stat().st_size > 0, run.describe()
    msgs = [m for m in tlog_messages(tlog, [message]) if m.get_srcSystem() == GCS_SYSID]
    if message == "COMMAND_INT":
        msgs = [m for m in msgs if m.command == CMD_DO_REPOSITION]
    assert len(msgs) > 100, f"only {len(msgs)} {message} from system {GCS_SYSID} in the tlog"
    leads = _lead_points(run, mission)
    sysids = {u.sysid for u in mission.uavs}
    assert {m.target_system for m in msgs} == sysids
    m_per_deg_lat = 111_320.0
    m_per_deg_lon = m_per_deg_lat * math.cos(math.radians(mission.origin.lat_deg))
    worst: list[tuple[float, int, float, float]] = []
    for m in msgs:
        if message == "COMMAND_INT":
            lat, lon = m.x / 1e7, m.y / 1e7
        else:
            lat, lon = m.lat_int / 1e7, m.lon_int / 1e7
        pts = leads[m.target_system]
        d = np.hypot((pts[:, 0] - lat) * m_per_deg_lat, (pts[:, 1] - lon) * m_per_deg_lon)
        worst.append((float(d.min()), m.target_system, lat, lon))
    worst.sort(reverse=True)
    assert worst[0][0] <= LEAD_MATCH_M, f"setpoints matching no logged lead point: {worst[:5]}"


def assert_mavlogdump_reads(run: Run) -> None:
    script = Path(sys.executable).parent / "mavlogdump.py"
    assert script.exists(), script
    r = subprocess.run([sys.executable, str(script), str(run.folder / "flight.tlog")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    lines = r.stdout.splitlines()
    assert len(lines) > 1000, r.stdout[-2000:]
    assert any("HEARTBEAT" in line for line in lines)
    assert any("SET_POSITION_TARGET_GLOBAL_INT" in line or "COMMAND_INT" in line
               for line in lines)


# -- the paper's mission, PX4 flavour -------------------------------------------------------
def test_paper_run_destroys_the_target_and_loses_no_uav(paper_run: Run) -> None:
    assert_target_destroyed(paper_run)
    assert_no_losses(paper_run)
    report = paper_run.report
    assert report is not None and report["speedup"] == "max" and report["lockstep"] is True
    assert report["late_cycles"] == 0, paper_run.describe()
    assert (paper_run.folder / "summary.txt").read_text().startswith("mission paper_6_3")


def test_paper_run_reports_the_referee_and_the_ground_station_view(paper_run: Run) -> None:
    report = paper_run.report
    assert report is not None
    truth = json.loads((paper_run.folder / "truth.json").read_text())
    assert report["referee"] == truth
    # the referee's figure where both views measure one, and both are kept
    for key in ("min_separation_m", "sector_exposure_s", "max_continuous_sector_exposure_s"):
        assert report["figures_from"][key] == "referee"
        assert report[key] == truth[key]
        assert key in report["ground_station"]
    # the two views of the separation agree to a few metres (telemetry vs truth)
    assert abs(report["ground_station"]["min_separation_m"] - truth["min_separation_m"]) < 50.0
    # one clock: the referee's kill time is the ground station's
    assert truth["kill_t_s"] == report["kill_t_s"]
    assert [r["hit"] for r in truth["releases"]] == [r["hit"] for r in report["releases"]]
    fleet_kill = [e for e in _fleet_truth(paper_run) if e["event"] == "target_destroyed"]
    judged = [e for e in paper_run.events if e.get("event") == "judgement"
              and e.get("judgement") == "target_destroyed"]
    assert len(fleet_kill) == len(judged) == 1
    assert fleet_kill[0]["t_s"] == judged[0]["t_s"] == report["kill_t_s"]


def test_paper_run_releases_from_outside_the_radar_sector(paper_run: Run,
                                                         mission: Mission) -> None:
    assert_releases_outside_sector(paper_run, mission)


def test_paper_run_leader_p_low_on_approach_high_at_release(paper_run: Run,
                                                            mission: Mission) -> None:
    assert_leader_p_shape(paper_run, mission)


def test_paper_run_keeps_separation_and_out_of_lock(paper_run: Run, mission: Mission) -> None:
    assert_separation_and_exposure(paper_run, mission)


def test_paper_tlog_holds_the_setpoints_sent(paper_run: Run, mission: Mission) -> None:
    assert_tlog_holds_setpoints(paper_run, mission, "SET_POSITION_TARGET_GLOBAL_INT")


def test_paper_tlog_reads_with_mavlogdump(paper_run: Run) -> None:
    assert_mavlogdump_reads(paper_run)


# -- other autopilots and backends ------------------------------------------------------------
def test_ardupilot_fleet_run(ardupilot_run: Run, mission: Mission) -> None:
    assert_paper_engagement(ardupilot_run, mission)
    flavours = {e.get("flavour") for e in ardupilot_run.events
                if e.get("event") == "vehicle_discovered"}
    assert flavours == {"arduplane"}, flavours


def test_ardupilot_tlog_holds_the_reposition_commands(ardupilot_run: Run,
                                                      mission: Mission) -> None:
    assert_tlog_holds_setpoints(ardupilot_run, mission, "COMMAND_INT")


def assert_free_engagement(run: Run, mission: Mission) -> None:
    assert_target_destroyed(run)
    assert_no_losses(run)
    assert_releases_outside_sector(run, mission)
    assert run.report is not None and run.report["lockstep"] is False
    assert 0.0 <= run.report["late_fraction"] <= 1.0
    assert run.report["min_separation_m"] >= mission.planner.safe_distance_m, run.describe()


@pytest.mark.peer
def test_mavsdk_backend_flies_free_against_px4_fleet(free_runs: dict[str, Run],
                                                    mission: Mission) -> None:
    run = free_runs["mavsdk"]
    assert run.report is not None and run.report["backend"] == "mavsdk", run.describe()
    assert_free_engagement(run, mission)


def test_free_running_ardupilot_fleet(free_runs: dict[str, Run], mission: Mission) -> None:
    run = free_runs["ardupilot"]
    assert_free_engagement(run, mission)
    assert run.report is not None and run.report["speedup"] == FREE_SPEEDUP
    flavours = {e.get("flavour") for e in run.events if e.get("event") == "vehicle_discovered"}
    assert flavours == {"arduplane"}, flavours


def test_free_running_behind_its_cycles_lowers_the_fleet_speedup(tmp_path: Path) -> None:
    # 100x: 1000 planning cycles per wall second, more than any machine here runs, so the
    # cycles fall behind; the run halves SIM_SPEEDUP on the fleet (and its own clock).
    run = occupy_run(PAPER_MISSION, tmp_path / "run", "--no-lockstep", "--duration", "120",
                     speedup=100.0, timeout_s=RUN_TIMEOUT_S)
    assert not run.timed_out, run.describe()
    _no_traceback(run)
    lowered = [e for e in run.events if e.get("event") == "speedup_lowered"]
    assert lowered, run.describe()
    assert lowered[0]["from"] == 100.0 and lowered[0]["to"] == 50.0
    for a, b in itertools.pairwise(lowered):
        assert b["from"] == a["to"] and b["to"] == max(1.0, a["to"] / 2)
    assert run.report is not None and run.report["speedup"] == lowered[-1]["to"]
    assert run.report["late_cycles"] > 0 and run.report["late_fraction"] > 0.0
    # the fleet took it: PARAM_SET from us, PARAM_VALUE SIM_SPEEDUP with the value back
    msgs = tlog_messages(run.folder / "flight.tlog", ["PARAM_SET", "PARAM_VALUE"])
    sets = [m.param_value for m in msgs if m.get_type() == "PARAM_SET"
            and m.param_id == "SIM_SPEEDUP" and m.get_srcSystem() == GCS_SYSID]
    acks = [m.param_value for m in msgs if m.get_type() == "PARAM_VALUE"
            and m.param_id == "SIM_SPEEDUP"]
    assert sets == [e["to"] for e in lowered]
    assert lowered[0]["to"] in acks


# -- faults and a fleet started separately ------------------------------------------------------
@pytest.fixture(scope="module")
def fault_run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    base = tmp_path_factory.mktemp("fault")
    path = mission_with_faults(base / "paper_fail_1.toml",
                               [{"kind": "vehicle_failure", "sysid": 1, "start_s": 60}])
    assert [f.kind for f in load_mission(path).faults] == ["vehicle_failure"]
    return occupy_run(path, base / "run", *DURATION, speedup=SPEEDUP, timeout_s=RUN_TIMEOUT_S)


def test_vehicle_failure_mid_approach_is_reported_honestly(fault_run: Run,
                                                           mission: Mission) -> None:
    run = fault_run
    assert not run.timed_out, run.describe()
    _no_traceback(run)
    assert run.report is not None, run.describe()
    outcome = run.report["outcome"]
    # honest: a kill with the loss on record, or a failed outcome with exit 1
    assert outcome == "target_destroyed" or outcome in FAILED_OUTCOMES, run.describe()
    assert run.returncode == (0 if outcome == "target_destroyed" else 1), run.describe()
    assert [loss["sysid"] for loss in run.report["losses"]] == [1], run.describe()
    assert any(e["event"] == "vehicle_failure" and e["sysid"] == 1 for e in _fleet_truth(run))
    if outcome == "target_destroyed":
        assert all(r["sysid"] != 1 for r in run.report["releases"]), run.describe()
        assert_releases_outside_sector(run, mission)


def test_vehicle_failure_the_other_two_re_form(fault_run: Run) -> None:
    run = fault_run
    lost_at = next((e["t_s"] for e in run.events
                    if e.get("event") == "planner" and e.get("text") == "lost 1"), None)
    assert lost_at is not None, "the planner never noted the loss" + run.describe()
    # Until the target is destroyed: from EGRESS on there is no target to score against, so
    # a cycle carries setpoints but no per-UAV indices.
    after = [c for c in run.cycles if c["t_s"] > lost_at and c["leader"] is not None
             and c["phase"] != "EGRESS"]
    assert after, "no cycle with a leader after the loss" + run.describe()
    for c in after:
        assert set(c["uavs"]) == {"2", "3"}, (c["t_s"], sorted(c["uavs"]))
        assert set(c["setpoints"]) == {"2", "3"}, c["t_s"]
        assert "1" not in c["setpoints"], c["t_s"]
        assert c["leader"] in (2, 3), c["t_s"]
        roles = sorted(u["role"] for u in c["uavs"].values())
        assert roles == ["leader", "wingman"], (c["t_s"], roles)
        assert c["uavs"][str(c["leader"])]["role"] == "leader"
    # and the planner keeps flying them for more than a moment
    assert after[-1]["t_s"] - lost_at > 5.0, run.describe()


def test_connect_to_a_fleet_started_separately(tmp_path: Path, mission: Mission) -> None:
    ports = free_udp_ports(len(mission.uavs))
    with fleet_process(PAPER_MISSION, "--ports", ",".join(map(str, ports)), "--lockstep",
                       "--event-log", str(tmp_path / "fleet_events.jsonl")) as fleet:
        urls = [e["pymavlink"] for e in fleet.endpoints]
        assert len(urls) == len(mission.uavs), fleet.lines
        connect = [a for url in urls for a in ("--connect", url)]
        run = occupy_run(PAPER_MISSION, tmp_path / "run", *connect, "--lockstep", *DURATION,
                         speedup=SPEEDUP, timeout_s=RUN_TIMEOUT_S)
        assert fleet.proc.poll() is None, "occupy run must not stop a fleet it did not start"
    links = {e.get("link") for e in run.events if e.get("event") == "vehicle_discovered"}
    assert links == set(urls), run.describe()
    # the run folder has no fleet log of its own: the fleet was not started by the run
    assert not (run.folder / "fleet_events.jsonl").exists()
    assert_target_destroyed(run)
    assert run.report is not None and run.report["losses"] == [], run.describe()
    assert_releases_outside_sector(run, mission)


# -- bad input and signals ----------------------------------------------------------------
@pytest.mark.parametrize("args", [
    ("run", str(PAPER_MISSION), "--headless", "--connect", "foo:bar"),
    ("run", str(REPO / "missions" / "no_such_mission.toml"), "--headless"),
    ("run", str(PAPER_MISSION), "--headless", "--speedup", "-1"),
    ("run", str(PAPER_MISSION), "--headless", "--no-lockstep", "--speedup", "max"),
    ("run", str(PAPER_MISSION), "--headless", "--backend", "mavsdk", "--lockstep"),
    ("run", str(REPO / "tools"), "--headless"),
], ids=["connect-foo-bar", "missing-mission", "negative-speedup", "free-running-max",
        "mavsdk-lockstep", "folder-not-a-run"])
def test_bad_input_exits_2_with_one_line(tmp_path: Path, args: tuple[str, ...]) -> None:
    r = subprocess.run([sys.executable, "-m", "gcs_occupy", *args, "--out",
                        str(tmp_path / "run")], capture_output=True, text=True, timeout=30,
                       cwd=str(REPO))
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, f"expected a one-line message, got:\n{r.stderr}"
    assert lines[0].startswith("occupy"), lines


def test_a_run_folder_flies_again_as_it_was_flown(paper_run: Run, tmp_path: Path) -> None:
    # `occupy run RUN_DIR`: the folder's own mission.toml, seed and options, not missions/
    kept = json.loads((paper_run.folder / "run.json").read_text())
    assert kept["seed"] == 1 and kept["speedup"] == "max"
    again = occupy_run(paper_run.folder, tmp_path / "again", speedup="max",
                       timeout_s=RUN_TIMEOUT_S)
    assert again.report is not None and paper_run.report is not None, again.describe()
    assert again.report["outcome"] == paper_run.report["outcome"] == "target_destroyed"
    assert again.report["kill_t_s"] == paper_run.report["kill_t_s"]
    assert [(r["sysid"], r["t_s"]) for r in again.report["releases"]] == [
        (r["sysid"], r["t_s"]) for r in paper_run.report["releases"]]
    assert (tmp_path / "again" / "mission.toml").read_bytes() == (
        paper_run.folder / "mission.toml").read_bytes()


@pytest.fixture
def running_occupy(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], Path]]:
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs_occupy", "run", str(PAPER_MISSION), "--headless",
         "--speedup", "10", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO),
        start_new_session=True)
    try:
        yield proc, out
    finally:
        if proc.poll() is None:
            kill_group(proc)
        proc.communicate()


def test_sigterm_leaves_a_readable_interrupted_run_folder(
        running_occupy: tuple[subprocess.Popen[str], Path], mission: Mission) -> None:
    proc, out = running_occupy
    # wait until it flies (cycles being written), then a few seconds more
    deadline = time.monotonic() + 30.0
    cycles = out / "cycles.jsonl"
    while time.monotonic() < deadline and proc.poll() is None and not (
            cycles.exists() and cycles.stat().st_size > 0):
        time.sleep(0.2)
    time.sleep(3.0)
    assert proc.poll() is None, "occupy run ended before the signal"
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=30)
    assert "Traceback" not in stderr, stderr
    assert proc.returncode not in (0, 2), (proc.returncode, stderr)
    run = load_run(Run([], out, proc.returncode, "", stderr, 0.0))
    assert run.report is not None and run.report["outcome"] == "interrupted", run.describe()
    assert run.cycles and run.cycles[-1]["t_s"] > 10.0, "cycles.jsonl lost its lines"
    assert (out / "summary.txt").read_text().startswith("mission paper_6_3")
    msgs = tlog_messages(out / "flight.tlog")
    assert len(msgs) > 100
    assert any(m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"
               and m.get_srcSystem() == GCS_SYSID for m in msgs)
    # the bundled fleet (in the run's process group) was stopped with the run
    time.sleep(0.5)
    with pytest.raises(ProcessLookupError):
        os.killpg(proc.pid, 0)


def test_ctrl_c_reaches_the_run_and_its_fleet_and_ends_interrupted(
        running_occupy: tuple[subprocess.Popen[str], Path]) -> None:
    # A terminal's Ctrl-C signals the whole foreground group: the lockstepped fleet goes at
    # once, and the run must end "interrupted" (exit 130), not report a lost fleet.
    proc, out = running_occupy
    cycles = out / "cycles.jsonl"
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and proc.poll() is None and not (
            cycles.exists() and cycles.stat().st_size > 0):
        time.sleep(0.2)
    assert proc.poll() is None, "occupy run ended before the signal"
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, (proc.returncode, stderr)
    assert "Traceback" not in stderr and "fleet exited" not in stderr, stderr
    assert stderr.strip().splitlines()[-1].startswith("occupy: interrupted"), stderr
    run = load_run(Run([], out, proc.returncode, "", stderr, 0.0))
    assert run.report is not None and run.report["outcome"] == "interrupted", run.describe()


def test_a_vehicle_that_leaves_offboard_is_taken_back(tmp_path: Path) -> None:
    # A 2 s link cut is longer than PX4's COM_OF_LOSS_T (1 s): UAV 1 leaves OFFBOARD for
    # Return (COM_OBL_RC_ACT as shipped, no RC).
    # When the link returns, the ground station notices and switches it back to OFFBOARD.
    path = mission_with_faults(tmp_path / "paper_cut_1.toml",
                               [{"kind": "link_cut", "sysid": 1, "start_s": 40, "end_s": 42}])
    run = occupy_run(path, tmp_path / "run", *DURATION, speedup=SPEEDUP,
                     timeout_s=RUN_TIMEOUT_S)
    assert not run.timed_out, run.describe()
    _no_traceback(run)
    lost = [e["t_s"] for e in run.events
            if e.get("event") == "guidance_lost" and e.get("sysid") == 1]
    assert lost, "the fall-back to HOLD went unnoticed" + run.describe()
    assert all(e.get("sysid") == 1 for e in run.events if e.get("event") == "guidance_lost")
    assert any(e.get("event") == "engaged" and e.get("sysid") == 1 and e["t_s"] > lost[0]
               for e in run.events), "UAV 1 was never taken back" + run.describe()
    assert run.report is not None and run.report["outcome"] == "target_destroyed", run.describe()


def test_a_wingman_whose_gps_fails_is_not_flown_to_its_slot(tmp_path: Path) -> None:
    """Issue 8 item 7 over MAVLink: the fleet reports wingman 1's GPS unhealthy (SYS_STATUS,
    GPS_RAW_INT) from 3 to 8 s; while the ground station believes it, the planner flies it on
    its course (task ``course``), not to its formation slot; before and after, the slot."""
    path = mission_with_faults(tmp_path / "paper_gps_1.toml",
                               [{"kind": "gps_fault", "sysid": 1, "start_s": 3, "end_s": 8}])
    run = occupy_run(path, tmp_path / "run", "--duration", "14", speedup=SPEEDUP,
                     timeout_s=RUN_TIMEOUT_S)
    assert not run.timed_out, run.describe()
    _no_traceback(run)
    tasks = [(c["t_s"], c["phase"], c["setpoints"]["1"]["task"]) for c in run.cycles
             if "1" in c["setpoints"]]
    in_form_up = [(t, task) for t, phase, task in tasks if phase == "FORM_UP"]
    assert {task for t, task in in_form_up if t < 2.5} == {"slot"}, tasks[:40]
    assert {task for t, task in in_form_up if 4.0 <= t <= 7.5} == {"course"}, tasks
    assert {task for t, task in in_form_up if t >= 9.5} <= {"slot"}, tasks
    health = [e for e in run.events if e.get("event") == "gps_health" and e.get("sysid") == 1]
    assert [e.get("healthy") for e in health][:2] == [False, True], health
