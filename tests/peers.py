"""Scripted pymavlink systems on loopback UDP, for the ground station's trust and link tests.

A :class:`MavPeer` is one MAVLink system (its own sysid, component, sequence numbers and,
with a key, signing) on its own UDP socket, sending to a ground station's ``udpin`` port:
a vehicle, a spoofer claiming a vehicle's sysid, a stray ACK sender. It packs real MAVLink 2
frames (``frames`` keeps every one it packed, sent or dropped), and records what the ground
station sends back.

:func:`lockstep_station` gives a :class:`GroundStation` on a :class:`LockstepClock` the test
moves by hand (:func:`at`), so time-dependent behaviour (link loss, loss windows, TIMESYNC
round trips) is exact: no wall-clock waits decide anything.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from gcs_occupy.clock import AnyClock, LockstepClock, settle
from gcs_occupy.link.station import GroundStation
from gcs_occupy.mission import Origin
from gcs_occupy.ports import free_udp_ports

ORIGIN = Origin(47.397742, 8.545594, 488.0)
PX4_AUTOPILOT, FIXED_WING = 12, 1
SENSOR_GPS = 0x20


class MavPeer(asyncio.DatagramProtocol):
    """One MAVLink system on its own loopback socket, talking to ``dest``."""

    def __init__(self, dest: tuple[str, int], sysid: int = 1, compid: int = 1,
                 key: bytes | None = None, loss: float = 0.0, seed: int = 0) -> None:
        self.dest = dest
        self.sysid = sysid
        self.mav = mavlink.MAVLink(None, sysid, compid)
        self.mav.robust_parsing = True
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        self.loss = loss
        self.rng = random.Random(seed)
        self.frames: list[bytes] = []  # every frame packed, sent or not
        self.sent = 0
        self.received: list[Any] = []
        self.on_message: Callable[[Any], None] | None = None
        self.transport: asyncio.DatagramTransport | None = None

    @classmethod
    async def open(cls, port: int, **kw: Any) -> MavPeer:
        loop = asyncio.get_running_loop()
        peer = cls(("127.0.0.1", port), **kw)
        await loop.create_datagram_endpoint(lambda: peer, local_addr=("127.0.0.1", 0))
        return peer

    @property
    def address(self) -> tuple[str, int]:
        assert self.transport is not None
        host, port = self.transport.get_extra_info("sockname")[:2]
        return str(host), int(port)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        for msg in self.mav.parse_buffer(data) or []:
            if msg.get_type() == "BAD_DATA":
                continue
            self.received.append(msg)
            if self.on_message is not None:
                self.on_message(msg)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()

    # -- sending ------------------------------------------------------------------------
    def send(self, msg: Any) -> bytes:
        """Pack ``msg`` (using a sequence number) and send it, unless the link loses it."""
        frame = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256  # pack() leaves it to send(), as it does
        self.frames.append(frame)
        if self.loss and self.rng.random() < self.loss:
            return frame
        self.send_raw(frame)
        return frame

    def send_raw(self, frame: bytes) -> None:
        assert self.transport is not None
        self.transport.sendto(frame, self.dest)
        self.sent += 1

    def heartbeat(self) -> bytes:
        # PX4 fixed wing, armed, custom mode AUTO.LOITER.
        return self.send(self.mav.heartbeat_encode(FIXED_WING, PX4_AUTOPILOT, 1 | 128,
                                                   4 << 16 | 3 << 24, 4))

    def position(self, t_s: float, lat_deg: float = ORIGIN.lat_deg,
                 lon_deg: float = ORIGIN.lon_deg, alt_m: float = 1000.0) -> bytes:
        return self.send(self.mav.global_position_int_encode(
            int(t_s * 1000), round(lat_deg * 1e7), round(lon_deg * 1e7),
            round((ORIGIN.alt_m + alt_m) * 1000), round(alt_m * 1000), 20000, 0, 0, 9000))

    def sys_status(self, gps_healthy: bool) -> bytes:
        health = 0xFFFF if gps_healthy else 0xFFFF & ~SENSOR_GPS
        return self.send(self.mav.sys_status_encode(0xFFFF, 0xFFFF, health, 100, 12000, 0, 90,
                                                    0, 0, 0, 0, 0, 0))

    def gps_raw(self, fix_type: int) -> bytes:
        return self.send(self.mav.gps_raw_int_encode(0, fix_type, round(ORIGIN.lat_deg * 1e7),
                                                     round(ORIGIN.lon_deg * 1e7), 0, 100, 100,
                                                     0, 0, 12))

    def ack(self, command: int, result: int = 0, target_system: int = 255,
            target_component: int = 190) -> bytes:
        return self.send(self.mav.command_ack_encode(command, result, 0, 0, target_system,
                                                     target_component))


async def until(predicate: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Yield to the loop until ``predicate()`` (datagrams on loopback take microseconds;
    the bound only keeps a broken test from hanging)."""
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            return False
        await asyncio.sleep(0.002)
    return True


async def delivered(station: GroundStation, count: int) -> None:
    """Until the station has taken ``count`` more datagrams' worth of frames in."""
    target = station.counters["received"] + count
    assert await until(lambda: station.counters["received"] >= target), "frames not received"


async def at(clock: LockstepClock, t_s: float) -> None:
    """Move the station's mission clock to ``t_s`` and let everything due run."""
    clock.advance_to(t_s)
    await settle()
    await asyncio.sleep(0)


@contextlib.asynccontextmanager
async def station(clock: AnyClock | None = None, links: int = 1, **kw: Any
                  ) -> AsyncIterator[tuple[GroundStation, list[int]]]:
    """A started ground station listening on ``links`` loopback UDP ports."""
    gcs = GroundStation(ORIGIN, clock or LockstepClock(), **kw)
    ports = free_udp_ports(links)
    try:
        for port in ports:
            await gcs.add_link(f"udpin:127.0.0.1:{port}")
        await gcs.start()
        yield gcs, ports
    finally:
        await gcs.close()


def state_dir(tmp_path: Path, name: str = "state") -> Path:
    folder = tmp_path / name
    folder.mkdir(exist_ok=True)
    return folder
