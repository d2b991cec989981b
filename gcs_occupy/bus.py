"""The MQTT bus (aiomqtt against a real broker): publish the mission, take tracks and commands.

Topics under ``occupy/<mission>/``:

| topic | direction | payload |
|---|---|---|
| ``state`` | out, retained, 1 Hz and on change | phase and summary |
| ``vehicles/<sysid>`` | out | telemetry snapshot |
| ``threat`` | out, every planning cycle | per-UAV indices and P |
| ``events`` | out | one event |
| ``tracks/<id>`` | in | an external target track |
| ``sources/<name>/tracks/<id>`` | in | the same, from the surveillance source ``<name>`` |
| ``sources/<name>/mark`` | in | ``{"t_s"}``: the source has sent everything up to ``t_s`` |
| ``cmd`` | in | ``pause``, ``resume``, ``abort``, ``set_weights`` |
| ``cmd/result`` | out | ``{"id", "command", "ok", "error"}`` for each command |

The broker going away never stops the flying: the client reconnects with jittered
exponential back-off, reports its state, and drops (and counts) what it could not send.

Inbound is bounded too (issue 8): at most :data:`INBOX_LIMIT` messages wait for the receiver
(aiomqtt's ``max_queued_incoming_messages``), the last :data:`COMMAND_RESERVE` places of them
for commands only, so a flood of tracks is dropped (and counted) before a single operator
command is; a payload over :data:`MAX_PAYLOAD_BYTES` is refused unread; the receiver lets the
planning loop run between every :data:`RECEIVE_BATCH` messages.

Surveillance sources (the bundled fleet's radar, ``sim_link.radar``) publish tracks under
their own name, so a broker's ACL can keep anyone else off it; the run decides whether it
trusts the name. In lockstep a source marks each step after its reports (``sources/<name>/
mark``), and :meth:`MqttBus.wait_for_sources` holds the next planning cycle until every
trusted source has marked its time (or, silent for ``stall_s``, is declared lost).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import random
import ssl
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import aiomqtt
from aiomqtt.exceptions import MqttConnectError

from .mission import BusUrl, BusUrlError, parse_bus_url

log = logging.getLogger(__name__)

OUTBOX_LIMIT = 1000
INBOX_LIMIT = 1000
"""Inbound messages waiting for the receiver at most (commands included)."""
COMMAND_RESERVE = 100
"""The last places of the inbox, taken only by commands: a track flood never drops one."""
MAX_PAYLOAD_BYTES = 4096
"""A track or a command is a few hundred bytes; anything larger is refused unread."""
RECEIVE_BATCH = 20
"""Messages handled before the receiver yields to the planning loop."""
REJECTIONS_LOGGED = 20
"""Refused tracks logged one by one; after these, only counted (``tracks_rejected``)."""
CONNECTED, CONNECTING, DISCONNECTED, AUTH_FAILED, STOPPED = (
    "connected", "connecting", "disconnected", "auth_failed", "stopped")
SOURCES = "sources"
"""``occupy/<mission>/sources/<name>/...``: what a named surveillance source publishes."""
SOURCE_STALL_S = 10.0
"""Wall seconds a lockstepped cycle waits for a trusted source's mark before the source is
declared lost (and no longer waited for until it marks again)."""

__all__ = ["AUTH_FAILED", "CONNECTED", "BusUrl", "BusUrlError", "MqttBus", "parse_bus_url"]

CommandHandler = Callable[[str, dict[str, Any]], str | None]  # -> error text, or None if ok
TrackHandler = Callable[[str, dict[str, Any]], str | None]
SourceTrackHandler = Callable[[str, str, dict[str, Any]], str | None]  # (source, id, body)


class MqttBus:
    """One aiomqtt client owning its lifecycle; ``run()`` is its task."""

    def __init__(self, url: BusUrl, mission: str, *, on_command: CommandHandler,
                 on_track: TrackHandler, on_state: Callable[[str, str], None] | None = None,
                 ca_file: str | None = None,
                 on_source_track: SourceTrackHandler | None = None) -> None:
        self.url = url
        self.prefix = f"occupy/{mission}"
        self.on_command = on_command
        self.on_track = on_track
        self.on_source_track = on_source_track
        self.on_state = on_state or (lambda state, detail: None)
        self.ca_file = ca_file
        self.state = DISCONNECTED
        self.detail = ""
        self._outbox: asyncio.Queue[tuple[str, bytes, bool, int]] = asyncio.Queue(OUTBOX_LIMIT)
        self.dropped = 0
        self.published = 0
        self.received = 0
        self.reconnects = 0
        self.tracks_received = 0
        self.tracks_rejected = 0
        self.inbox_dropped = 0  # tracks the full inbox had no place for
        self.commands_dropped = 0
        self._retained: dict[str, bytes] = {}
        self._in_flight = False
        # Surveillance sources: the latest mark of each (mission s), counts, and the lost.
        self.source_marks: dict[str, float] = {}
        self.source_tracks: dict[str, int] = {}
        self.sources_lost: dict[str, float] = {}  # name -> the time it was waited for
        self._marked = asyncio.Event()

    # -- publishing (never blocks, never raises) --------------------------------------
    def publish(self, subtopic: str, payload: dict[str, Any], *, retain: bool = False,
                qos: int = 0) -> None:
        topic = f"{self.prefix}/{subtopic}"
        data = json.dumps(payload, separators=(",", ":"), allow_nan=False,
                          default=str).encode()
        if retain:
            self._retained[topic] = data
        if self.state != CONNECTED:
            self.dropped += 1
            return
        try:
            self._outbox.put_nowait((topic, data, retain, qos))
        except asyncio.QueueFull:
            self.dropped += 1

    def _set_state(self, state: str, detail: str = "") -> None:
        if (state, detail) != (self.state, self.detail):
            self.state, self.detail = state, detail
            self.on_state(state, detail)

    # -- the task ---------------------------------------------------------------------
    def _client(self) -> aiomqtt.Client:
        tls_context = None
        if self.url.tls:
            tls_context = ssl.create_default_context(cafile=self.ca_file)
        return aiomqtt.Client(self.url.host, self.url.port, username=self.url.username,
                              password=self.url.password, tls_context=tls_context,
                              timeout=5.0, keepalive=10,
                              max_queued_incoming_messages=INBOX_LIMIT,
                              queue_type=self._inbox_type())

    def _inbox_type(self) -> type[asyncio.Queue[aiomqtt.Message]]:
        """aiomqtt's incoming queue, bounded, counting what it drops (aiomqtt itself would
        log a warning per message of a flood and count nothing)."""
        bus = self
        command_topic = f"{self.prefix}/cmd"

        class Inbox(asyncio.Queue[aiomqtt.Message]):
            def put_nowait(self, item: aiomqtt.Message) -> None:
                waiting = self.qsize()
                if str(item.topic) == command_topic:
                    if waiting >= INBOX_LIMIT:
                        bus.commands_dropped += 1
                        return
                elif waiting >= INBOX_LIMIT - COMMAND_RESERVE:
                    bus.inbox_dropped += 1
                    return
                super().put_nowait(item)

        return Inbox

    def inbound_counters(self) -> dict[str, int]:
        """The report's figures of what came in, and what was dropped or refused."""
        return {"received": self.received, "tracks_received": self.tracks_received,
                "tracks_rejected": self.tracks_rejected, "inbox_dropped": self.inbox_dropped,
                "commands_dropped": self.commands_dropped}

    def source_counters(self) -> dict[str, dict[str, Any]]:
        """Per surveillance source heard: tracks taken in, its last mark, when it was lost."""
        names = sorted(set(self.source_marks) | set(self.source_tracks) | set(self.sources_lost))
        return {name: {"tracks": self.source_tracks.get(name, 0),
                       "last_mark_t_s": self.source_marks.get(name),
                       "lost_at_t_s": self.sources_lost.get(name)} for name in names}

    async def wait_for_sources(self, until_s: float, sources: Sequence[str],
                               stall_s: float = SOURCE_STALL_S) -> list[str]:
        """Until every one of ``sources`` has marked ``until_s`` (mission s): their reports up
        to then have been handled (a source's messages arrive in the order it sent them).
        A source not marked within ``stall_s`` wall seconds is declared lost (and waited
        for again once it marks); returns the sources lost by this call."""
        def behind() -> list[str]:
            return [s for s in sources if s not in self.sources_lost
                    and self.source_marks.get(s, -math.inf) < until_s - 1e-6]

        deadline = time.monotonic() + stall_s
        pending = behind()
        while pending:
            left = deadline - time.monotonic()
            if left <= 0.0:
                for name in pending:
                    self.sources_lost[name] = until_s
                    log.warning("surveillance source %r lost: no mark for t=%.3f s within "
                                "%g s", name, until_s, stall_s)
                    self.on_state(self.state, f"surveillance source {name!r} lost: no mark "
                                              f"for t={until_s:.3f} s within {stall_s:g} s")
                return pending
            self._marked.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._marked.wait(), min(left, 0.5))
            pending = behind()
        return []

    async def run(self) -> None:
        delay = 0.5
        while True:
            self._set_state(CONNECTING)
            try:
                async with self._client() as client:
                    await client.subscribe(f"{self.prefix}/tracks/+", qos=1)
                    await client.subscribe(f"{self.prefix}/{SOURCES}/+/tracks/+", qos=1)
                    await client.subscribe(f"{self.prefix}/{SOURCES}/+/mark", qos=1)
                    await client.subscribe(f"{self.prefix}/cmd", qos=1)
                    for topic, data in self._retained.items():  # re-send state after a gap
                        await client.publish(topic, data, qos=1, retain=True)
                    self._set_state(CONNECTED)
                    delay = 0.5
                    async with asyncio.TaskGroup() as group:
                        group.create_task(self._sender(client), name="mqtt sender")
                        group.create_task(self._receiver(client), name="mqtt receiver")
            except Exception as exc:  # the bus outlives any failure; CancelledError passes
                if self._on_failure(exc):
                    delay = max(delay, 5.0)
            self._drain()
            self.reconnects += 1
            await asyncio.sleep(delay * random.uniform(0.5, 1.5))
            delay = min(delay * 2.0, 10.0)

    def _on_failure(self, exc: BaseException) -> bool:
        """Report why the session ended; True if the broker refused the credentials."""
        leaves = list(_leaves(exc))
        for leaf in leaves:
            # Only a refused CONNECT is about credentials: a publish on a lost connection
            # fails with paho's rc 4 (MQTT_ERR_NO_CONN), which is not "bad password".
            if isinstance(leaf, MqttConnectError) and (
                    leaf.rc in (4, 5, 134, 135) or "authori" in str(leaf).lower()):
                self._set_state(AUTH_FAILED, f"broker refused the credentials: {leaf}")
                return True
        known = [e for e in leaves if isinstance(e, aiomqtt.MqttError | OSError)]
        if known:
            self._set_state(DISCONNECTED, str(known[0]) or "connection lost")
        else:
            log.error("MQTT bus failed", exc_info=leaves[0] if leaves else exc)
            self._set_state(DISCONNECTED, f"bus error: {leaves[0] if leaves else exc!r}")
        return False

    def _drain(self) -> None:
        while not self._outbox.empty():
            self._outbox.get_nowait()
            self.dropped += 1

    async def _sender(self, client: aiomqtt.Client) -> None:
        while True:
            topic, data, retain, qos = await self._outbox.get()
            self._in_flight = True
            try:
                await client.publish(topic, data, qos=qos, retain=retain)
            except BaseException:
                self.dropped += 1  # this one was taken from the outbox and never sent
                raise
            finally:
                self._in_flight = False
            self.published += 1

    async def _receiver(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            self.received += 1
            topic = str(message.topic)
            reply = self._handle(topic, message.payload)
            if reply is not None:
                await client.publish(f"{self.prefix}/cmd/result",
                                     json.dumps(reply).encode(), qos=1)
            elif self.received % RECEIVE_BATCH == 0:
                # A queued message is taken without suspending: let the planning loop run.
                await asyncio.sleep(0)

    def _handle(self, topic: str, payload: Any) -> dict[str, Any] | None:
        """Decode one inbound message; a command gets a result, bad input an error."""
        is_command = topic == f"{self.prefix}/cmd"
        # sources/<name>/tracks/<id> or sources/<name>/mark: the source's name
        levels = topic[len(self.prefix) + 1:].split("/")
        source = levels[1] if levels[0] == SOURCES and len(levels) >= 3 else None
        is_mark = source is not None and levels[2] == "mark"
        if not (is_command or is_mark):
            self.tracks_received += 1
        try:
            raw = bytes(payload)
            if len(raw) > MAX_PAYLOAD_BYTES:
                raise ValueError(f"payload of {len(raw)} bytes (at most {MAX_PAYLOAD_BYTES})")
            body = json.loads(raw.decode("utf-8"))
            if not isinstance(body, dict):
                raise ValueError("payload must be a JSON object")
        except (ValueError, UnicodeDecodeError) as exc:
            if is_command:
                log.warning("bad MQTT payload on %s: %s", topic, exc)
                return {"id": None, "command": None, "ok": False,
                        "error": f"malformed JSON: {exc}"}
            self._track_rejected(topic, f"malformed JSON: {exc}")
            return None
        if is_command:
            name = body.get("command")
            try:
                error = self.on_command(name if isinstance(name, str) else "", body)
            except Exception as exc:  # a handler bug must not take the bus down
                log.exception("MQTT command %r failed", name)
                error = f"command failed: {exc!r}"
            return {"id": body.get("id"), "command": name, "ok": error is None, "error": error}
        if is_mark:
            assert source is not None
            self._source_mark(source, body)
            return None
        track_id = levels[-1]
        try:
            if source is None:
                error = self.on_track(track_id, body)
            elif self.on_source_track is None:
                error = "surveillance sources are not taken here"
            else:
                self.source_tracks[source] = self.source_tracks.get(source, 0) + 1
                error = self.on_source_track(source, track_id, body)
        except Exception as exc:  # e.g. a field of the wrong type the handler did not expect
            error = f"track rejected: {exc!r}"
        if error is not None:
            self._track_rejected(track_id, error)
        return None

    def _source_mark(self, source: str, body: dict[str, Any]) -> None:
        t_s = body.get("t_s")
        if isinstance(t_s, bool) or not isinstance(t_s, int | float) or not math.isfinite(t_s):
            self._track_rejected(f"{source}/mark", f"t_s must be mission seconds, got {t_s!r}")
            return
        if t_s > self.source_marks.get(source, -math.inf):
            self.source_marks[source] = float(t_s)
        if source in self.sources_lost:
            del self.sources_lost[source]
            self.on_state(self.state, f"surveillance source {source!r} marks again "
                                      f"(t={t_s:.3f} s)")
        self._marked.set()

    def _track_rejected(self, where: str, error: str) -> None:
        self.tracks_rejected += 1
        if self.tracks_rejected <= REJECTIONS_LOGGED:
            log.warning("rejected MQTT track %s: %s", where, error)
            if self.tracks_rejected == REJECTIONS_LOGGED:
                log.warning("further rejected MQTT tracks are only counted")

    async def close(self, task: asyncio.Task[None] | None, flush_s: float = 1.0) -> None:
        """Stop the task, first giving the outbox up to ``flush_s`` to drain (the final state)."""
        if task is not None:
            loop = asyncio.get_running_loop()
            deadline = loop.time() + flush_s
            while (self.state == CONNECTED and not task.done()
                   and (not self._outbox.empty() or self._in_flight) and loop.time() < deadline):
                await asyncio.sleep(0.01)
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
            except Exception:
                log.exception("MQTT bus task failed")
        self._drain()
        self._set_state(STOPPED)


def _leaves(exc: BaseException) -> Iterator[BaseException]:
    """The exceptions inside (nested) exception groups, or ``exc`` itself."""
    if isinstance(exc, BaseExceptionGroup):
        for inner in exc.exceptions:
            yield from _leaves(inner)
    else:
        yield exc
