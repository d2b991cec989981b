"""The ground station's command layer against a scripted pymavlink vehicle on real UDP.

The vehicle is a few lines of pymavlink on a loopback socket: it sends heartbeats and
answers commands the way each test scripts it (drop, delay, deny, unsupported, NaN
parameters), so retries, time-outs and errors are exercised on real MAVLink bytes.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_occupy.clock import MissionClock
from gcs_occupy.link import encode
from gcs_occupy.link.station import (
    CommandDenied,
    CommandTimeout,
    CommandUnsupported,
    GroundStation,
    signing_key,
)
from gcs_occupy.mission import Origin

ORIGIN = Origin(47.397742, 8.545594, 488.0)
Script = Callable[[Any, int], int | None]  # (command message, attempt) -> result or None


@dataclass
class ScriptedVehicle(asyncio.DatagramProtocol):
    """A PX4-looking system 1 that answers COMMAND_LONG as ``script`` says."""

    script: Script
    delay_s: float = 0.0
    sysid: int = 1
    autopilot: int = 12
    key: bytes | None = None
    key_passphrase: str | None = None
    received: list[Any] = field(default_factory=list)
    attempts: dict[int, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.mav = mavlink.MAVLink(None, self.sysid, 1)
        self.mav.robust_parsing = True
        if self.key is not None:
            self.mav.signing.secret_key = self.key
            self.mav.signing.sign_outgoing = True
        self.transport: asyncio.DatagramTransport | None = None
        self.gcs: tuple[str, int] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                continue
            self.received.append(msg)
            if msg.get_type() == "COMMAND_LONG":
                attempt = self.attempts.get(msg.command, 0)
                self.attempts[msg.command] = attempt + 1
                result = self.script(msg, attempt)
                if result is not None:
                    ack = self.mav.command_ack_encode(msg.command, result, 0, 0, 255, 190)
                    asyncio.get_running_loop().call_later(
                        self.delay_s, self._send, ack.pack(self.mav), addr)

    def _send(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.transport is not None:
            self.transport.sendto(data, addr)

    def heartbeat(self, addr: tuple[str, int]) -> None:
        hb = self.mav.heartbeat_encode(1, self.autopilot, 1 | 128, 4 << 16 | 3 << 24, 4)
        self._send(hb.pack(self.mav), addr)


@contextlib.asynccontextmanager
async def station_and_vehicle(script: Script, **vehicle_kw: Any
                              ) -> AsyncIterator[tuple[GroundStation, ScriptedVehicle]]:
    loop = asyncio.get_running_loop()
    vehicle = ScriptedVehicle(script, **vehicle_kw)
    transport, _ = await loop.create_datagram_endpoint(lambda: vehicle,
                                                       local_addr=("127.0.0.1", 0))
    port = transport.get_extra_info("sockname")[1]
    passphrase = vehicle_kw.get("key_passphrase")
    gcs = GroundStation(ORIGIN, MissionClock(), signing_passphrase=passphrase)
    link = await gcs.add_link(f"udpout:127.0.0.1:{port}")
    await gcs.start()
    beat = asyncio.create_task(_beat(vehicle, link))
    try:
        assert await gcs.wait_for_vehicles(1, timeout_s=5.0) == [vehicle.sysid]
        yield gcs, vehicle
    finally:
        beat.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await beat
        await gcs.close()
        transport.close()


async def _beat(vehicle: ScriptedVehicle, link: Any) -> None:
    while True:
        vehicle.heartbeat(("127.0.0.1", link.local_port))
        await asyncio.sleep(0.2)


async def test_accepted_command_returns_and_sends_one_attempt() -> None:
    async with station_and_vehicle(lambda msg, attempt: 0) as (gcs, vehicle):
        await gcs.vehicles[1].arm()
        arms = [m for m in vehicle.received if m.get_type() == "COMMAND_LONG"
                and m.command == encode.CMD_COMPONENT_ARM_DISARM]
        assert len(arms) == 1 and arms[0].param1 == 1.0
        assert arms[0].target_system == 1


async def test_dropped_commands_are_retried_with_rising_confirmation() -> None:
    # The vehicle ignores the first two attempts, as a lossy link would.
    async with station_and_vehicle(lambda msg, attempt: None if attempt < 2 else 0) as (
        gcs, vehicle,
    ):
        await gcs.vehicles[1].command(encode.arm(1), timeout_s=0.2, retries=4)
        confirmations = [m.confirmation for m in vehicle.received
                         if m.get_type() == "COMMAND_LONG"
                         and m.command == encode.CMD_COMPONENT_ARM_DISARM]
        assert confirmations == [0, 1, 2]
        assert gcs.counters["command_retries"] == 2


async def test_silent_vehicle_times_out_with_a_clear_error() -> None:
    async with station_and_vehicle(lambda msg, attempt: None) as (gcs, _):
        with pytest.raises(CommandTimeout) as err:
            await gcs.vehicles[1].command(encode.arm(1), timeout_s=0.1, retries=2)
        assert "no COMMAND_ACK after 3 attempts" in str(err.value)
        assert err.value.sysid == 1 and err.value.command == encode.CMD_COMPONENT_ARM_DISARM


async def test_delayed_ack_within_timeout_is_accepted_without_retry() -> None:
    async with station_and_vehicle(lambda msg, attempt: 0, delay_s=0.15) as (gcs, vehicle):
        await gcs.vehicles[1].command(encode.arm(1), timeout_s=0.5, retries=2)
        assert vehicle.attempts[encode.CMD_COMPONENT_ARM_DISARM] == 1


@pytest.mark.parametrize(("result", "error", "word"), [
    (2, CommandDenied, "DENIED"), (4, CommandDenied, "FAILED"),
    (3, CommandUnsupported, "UNSUPPORTED"),
])
async def test_refusals_raise_precise_errors(result: int, error: type, word: str) -> None:
    async with station_and_vehicle(lambda msg, attempt: result) as (gcs, vehicle):
        with pytest.raises(error) as err:
            await gcs.vehicles[1].arm()
        assert word in str(err.value) and err.value.result == result
        # A refusal is an answer: no retries.
        assert vehicle.attempts[encode.CMD_COMPONENT_ARM_DISARM] == 1


async def test_in_progress_waits_for_the_final_ack() -> None:
    def script(msg: Any, attempt: int) -> int | None:
        return 5 if attempt == 0 else None

    async with station_and_vehicle(script) as (gcs, vehicle):
        task = asyncio.create_task(gcs.vehicles[1].command(encode.arm(1), timeout_s=0.3))
        await asyncio.sleep(0.4)
        assert not task.done()  # IN_PROGRESS is not the end
        final = vehicle.mav.command_ack_encode(encode.CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 255, 190)
        link = gcs.transports[0]
        vehicle._send(final.pack(vehicle.mav), ("127.0.0.1", link.local_port))  # type: ignore[attr-defined]
        assert await asyncio.wait_for(task, 2.0) == 0


async def test_temporarily_rejected_mode_change_is_retried() -> None:
    def script(msg: Any, attempt: int) -> int:
        return 1 if attempt < 2 else 0  # PX4 refuses OFFBOARD until setpoints flow

    async with station_and_vehicle(script) as (gcs, vehicle):
        await gcs.vehicles[1].set_mode("OFFBOARD")
        modes = [m for m in vehicle.received if m.get_type() == "COMMAND_LONG"
                 and m.command == encode.CMD_DO_SET_MODE]
        assert len(modes) == 3 and modes[-1].param2 == 6


async def test_weapon_release_uses_each_flavours_command() -> None:
    px4 = encode.weapon_release(1, "px4", channel=1)
    assert px4.fields["command"] == encode.CMD_DO_SET_ACTUATOR and px4.fields["param1"] == 1.0
    assert math.isnan(px4.fields["param2"])
    ardu = encode.weapon_release(1, "arduplane", channel=9)
    assert ardu.fields["command"] == encode.CMD_DO_SET_SERVO
    assert (ardu.fields["param1"], ardu.fields["param2"]) == (9.0, 1900.0)


async def test_signed_station_talks_only_to_a_signed_vehicle() -> None:
    key = signing_key("occupy-test")
    async with station_and_vehicle(lambda msg, attempt: 0, key=key,
                                   key_passphrase="occupy-test") as (gcs, vehicle):
        await gcs.vehicles[1].arm()
        assert vehicle.mav.signing.goodsig_count > 0


async def test_signed_station_ignores_an_unsigned_vehicle() -> None:
    loop = asyncio.get_running_loop()
    vehicle = ScriptedVehicle(lambda msg, attempt: 0)
    transport, _ = await loop.create_datagram_endpoint(lambda: vehicle,
                                                       local_addr=("127.0.0.1", 0))
    gcs = GroundStation(ORIGIN, MissionClock(), signing_passphrase="occupy-test")
    try:
        link = await gcs.add_link(f"udpout:127.0.0.1:{transport.get_extra_info('sockname')[1]}")
        for _ in range(5):
            vehicle.heartbeat(("127.0.0.1", link.local_port))  # type: ignore[attr-defined]
        assert await gcs.wait_for_vehicles(1, timeout_s=0.5) == []
        counts = gcs.trust_counters()
        assert counts["signing_unsigned_rejected"] >= 5 and counts["signed_ok"] == 0
    finally:
        await gcs.close()
        transport.close()
