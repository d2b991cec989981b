"""Sockets for MAVLink: UDP in, UDP out and TCP, behind one small interface.

A transport delivers ``(bytes, peer)`` to its receiver and sends bytes to a peer (or to
every known peer). Connection strings follow pymavlink/MAVSDK habits: ``udpin:HOST:PORT``
(we listen; peers are learnt from what arrives), ``udpout:HOST:PORT`` (we send there), and
``tcp:HOST:PORT`` (we connect, and reconnect with back-off). ``udpin://HOST:PORT`` works too.

Bounded: a transport remembers at most :data:`MAX_PEERS` peers that are not *pinned* (the
``udpout`` address and every peer a vehicle was discovered on are pinned); a new one beyond
that evicts the least recently heard (``peers_evicted``), and one silent for
:data:`PEER_IDLE_S` is forgotten (``peers_expired``); the owner hears of both through
``on_forget`` and frees what it kept per peer. Once a peer is pinned, broadcasts go to the
pinned peers only, so strangers are never sent our traffic. A TCP write that would grow the
socket's unsent buffer past :data:`MAX_WRITE_BUFFER` is dropped (``tx_dropped_full``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import time
from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger(__name__)

Peer = tuple[str, int]
Receiver = Callable[[bytes, Peer], None]
KINDS = ("udpin", "udpout", "tcp")
MAX_PEERS = 64
"""Unpinned peers remembered per transport (each may have a parser at the station)."""
PEER_IDLE_S = 30.0
"""Wall seconds after which a silent unpinned peer is forgotten."""
MAX_WRITE_BUFFER = 1 << 20
"""Bytes a TCP socket may hold unsent before further writes are dropped."""


class LinkUrlError(ValueError):
    """A connection string we cannot use; the message says why."""


@dataclass(frozen=True)
class LinkUrl:
    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_link_url(url: str) -> LinkUrl:
    """``udpin:0.0.0.0:14550``, ``udpout://127.0.0.1:14540``, ``tcp:127.0.0.1:5760``."""
    text = url.strip()
    kind, sep, rest = text.partition(":")
    if not sep or kind not in KINDS:
        raise LinkUrlError(f"{url!r}: must start with one of {', '.join(k + ':' for k in KINDS)}")
    rest = rest.removeprefix("//")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise LinkUrlError(f"{url!r}: expected {kind}:HOST:PORT")
    try:
        port = int(port_text)
    except ValueError:
        raise LinkUrlError(f"{url!r}: port {port_text!r} is not a number") from None
    if not 0 < port < 65536:
        raise LinkUrlError(f"{url!r}: port {port} is out of range")
    return LinkUrl(kind, host, port)


MAX_DATAGRAM_BYTES = 1200
"""Frames queued for one peer are sent together up to this size (below any loopback or
Ethernet MTU)."""


class Transport:
    """One socket (or TCP stream) carrying MAVLink bytes."""

    def __init__(self, url: LinkUrl, receiver: Receiver) -> None:
        self.url = url
        self.receiver = receiver
        # peer -> wall time last heard, least recent first
        self.peers: OrderedDict[Peer, float] = OrderedDict()
        self.pinned: set[Peer] = set()
        self.on_forget: Callable[[Peer], None] | None = None
        self.counters: Counter[str] = Counter()
        self.bytes_in = 0
        self.bytes_out = 0
        self.send_errors = 0
        self.held = False
        """Queue what is sent until :meth:`flush` (lockstep: everything sent between two
        grants goes out with the second, one datagram per peer)."""

    async def open(self) -> None:
        raise NotImplementedError

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        raise NotImplementedError

    def flush(self) -> None:
        """Send what is queued now (a stream transport queues nothing)."""

    async def close(self) -> None:
        raise NotImplementedError

    def _deliver(self, data: bytes, peer: Peer) -> None:
        self.bytes_in += len(data)
        peers = self.peers
        if peer in peers:
            peers.move_to_end(peer)
        elif len(peers) - len(self.pinned) >= MAX_PEERS:
            self._evict_one()
        peers[peer] = time.monotonic()
        self.receiver(data, peer)

    def pin(self, peer: Peer) -> None:
        """Never forget ``peer`` (a vehicle's); broadcasts go to pinned peers from now on."""
        self.pinned.add(peer)
        self.peers.setdefault(peer, time.monotonic())

    def broadcast_peers(self) -> list[Peer]:
        return list(self.pinned) if self.pinned else list(self.peers)

    def _evict_one(self) -> None:
        victim = next((p for p in self.peers if p not in self.pinned), None)
        if victim is not None:
            self.counters["peers_evicted"] += 1
            self._forget(victim)

    def _forget(self, peer: Peer) -> None:
        self.peers.pop(peer, None)
        if self.on_forget is not None:
            self.on_forget(peer)

    def expire_idle(self, idle_s: float = PEER_IDLE_S) -> None:
        """Forget unpinned peers silent for ``idle_s`` wall seconds."""
        cutoff = time.monotonic() - idle_s
        stale = [p for p, heard in self.peers.items() if heard < cutoff and p not in self.pinned]
        for peer in stale:
            self.counters["peers_expired"] += 1
            self._forget(peer)


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpTransport) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        try:
            self.owner._deliver(data, (addr[0], addr[1]))
        except Exception:  # a receiver bug must not kill the socket
            log.exception("MAVLink receiver failed on a datagram from %s", addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable when nobody listens yet: normal until the peer starts.
        self.owner.send_errors += 1


class UdpTransport(Transport):
    def __init__(self, url: LinkUrl, receiver: Receiver) -> None:
        super().__init__(url, receiver)
        self._udp: asyncio.DatagramTransport | None = None
        self._out: dict[Peer, bytearray] = {}
        self._flush_soon = False

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        if self.url.kind == "udpin":
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=(self.url.host, self.url.port))
        else:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=("0.0.0.0", 0))
            self.pin((self.url.host, self.url.port))
        self._udp = transport

    @property
    def local_port(self) -> int:
        assert self._udp is not None
        return int(self._udp.get_extra_info("sockname")[1])

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        """Queue ``data`` for ``peer`` (default: every peer); what is sent in one pass of the
        event loop goes out as one datagram per peer (several MAVLink frames in a datagram,
        as mavlink-router and MAVProxy send them), in order, at the end of the pass."""
        if self._udp is None or self._udp.is_closing():
            return
        out = self._out
        for target in [peer] if peer is not None else self.broadcast_peers():
            buf = out.get(target)
            if buf is None:
                buf = out[target] = bytearray()
            elif len(buf) + len(data) > MAX_DATAGRAM_BYTES:
                self._sendto(bytes(buf), target)
                buf.clear()
            buf += data
        if not self._flush_soon and not self.held:
            try:
                asyncio.get_running_loop().call_soon(self.flush)
                self._flush_soon = True
            except RuntimeError:  # no loop running: send now
                self.flush()

    def _forget(self, peer: Peer) -> None:
        self._out.pop(peer, None)  # what was queued for a forgotten peer goes nowhere
        super()._forget(peer)

    def flush(self) -> None:
        self._flush_soon = False
        for target, buf in self._out.items():
            if buf:
                self._sendto(bytes(buf), target)
                buf.clear()

    def _sendto(self, data: bytes, target: Peer) -> None:
        if self._udp is None or self._udp.is_closing():
            return
        try:
            self._udp.sendto(data, target)
            self.bytes_out += len(data)
        except OSError:
            self.send_errors += 1

    async def close(self) -> None:
        if self._udp is not None:
            self.flush()
            self._udp.close()
            self._udp = None
            await asyncio.sleep(0)  # the socket is released on the next pass: rebindable after


class TcpTransport(Transport):
    """A TCP client that reconnects with jittered exponential back-off."""

    def __init__(self, url: LinkUrl, receiver: Receiver) -> None:
        super().__init__(url, receiver)
        self._writer: asyncio.StreamWriter | None = None
        self._task: asyncio.Task[None] | None = None
        self._closing = False
        self.connected = asyncio.Event()
        self.reconnects = 0

    async def open(self) -> None:
        self._task = asyncio.create_task(self._run(), name=f"tcp {self.url}")
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.connected.wait(), timeout=5.0)

    async def _run(self) -> None:
        delay = 0.2
        peer = (self.url.host, self.url.port)
        while not self._closing:
            try:
                reader, writer = await asyncio.open_connection(self.url.host, self.url.port)
            except OSError:
                await asyncio.sleep(delay * random.uniform(0.5, 1.5))
                delay = min(delay * 2, 5.0)
                continue
            self._writer, delay = writer, 0.2
            self.connected.set()
            try:
                while data := await reader.read(65536):
                    self._deliver(data, peer)
            except OSError:
                pass
            finally:
                self.connected.clear()
                self._writer = None
                writer.close()
            if not self._closing:
                self.reconnects += 1

    def send(self, data: bytes, peer: Peer | None = None) -> None:
        if self._writer is None:
            self.send_errors += 1
            return
        # The loop drains the socket as it becomes writable; a peer that stops reading
        # must not grow our memory without bound.
        if self._writer.transport.get_write_buffer_size() > MAX_WRITE_BUFFER:
            self.counters["tx_dropped_full"] += 1
            return
        try:
            self._writer.write(data)
            self.bytes_out += len(data)
        except OSError:
            self.send_errors += 1

    async def close(self) -> None:
        self._closing = True
        if self._writer is not None:
            self._writer.close()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task


def make_transport(url: LinkUrl, receiver: Receiver) -> Transport:
    return TcpTransport(url, receiver) if url.kind == "tcp" else UdpTransport(url, receiver)
