"""Floods (issue 8): tracks, MQTT messages and UDP peers by the thousand; memory bounded,
counters correct, the mission still flown and its cycles on time.

- 10,000 foreign tracks a second through the service's ``on_track`` (in process): the table
  never holds more than its cap, the target is never evicted and is the planner's only
  track, every report is counted once; untrusted and implausible floods are counted and
  logged a bounded number of times; memory stops growing.
- The bus's inbox (aiomqtt's incoming queue) stays bounded and keeps room for commands.
- A burst of MQTT messages on ``tracks/<id>`` against a real mosquitto during a lockstepped
  ``occupy run --speedup max``: the mission completes and the counters account for every
  message the run received.
- 1,000 UDP peers sending to the ground station's ``udpin`` port of a lockstepped run: the
  mission completes; the peers are bounded (``transport.MAX_PEERS``).
- A free-running 1x run under 10,000 ADS-B tracks a second from a named surveillance
  source: cycles on time, counted as late cycles (no wall-clock assertion).
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import socket
import sys
import time
import tracemalloc
from pathlib import Path
from typing import Any

import aiomqtt
import pytest
from broker import Broker
from runs import PAPER_MISSION, Run, load_run, occupy_process, read_jsonl
from test_tracks_trust import _engagement, target_id, track

from gcs_occupy.bus import COMMAND_RESERVE, INBOX_LIMIT, MqttBus, parse_bus_url
from gcs_occupy.link.transport import MAX_PEERS
from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.model import planning_to_geodetic
from gcs_occupy.tracks import LOGGED_REJECTIONS, TRACK_CAP

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
from fuzz_gcs import connected_run, udp_socket_state

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink

FOREIGN = 0x400000


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(PAPER_MISSION)


# -- in process ------------------------------------------------------------------------
def test_ten_thousand_foreign_tracks_a_second_through_on_track(mission: Mission,
                                                               tmp_path: Path) -> None:
    run = _engagement(mission, tmp_path)
    clock, tid = run.clock, target_id(mission)
    per_cycle = 1000  # 10,000 a second at 10 Hz
    rng = random.Random(8)
    seconds = 3
    for cycle in range(10 * seconds):
        t = 0.1 * (cycle + 1)
        clock.advance_to(t)
        if cycle % 5 == 0:  # the real target, at the fleet's 2 Hz
            run.on_track(track(tid), 1)
        for k in range(per_cycle):
            ident = FOREIGN + cycle * per_cycle + k
            run.on_track(track(ident, rng.uniform(-50e3, 50e3), rng.uniform(-50e3, 50e3),
                               v_mps=rng.uniform(50.0, 300.0)), 1 + k % 3)
        assert len(run.tracks) <= TRACK_CAP
        states = run._track_states(t)
        assert [s.track_id for s in states] == [tid]  # never a foreign one
        assert len(run.snapshot.tracks) <= 6  # the target and a few others, for people
    flood = per_cycle * 10 * seconds
    c = run.tracks.counters()
    assert c["held"] == TRACK_CAP
    assert c["foreign_updates"] == c["foreign_admitted"] == flood
    assert c["evicted"] == flood - (TRACK_CAP - 1)
    assert c["target_updates"] == 2 * seconds and c["rejected"] == {}
    assert [e["event"] for e in run.snapshot.events] == ["track_table_full"]
    run.recorder.finish(run.report("timeout"), "")


def test_untrusted_and_implausible_floods_are_counted_and_logged_boundedly(
        mission: Mission, tmp_path: Path) -> None:
    run = _engagement(mission, tmp_path)
    tid = target_id(mission)
    run.on_track(track(tid), 1)
    for k in range(10_000):
        run.on_track(track(FOREIGN + k), 200)  # a system we never discovered
        run.on_track(track(FOREIGN + k, v_mps=1e5), 2)  # ours, but no aircraft flies so
    run.on_track(track(tid, 0.0, 0.0), 3)  # the target "at the origin": a jump
    assert run.tracks.rejected == {"untrusted_source": 10_000, "speed": 10_000, "jump": 1}
    assert len(run.tracks) == 1
    logged = [e for e in run.snapshot.events if e["event"] == "track_rejected"]
    assert len(logged) == LOGGED_REJECTIONS + 1  # the target's jump always logged
    assert logged[-1]["target"] is True and logged[-1]["reason"] == "jump"
    est = run.tracks.engaged(0.0)
    assert est is not None and est.track.x_m == pytest.approx(50_000.0)
    run.recorder.finish(run.report("timeout"), "")


def test_memory_stops_growing_under_a_flood(mission: Mission, tmp_path: Path) -> None:
    run = _engagement(mission, tmp_path)

    def flood(start: int, count: int) -> None:
        for k in range(count):
            run.on_track(track(FOREIGN + start + k), 1)

    tracemalloc.start()
    try:
        flood(0, 2_000)  # the table is full from here on, all it holds traced
        before, _ = tracemalloc.get_traced_memory()
        flood(2_000, 10_000)
        after, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # 10,000 more tracks held would be megabytes; a full table replaces what it holds.
    assert after - before < 64 * 1024, f"grew {after - before} bytes"
    assert len(run.tracks) == TRACK_CAP - 1  # the last place is kept for the target
    run.recorder.finish(run.report("timeout"), "")


def _message(topic: str, payload: bytes = b"{}") -> aiomqtt.Message:
    return aiomqtt.Message(topic, payload, 0, False, 0, None)


def test_the_bus_inbox_is_bounded_and_keeps_room_for_commands() -> None:
    bus = MqttBus(parse_bus_url("mqtt://127.0.0.1:1"), "m", on_command=lambda n, b: None,
                  on_track=lambda i, b: None)
    inbox = bus._inbox_type()(maxsize=INBOX_LIMIT)
    for k in range(5000):
        inbox.put_nowait(_message(f"occupy/m/tracks/{k}"))
    assert inbox.qsize() == INBOX_LIMIT - COMMAND_RESERVE
    assert bus.inbox_dropped == 5000 - (INBOX_LIMIT - COMMAND_RESERVE)
    for _ in range(COMMAND_RESERVE + 7):
        inbox.put_nowait(_message("occupy/m/cmd"))
    assert inbox.qsize() == INBOX_LIMIT
    assert bus.commands_dropped == 7
    assert bus.inbound_counters()["inbox_dropped"] == bus.inbox_dropped


def test_oversized_and_malformed_tracks_are_refused_and_counted() -> None:
    seen: list[str] = []
    bus = MqttBus(parse_bus_url("mqtt://127.0.0.1:1"), "m", on_command=lambda n, b: None,
                  on_track=lambda i, b: seen.append(i) or None)
    assert bus._handle("occupy/m/tracks/1", b'{"lat_deg": 1, "pad": "' + b"x" * 5000 + b'"}') \
        is None
    assert bus._handle("occupy/m/tracks/2", b"not json") is None
    assert bus._handle("occupy/m/tracks/3", b'{"lat_deg": 1}') is None
    assert seen == ["3"]
    assert bus.inbound_counters() | {"received": 0} == {
        "received": 0, "tracks_received": 3, "tracks_rejected": 2, "inbox_dropped": 0,
        "commands_dropped": 0}


# -- against real processes -------------------------------------------------------------
PREFIX = "occupy/paper_6_3"
BURST = 20_000


def _geodetic(mission: Mission, x_m: float, y_m: float, alt_m: float) -> tuple[float, ...]:
    o = mission.origin
    lat, lon, amsl = planning_to_geodetic(x_m, y_m, alt_m, o.lat_deg, o.lon_deg, o.alt_m)
    return float(lat), float(lon), float(amsl)


def burst_messages(mission: Mission, seed: int = 5) -> tuple[list[tuple[str, bytes]],
                                                            dict[str, int]]:
    """``BURST`` messages on ``tracks/<id>``, one tenth each of: implausible speed, a time
    from the future, malformed JSON and the target's own id at the origin (a jump); the
    rest plausible foreign aircraft near the fleet."""
    rng = random.Random(seed)
    out, kinds = [], dict.fromkeys(("foreign", "speed", "future", "malformed", "jump"), 0)
    for k in range(BURST):
        lat, lon, amsl = _geodetic(mission, rng.uniform(-40e3, 40e3), rng.uniform(-40e3, 40e3),
                                   rng.uniform(500.0, 9000.0))
        body: dict[str, Any] = {"lat_deg": lat, "lon_deg": lon, "alt_m": amsl,
                                "heading_deg": rng.uniform(0, 360), "speed_mps": 220.0}
        topic = f"{PREFIX}/tracks/{100_000 + k}"
        kind = ("speed", "future", "malformed", "jump")[k % 10 - 6] if k % 10 >= 6 else "foreign"
        if kind == "speed":
            body["speed_mps"] = 1e5
        elif kind == "future":
            body["t_s"] = 1e6
        elif kind == "jump":
            topic = f"{PREFIX}/tracks/0x{target_id(mission):06X}"
            lat, lon, amsl = _geodetic(mission, 0.0, 0.0, mission.enemy.alt_m)
            body.update(lat_deg=lat, lon_deg=lon, alt_m=amsl, speed_mps=mission.enemy.speed_mps)
        kinds[kind] += 1
        payload = b"{not json" if kind == "malformed" else json.dumps(body).encode()
        out.append((topic, payload))
    return out, kinds


async def _wait_phase(client: aiomqtt.Client, phases: set[str], timeout_s: float) -> None:
    async with asyncio.timeout(timeout_s):
        async for message in client.messages:
            body = json.loads(bytes(message.payload))  # type: ignore[arg-type]
            if body.get("phase") in phases:
                return


@pytest.mark.slow
@pytest.mark.broker
async def test_mqtt_burst_during_a_lockstepped_run(mosquitto: Broker, mission: Mission,
                                                   paper_lockstep_run: Run,
                                                   tmp_path: Path) -> None:
    messages, kinds = burst_messages(mission)
    out = tmp_path / "run"
    with occupy_process(PAPER_MISSION, out, "--mqtt", mosquitto.url(), speedup="max") as proc:
        done = asyncio.create_task(asyncio.to_thread(proc.communicate, timeout=240))
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as client:
            await client.subscribe(f"{PREFIX}/state", qos=1)
            await _wait_phase(client, {"FORM_UP", "TRACK"}, 60)
            for topic, payload in messages:
                await client.publish(topic, payload, qos=0)
        await done
    run = load_run(Run([], out, proc.returncode, "", "", 0.0))
    report = run.report
    assert report is not None, run.describe()
    bus, tracks = report["bus"], report["tracks"]
    print(f"\nMQTT burst of {BURST}: bus {bus}\ntracks {tracks}")
    # The mission is the unflooded one: the same kill, the same releases.
    ref = paper_lockstep_run.report
    assert ref is not None
    assert report["outcome"] == "target_destroyed", run.describe()
    assert report["kill_t_s"] == ref["kill_t_s"]
    assert [r["sysid"] for r in report["releases"]] == [r["sysid"] for r in ref["releases"]]
    # Every message the run took in is accounted for, once.
    received, rejected, dropped = bus["tracks_received"], bus["tracks_rejected"], \
        bus["inbox_dropped"]
    assert received + dropped <= BURST  # (the broker may drop some of a QoS 0 burst too)
    # Whether the burst outruns the receiver depends on the machine (a fast one drains it),
    # so the drops are not asserted here: the bounded inbox's exact drop count is proven by
    # test_the_bus_inbox_is_bounded_and_keeps_room_for_commands.
    assert received >= INBOX_LIMIT - COMMAND_RESERVE
    assert received == rejected + tracks["foreign_updates"] + tracks["superseded"]
    table_rejected = sum(tracks["rejected"].values())
    assert rejected - table_rejected <= kinds["malformed"]  # refused by the bus: malformed
    assert set(tracks["rejected"]) == {"speed", "future", "jump"}
    assert tracks["rejected"]["jump"] <= kinds["jump"]
    assert tracks["foreign_updates"] <= kinds["foreign"]
    assert tracks["held"] <= TRACK_CAP and tracks["evicted"] > 0


def _peer_frames(k: int) -> bytes:
    """What one of the 1,000 peers sends: a ground station's heartbeat, an ADS-B report of
    an aircraft of its own, and junk."""
    mav = mavlink.MAVLink(None, srcSystem=100 + k % 100, srcComponent=190)
    hb = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)  # MAV_TYPE_GCS, AUTOPILOT_INVALID
    adsb = mav.adsb_vehicle_encode(0x500000 + k, int(47.4e7), int(8.55e7), 0, 1_500_000,
                                   9000, 20000, 0, b"PEER", 7, 1, 31, 0).pack(mav)
    return bytes(hb) + bytes(adsb) + random.Random(k).randbytes(40)


@pytest.mark.slow
def test_a_thousand_udp_peers_on_the_udpin_port(paper_lockstep_run: Run,
                                                tmp_path: Path) -> None:
    folder = tmp_path / "run"
    with connected_run(folder) as run:
        assert run.wait_discovered(3), "no vehicles"
        first = udp_socket_state(run.port)
        peers = 0
        while peers < 1000 and run.alive():
            socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(50)]
            try:
                for sock in socks:
                    sock.bind(("127.0.0.1", 0))
                    sock.sendto(_peer_frames(peers), ("127.0.0.1", run.port))
                    peers += 1
            finally:
                for sock in socks:
                    sock.close()
            time.sleep(0.01)
        time.sleep(0.5)  # the last datagrams read before the count
        last = udp_socket_state(run.port)
        code = run.wait(240)
    report = json.loads((folder / "report.json").read_text())
    ref = paper_lockstep_run.report
    assert ref is not None
    print(f"\n1,000 UDP peers: {peers} sent; tracks {report['tracks']}; "
          f"trust {report['trust']}")
    assert peers == 1000
    assert code == 0 and report["outcome"] == "target_destroyed"
    assert report["kill_t_s"] == ref["kill_t_s"]
    assert report["tracks"]["rejected"].get("untrusted_source", 0) > 0
    assert report["tracks"]["foreign_updates"] == 0
    # Peers and their parsers bounded (the link's cap), the vehicles' own never forgotten.
    trust = report["trust"]
    # (a closed socket's port may come back: at most 1,000 distinct peers, the fleet apart)
    forgotten = trust["peers_evicted"] + trust["peers_expired"]
    assert trust["parsers"] <= MAX_PEERS + 1
    # every peer the kernel delivered is forgotten but the last MAX_PEERS (a loaded machine
    # drops some datagrams: counted by the kernel; a reused port is the same peer again)
    assert first is not None and last is not None
    drops = last[1] - first[1]
    assert 1000 - drops - MAX_PEERS - 10 <= forgotten <= 1000 - (trust["parsers"] - 1), drops
    assert trust["handler_errors"] == 0


def _flood_frames(mission: Mission, count: int, sysid: int) -> list[bytes]:
    """``count`` ADS-B reports of distinct aircraft near the fleet, from ``sysid`` (an ADS-B
    receiver, component 156), packed some twenty to a datagram."""
    rng = random.Random(3)
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=156)
    frames = []
    for k in range(count):
        lat, lon, amsl = _geodetic(mission, rng.uniform(-60e3, 60e3), rng.uniform(-60e3, 60e3),
                                   rng.uniform(500.0, 9000.0))
        frames.append(bytes(mav.adsb_vehicle_encode(
            0x600000 + k, round(lat * 1e7), round(lon * 1e7), 0, round(amsl * 1000),
            rng.randrange(36000), 22000, 0, b"FLOOD", 7, 1, 31, 0).pack(mav)))
        mav.seq = (mav.seq + 1) & 0xFF
    return [b"".join(frames[i:i + 20]) for i in range(0, len(frames), 20)]


@pytest.mark.slow
def test_cycles_on_time_at_1x_under_ten_thousand_tracks_a_second(mission: Mission,
                                                                  tmp_path: Path) -> None:
    """Free running at 1x for 20 mission seconds, 10,000 ADS-B tracks a second from a named
    surveillance source: the late cycles counted (the run's own measure), not wall time."""
    rate, source, flood_s = 10_000, 77, 8.0
    datagrams = _flood_frames(mission, rate, source)  # one second's worth, sent each second
    per_tick = len(datagrams) // 100  # every 10 ms, as a steady stream arrives
    folder = tmp_path / "run"
    sent = 0
    with connected_run(folder, "--adsb-source", str(source), "--duration", "11",
                       speedup="1", lockstep=False) as run:
        assert run.wait_discovered(3), "no vehicles"
        first = udp_socket_state(run.port)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            start = time.monotonic()
            tick = 0
            while time.monotonic() - start < flood_s and run.alive():
                k = (tick % 100) * per_tick
                for d in datagrams[k:k + per_tick]:
                    sock.sendto(d, ("127.0.0.1", run.port))
                sent += per_tick
                tick += 1
                time.sleep(max(0.0, start + 0.01 * tick - time.monotonic()))
        time.sleep(0.5)  # the last datagrams read before the count
        last = udp_socket_state(run.port)
        code = run.wait(120)
    report = json.loads((folder / "report.json").read_text())
    tracks = report["tracks"]
    drops = None if first is None or last is None else last[1] - first[1]
    print(f"\n1x under {rate} tracks/s: {20 * sent} sent in {sent} datagrams ({drops} dropped "
          f"by the kernel), cycles {report['cycles']}, late {report['late_cycles']} "
          f"({report['late_fraction']:.1%}); tracks {tracks}")
    assert code in (0, 1) and report["outcome"] == "timeout"
    assert tracks["held"] <= TRACK_CAP
    assert drops is not None
    # Every report that reached the ground station is in the table's count, once (the
    # kernel's drops also count the fleet's datagrams to that socket).
    assert 20 * (sent - drops) <= tracks["foreign_updates"] <= 20 * sent
    assert tracks["foreign_updates"] % 20 == 0  # whole datagrams: none half parsed
    # A quarter at least got in, on a loaded machine too (the kernel drops what waits too
    # long while the cores are busy elsewhere; on a quiet one, none).
    assert tracks["foreign_updates"] > 0.25 * 20 * sent
    assert tracks["evicted"] == tracks["foreign_admitted"] - (TRACK_CAP - 1)
    assert tracks["target_updates"] > 0
    # Nothing of the flood was refused; only, perhaps, our vehicles' first reports of the
    # target, which may come before their heartbeat has made them known.
    assert set(tracks["rejected"]) <= {"untrusted_source"}
    refused = [e for e in read_jsonl(folder / "events.jsonl") if e["event"] == "track_rejected"]
    assert all(e["target"] and e["t_s"] < 2.0 for e in refused), refused
    assert report["cycles"] >= 80
    # Without the cap every cycle would be late (20,000 tracks cost 590 ms a cycle); a
    # loaded machine makes the odd one late.
    assert report["late_fraction"] <= 0.05, report
