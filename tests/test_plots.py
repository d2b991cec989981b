"""``occupy plot RUN_DIR``: PNGs from a run folder, and clear errors on bad input.

The run folder is written by the real recorder (:class:`RunRecorder`) from real planner
decisions (:meth:`Planner.plan`) through :func:`cycle_record`, so the schema cannot drift
from what ``occupy run`` writes. The world is deliberately crude (1 s steps, straight-line
target, UAVs turning toward the commanded course at their turn-rate limit) but it takes the
planner through TRACK, OCCUPY and ATTACK to a kill in about 130 cycles.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from PIL import Image

from gcs_occupy.cli import main
from gcs_occupy.mission import load_mission
from gcs_occupy.model import max_turn_rate
from gcs_occupy.planner import Phase, Planner, TrackState, VehicleState
from gcs_occupy.plots import MAP_PNG, P_PNG, THREAT_PNG, PlotError, load_run
from gcs_occupy.record import MISSION_FILE, RunRecorder
from gcs_occupy.service import ReleaseEntry, cycle_record

REPO = Path(__file__).resolve().parents[1]
MISSION_PATH = REPO / "missions" / "paper_6_3.toml"
PNGS = (MAP_PNG, P_PNG, THREAT_PNG)
RUN_NAME = "paper_6_3-20260101T000000Z"  # record.default_run_dir's shape
_DT_S = 1.0
# one wingman drops out this long after the kill (so the planner's decisions stay the paper's),
# and the loss marker is drawn
_LOST_SYSID, _LOST_AFTER_KILL_S = 3, 2.0


def _fly(mission_file: Path, folder: Path, max_cycles: int = 200) -> dict[str, Any]:
    """Fly the crude world into ``folder``, keeping the mission as ``occupy run`` does;
    returns the report written."""
    mission = load_mission(mission_file)
    planner = Planner(mission)
    recorder = RunRecorder(folder)
    recorder.keep_inputs(mission_file, seed=mission.sim.seed, lockstep=True, speedup=10.0)
    vehicles = {u.sysid: [u.x_m, u.y_m, u.alt_m, u.theta_rad, u.speed_mps] for u in mission.uavs}
    missiles = {u.sysid: mission.ours.missiles for u in mission.uavs}
    e = mission.enemy
    target = [e.x_m, e.y_m, e.theta_rad, e.speed_mps]
    releases: list[ReleaseEntry] = []
    losses: list[dict[str, Any]] = []
    kill_t: float | None = None
    t = 0.0
    for k in range(max_cycles):
        t = k * _DT_S
        if kill_t is not None and t >= kill_t + _LOST_AFTER_KILL_S and _LOST_SYSID in vehicles:
            del vehicles[_LOST_SYSID]
            losses.append({"sysid": _LOST_SYSID, "t_s": t, "cause": "link_lost"})
            recorder.event({"t_s": t, "event": "link_lost", "sysid": _LOST_SYSID})
        states = [VehicleState(s, *v, missiles_left=missiles[s]) for s, v in vehicles.items()]
        track = TrackState(1, target[0], target[1], e.alt_m, target[2], target[3],
                           destroyed=kill_t is not None)
        decision = planner.plan(states, [track], t)
        for text in decision.events:
            recorder.event({"event": "planner", "t_s": t, "text": text})
        recorder.cycle(cycle_record(decision, states, track))
        for rel in decision.releases:
            if missiles[rel.sysid] <= 0 or kill_t is not None:
                continue
            missiles[rel.sysid] -= 1
            entry = ReleaseEntry(rel.sysid, t, rel.range_m, rel.P, rel.m)
            releases.append(entry)
            recorder.event({"event": "release", **entry.as_dict()})
            entry.hit = len(releases) > 1  # the first misses, the second kills
            recorder.event({"event": "release_judged", "sysid": rel.sysid, "hit": entry.hit})
            if entry.hit:
                kill_t = t
                recorder.event({"t_s": t, "event": "statustext", "sysid": rel.sysid,
                                "text": f"Target {e.name} destroyed at "
                                        f"{rel.range_m / 1000:.1f} km"})
        if kill_t is not None and t - kill_t >= 5.0:
            break
        for sp in decision.setpoints:
            v = vehicles[sp.sysid]
            u_max_radps = float(max_turn_rate(v[4], mission.airframe.bank_max_rad))
            turn = math.remainder(sp.course_rad - v[3], math.tau)
            v[3] += max(-u_max_radps * _DT_S, min(u_max_radps * _DT_S, turn))
            v[4] = sp.speed_mps
            v[0] += _DT_S * v[4] * math.cos(v[3])
            v[1] += _DT_S * v[4] * math.sin(v[3])
        if kill_t is None:
            target[0] += _DT_S * target[3] * math.cos(target[2])
            target[1] += _DT_S * target[3] * math.sin(target[2])
    report = {"mission": mission.name,
              "outcome": "target_destroyed" if kill_t is not None else "timeout",
              "kill_t_s": kill_t, "releases": [r.as_dict() for r in releases],
              "losses": losses, "mission_time_s": t, "cycles": k + 1}
    recorder.finish(report, f"mission {mission.name}: {report['outcome']}")
    return report


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("runs") / RUN_NAME
    report = _fly(MISSION_PATH, folder)
    # The world must reach what the plots draw, else the test proves little.
    assert report["outcome"] == "target_destroyed", report
    assert [r["hit"] for r in report["releases"]] == [False, True]
    return folder


@pytest.fixture
def run_copy(recorded_run: Path, tmp_path: Path) -> Path:
    folder = tmp_path / RUN_NAME
    shutil.copytree(recorded_run, folder)
    for name in PNGS:
        (folder / name).unlink(missing_ok=True)
    return folder


def _plot_process(*args: str | Path, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    """``occupy plot`` as its own process: the real entry point, once."""
    return subprocess.run([sys.executable, "-m", "gcs_occupy", "plot", *map(str, args)],
                          capture_output=True, text=True, timeout=60, cwd=cwd)


@dataclass
class Plotted:
    returncode: int
    stderr: str


Plot = Callable[..., Plotted]


@pytest.fixture
def plot(capsys: pytest.CaptureFixture[str]) -> Plot:
    """``occupy plot ARGS`` through the CLI's ``main`` in this process (no interpreter and
    matplotlib start-up per call); its exit code and what it printed on stderr."""
    def run(*args: str | Path) -> Plotted:
        capsys.readouterr()
        code = main(["plot", *map(str, args)])
        return Plotted(code, capsys.readouterr().err)
    return run


def _assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", path
    assert len(data) > 20_000, (path, len(data))
    with Image.open(path) as img:
        img.load()
        assert img.width >= 800 and img.height >= 500, img.size
        colours = img.convert("RGB").getcolors(maxcolors=1 << 20)
    assert colours is not None and len(colours) > 50, path  # not blank or nearly so


def test_plot_writes_three_pngs(run_copy: Path) -> None:
    result = _plot_process(run_copy)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.startswith("occupy: wrote "), result.stderr
    for name in PNGS:
        _assert_png(run_copy / name)


def test_out_dir_and_mission_option(run_copy: Path, tmp_path: Path, plot: Plot) -> None:
    out = tmp_path / "pngs" / "nested"
    result = plot(run_copy, "--mission", MISSION_PATH, "--out", out)
    assert result.returncode == 0, result.stderr
    for name in PNGS:
        _assert_png(out / name)
        assert not (run_copy / name).exists()


def test_loaded_run_has_what_the_map_draws(recorded_run: Path) -> None:
    run = load_run(recorded_run)
    assert run.geometry.source == "mission paper_6_3"
    assert run.sysids == [1, 2, 3]
    assert run.outcome == "target_destroyed" and run.kill_t_s is not None
    assert [r.hit for r in run.releases] == [False, True]
    assert run.kill_t_s is not None
    assert run.losses == [(_LOST_SYSID, run.kill_t_s + _LOST_AFTER_KILL_S, "link_lost")]
    assert {Phase.OCCUPY.value, Phase.ATTACK.value} <= {p for _, p in run.phase_changes}
    assert not any(math.isnan(v) for v in run.target[:, 0])
    assert run.skipped_lines == 0 and run.notes == []


def test_truncated_last_line_is_skipped(run_copy: Path, plot: Plot) -> None:
    cycles = run_copy / "cycles.jsonl"
    text = cycles.read_text()
    lines = text.splitlines(keepends=True)
    cycles.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    assert load_run(run_copy).skipped_lines == 1
    result = plot(run_copy)
    assert result.returncode == 0, result.stderr
    for name in PNGS:
        _assert_png(run_copy / name)


def test_partial_run_without_report_or_events(run_copy: Path, plot: Plot) -> None:
    """A run killed early: no report.json, no events.jsonl, half the cycles; the mission
    comes from the folder's own copy."""
    (run_copy / "report.json").unlink()
    (run_copy / "events.jsonl").unlink()
    cycles = run_copy / "cycles.jsonl"
    lines = cycles.read_text().splitlines(keepends=True)
    cycles.write_text("".join(lines[: len(lines) // 2]))
    run = load_run(run_copy)
    assert run.geometry.source == "mission paper_6_3"
    assert run.outcome == "unfinished" and run.releases == [] and run.kill_t_s is None
    result = plot(run_copy)
    assert result.returncode == 0, result.stderr
    for name in PNGS:
        _assert_png(run_copy / name)


def test_older_folder_of_an_unknown_mission_falls_back_to_defaults(run_copy: Path) -> None:
    (run_copy / MISSION_FILE).unlink()
    report = json.loads((run_copy / "report.json").read_text())
    report["mission"] = "no_such_mission"
    (run_copy / "report.json").write_text(json.dumps(report))
    run = load_run(run_copy)
    assert run.geometry.source.startswith("defaults")
    assert run.geometry.p_release == pytest.approx(0.55)
    assert run.mission_note is not None and "no_such_mission" in run.mission_note


def _elsewhere_mission(path: Path) -> Path:
    """The paper's mission renamed and with another release threshold and enemy radar
    range, in a folder that is not ``missions/``."""
    text = MISSION_PATH.read_text()
    for old, new in (('name = "paper_6_3"', 'name = "far_field"'),
                     ("p_release = 0.55", "p_release = 0.6"),
                     ("radar_range_km = 8", "radar_range_km = 9")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


def test_a_mission_outside_missions_plots_with_the_runs_own_copy(
        tmp_path: Path, plot: Plot, monkeypatch: pytest.MonkeyPatch) -> None:
    source = _elsewhere_mission(tmp_path / "scratch" / "far_field.toml")
    folder = tmp_path / "runs" / "far_field-20260101T000000Z"
    _fly(source, folder, max_cycles=30)
    assert (folder / MISSION_FILE).read_bytes() == source.read_bytes()
    source.unlink()  # the run folder alone must do
    monkeypatch.chdir(tmp_path)  # and no missions/ folder around
    run = load_run(folder)
    assert run.geometry.source == "mission far_field"
    assert run.geometry.p_release == pytest.approx(0.6)
    assert run.geometry.enemy_radar_range_m == pytest.approx(9000.0)
    assert run.mission_note is None and run.notes == []
    result = plot(folder)
    assert result.returncode == 0, result.stderr
    assert "defaults" not in result.stderr and "occupy: note:" not in result.stderr, result.stderr
    for name in PNGS:
        _assert_png(folder / name)


def test_older_folder_without_mission_toml_plots_with_one_note(run_copy: Path,
                                                              plot: Plot) -> None:
    (run_copy / MISSION_FILE).unlink()
    run = load_run(run_copy)
    assert run.geometry.source == "mission paper_6_3"  # found by name under missions/
    result = plot(run_copy)
    assert result.returncode == 0, result.stderr
    notes = [line for line in result.stderr.splitlines() if line.startswith("occupy: note:")]
    assert len(notes) == 1 and MISSION_FILE in notes[0] and "paper_6_3.toml" in notes[0], (
        result.stderr)
    for name in PNGS:
        _assert_png(run_copy / name)


def _bad_inputs(tmp_path: Path) -> dict[str, list[str | Path]]:
    empty_dir = tmp_path / "empty_dir"
    empty_dir.mkdir()
    a_file = tmp_path / "a_file.txt"
    a_file.write_text("hello\n")
    empty_cycles = tmp_path / "empty_cycles"
    empty_cycles.mkdir()
    (empty_cycles / "cycles.jsonl").write_text("")
    garbage = tmp_path / "garbage"
    garbage.mkdir()
    (garbage / "cycles.jsonl").write_text('[1, 2]\n{"t_s": 0.0, "pha\n')
    one_cycle = tmp_path / "one_cycle"
    one_cycle.mkdir()
    (one_cycle / "cycles.jsonl").write_text('{"t_s": 0.0, "phase": "CONNECT", "uavs": {}}\n')
    return {"missing": [tmp_path / "nope"], "file": [a_file], "empty_dir": [empty_dir],
            "empty_cycles": [empty_cycles], "garbage": [garbage],
            "bad_mission": [one_cycle, "--mission", tmp_path / "nope.toml"]}


@pytest.mark.parametrize("case", ["missing", "file", "empty_dir", "empty_cycles", "garbage",
                                  "bad_mission"])
def test_bad_input_exits_2_with_one_line(case: str, tmp_path: Path, plot: Plot) -> None:
    result = plot(*_bad_inputs(tmp_path)[case])
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("occupy: "), result.stderr
    assert not list(tmp_path.rglob("*.png"))


def test_load_run_errors_in_process(tmp_path: Path) -> None:
    with pytest.raises(PlotError, match="not a run folder"):
        load_run(tmp_path)
