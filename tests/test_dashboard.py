"""The dashboard: every field at 160 columns, a compact layout at 40, colours, refresh rate,
link quality (degraded is not lost) and the trust pane (what was refused or dropped).

Real parts throughout: a Decision from the paper mission's planner, VehicleSnapshots with
real Positions, a Track, the trust counters of a real run's ground station, track table and
bus, rendered to a recording rich Console.
"""

from __future__ import annotations

import asyncio
import dataclasses
import io
import math
import re
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from gcs_occupy import dashboard
from gcs_occupy.link.convert import Position, Track
from gcs_occupy.link.station import VehicleSnapshot
from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.model import planning_to_geodetic, theta_to_yaw
from gcs_occupy.planner import Planner, TrackState, VehicleState
from gcs_occupy.runview import Snapshot

MISSION_PATH = Path(__file__).resolve().parents[1] / "missions" / "paper_6_3.toml"
ANSI = {"green": "\x1b[32m", "yellow": "\x1b[33m", "red": "\x1b[31m"}


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION_PATH)


def make_snapshot(mission: Mission, P: tuple[float, ...] | None = None) -> Snapshot:
    vehicles = [VehicleState(u.sysid, u.x_m, u.y_m, u.alt_m, u.theta_rad, u.speed_mps,
                             missiles_left=mission.ours.missiles) for u in mission.uavs]
    e, o = mission.enemy, mission.origin
    decision = Planner(mission).plan(
        vehicles, [TrackState(e.icao_address, e.x_m, e.y_m, e.alt_m, e.theta_rad,
                              e.speed_mps, 0.4)], 12.5)
    assert len(decision.uavs) == len(mission.uavs)
    if P is not None:  # the same real decision with chosen P values (for the colours)
        decision = dataclasses.replace(decision, uavs=tuple(
            dataclasses.replace(u, P=p) for u, p in zip(decision.uavs, P, strict=True)))
    snaps = {}
    for u in mission.uavs:
        lat, lon, amsl = planning_to_geodetic(u.x_m, u.y_m, u.alt_m, o.lat_deg, o.lon_deg,
                                              o.alt_m)
        pos = Position(12.0, float(lat), float(lon), float(amsl), u.x_m, u.y_m, u.alt_m,
                       u.speed_mps, u.theta_rad, 0.0)
        snaps[u.sysid] = VehicleSnapshot(
            sysid=u.sysid, flavour="ardupilot" if u.sysid == 3 else "px4",
            mode="OFFBOARD" if u.sysid != 3 else "GUIDED", armed=True, link_ok=True,
            heartbeat_age_s=0.9, position=pos, gps_ok=True, landed_state=2,
            guided=True, setpoint_age_s=0.1 * u.sysid, link_age_s=0.2 * u.sysid,
            link_quality="degraded" if u.sysid == 2 else "ok",
            loss_pct={1: 0.0, 2: 21.4}.get(u.sysid), latency_s=0.15 if u.sysid == 2 else None)
    lat, lon, _ = planning_to_geodetic(e.x_m, e.y_m, e.alt_m, o.lat_deg, o.lon_deg, o.alt_m)
    track = Track(e.icao_address, e.x_m, e.y_m, e.alt_m, e.theta_rad, e.speed_mps,
                  float(lat), float(lon), "BANDIT", "mqtt")
    events = [{"t_s": 3.4, "event": "planner", "text": "phase CONNECT->ARM_TAKEOFF"},
              {"t_s": 5.0, "event": "bus", "state": "connected"},
              {"t_s": 9.1, "event": "operator_command", "command": "pause", "source": "mqtt"}]
    return Snapshot(mission, t_s=12.5, wall_s=1.25, speedup=10.0, decision=decision,
                    vehicles=snaps, tracks=[(track, 0.4, False)], events=events,
                    bus_state="connected")


def record(snapshot: Snapshot, width: int) -> Console:
    console = Console(record=True, width=width, file=io.StringIO(), color_system="standard")
    console.print(dashboard.render(snapshot, width))
    return console


def test_wide_layout_has_every_field(mission: Mission) -> None:
    snap = make_snapshot(mission)
    text = record(snap, 160).export_text(clear=False)
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 160
    # Banner: phase, mission time, speed-up, bus, fleet total threat.
    d = snap.decision
    assert d is not None
    banner = lines[0]
    fleet_threat = sum(u.threat for u in d.uavs)
    for item in (d.phase.value, "t=   12.5 s", "x10", "bus: connected",
                 f"fleet threat {fleet_threat:.2f}"):
        assert item in banner, item
    # Vehicles: every column, every vehicle's values.
    for col in ("id", "flavour", "mode", "arm", "link", "pos km", "alt", "v", "hdg", "role",
                "sp"):
        assert col in text, col
    for u in mission.uavs:
        row = next(line for line in lines if line.startswith(f"{u.sysid} ")
                   or line.startswith(f" {u.sysid} "))
        for value in ("ardupilot" if u.sysid == 3 else "px4",
                      "GUIDED" if u.sysid == 3 else "OFFBOARD",
                      f"{0.2 * u.sysid:.1f}s", f"{u.x_m / 1000:.1f},{u.y_m / 1000:.1f}",
                      f"{u.alt_m:.0f}", f"{u.speed_mps:.0f}",
                      f"{math.degrees(float(theta_to_yaw(u.theta_rad))):.0f}", u.role,
                      f"{0.1 * u.sysid:.1f}"):
            assert value in row, (value, row)
    # Target track: id, position, compass heading, speed, age, source.
    e = mission.enemy
    for value in (f"{e.icao_address:06X}", f"{e.x_m / 1000:.1f},{e.y_m / 1000:.1f}",
                  f"{math.degrees(float(theta_to_yaw(e.theta_rad))):.0f}",
                  f"{e.speed_mps:.0f}", "0.4s", "mqtt", "src", "age"):
        assert value in text, value
    # Indices per UAV: m, D, Ta, Tr, Tv, Tsd, S, threat, T, W, P now and best.
    for col in ("UAV", " m ", "D km", "Ta", "Tr", "Tv", "Tsd", " S ", "threat", " T ", " W ",
                " P ", "P best", "task"):
        assert col in text, col
    header = next(line for line in lines if "Tsd" in line)
    assert header.split() == ["UAV", "m", "D", "km", "Ta", "Tr", "Tv", "Tsd", "S", "threat",
                              "T", "W", "P", "P", "best", "task"]
    relative_T = (mission.ours.aerial_index * 3 / 2 - mission.enemy.side.aerial_index / 2) / (
        mission.ours.aerial_index * 3 / 2)
    for ud in d.uavs:
        row = next(line for line in lines if line.split()[:1] == [
            f"{ud.sysid}{'*' if ud.role == 'leader' else ''}"] and "." in line.split()[2])
        cells = row.split()
        assert cells[1] == f"{int(ud.m):+d}"
        assert cells[2] == f"{ud.distance_m / 1000:.2f}"
        assert cells[3:10] == [f"{getattr(ud, k):.2f}" for k in ("Ta", "Tr", "Tv", "Tsd", "S",
                                                               "threat")] + [
            f"{relative_T:.2f}"]
        assert cells[10] == f"{ud.W:.2f}"
        assert cells[11] == f"{ud.P:.3f}"
        assert cells[13] == ud.task
    # W = b1 T + b2 S (the paper's b1 = b2 = 0.5) - the T shown is the model's.
    assert abs(d.uavs[0].W - (0.5 * relative_T + 0.5 * d.uavs[0].S)) < 1e-6
    # Events pane.
    assert "events" in text and "phase CONNECT->ARM_TAKEOFF" in text
    assert "bus: state=connected" in text and "operator_command" in text


def test_compact_layout_at_40_columns(mission: Mission) -> None:
    snap = make_snapshot(mission)
    text = record(snap, 40).export_text(clear=False)
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 40
    assert "…" not in text  # nothing cut mid-value
    d = snap.decision
    assert d is not None
    for value in (d.phase.value, "12.5 s", "x10", "OFFBOARD", "GUIDED", "0.0,5.0", "7.0,0.0",
                  "lead", "wing", f"{mission.enemy.icao_address:06X}", "50.0,50.0", "mqtt",
                  "events"):
        assert value in text, value
    for u in d.uavs:
        assert f"{u.distance_m / 1000:.2f}" in text
        assert f"{u.S:.2f}" in text and f"{u.threat:.2f}" in text and f"{u.P:.3f}" in text
    assert "Tsd" not in text and "flavour" not in text  # the compact column set


def test_p_colour_coding(mission: Mission) -> None:
    release = mission.planner.p_release
    assert release == pytest.approx(0.55)
    assert dashboard.p_style(0.55, release) == "green"
    assert dashboard.p_style(0.9, release) == "green"
    assert dashboard.p_style(0.549, release) == "yellow"
    assert dashboard.p_style(0.5, release) == "yellow"
    assert dashboard.p_style(0.499, release) == "red"
    assert dashboard.p_style(math.nan, release) == "dim"
    snap = make_snapshot(mission, P=(0.812, 0.523, 0.111))
    for width in (160, 40):
        styled = record(snap, width).export_text(clear=False, styles=True)
        assert f"{ANSI['green']}0.812" in styled
        assert f"{ANSI['yellow']}0.523" in styled
        assert f"{ANSI['red']}0.111" in styled
    # link ages: green when ok, amber when the link loses frames (UAV 2 here)
    styled = record(snap, 160).export_text(clear=False, styles=True)
    assert re.search(re.escape(ANSI["green"]) + r" *0\.2s", styled)
    assert re.search(re.escape(ANSI["yellow"]) + r" *0\.4s deg", styled)
    assert re.search(re.escape(ANSI["yellow"]) + r" *21%", styled)  # its loss, amber too


class FakeTime:
    """Wall time for the dashboard that moves only when it sleeps; sleep ``late`` oversleeps
    by ``late_by_s`` (a slow terminal), and the last one never returns (until cancelled)."""

    def __init__(self, sleeps: int, late: int, late_by_s: float) -> None:
        self.t, self.limit = 1000.0, sleeps
        self.asked: list[float] = []
        self.late, self.late_by_s = late, late_by_s
        self.done = asyncio.Event()

    def now(self) -> float:
        return self.t

    async def sleep(self, dt: float) -> None:
        self.asked.append(dt)
        if len(self.asked) == self.limit:
            self.done.set()
            await asyncio.Event().wait()
        self.t += dt + (self.late_by_s if len(self.asked) == self.late else 0.0)
        await asyncio.sleep(0)


def test_publish_does_not_render_and_run_refreshes_at_its_rate(mission: Mission) -> None:
    snap = make_snapshot(mission)
    out = io.StringIO()
    fake = FakeTime(sleeps=8, late=3, late_by_s=0.6)
    board = dashboard.Dashboard(Console(file=out, width=120, force_terminal=True),
                                refresh_hz=4.0, now=fake.now, sleep=fake.sleep)
    for _ in range(50):  # the run's cycles: no frame, no output
        board.publish(snap)
    assert board.frames == 0 and out.getvalue() == ""
    assert board.snapshot is snap

    async def run_until_done() -> int:
        task = asyncio.create_task(board.run())
        await fake.done.wait()
        frames = board.frames
        board.publish(snap)  # publishing while it runs is still just a reference swap
        assert board.frames == frames
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return frames

    frames = asyncio.run(run_until_done())
    assert frames == 1 + len(fake.asked)  # the first frame, then one per period
    # One period (4 Hz) between frames; after the slow one, the next frame at once and the
    # schedule restarts from there (no burst to catch up).
    assert fake.asked == pytest.approx([0.25, 0.25, 0.25, 0.0, 0.25, 0.25, 0.25, 0.25])
    assert board.frames == frames + 1  # the final frame on the way out
    assert "FORM_UP" in out.getvalue() and "threat" in out.getvalue()


# -- link quality and trust --------------------------------------------------------------------
def row_of(text: str, sysid: int) -> list[str]:
    return next(line.split() for line in text.splitlines()
                if line.split()[:2] in ([str(sysid), "px4"], [str(sysid), "ardupilot"]))


def test_a_degraded_link_shows_its_loss_and_latency_and_is_not_lost(mission: Mission) -> None:
    snap = make_snapshot(mission)
    lost = dataclasses.replace(snap.vehicles[3], link_ok=False, link_quality="lost",
                               link_age_s=4.2, loss_pct=None)
    snap.vehicles[3] = lost
    text = record(snap, 160).export_text(clear=False)
    for col in ("link", "loss", "lat"):
        assert col in text.splitlines()[3].split(), col
    assert row_of(text, 1)[4:7] == ["0.2s", "0%", "—"]  # ok: no word, loss 0, no latency yet
    assert row_of(text, 2)[4:8] == ["0.4s", "deg", "21%", "150ms"]  # degraded: loss, latency
    assert row_of(text, 3)[4:7] == ["4.2s", "lost", "—"]
    styled = record(snap, 160).export_text(clear=False, styles=True)
    assert re.search(re.escape("\x1b[1;31m") + r" *4\.2s lost", styled)  # red, bold
    compact = record(snap, 40).export_text(clear=False)
    assert "0.4s deg" in compact and "4.2s lost" in compact
    assert max(len(line) for line in compact.splitlines()) <= 40


@pytest.fixture
def trust_snapshot(mission: Mission, tmp_path: Path) -> tuple[Snapshot, dict[str, Any]]:
    """The snapshot's ``trust`` as a run makes it (Engagement.trust_view): a real ground
    station's counters (with a signing key), the run's track table after it refused reports
    from a stranger, too fast and from the future, and the bus surface's figures."""
    from gcs_occupy.bus import MqttBus, parse_bus_url
    from gcs_occupy.clock import LockstepClock
    from gcs_occupy.link.station import GroundStation
    from gcs_occupy.operator import MqttSurface
    from gcs_occupy.record import RunRecorder
    from gcs_occupy.service import Engagement, RunOptions

    clock = LockstepClock(math.inf)
    run = Engagement(mission, RunOptions(str(MISSION_PATH)), RunRecorder(tmp_path / "run"),
                     clock)
    station = GroundStation(mission.origin, clock, signing_passphrase="trust pane",
                            signing_state_dir=tmp_path / "state")
    station.counters.update(sysid_conflicts=1, sysid_conflict_msgs=42, acks_not_for_us=5,
                            referee_rejected=2)
    assert station.signature_check is not None
    station.signature_check.counts.update(unsigned=12, bad_signature=7)
    run.backend = station
    e, o = mission.enemy, mission.origin
    lat, lon, _ = planning_to_geodetic(e.x_m, e.y_m, e.alt_m, o.lat_deg, o.lon_deg, o.alt_m)
    enemy = Track(e.icao_address, e.x_m, e.y_m, e.alt_m, e.theta_rad, e.speed_mps,
                  float(lat), float(lon), "BANDIT", "adsb")
    run.on_track(enemy, 200)  # not one of ours, not a named source
    body = {"lat_deg": float(lat), "lon_deg": float(lon), "alt_m": e.alt_m,
            "heading_deg": 225.0, "speed_mps": 530.0}
    assert run.external_track(str(e.icao_address), {**body, "speed_mps": 1e5}) is not None
    assert run.external_track(str(e.icao_address), {**body, "t_s": 60.0}) is not None
    surface = MqttSurface("mqtt://127.0.0.1:1883")
    surface.bus = MqttBus(parse_bus_url("mqtt://127.0.0.1:1883"), mission.name,
                          on_command=lambda name, body: None, on_track=lambda i, b: None)
    surface.bus.inbox_dropped, surface.bus.tracks_rejected = 380, 3
    run.counter_sources.append((surface.name, surface.counters))
    trust = run.trust_view()
    run.recorder.finish(run.report("timeout"), "")
    snap = make_snapshot(mission)
    snap.trust = trust
    return snap, trust


def test_the_trust_pane_shows_every_refusal_and_drop(
        trust_snapshot: tuple[Snapshot, dict[str, Any]]) -> None:
    snap, trust = trust_snapshot
    assert set(trust) == {"link", "tracks", "bus"}
    assert trust["tracks"]["rejected"] == {"future": 1, "speed": 1, "untrusted_source": 1}
    text = record(snap, 160).export_text(clear=False)
    pane = text[text.index("trust"):text.index("events")]
    flat = " ".join(pane.replace("│", " ").split())
    for item in ("tracks: rejected future 1, rejected speed 1, rejected untrusted_source 1,"
                 " evicted 0, expired 0, foreign 0",
                 "link: sysid conflicts 1, conflicting msgs 42, ACKs not for us 5, marks refused 0,"
                 " judgements refused 2, bad frames 0, handler errors 0, unsigned 12,"
                 " bad signature 7, replay 0, stale signed 0, peers evicted 0,"
                 " peers expired 0, TCP writes dropped 0",
                 "bus: inbox dropped 380, commands dropped 0, tracks refused 3,"
                 " outbox dropped 0"):
        assert item in flat, (item, flat)
    # Every counter of the link's trust figures that is a refusal or a drop is shown.
    shown = {label for _, items in dashboard.trust_items(trust) for label, _ in items}
    assert len(shown) == sum(len(items) for _, items in dashboard.trust_items(trust))
    info = {"signed_ok", "parsers"}
    assert len([k for k in trust["link"] if k not in info]) == len(
        next(items for group, items in dashboard.trust_items(trust) if group == "link"))
    styled = record(snap, 160).export_text(clear=False, styles=True)
    assert f"{ANSI['yellow']}380" in styled and f"{ANSI['yellow']}7" in styled
    assert "\x1b[2m0" in styled  # zeros dimmed


def test_the_compact_trust_pane_shows_only_what_was_refused(
        trust_snapshot: tuple[Snapshot, dict[str, Any]], mission: Mission) -> None:
    snap, _ = trust_snapshot
    text = record(snap, 40).export_text(clear=False)
    assert max(len(line) for line in text.splitlines()) <= 40
    pane = text[text.index("trust"):text.index("events")]
    flat = " ".join(pane.replace("│", " ").split())
    for item in ("rejected speed 1", "sysid conflicts 1", "conflicting msgs 42", "unsigned 12",
                 "bad signature 7", "inbox dropped 380", "tracks refused 3"):
        assert item in flat, (item, flat)
    for zero in ("replay", "evicted", "commands dropped", "marks refused"):
        assert zero not in flat, zero
    quiet = make_snapshot(mission)  # a run that refused nothing says so
    assert "nothing refused or dropped" in record(quiet, 40).export_text(clear=False)
