"""The bundled fleet's MQTT surveillance radar (issue 9 item 3: the target reported "optionally
by an MQTT surveillance radar instead of ADS-B") and the ground station taking it as a named
surveillance source.

The radar publishes the scene's own target report (the noise, latency, dropouts and rate of
ADS-B's), stamped in lockstep with mission time; the ground station plans for ``t`` only
after the radar's mark of ``t``, so a lockstepped radar run is a pure function of mission
and seed: flown twice side by side, the cycles are the same. End to end: the paper mission,
ADS-B off, the target seen only by the radar through a real mosquitto, destroyed with no loss.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
from broker import Broker, running_broker
from runs import PAPER_MISSION, Run, kill_group, mission_variant, occupy_run, tlog_messages

from gcs_occupy.bus import MqttBus, parse_bus_url
from gcs_occupy.clock import LockstepClock
from gcs_occupy.mission import Mission, MissionError, load_mission
from gcs_occupy.record import RunRecorder
from gcs_occupy.service import Engagement, RunOptions
from gcs_occupy.tracks import RANK_EXTERNAL, RANK_SURVEILLANCE
from sim_link import cli as sim_cli
from sim_link.radar import CONNECTED, Radar, track_name
from sim_link.scene import Scene
from sim_link.testing import free_udp_ports
from sim_link.world import World

SENSOR = {"target_sigma_m": 30.0, "target_sigma_mps": 5.0, "target_rate_hz": 1.0,
          "target_dropout": 0.1, "target_latency_s": 0.5}
"""The target as README's "realism on" reports it (30 m, 5 m/s, 1 Hz, 10 % lost, 0.5 s late)."""
PERIOD_S = 0.1  # the paper mission's planning period: one lockstep grant


def radar_mission(path: Path, sensor: bool = True, source: str = "radar") -> Path:
    """The paper mission with the target reported by the radar (``source``), the sensor's
    noise on, and the ground station assuming the latency (``track_latency_s``)."""
    sim = f'[sim]\ntarget_source = "{source}"\n'
    if sensor:
        sim += "".join(f"{k} = {v}\n" for k, v in SENSOR.items())
    swaps = [("[sim]\n", sim)]
    if sensor:
        swaps.append(("horizon_s = 600\n", "horizon_s = 600\ntrack_latency_s = 0.5\n"))
    return mission_variant(path, swaps)


def queued(radar: Radar) -> list[tuple[str, dict[str, Any]]]:
    out = []
    while not radar._outbox.empty():
        topic, data = radar._outbox.get_nowait()
        out.append((topic, json.loads(data)))
    return out


def fly_marks(world: World, radar: Radar, until_s: float) -> list[tuple[str, dict[str, Any]]]:
    """Step ``world`` grant by grant as a lockstepped fleet does, marking each step."""
    out = []
    granted = 0.0
    radar.on_mark(world.t_s)  # the fleet's first mark, before any grant
    out += queued(radar)
    while granted < until_s - 1e-9:
        granted = round(granted + PERIOD_S, 3)
        while world.t_s + world.dt_s * 0.5 <= granted:
            world.step()
        radar.on_mark(world.t_s)
        out += queued(radar)
    return out


# -- the mission keys and the flags ---------------------------------------------------------
def test_target_reports_are_adsb_unless_the_mission_says_otherwise(tmp_path: Path) -> None:
    sim = load_mission(PAPER_MISSION).sim
    assert (sim.target_source, sim.adsb, sim.radar, sim.radar_mqtt, sim.radar_name) == (
        "adsb", True, False, None, "radar")
    both = load_mission(mission_variant(tmp_path / "both.toml", [(
        "[sim]\n", '[sim]\ntarget_source = "both"\nradar_mqtt = "mqtt://u:p@127.0.0.1:1884"\n'
                   'radar_name = "east"\n')])).sim
    assert (both.adsb, both.radar, both.radar_mqtt, both.radar_name) == (
        True, True, "mqtt://u:p@127.0.0.1:1884", "east")


@pytest.mark.parametrize(("line", "field"), [
    ('target_source = "sonar"', "sim.target_source"),
    ('radar_mqtt = "http://127.0.0.1"', "sim.radar_mqtt"),
    ('radar_name = "a/b"', "sim.radar_name"),
    ('radar_name = "#"', "sim.radar_name"),
])
def test_a_bad_radar_key_names_file_and_field(tmp_path: Path, line: str, field: str) -> None:
    path = mission_variant(tmp_path / "bad.toml", [("[sim]\n", f"[sim]\n{line}\n")])
    with pytest.raises(MissionError) as err:
        load_mission(path)
    assert str(err.value).startswith(f"{path}: {field}: ")


def test_occupy_sim_needs_a_broker_for_its_radar(capsys: pytest.CaptureFixture[str]) -> None:
    assert sim_cli.main([str(PAPER_MISSION), "--target-source", "radar"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--radar-mqtt URL" in err, err
    assert sim_cli.main([str(PAPER_MISSION), "--target-source", "radar",
                         "--radar-mqtt", "tcp://127.0.0.1:1883"]) == 2
    assert "sim.radar_mqtt" in capsys.readouterr().err


# -- what the radar publishes ---------------------------------------------------------------
def _radar(mission: Mission, world: World | None = None) -> tuple[World, Radar]:
    world = world or World(mission)
    radar = Radar(world, parse_bus_url("mqtt://127.0.0.1:1"), lockstep=True)
    radar.state = CONNECTED  # what it would send, taken from its queue (no broker here)
    return world, radar


def test_the_radar_reports_the_scenes_noisy_report_stamped_with_mission_time(
        tmp_path: Path) -> None:
    mission = load_mission(radar_mission(tmp_path / "m.toml"))
    world, radar = _radar(mission)
    replay = Scene(mission)  # the same seed: the same sensor draws (the target flies straight)
    sent = fly_marks(world, radar, 60.0)
    prefix = f"occupy/{mission.name}/sources/radar"
    assert sent[0] == (f"{prefix}/mark", {"t_s": 0.0})  # nothing before the first grant
    # The target's id as the ground station designates it by default: its ICAO address.
    assert track_name(mission) == f"0x{mission.enemy.icao_address & 0xFFFFFF:06X}"
    tracks = [(topic, body) for topic, body in sent if "/tracks/" in topic]
    assert {topic for topic, _ in tracks} == {f"{prefix}/tracks/{track_name(mission)}"}
    # Each report once, then the step's mark: reports and marks alternate in step order.
    marks = [body["t_s"] for topic, body in sent if topic.endswith("/mark")]
    assert marks == [round(k * PERIOD_S, 3) for k in range(len(marks))]
    # The replayed scene's sensor: the radar's reports are exactly its reports, each at
    # the first mark after it became current; 1 Hz with 10 % lost.
    expected = []
    last = None
    for t in marks[1:]:
        while replay.t_s + replay.dt_s * 0.5 <= t:
            replay.step()
        rep = replay.target_report()
        if rep is not None and rep is not last:
            last = rep
            lat, lon, amsl = world.to_geodetic(rep.x_m, rep.y_m, rep.alt_m)
            expected.append((t, round(lat, 7), round(lon, 7), round(amsl, 2),
                             round(rep.v_mps, 2)))
    got = [(b["t_s"], b["lat_deg"], b["lon_deg"], b["alt_m"], b["speed_mps"])
           for _, b in tracks]
    assert got == expected
    sensor = replay.sensor
    assert sensor is not None and sensor.dropped > 0
    assert sensor.taken - sensor.dropped - 1 <= len(got) <= sensor.taken - sensor.dropped
    assert all(b["callsign"] == world.target.name for _, b in tracks)
    assert radar.reports == len(got) and radar.dropped == 0


def test_without_a_sensor_the_radar_reports_the_truth_at_its_update_rate(
        tmp_path: Path) -> None:
    mission = load_mission(radar_mission(tmp_path / "m.toml", sensor=False))
    world, radar = _radar(mission)
    sent = fly_marks(world, radar, 20.0)
    times = [b["t_s"] for topic, b in sent if "/tracks/" in topic]
    # 2 Hz (the default target_rate_hz, ADS-B's): the first at the first step's mark.
    assert times[:4] == [0.1, 0.5, 1.0, 1.5]
    assert len(times) == 1 + round(20.0 / 0.5)  # 0.1, then 0.5, 1.0, ... 20.0
    last = [b for topic, b in sent if "/tracks/" in topic][-1]
    lat, lon, _ = world.to_geodetic(world.target.x_m, world.target.y_m, world.target.alt_m)
    # the last report (t = 20 s) is the truth of the mark's step
    assert (last["lat_deg"], last["lon_deg"]) == (round(lat, 7), round(lon, 7))


def test_radar_only_means_no_adsb_from_the_vehicles(tmp_path: Path) -> None:
    for source, adsb in (("radar", False), ("both", True)):
        mission = load_mission(radar_mission(tmp_path / f"{source}.toml", False, source))
        world = World(mission)
        names = set()
        for _ in range(round(5.0 / world.dt_s)):
            world.step()
            names |= {name for _, name, _ in world.drain()}
        assert ("ADSB_VEHICLE" in names) is adsb, source
        assert (world.adsb_fields() is not None) is adsb


# -- the ground station's side ---------------------------------------------------------------
def _bus(seen: list[tuple[str, str, dict[str, Any]]]) -> MqttBus:
    def source_track(source: str, track_id: str, body: dict[str, Any]) -> None:
        seen.append((source, track_id, body))

    return MqttBus(parse_bus_url("mqtt://127.0.0.1:1"), "m", on_command=lambda n, b: None,
                   on_track=lambda i, b: "plain", on_source_track=source_track)


async def test_the_bus_takes_a_sources_tracks_and_waits_for_its_marks() -> None:
    seen: list[tuple[str, str, dict[str, Any]]] = []
    bus = _bus(seen)
    assert bus._handle("occupy/m/sources/radar/tracks/0xE0C001",
                       b'{"lat_deg": 1, "t_s": 0.1}') is None
    assert seen == [("radar", "0xE0C001", {"lat_deg": 1, "t_s": 0.1})]
    assert bus._handle("occupy/m/sources/radar/mark", b'{"t_s": "soon"}') is None
    assert bus.tracks_rejected == 1 and "radar" not in bus.source_marks
    bus._handle("occupy/m/sources/radar/mark", b'{"t_s": 0.1}')
    assert bus.source_marks == {"radar": 0.1} and bus.tracks_received == 1
    # Marked already: no wait. Behind: the wait ends when the mark comes.
    assert await asyncio.wait_for(bus.wait_for_sources(0.1, ["radar"]), 0.1) == []
    loop = asyncio.get_running_loop()
    loop.call_later(0.05, bus._handle, "occupy/m/sources/radar/mark", b'{"t_s": 0.2}')
    waiting = asyncio.ensure_future(bus.wait_for_sources(0.2, ["radar"], stall_s=5.0))
    await asyncio.sleep(0.01)
    assert not waiting.done()
    assert await asyncio.wait_for(waiting, 2.0) == []
    # Silent past stall_s: lost, said, and not waited for again until it marks.
    states: list[str] = []
    bus.on_state = lambda state, detail: states.append(detail)
    assert await bus.wait_for_sources(0.3, ["radar"], stall_s=0.05) == ["radar"]
    assert bus.sources_lost == {"radar": 0.3} and "lost" in states[-1]
    assert await asyncio.wait_for(bus.wait_for_sources(0.4, ["radar"]), 0.1) == []
    bus._handle("occupy/m/sources/radar/mark", b'{"t_s": 0.4}')
    assert bus.sources_lost == {} and "marks again" in states[-1]
    assert bus.source_counters() == {
        "radar": {"tracks": 1, "last_mark_t_s": 0.4, "lost_at_t_s": None}}


def test_only_a_named_surveillance_source_is_taken_and_it_outranks_the_bus(
        tmp_path: Path) -> None:
    mission = load_mission(PAPER_MISSION)
    run = Engagement(mission, RunOptions(str(PAPER_MISSION), surveillance_sources=["radar"]),
                     RunRecorder(tmp_path), LockstepClock())
    lat, lon, amsl = World(mission).to_geodetic(mission.enemy.x_m, mission.enemy.y_m,
                                                mission.enemy.alt_m)
    body = {"lat_deg": lat, "lon_deg": lon, "alt_m": amsl, "heading_deg": 225.0,
            "speed_mps": mission.enemy.speed_mps, "t_s": 0.0}
    ident = track_name(mission)
    assert run.external_track(ident, body, "spoofer") == (
        "untrusted surveillance source 'spoofer'")
    assert run.tracks.rejected == {"untrusted_source": 1}
    assert run.external_track(ident, body) is None
    assert run.external_track(ident, body, "radar") is None
    assert set(run.tracks._target) == {RANK_SURVEILLANCE, RANK_EXTERNAL}
    engaged = run.tracks.engaged(0.0)
    assert engaged is not None and engaged.track.source == "mqtt/radar"
    rejected = [e for e in run.snapshot.events if e.get("event") == "track_rejected"]
    assert [e["source"] for e in rejected] == ["mqtt/spoofer"]


# -- end to end: the paper mission, the target seen only by the radar -------------------------
@contextlib.contextmanager
def captured(broker: Broker, out: Path) -> Iterator[Path]:
    """``mosquitto_sub`` writing every surveillance-source message of ``broker`` to ``out``
    (``topic payload`` lines), subscribed before this yields; stopped when the block ends."""
    with out.open("w") as sink:
        proc = subprocess.Popen(
            ["mosquitto_sub", "-h", broker.host, "-p", str(broker.port), "-q", "1", "-v",
             "-t", "occupy/+/sources/#", "-t", "probe"],
            stdout=sink, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            deadline = time.monotonic() + 10.0
            while "probe" not in out.read_text():  # subscribed once it hears its probe
                assert time.monotonic() < deadline and proc.poll() is None, "no mosquitto_sub"
                subprocess.run(["mosquitto_pub", "-h", broker.host, "-p", str(broker.port),
                                "-t", "probe", "-m", "x"], check=True, timeout=10)
                time.sleep(0.1)
            yield out
        finally:
            kill_group(proc)


def _radar_run(mission: Path, folder: Path, capture: bool) -> tuple[Run, list[str]]:
    with running_broker(folder) as broker, contextlib.ExitStack() as stack:
        lines = stack.enter_context(captured(broker, folder / "radar.txt")) if capture else None
        run = occupy_run(mission, folder / "run", "--mqtt", broker.url(), "--duration", "300",
                         speedup="max", timeout_s=240.0)
        time.sleep(0.2)  # the last marks reach mosquitto_sub
    return run, ([] if lines is None else lines.read_text().splitlines())


@pytest.mark.slow
@pytest.mark.broker
def test_the_paper_mission_seen_only_by_the_radar_is_destroyed_and_repeats(
        tmp_path: Path) -> None:
    mission_path = radar_mission(tmp_path / "paper_radar.toml")
    mission = load_mission(mission_path)
    folders = [tmp_path / "a", tmp_path / "b"]
    for folder in folders:
        folder.mkdir()
    with ThreadPoolExecutor(2) as pool:  # side by side: twice the load, the same answer
        futures = [pool.submit(_radar_run, mission_path, folder, k == 0)
                   for k, folder in enumerate(folders)]
        (first, lines), (second, _) = (f.result() for f in futures)
    for run in (first, second):
        report = run.report
        assert report is not None and run.returncode == 0, run.describe()
        assert report["lockstep"] is True
        assert report["outcome"] == "target_destroyed" and report["losses"] == [], run.describe()
        # Only the radar saw it: every report it sent believed, as a named surveillance source.
        assert not tlog_messages(run.folder / "flight.tlog", ["ADSB_VEHICLE"])
        sources = report["bus"]["sources"]
        assert sources["radar"]["lost_at_t_s"] is None
        assert report["tracks"]["rejected"] == {}
        assert report["tracks"]["target_updates"] == sources["radar"]["tracks"] > 0
        # ... and every one it sent arrived (the fleet's count, in the referee's truth.json)
        sent = report["referee"]["radar"]
        assert sent["dropped"] == 0 and sent["reports"] == sources["radar"]["tracks"]
        assert sent["marks"] >= report["mission_time_s"] / PERIOD_S
    # Lockstep: the radar's reports reached the ground station before it planned for their
    # time, so the two runs planned alike, cycle for cycle.
    assert first.cycles == second.cycles
    assert first.report is not None and second.report is not None
    assert first.report["releases"] == second.report["releases"]
    # What the radar sent (overheard on the broker): the tracks the ground station took,
    # each stamped with the mission time of a step's end, at 1 Hz less the dropouts.
    prefix = f"occupy/{mission.name}/sources/radar/"
    reports = [json.loads(line.split(" ", 1)[1]) for line in lines
               if line.startswith(prefix + "tracks/")]
    marks = [json.loads(line.split(" ", 1)[1])["t_s"] for line in lines
             if line.startswith(prefix + "mark")]
    assert len(reports) == first.report["bus"]["sources"]["radar"]["tracks"]
    stamps = [r["t_s"] for r in reports]
    assert stamps == sorted(stamps) and all(
        math.isclose(t * 10.0, round(t * 10.0), abs_tol=1e-6) for t in stamps)
    kill_t = first.report["kill_t_s"]
    assert stamps[-1] <= kill_t + PERIOD_S
    assert 0.7 * kill_t <= len(reports) <= kill_t + 1  # 1 Hz, 10 % lost
    assert marks[-1] >= kill_t and set(stamps) <= set(marks)


@pytest.mark.broker
def test_occupy_sim_free_running_publishes_the_target_without_mission_time(
        mosquitto: Broker, tmp_path: Path) -> None:
    mission = load_mission(PAPER_MISSION)
    with captured(mosquitto, tmp_path / "radar.txt") as lines:
        done = subprocess.run(
            [sys.executable, "-m", "sim_link", str(PAPER_MISSION), "--shared", "--ports",
             str(free_udp_ports(1)[0]), "--target-source", "radar", "--radar-mqtt",
             mosquitto.url(), "--radar-name", "east", "--speedup", "4", "--duration", "6"],
            capture_output=True, text=True, timeout=60)
        time.sleep(0.2)
        heard = lines.read_text().splitlines()
    assert done.returncode == 0, done.stderr
    said = [line for line in done.stdout.splitlines() if line.startswith("TARGET")]
    assert said and "ADSB_VEHICLE" not in said[0] and "radar 'east'" in said[0], done.stdout
    stats = json.loads(done.stdout.splitlines()[-1].removeprefix("radar: "))
    topic = f"occupy/{mission.name}/sources/east/tracks/{track_name(mission)}"
    bodies = [json.loads(line.split(" ", 1)[1]) for line in heard if line.startswith(topic)]
    # 6 mission seconds at 2 Hz; free running: dated by arrival (no t_s), and no marks.
    assert stats["dropped"] == 0 and len(bodies) == stats["published"] == stats["reports"]
    assert 10 <= len(bodies) <= 13, bodies
    assert all("t_s" not in b and b["speed_mps"] == mission.enemy.speed_mps for b in bodies)
    assert not [line for line in heard if "/mark" in line]
