"""A loopback UDP relay that records a link it does not own into the ``.tlog``.

MAVSDK owns its sockets, so to log every MAVLink message in and out of a MAVSDK-flown
vehicle the relay sits between the vehicle's link and MAVSDK: it takes the link's place
(``udpin`` or ``udpout``), hands MAVSDK a private loopback port, forwards datagrams both ways
unchanged and writes each message they carry to the tlog.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..ports import free_udp_ports
from .transport import LinkUrl

Peer = tuple[str, int]


class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, Peer], None]) -> None:
        self.on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.on_datagram(data, (addr[0], addr[1]))


class TlogRelay:
    """Vehicle link <-> MAVSDK on ``udpin://127.0.0.1:<inner_port>``, every message logged."""

    def __init__(self, url: LinkUrl, tlog: Callable[[bytes], None],
                 on_message: Callable[[Any], None] | None = None) -> None:
        if url.kind not in ("udpin", "udpout"):
            raise ValueError(f"the tlog relay handles UDP links, not {url.kind}")
        self.url = url
        self.tlog = tlog
        self.on_message = on_message  # every message from the vehicle, parsed
        self.inner_port = free_udp_ports(1)[0]
        self._vehicle: Peer | None = (url.host, url.port) if url.kind == "udpout" else None
        self._outer: asyncio.DatagramTransport | None = None
        self._inner: asyncio.DatagramTransport | None = None
        self._parsers = {"in": self._parser(), "out": self._parser()}

    @staticmethod
    def _parser() -> Any:
        mav = mavlink.MAVLink(None)
        mav.robust_parsing = True
        return mav

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://127.0.0.1:{self.inner_port}"

    def _log(self, direction: str, data: bytes) -> None:
        try:
            messages = self._parsers[direction].parse_buffer(data) or []
        except Exception:  # a malformed frame is forwarded all the same, just not logged
            return
        for msg in messages:
            if msg.get_type() != "BAD_DATA":
                self.tlog(bytes(msg.get_msgbuf()))
                if direction == "in" and self.on_message is not None:
                    self.on_message(msg)

    def _from_vehicle(self, data: bytes, addr: Peer) -> None:
        self._vehicle = addr
        self._log("in", data)
        if self._inner is not None:
            self._inner.sendto(data, ("127.0.0.1", self.inner_port))

    def _from_mavsdk(self, data: bytes, addr: Peer) -> None:
        self._log("out", data)
        if self._outer is not None and self._vehicle is not None:
            self._outer.sendto(data, self._vehicle)

    async def open(self) -> str:
        loop = asyncio.get_running_loop()
        local = (self.url.host, self.url.port) if self.url.kind == "udpin" else ("0.0.0.0", 0)
        self._outer, _ = await loop.create_datagram_endpoint(
            lambda: _Side(self._from_vehicle), local_addr=local)
        self._inner, _ = await loop.create_datagram_endpoint(
            lambda: _Side(self._from_mavsdk), local_addr=("127.0.0.1", 0))
        return self.mavsdk_url

    def close(self) -> None:
        for transport in (self._outer, self._inner):
            if transport is not None:
                transport.close()
