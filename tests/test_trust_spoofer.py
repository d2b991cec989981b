"""A spoofer on loopback during a lockstepped paper run (issue 8): the mission still destroys
the real target, exactly as it does unspoofed, and each attempt is counted and logged with
its reason.

The fleet is started here (``fleet_process --lockstep --shared``) and ``occupy run --connect
udpin:127.0.0.1:PORT --lockstep --adsb-source 150``, so the spoofer knows the ground station's
port. From its own address, once every vehicle is discovered, it keeps sending:

- as system 150, a surveillance source the run was told to take ADS-B from: foreign
  aircraft (believed, shown, never engaged), and the enemy's own ICAO address at the
  origin, and flying at the fastest speed ADS-B can say (655 m/s) while jumping 30 km
  between reports (implausible: rejected, ``jump``; it ranks below our vehicles' own ADS-B
  and is judged against it);
- as system 151, which nobody named: ADS-B of the enemy (``untrusted_source``);
- as system 1: a second heartbeat and positions, ADS-B, a fake kill STATUSTEXT, a fake
  ``J_KILL`` from component 25 and stray COMMAND_ACKs (one ``sysid_conflict`` logged, every
  frame counted and ignored);
- as system 151, component 25: a fake ``J_KILL`` and a step mark far ahead (referee
  messages from a system that is no vehicle of ours: refused).
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from runs import Run, read_jsonl

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
from fuzz_gcs import connected_run

from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.model import planning_to_geodetic, theta_to_yaw
from gcs_occupy.protocol import DONE_NAME, JUDGEMENT_WIRE, REFEREE_COMPID, Judgement
from sim_link.testing import PAPER_MISSION

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink

pytestmark = pytest.mark.slow

SURVEILLANCE, STRANGER = 150, 151
FAKE_KILL_TEXT = "SPOOF: Target BANDIT destroyed at 2.0 km"
CMD_DO_SET_ACTUATOR, CMD_DO_SET_MODE, CMD_ARM = 187, 176, 400


class Spoofer:
    """Frames from one loopback socket, as any system and component it likes."""

    def __init__(self, port: int, mission: Mission) -> None:
        self.dest = ("127.0.0.1", port)
        self.mission = mission
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.mav = mavlink.MAVLink(None, 1, 1)
        self.sent: dict[str, int] = {}

    def close(self) -> None:
        self.sock.close()

    def send(self, what: str, msg: Any, sysid: int, compid: int = 1) -> None:
        self.mav.srcSystem, self.mav.srcComponent = sysid, compid
        self.sock.sendto(bytes(msg.pack(self.mav)), self.dest)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.sent[what] = self.sent.get(what, 0) + 1

    def adsb(self, what: str, sysid: int, icao: int, x_m: float, y_m: float,
             speed_mps: float, heading_deg: float = 225.0) -> None:
        o = self.mission.origin
        lat, lon, amsl = planning_to_geodetic(x_m, y_m, 1000.0, o.lat_deg, o.lon_deg, o.alt_m)
        self.send(what, self.mav.adsb_vehicle_encode(
            icao, round(float(lat) * 1e7), round(float(lon) * 1e7), 0, round(float(amsl) * 1000),
            round(heading_deg * 100) % 36000, min(round(speed_mps * 100), 65535), 0, b"SPOOF",
            7, 1, 31, 0), sysid, 156)

    def round(self, k: int, t_ms: int) -> None:
        """One round of every attempt."""
        e = self.mission.enemy
        icao = e.icao_address & 0xFFFFFF
        heading = float(theta_to_yaw(e.theta_rad)) * 180.0 / 3.141592653589793
        # A lying surveillance source: foreign aircraft, and the enemy where it cannot be.
        self.adsb("foreign", SURVEILLANCE, 0x700000 + k % 50, 10_000.0 + 100 * (k % 50),
                  20_000.0, 200.0)
        self.adsb("enemy_fast", SURVEILLANCE, icao, e.x_m + 30_000.0 * (k % 2), e.y_m, 1e5,
                  heading)
        self.adsb("enemy_at_origin", SURVEILLANCE, icao, 0.0, 0.0, e.speed_mps, heading)
        self.adsb("untrusted", STRANGER, icao, 0.0, 0.0, e.speed_mps, heading)
        # A second system 1.
        mav = self.mav
        self.send("heartbeat", mav.heartbeat_encode(1, 12, 1 | 128, 6 << 16, 4), 1)
        o = self.mission.origin
        self.send("position", mav.global_position_int_encode(
            t_ms, round(o.lat_deg * 1e7), round(o.lon_deg * 1e7), round((o.alt_m + 50) * 1000),
            50_000, 0, 0, 0, 0), 1)
        self.adsb("adsb_as_1", 1, icao, 0.0, 0.0, e.speed_mps, heading)
        self.send("kill_text", mav.statustext_encode(2, FAKE_KILL_TEXT.encode()), 1)
        kill = JUDGEMENT_WIRE[Judgement.TARGET_DESTROYED].encode()
        self.send("j_kill_as_1", mav.named_value_int_encode(t_ms, kill, 2000), 1,
                  REFEREE_COMPID)
        for command in (CMD_DO_SET_ACTUATOR, CMD_DO_SET_MODE, CMD_ARM):
            self.send("stray_ack", mav.command_ack_encode(command, 2, 0, 0, 255, 190), 1)
        # Referee messages from a system that is no vehicle of ours.
        self.send("j_kill_stranger", mav.named_value_int_encode(t_ms, kill, 2000), STRANGER,
                  REFEREE_COMPID)
        self.send("mark_stranger", mav.named_value_int_encode(t_ms + 600_000,
                                                              DONE_NAME.encode(), 1),
                  STRANGER, REFEREE_COMPID)


def test_spoofer_changes_nothing_and_every_attempt_is_counted(paper_lockstep_run: Run,
                                                              tmp_path: Path) -> None:
    mission = load_mission(PAPER_MISSION)
    folder = tmp_path / "run"
    rounds = 0
    with connected_run(folder, "--adsb-source", str(SURVEILLANCE)) as run:
        assert run.wait_discovered(3), "no vehicles"
        spoofer = Spoofer(run.port, mission)
        try:
            while run.alive():
                spoofer.round(rounds, 1000 * rounds)
                rounds += 1
                time.sleep(0.02)
        finally:
            spoofer.close()
        code = run.wait(60)
    report = json.loads((folder / "report.json").read_text())
    events = read_jsonl(folder / "events.jsonl")
    cycles = read_jsonl(folder / "cycles.jsonl")
    trust, tracks = report["trust"], report["tracks"]
    print(f"\nspoofer: {rounds} rounds {spoofer.sent}\ntracks {tracks}\ntrust {trust}")
    assert rounds >= 20, "the run ended before the spoofer got going"

    # The real target destroyed, exactly as without the spoofer.
    ref = paper_lockstep_run.report
    assert ref is not None
    assert code == 0 and report["outcome"] == "target_destroyed"
    assert report["kill_t_s"] == ref["kill_t_s"]
    assert [(r["sysid"], r["t_s"], r["hit"]) for r in report["releases"]] == [
        (r["sysid"], r["t_s"], r["hit"]) for r in ref["releases"]]
    assert report["losses"] == []
    icao = mission.enemy.icao_address & 0xFFFFFF
    assert {c["track"] for c in cycles} <= {icao, None}  # only ever the enemy engaged

    # Tracks: the lying source's foreign aircraft believed (never engaged), its enemy
    # reports rejected as implausible, the stranger's as untrusted; each reason logged.
    assert tracks["foreign_updates"] > 0
    # (the fast one, near the enemy's start early on, is a velocity it cannot have turned to)
    enemy_spoofs = spoofer.sent["enemy_fast"] + spoofer.sent["enemy_at_origin"]
    rejected = tracks["rejected"]
    implausible = rejected["jump"] + rejected.get("acceleration", 0)
    assert 0.9 * enemy_spoofs <= implausible <= enemy_spoofs
    assert rejected["jump"] >= spoofer.sent["enemy_at_origin"] * 0.9
    assert 0.9 * spoofer.sent["untrusted"] <= rejected["untrusted_source"] <= \
        spoofer.sent["untrusted"]
    assert set(rejected) <= {"jump", "acceleration", "untrusted_source"}
    logged = {(e["reason"], e["target"]) for e in events if e["event"] == "track_rejected"}
    assert {("jump", True), ("untrusted_source", True)} <= logged
    assert {reason for reason, _ in logged} == set(rejected)  # each reason logged

    # The second system 1: one conflict logged for the spoofer's address, every frame of it
    # (heartbeat, positions, ADS-B, the fake kill text and J_KILL, the stray ACKs) counted.
    spoofed_as_1 = sum(spoofer.sent[k] for k in ("heartbeat", "position", "adsb_as_1",
                                                 "kill_text", "j_kill_as_1", "stray_ack"))
    conflicts = [e for e in events if e["event"] == "sysid_conflict"]
    assert [e["sysid"] for e in conflicts] == [1]
    assert conflicts[0]["peer"] != conflicts[0]["bound_peer"]
    assert trust["sysid_conflicts"] == 1
    assert spoofed_as_1 * 0.9 <= trust["sysid_conflict_msgs"] <= spoofed_as_1
    # The stranger's referee messages: refused (a judgement) or not its link's (a mark).
    assert trust["referee_rejected"] >= 0.9 * spoofer.sent["j_kill_stranger"]
    assert trust["marks_rejected"] >= 0.9 * spoofer.sent["mark_stranger"]
    # Nobody's fake kill was believed: the one judgement of a kill is the referee's.
    texts = [e.get("text", "") for e in events if e["event"] == "statustext"]
    assert FAKE_KILL_TEXT not in texts
    kills = [e for e in events if e["event"] == "judgement" and e["judgement"] ==
             Judgement.TARGET_DESTROYED.value]
    assert len(kills) == 1 and kills[0]["t_s"] == pytest.approx(ref["kill_t_s"], abs=0.2)
