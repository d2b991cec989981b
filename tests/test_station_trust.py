"""What the ground station believes, and from whom: identity, ACKs addressed to us, signing.

Real MAVLink 2 frames over loopback UDP from pymavlink peers (``tests/peers.py``) and the
bundled fleet in-process; the station runs on a clock the test moves, so nothing here
depends on how fast the machine is.
"""

from __future__ import annotations

import asyncio
import dataclasses
import hashlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from peers import ORIGIN, MavPeer, at, delivered, station, until
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_occupy.clock import LockstepClock, MissionClock
from gcs_occupy.link import encode
from gcs_occupy.link import station as gcs_station
from gcs_occupy.link.convert import Track
from gcs_occupy.link.station import CommandTimeout, GroundStation
from gcs_occupy.mission import load_mission
from gcs_occupy.signing import forget_shared_states, signing_key
from gcs_occupy.tracks import TrackTable
from sim_link import transport as sim_transport
from sim_link.fleet import run_fleet
from sim_link.testing import PAPER_MISSION, AsyncGcs, free_udp_ports

HEX_KEY = "00112233445566778899aabbccddeeff" * 2
PASSPHRASE = "occupy trust test"
CHANGE_SPEED = 178
SPOOF_LAT = ORIGIN.lat_deg + 0.5


def events(sink: list[dict[str, Any]], kind: str) -> list[dict[str, Any]]:
    return [e for e in sink if e["event"] == kind]


@pytest.fixture
def fleet_state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """The in-process fleet's signing state in a folder of this test's own (tests that
    move timestamps must not leave them to the next test)."""
    folder = tmp_path / "fleet-state"
    monkeypatch.setenv("OCCUPY_STATE_DIR", str(folder))
    forget_shared_states()
    yield folder
    forget_shared_states()


# -- identity -----------------------------------------------------------------------------
@pytest.mark.parametrize("other_link", [False, True], ids=["same-port", "other-link"])
async def test_a_second_sysid_1_is_reported_once_per_source_and_ignored(other_link: bool
                                                                        ) -> None:
    log: list[dict[str, Any]] = []
    clock = LockstepClock()
    async with station(clock, links=2, on_event=log.append) as (gcs, ports):
        real = await MavPeer.open(ports[0])
        real.heartbeat()
        real.position(0.0)
        assert await until(lambda: 1 in gcs.vehicles)
        spoof_port = ports[1] if other_link else ports[0]
        spoofers = [await MavPeer.open(spoof_port), await MavPeer.open(spoof_port)]
        seen_lat = []
        for k in range(20):
            for s in spoofers:
                s.heartbeat()
                s.position(0.1 * k, lat_deg=SPOOF_LAT)
                s.ack(encode.CMD_COMPONENT_ARM_DISARM)
            real.position(0.1 * k)
            await delivered(gcs, 1 + 3 * len(spoofers))
            snap = gcs.snapshots()[1]
            assert snap.position is not None
            seen_lat.append(snap.position.lat_deg)
        # The spoofers' position never reached the snapshot.
        assert max(abs(lat - ORIGIN.lat_deg) for lat in seen_lat) < 1e-6
        conflicts = events(log, "sysid_conflict")
        assert len(conflicts) == 2  # once per source, however many frames it sent
        assert {c["peer"] for c in conflicts} == {f"{h}:{p}" for h, p in
                                                  (s.address for s in spoofers)}
        assert all(c["sysid"] == 1 and c["bound_peer"] == "{}:{}".format(*real.address)
                   for c in conflicts)
        counts = gcs.trust_counters()
        assert counts["sysid_conflicts"] == 2
        assert counts["sysid_conflict_msgs"] == 2 * 20 * 3
        # Commands still go to the real vehicle only, and a spoofer's ACK (addressed to
        # us, as a spoofer would) does not complete them.
        vehicle = gcs.vehicles[1]
        assert vehicle.peer == real.address
        task = asyncio.create_task(vehicle.command(encode.arm(1), timeout_s=0.5, retries=0))
        assert await until(lambda: any(m.get_type() == "COMMAND_LONG" for m in real.received))
        for s in spoofers:
            s.ack(encode.CMD_COMPONENT_ARM_DISARM)
        await delivered(gcs, len(spoofers))
        await asyncio.sleep(0)
        assert not task.done()
        assert not any(m.get_type() == "COMMAND_LONG" for s in spoofers for m in s.received)
        real.ack(encode.CMD_COMPONENT_ARM_DISARM)
        assert await asyncio.wait_for(task, 2.0) == 0
        # Strangers on the vehicle's link are not sent our traffic once it is bound (a link
        # with no vehicle yet still greets whoever speaks on it: that is discovery).
        for t in (1.0, 2.0, 3.0):
            await at(clock, t)
        assert await until(lambda: sum(m.get_type() == "HEARTBEAT" for m in real.received) >= 3)
        greeted = any(m.get_type() == "HEARTBEAT" for s in spoofers for m in s.received)
        assert greeted is other_link
        for p in (real, *spoofers):
            p.close()


@pytest.mark.parametrize(("target", "compid"), [
    ((254, 190), 1), ((255, 191), 1), ((1, 1), 1), ((255, 190), 2),
], ids=["other-system", "other-component", "to-itself", "from-a-camera"])
async def test_stray_command_acks_do_not_complete_a_command(target: tuple[int, int],
                                                            compid: int) -> None:
    clock = LockstepClock()
    async with station(clock) as (gcs, ports):
        real = await MavPeer.open(ports[0])
        real.heartbeat()
        assert await until(lambda: 1 in gcs.vehicles)
        # From the vehicle's own address (so only the ACK rule can refuse them).
        stray = mavlink.MAVLink(None, 1, compid)
        task = asyncio.create_task(gcs.vehicles[1].command(encode.arm(1), timeout_s=1.0,
                                                           retries=0))
        await asyncio.sleep(0)
        for _ in range(3):
            real.send_raw(stray.command_ack_encode(encode.CMD_COMPONENT_ARM_DISARM, 0, 0, 0,
                                                   *target).pack(stray))
        await delivered(gcs, 3)
        assert not task.done()
        assert gcs.trust_counters()["acks_not_for_us"] == 3
        await at(clock, 1.5)  # the command's time-out, in mission time
        with pytest.raises(CommandTimeout):
            await task
        real.close()


@pytest.mark.parametrize("target", [(255, 190), (255, 0), (0, 0)])
async def test_acks_addressed_to_us_complete_a_command(target: tuple[int, int]) -> None:
    async with station() as (gcs, ports):
        real = await MavPeer.open(ports[0])
        real.heartbeat()
        assert await until(lambda: 1 in gcs.vehicles)
        task = asyncio.create_task(gcs.vehicles[1].command(encode.arm(1), timeout_s=1.0,
                                                           retries=0))
        await asyncio.sleep(0)
        real.ack(encode.CMD_COMPONENT_ARM_DISARM, 0, *target)
        assert await asyncio.wait_for(task, 2.0) == 0
        assert gcs.trust_counters()["acks_not_for_us"] == 0
        real.close()


async def test_step_marks_come_from_one_source_per_link() -> None:
    async with station() as (gcs, ports):
        fleet = await MavPeer.open(ports[0], compid=25)
        stranger = await MavPeer.open(ports[0], compid=25)
        fleet.send(fleet.mav.named_value_int_encode(100, b"LS_DONE", 1))
        assert await until(lambda: gcs.marked_until() == pytest.approx(0.1))
        stranger.send(stranger.mav.named_value_int_encode(90_000, b"LS_DONE", 2))
        assert await until(lambda: gcs.trust_counters()["marks_rejected"] == 1)
        assert gcs.marked_until() == pytest.approx(0.1)
        fleet.close()
        stranger.close()


# -- signing ------------------------------------------------------------------------------
def test_one_key_derivation_for_both_sides() -> None:
    assert sim_transport.signing_key is signing_key is gcs_station.signing_key
    assert signing_key(HEX_KEY) == bytes.fromhex(HEX_KEY)
    assert signing_key(PASSPHRASE) == hashlib.sha256(PASSPHRASE.encode()).digest()
    assert signing_key("zz" * 32) == hashlib.sha256(b"zz" * 32).digest()  # not hex: a phrase


@pytest.mark.parametrize("key_text", [HEX_KEY, PASSPHRASE], ids=["64-hex", "passphrase"])
async def test_fleet_and_station_agree_on_the_same_key_text(key_text: str, tmp_path: Path,
                                                            fleet_state: Path) -> None:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=2.0,
                         signing_key=key_text) as fleet:
        gcs = GroundStation(ORIGIN, MissionClock(2.0), signing_passphrase=key_text,
                            signing_state_dir=tmp_path)
        try:
            for port in ports:
                await gcs.add_link(f"udpin:127.0.0.1:{port}")
            await gcs.start()
            assert await gcs.wait_for_vehicles(3, timeout_s=10.0) == [1, 2, 3]
            await gcs.vehicles[2].command(encode.command_long(2, CHANGE_SPEED, 1, 320.0, -1))
            assert fleet.world.state.cmd_speed_mps[1] == 320.0
            counts = gcs.trust_counters()
            assert counts["signed_ok"] > 0
            assert counts["signing_bad_signature_rejected"] == 0
            assert counts["signing_unsigned_rejected"] == 0
            links = fleet.stats()["links"]
            assert links["rx_signed_ok"] >= 1 and links.get("rx_badsig_rejected", 0) == 0
        finally:
            await gcs.close()


async def test_unsigned_and_wrongly_signed_frames_are_refused_and_counted(tmp_path: Path
                                                                          ) -> None:
    key = signing_key(PASSPHRASE)
    async with station(signing_passphrase=PASSPHRASE, signing_state_dir=tmp_path) as (
            gcs, ports):
        unsigned = await MavPeer.open(ports[0], sysid=1)
        wrong = await MavPeer.open(ports[0], sysid=2, key=signing_key("not the key"))
        good = await MavPeer.open(ports[0], sysid=3, key=key)
        for _ in range(5):
            unsigned.heartbeat()
            wrong.heartbeat()
            good.heartbeat()
        assert await until(lambda: gcs.trust_counters()["signed_ok"] == 5)
        assert await until(lambda: gcs.trust_counters()["signing_bad_signature_rejected"] == 5)
        counts = gcs.trust_counters()
        assert counts["signing_unsigned_rejected"] == 5
        assert sorted(gcs.vehicles) == [3]
        for p in (unsigned, wrong, good):
            p.close()


async def test_a_signed_frame_replayed_after_a_restart_is_refused(tmp_path: Path) -> None:
    key = signing_key(HEX_KEY)
    kept = tmp_path / "kept"
    async with station(signing_passphrase=HEX_KEY, signing_state_dir=kept) as (gcs, ports):
        vehicle = await MavPeer.open(ports[0], key=key)
        for k in range(5):
            vehicle.heartbeat()
            vehicle.position(0.1 * k)
        assert await until(lambda: gcs.trust_counters()["signed_ok"] == 10)
        assert 1 in gcs.vehicles
    captured = list(vehicle.frames)
    vehicle.close()

    async def replay(state: Path) -> dict[str, int]:
        async with station(signing_passphrase=HEX_KEY, signing_state_dir=state) as (gcs, ports):
            attacker = await MavPeer.open(ports[0])
            for frame in captured:
                attacker.send_raw(frame)
            counts = gcs.trust_counters
            assert await until(lambda: counts()["signed_ok"] + counts()["signing_replay_rejected"]
                               == len(captured))
            attacker.close()
            return {**counts(), "discovered": len(gcs.vehicles)}

    # The restarted station remembers the streams' timestamps: every frame is a replay.
    after_restart = await replay(kept)
    assert after_restart["signing_replay_rejected"] == len(captured)
    assert after_restart["discovered"] == 0
    # Without the kept state (QGroundControl's gap) the same replay would be believed.
    forgetful = await replay(tmp_path / "fresh")
    assert forgetful["signed_ok"] == len(captured) and forgetful["discovered"] == 1


async def test_a_command_replayed_to_a_restarted_fleet_is_refused(
        fleet_state: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    key = signing_key(HEX_KEY)
    frames: list[bytes] = []
    async with run_fleet(PAPER_MISSION, ports=free_udp_ports(3), speedup=2.0,
                         signing_key=HEX_KEY) as fleet:
        gcs = AsyncGcs(fleet.endpoints[0].pymavlink, key=key)
        try:
            assert await gcs.wait("HEARTBEAT", timeout_s=5) is not None
            gcs.conn.mav.set_send_callback(lambda m, *_a, **_k: frames.append(
                bytes(m.get_msgbuf())))
            ack = await gcs.command(CHANGE_SPEED, 1, 350.0, -1)
            assert ack is not None and ack.result == 0
        finally:
            gcs.close()
    command = next(f for f in frames if f[7] | f[8] << 8 | f[9] << 16 == 76)  # COMMAND_LONG
    forget_shared_states()  # what a new process starts with: only the file

    async def replay_to_new_fleet() -> tuple[float, int]:
        async with run_fleet(PAPER_MISSION, ports=free_udp_ports(3), speedup=2.0,
                             signing_key=HEX_KEY) as fleet:
            attacker = AsyncGcs(fleet.endpoints[0].pymavlink)
            try:
                assert await attacker.wait("HEARTBEAT", timeout_s=5) is not None
                attacker.conn.write(command)
                await attacker.collect(0.5)
                links = fleet.stats()["links"]
                return (float(fleet.world.state.cmd_speed_mps[0]),
                        links.get("rx_replay_rejected", 0))
            finally:
                attacker.close()

    assert list(fleet_state.glob("signing-fleet-*.json"))  # what the restart read
    speed, replays = await replay_to_new_fleet()
    assert replays == 1 and speed != 350.0
    # The control: a fleet without the kept state obeys the captured command.
    monkeypatch.setenv("OCCUPY_STATE_DIR", str(fleet_state / "fresh"))
    forget_shared_states()
    speed, replays = await replay_to_new_fleet()
    assert replays == 0 and speed == 350.0


async def test_a_restarted_station_signs_above_its_last_run(tmp_path: Path,
                                                           fleet_state: Path) -> None:
    """A station whose last run signed ahead of the clock (a peer's clock ahead, or its own
    clock stepped back) restarts above that timestamp, so the still-running fleet takes its
    commands; without the kept state every command is refused as a replay."""
    ports = free_udp_ports(3)
    kept = tmp_path / "kept"

    async def connect(state: Path) -> GroundStation:
        gcs = GroundStation(ORIGIN, MissionClock(2.0), signing_passphrase=PASSPHRASE,
                            signing_state_dir=state)
        for port in ports:
            await gcs.add_link(f"udpin:127.0.0.1:{port}")
        await gcs.start()
        assert await gcs.wait_for_vehicles(3, timeout_s=10.0) == [1, 2, 3]
        return gcs

    async with run_fleet(PAPER_MISSION, ports=ports, speedup=2.0,
                         signing_key=PASSPHRASE) as fleet:
        first = await connect(kept)
        for mav in first._senders.values():
            mav.signing.timestamp += 300 * 100_000  # five minutes ahead of the clock
        await first.vehicles[1].command(encode.command_long(1, CHANGE_SPEED, 1, 330.0, -1))
        await first.close()
        second = await connect(kept)
        try:
            await second.vehicles[1].command(encode.command_long(1, CHANGE_SPEED, 1, 340.0,
                                                                 -1))
            assert fleet.world.state.cmd_speed_mps[0] == 340.0
        finally:
            await second.close()
        replays = fleet.stats()["links"].get("rx_replay_rejected", 0)
        forgetful = await connect(tmp_path / "fresh")
        try:
            with pytest.raises(CommandTimeout):
                await forgetful.vehicles[1].command(
                    encode.command_long(1, CHANGE_SPEED, 1, 350.0, -1), timeout_s=0.3,
                    retries=1)
            assert fleet.world.state.cmd_speed_mps[0] == 340.0
            assert fleet.stats()["links"]["rx_replay_rejected"] > replays
        finally:
            await forgetful.close()


def test_the_targets_report_relayed_by_every_vehicle_is_one_measurement() -> None:
    mission = load_mission(PAPER_MISSION)
    updates: list[float] = []

    class CountingFilter:  # what the table feeds its filter: one update per measurement
        def update(self, t_s: float, *_: float) -> None:
            updates.append(t_s)

        def predict(self, t_s: float) -> tuple[float, float, float, float]:
            return 0.0, 0.0, 0.0, 0.0

    table = TrackTable(target_id=7, track_filter=CountingFilter)  # type: ignore[arg-type]
    report = Track(7, 50_000.0, 50_000.0, 5_000.0, 3.9, 530.0, mission.origin.lat_deg,
                   mission.origin.lon_deg, "TGT", "adsb")
    for _ in mission.uavs:  # each of our vehicles forwards the same report
        assert table.update(report, 10.0) is None
    assert updates == [10.0] and table.relayed == len(mission.uavs) - 1
    moved = dataclasses.replace(report, x_m=50_053.0)  # the next report: a measurement
    table.update(moved, 10.1)
    table.update(moved, 10.6)  # the same values later: a target standing still, measured
    assert updates == [10.0, 10.1, 10.6] and table.target_updates == 3
    assert table.counters()["relayed"] == len(mission.uavs) - 1
