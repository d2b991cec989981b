"""The pymavlink ground station: discovery, GCS heartbeat, commands, setpoint streaming.

One :class:`GroundStation` owns the transports (one per ``--connect`` URL) and a
:class:`MavlinkVehicle` per discovered system. Everything runs on one asyncio loop with no
blocking call: bytes arrive through datagram/stream callbacks, are parsed by pymavlink and
dispatched by message name through one table; a handler's exception is logged, never
fatal. Raw fields become SI in :mod:`.convert`; outbound messages are built as data in
:mod:`.encode` and packed here. The ground station is system 255, component 190.

What is believed, and from whom:

* **Identity**: a sysid belongs to the transport and peer address its first HEARTBEAT (from
  component 1) came from. Anything else claiming that sysid is a ``sysid_conflict`` (one
  event per source, ``sysid_conflicts`` / ``sysid_conflict_msgs`` counted) and ignored: it
  never moves the vehicle's state, never answers its commands. Lockstep step marks are taken
  from one source per transport (the first; ``marks_rejected``).
* **Commands** complete only on a COMMAND_ACK from the vehicle's component 1 addressed to us
  (target 255/190, or 255/0, or 0/0 from senders that leave the fields empty;
  ``acks_not_for_us``).
* **Signing** (with a key): every frame must be signed with it and newer than the last of its
  stream; refusals are counted by reason (:mod:`gcs_occupy.signing`), and the timestamps
  persist across restarts.
* **Link health**: ``link_ok`` follows the last frame of *any* kind from the vehicle
  (component 1): lost after :data:`LINK_LOST_S` of silence, so a vehicle whose heartbeats
  are dropped but whose telemetry arrives is never lost. ``link_quality`` is ``degraded``
  when sequence gaps show more than 5 % loss (:mod:`.quality`); ``latency_s`` is half the
  TIMESYNC round trip, on our clock.
* **GPS health**: ``gps_ok`` needs SYS_STATUS's GPS bit present, enabled and healthy and the
  last GPS_RAW_INT's fix type at least 3D; every fix carries its age (``fix_age_s``: since
  it arrived, plus the one-way latency when known).

Bounded: each transport remembers at most ``transport.MAX_PEERS`` unpinned peers (one
parser each, freed with the peer); TCP writes beyond ``transport.MAX_WRITE_BUFFER`` unsent
bytes are dropped and counted. :meth:`GroundStation.trust_counters` gathers every counter.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from ..clock import AnyClock, LockstepClock
from ..mission import Origin
from ..protocol import REFEREE_COMPID, Judgement
from ..signing import REJECT_REASONS, SignatureCheck, SigningState, signing_key
from ..signing import timestamp_now as _signing_now
from ..wire import FramePacker, FrameSplitter
from . import encode
from .convert import (
    LANDED_IN_AIR,
    LANDED_ON_GROUND,
    Fix,
    Position,
    Track,
    fix_from_global,
    gps_fix_type,
    gps_healthy,
    positions_from_fixes,
    referee_message,
    track_from_adsb,
)
from .encode import Guidance, Outbound
from .flavour import (
    ARDUCOPTER,
    ARDUPLANE,
    AUTOPILOT_INVALID,
    MODE_FLAG_SAFETY_ARMED,
    PX4,
    TYPE_ADSB,
    TYPE_GCS,
    detect_flavour,
    guided_mode_name,
    mode_name,
    mode_request,
)
from .quality import LINK_DEGRADED, LINK_LOST, LINK_OK, LinkQuality, loss_pct
from .transport import LinkUrl, Peer, Transport, make_transport, parse_link_url

log = logging.getLogger(__name__)

GCS_SYSID, GCS_COMPID = 255, 190
LINK_LOST_S = 3.0
RESULT_NAMES = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED",
                4: "FAILED", 5: "IN_PROGRESS", 6: "CANCELLED"}
# Telemetry the planner needs, and at what rate (Hz of mission time).
# GLOBAL_POSITION_INT, LOCAL_POSITION_NED (float velocity), SYS_STATUS, EXTENDED_SYS_STATE,
# ADSB_VEHICLE, GPS_RAW_INT (fix type).
STREAMS_HZ = {33: 10.0, 32: 10.0, 1: 1.0, 245: 1.0, 246: 2.0, 24: 1.0,
              # ... and less of what we only log: ATTITUDE, VFR_HUD, POSITION_TARGET_*.
              30: 2.0, 74: 2.0, 85: 1.0, 87: 1.0}
VELOCITY_FRESH_S = 1.0
GPS_FIX_3D = 3
STREAM_OVERDUE = 1.05
"""A setpoint not re-sent for this many stream periods is overdue (5 % for jitter)."""
TIMESYNC_EVERY_S = 2.0
"""Mission seconds between two TIMESYNC requests to each vehicle (the latency probe)."""
MAX_CONFLICT_SOURCES = 256
"""Distinct conflicting sources reported (each once); beyond, only counted."""
EventSink = Callable[[dict[str, Any]], None]
TrackSink = Callable[[Track, int], None]
JudgementSink = Callable[[int, Judgement, float, int], None]
"""(sysid, judgement, mission t_s as the fleet stamped it, value: range in m or 0)."""


class CommandError(Exception):
    """A command that did not succeed; ``reason`` says why in words."""

    def __init__(self, sysid: int, command: int, reason: str, result: int | None = None):
        super().__init__(f"vehicle {sysid}: command {command} {reason}")
        self.sysid, self.command, self.reason, self.result = sysid, command, reason, result


class CommandDenied(CommandError):
    """The vehicle answered DENIED, FAILED, TEMPORARILY_REJECTED or CANCELLED."""


class CommandUnsupported(CommandError):
    """The vehicle does not know the command."""


class CommandTimeout(CommandError):
    """No COMMAND_ACK after every retry."""


__all__ = ["GCS_COMPID", "GCS_SYSID", "LINK_LOST_S", "CommandDenied", "CommandError",
           "CommandTimeout", "CommandUnsupported", "GroundStation", "MavlinkVehicle",
           "VehicleSnapshot", "signing_key"]


@dataclass
class VehicleSnapshot:
    """What the planner reads of one vehicle: SI only."""

    sysid: int
    flavour: str
    mode: str
    armed: bool
    link_ok: bool
    heartbeat_age_s: float
    position: Position | None
    gps_ok: bool
    landed_state: int
    guided: bool
    setpoint_age_s: float
    link_age_s: float = math.inf
    """Mission seconds since the last frame of any kind from the vehicle (component 1)."""
    link_quality: str = LINK_OK
    """``ok``, ``degraded`` (sequence gaps show > 5 % loss) or ``lost`` (silent)."""
    loss_pct: float | None = None
    """Frames lost over the last few seconds, from sequence gaps (None: too few to say)."""
    latency_s: float | None = None
    """Half the TIMESYNC round trip in mission seconds (None: not measured)."""
    fix_age_s: float = math.inf
    """Mission seconds since ``position`` was measured: since it arrived, plus the one-way
    latency (``latency_s``) when measured."""
    fix_type: int | None = None
    """GPS_RAW_INT's fix type (3 = 3D), None when none was received."""

    @property
    def airborne(self) -> bool:
        if self.landed_state == LANDED_IN_AIR:
            return True
        if self.landed_state == LANDED_ON_GROUND:
            return False
        return self.position is not None and self.position.v_mps > 5.0


@dataclass
class _Pending:
    future: asyncio.Future[int]
    command: int


@dataclass
class MavlinkVehicle:
    """One discovered system, and the commands and setpoints that fly it."""

    station: GroundStation
    sysid: int
    transport: Transport
    peer: Peer
    flavour: str
    base_mode: int = 0
    custom_mode: int = 0
    last_heartbeat_t: float = -math.inf
    last_heard_t: float = -math.inf  # any frame from component 1
    fix: Fix | None = None
    fix_t: float = -math.inf
    converted: tuple[Fix, Position | None] | None = None
    gps_health_ok: bool = True  # SYS_STATUS
    fix_type: int | None = None  # GPS_RAW_INT
    landed_state: int = 0
    velocity_ned_mps: tuple[float, float, float] | None = None
    velocity_t: float = -math.inf
    link_ok: bool = True
    setpoint: Guidance | None = None
    lead_geodetic: tuple[Guidance, tuple[int, int, float]] | None = None  # setpoint's lead
    streaming: bool = False
    last_setpoint_t: float = -math.inf
    statustexts: list[str] = field(default_factory=list)
    ack_results: Counter[str] = field(default_factory=Counter)
    quality: LinkQuality = field(default_factory=LinkQuality)
    rtt_s: float | None = None
    timesync_sent: dict[int, float] = field(default_factory=dict)  # ts1 -> our send time

    # -- state ------------------------------------------------------------------------
    @property
    def position(self) -> Position | None:
        """The latest fix in the planning frame (converted in bulk, once per fix)."""
        if self.fix is None:
            return None
        if self.converted is None or self.converted[0] is not self.fix:
            self.station.refresh_positions()
        return None if self.converted is None else self.converted[1]

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        return mode_name(self.flavour, self.base_mode, self.custom_mode)

    @property
    def gps_ok(self) -> bool:
        """GPS healthy (SYS_STATUS) and, once GPS_RAW_INT has been heard, a 3D fix."""
        return self.gps_health_ok and (self.fix_type is None or self.fix_type >= GPS_FIX_3D)

    @property
    def link_quality(self) -> str:
        if not self.link_ok:
            return LINK_LOST
        return LINK_DEGRADED if self.quality.degraded else LINK_OK

    def snapshot(self) -> VehicleSnapshot:
        now = self.station.clock.now()
        mode = self.mode
        latency_s = None if self.rtt_s is None else self.rtt_s / 2.0
        return VehicleSnapshot(
            self.sysid, self.flavour, mode, bool(self.base_mode & MODE_FLAG_SAFETY_ARMED),
            self.link_ok, now - self.last_heartbeat_t, self.position, self.gps_ok,
            self.landed_state, mode == guided_mode_name(self.flavour),
            now - self.last_setpoint_t,
            link_age_s=now - self.last_heard_t, link_quality=self.link_quality,
            loss_pct=loss_pct(self.quality.loss(now)),
            latency_s=latency_s, fix_age_s=now - self.fix_t + (latency_s or 0.0),
            fix_type=self.fix_type,
        )

    # -- commands ---------------------------------------------------------------------
    async def command(self, message: Outbound, timeout_s: float = 0.6, retries: int = 4) -> int:
        """Send a COMMAND_LONG/INT and wait for its ACK; raises a :class:`CommandError`."""
        return await self.station.command(self, message, timeout_s, retries)

    async def arm(self) -> None:
        await self.command(encode.arm(self.sysid))

    async def set_mode(self, name: str, attempts: int = 6) -> None:
        """Switch mode, retrying while the vehicle says TEMPORARILY_REJECTED."""
        request = mode_request(self.flavour, name)
        for attempt in range(attempts):
            try:
                await self.command(encode.set_mode(self.sysid, request))
                return
            except CommandDenied as exc:
                if exc.result != 1 or attempt == attempts - 1:
                    raise
                await self.station.clock.sleep(0.5)

    async def takeoff(self, alt_m: float) -> None:
        """Arm and climb out as each flavour expects."""
        if self.flavour == ARDUPLANE:
            await self.arm()
            await self.set_mode("TAKEOFF")
            return
        if self.flavour == ARDUCOPTER:
            await self.set_mode("GUIDED")
            await self.arm()
        else:
            await self.arm()
        await self.command(encode.takeoff(self.sysid, alt_m, self.station.origin))

    def set_setpoint(self, guidance: Guidance) -> None:
        """Send this setpoint now and keep streaming it until the next one."""
        self.station.set_setpoints([(self, guidance)])

    async def engage(self) -> None:
        """Put the vehicle under our guidance: PX4 OFFBOARD after >= 1 s of setpoints."""
        if self.flavour == PX4:
            started = self.station.clock.now()
            while self.setpoint is None:
                await self.station.clock.sleep(0.1)
            await self.station.clock.sleep_until(max(started, self.first_stream_t) + 1.0)
        await self.set_mode(guided_mode_name(self.flavour))

    @property
    def first_stream_t(self) -> float:
        return self.station.first_setpoint_t.get(self.sysid, self.station.clock.now())

    async def hold(self) -> None:
        self.streaming = False
        await self.set_mode("HOLD")

    async def release(self, channel: int) -> None:
        await self.command(encode.weapon_release(self.sysid, self.flavour, channel))

    def send(self, message: Outbound) -> None:
        self.station.send(message, self.transport, self.peer)


class GroundStation:
    """Links, discovery, heartbeat, ACK matching and the setpoint stream."""

    def __init__(
        self,
        origin: Origin,
        clock: AnyClock,
        *,
        signing_passphrase: str | None = None,
        setpoint_rate_hz: float = 10.0,
        on_event: EventSink | None = None,
        on_track: TrackSink | None = None,
        tlog: Callable[[bytes], None] | None = None,
        on_judgement: JudgementSink | None = None,
        signing_state_dir: Path | None = None,
    ) -> None:
        """``signing_passphrase``: a passphrase or 64 hex digits (:func:`signing_key`);
        ``signing_state_dir``: where its timestamps persist (default: the user's state
        directory, :func:`gcs_occupy.signing.state_dir`)."""
        self.origin = origin
        self.clock = clock
        self.setpoint_rate_hz = setpoint_rate_hz
        self.on_event = on_event or (lambda event: None)
        self.on_track = on_track or (lambda track, sysid: None)
        self.tlog = tlog
        self.key = signing_key(signing_passphrase) if signing_passphrase else None
        self.signing_state: SigningState | None = None
        self.signature_check: SignatureCheck | None = None
        if self.key is not None:
            self.signing_state = SigningState.for_key(self.key, "gcs", signing_state_dir)
            self.signature_check = SignatureCheck(self.key, self.signing_state)
        self.transports: list[Transport] = []
        self._senders: dict[int, Any] = {}  # id(transport) -> pymavlink MAVLink (seq, signing)
        # (id(transport), peer) -> parser; freed with the peer (transport.on_forget)
        self._parsers: dict[tuple[int, Peer], Any] = {}
        self._conflicts: set[tuple[int, int, Peer]] = set()  # (sysid, id(transport), peer)
        self._mark_source: dict[int, tuple[Peer, int]] = {}  # id(transport) -> (peer, sysid)
        self._timesync_seq = 0
        self.vehicles: dict[int, MavlinkVehicle] = {}
        self.first_setpoint_t: dict[int, float] = {}
        self._pending: dict[tuple[int, int], list[_Pending]] = {}
        self.counters: Counter[str] = Counter()
        self._unknown_warned: set[str] = set()
        self._tasks: list[asyncio.Task[None]] = []
        self.discovered = asyncio.Event()
        self.on_judgement = on_judgement or (lambda sysid, kind, t_s, value: None)
        # Lockstep: the last step mark (mission s) each transport delivered.
        self.marks: dict[int, float] = {}
        # (mission s, future): resolved once every link has marked that far
        self._mark_waiter: tuple[float, asyncio.Future[None]] | None = None
        self._fix_waiter: asyncio.Future[None] | None = None
        self._grant_seq = 0
        self._stream_next_t = 0.0
        self._streaming_checks = False  # lockstep: the clock calls _stream_tick
        self._handlers: dict[str, Callable[[Any, MavlinkVehicle | None, int], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "GLOBAL_POSITION_INT": self._on_global_position,
            "LOCAL_POSITION_NED": self._on_local_position,
            "COMMAND_ACK": self._on_command_ack,
            "ADSB_VEHICLE": self._on_adsb,
            "SYS_STATUS": self._on_sys_status,
            "EXTENDED_SYS_STATE": self._on_extended_sys_state,
            "STATUSTEXT": self._on_statustext,
            "GPS_RAW_INT": self._on_gps_raw,
            "TIMESYNC": self._on_timesync,
        }
        # decoded in full: what a handler reads, and the referee's NAMED_VALUE_INT
        self._splitter = FrameSplitter([*self._handlers, "NAMED_VALUE_INT"])
        self._packer = FramePacker()

    # -- set-up -----------------------------------------------------------------------
    def _sender(self) -> Any:
        mav = mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)
        if self.key is not None and self.signing_state is not None:
            mav.signing.secret_key = self.key
            mav.signing.sign_outgoing = True
            mav.signing.link_id = len(self._senders) % 256
            self.signing_state.register(mav.signing)  # above the last run's timestamps
        return mav

    @staticmethod
    def _parser() -> Any:
        # Keyless: signatures are checked in _dispatch, by reason (gcs_occupy.signing).
        mav = mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)
        mav.robust_parsing = True
        return mav

    async def add_link(self, url: str | LinkUrl) -> Transport:
        parsed = parse_link_url(url) if isinstance(url, str) else url
        transport = make_transport(parsed, self._ignore)

        def receive(data: bytes, peer: Peer) -> None:
            self._receive(transport, data, peer)

        def forget(peer: Peer) -> None:
            self._parsers.pop((id(transport), peer), None)

        transport.receiver = receive
        transport.on_forget = forget
        self._senders[id(transport)] = self._sender()
        await transport.open()
        self.transports.append(transport)
        return transport

    @staticmethod
    def _ignore(data: bytes, peer: Peer) -> None:
        return None

    async def start(self) -> None:
        self._tasks = [
            asyncio.create_task(self._heartbeat_loop(), name="gcs heartbeat"),
            asyncio.create_task(self._watchdog_loop(), name="link watchdog"),
        ]
        clock = self.clock
        if isinstance(clock, LockstepClock):
            # the stream's check as a clock callback: no task woken on every grant
            self._stream_next_t = clock.now()
            self._streaming_checks = True
            self._stream_tick()
        else:
            self._tasks.insert(1, asyncio.create_task(self._stream_loop(),
                                                      name="setpoint stream"))

    async def close(self) -> None:
        self._streaming_checks = False
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        for transport in self.transports:
            await transport.close()
        if self.signing_state is not None:
            self.signing_state.save()
        for pending in self._pending.values():
            for p in pending:
                if not p.future.done():
                    p.future.cancel()

    async def wait_for_vehicles(self, count: int, timeout_s: float) -> list[int]:
        """Wait (wall seconds) until ``count`` vehicles are known; returns their sysids."""
        deadline = time.monotonic() + timeout_s
        while len(self.vehicles) < count and time.monotonic() < deadline:
            self.discovered.clear()
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.discovered.wait(), deadline - time.monotonic())
        return sorted(self.vehicles)

    # -- sending ----------------------------------------------------------------------
    def send(self, message: Outbound, transport: Transport, peer: Peer | None = None) -> None:
        mav = self._senders[id(transport)]
        if self.key is not None:
            # Signing time follows the clock (pymavlink only adds 1 per frame), so a
            # receiver that meets us later finds our stream fresh.
            mav.signing.timestamp = max(mav.signing.timestamp, _signing_now())
        data = None if self.key is not None else self._packer.pack(
            message.name, message.fields, mav.seq, GCS_SYSID, GCS_COMPID)
        if data is None:  # signed, or what the packer leaves to pymavlink
            try:
                msg = getattr(mav, message.name.lower() + "_encode")(**message.fields)
                data = msg.pack(mav)
            except Exception as exc:  # a bad field value is our bug: say so, keep flying
                self.counters["encode_errors"] += 1
                log.error("cannot encode %s: %s", message.name, exc)
                return
        # pymavlink's pack leaves the sequence to its send(), which we do not use: one
        # number per frame, as a receiver counting losses expects
        mav.seq = (mav.seq + 1) & 0xFF
        transport.send(data, peer)
        self.counters["sent_" + message.name] += 1
        if self.tlog is not None:
            self.tlog(data)

    def broadcast(self, message: Outbound) -> None:
        for transport in self.transports:
            self.send(message, transport)

    def set_param(self, sysid: int, name: str, value: float) -> bool:
        """Send PARAM_SET of a REAL32 parameter (PARAM_VALUE answers); False: no such vehicle."""
        vehicle = self.vehicles.get(sysid)
        if vehicle is None:
            return False
        vehicle.send(encode.param_set_real(sysid, name, value))
        return True

    # -- lockstep ---------------------------------------------------------------------
    def hold_sends(self) -> None:
        """Lockstep: from now on what is sent waits for the next :meth:`grant` and goes out
        with it, one datagram per peer (the fleet wakes once a step, and anything sent while
        it steps reaches it at the next grant, never in the middle of a step)."""
        for transport in self.transports:
            transport.held = True

    def grant(self, until_s: float) -> None:
        """Let a lockstepped fleet run to ``until_s`` (on every link; grants are absolute,
        so repeating one is harmless); sent at once, after everything queued before it."""
        self._grant_seq += 1
        self.broadcast(encode.lockstep_grant(until_s, self._grant_seq))
        for transport in self.transports:
            transport.flush()

    def marked_until(self) -> float | None:
        """The mission time every lockstepped link has reached (None before all marked)."""
        if len(self.marks) < len(self.transports) or not self.marks:
            return None
        return min(self.marks.values())

    def fix_arrival(self) -> dict[int, float]:
        """When the last fix of each vehicle with a live link arrived (mission s)."""
        return {sysid: v.fix_t for sysid, v in self.vehicles.items()
                if v.link_ok and v.fix is not None}

    def next_fix(self) -> asyncio.Future[None]:
        """A future resolved by the next position fix to arrive (a free-running cycle
        starts on fresh telemetry)."""
        waiter = self._fix_waiter
        if waiter is None or waiter.done():
            waiter = self._fix_waiter = asyncio.get_running_loop().create_future()
        return waiter

    def wait_marked(self, until_s: float) -> asyncio.Future[None]:
        """A future resolved when every link has marked ``until_s`` (within a microsecond),
        straight from the datagram that brings the mark: no poll, no extra task."""
        waiter: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        seen = self.marked_until()
        if seen is not None and seen >= until_s - 1e-6:
            waiter.set_result(None)
        else:
            self._mark_waiter = (until_s, waiter)
        return waiter

    async def command(self, vehicle: MavlinkVehicle, message: Outbound, timeout_s: float,
                      retries: int) -> int:
        command = int(message.fields["command"])
        key = (vehicle.sysid, command)
        loop = asyncio.get_running_loop()
        for attempt in range(retries + 1):
            fields = dict(message.fields)
            if message.name == "COMMAND_LONG":
                fields["confirmation"] = min(attempt, 255)
            pending = _Pending(loop.create_future(), command)
            self._pending.setdefault(key, []).append(pending)
            vehicle.send(Outbound(message.name, fields))
            try:
                result = await self.clock.wait_reply(pending.future, timeout_s)
                while result == 5:  # IN_PROGRESS: the final ACK follows
                    pending = _Pending(loop.create_future(), command)
                    self._pending.setdefault(key, []).append(pending)
                    result = await self.clock.wait_reply(pending.future, 5.0)
            except TimeoutError:
                self._drop_pending(key, pending)
                self.counters["command_retries"] += 1
                continue
            name = RESULT_NAMES.get(result, f"result {result}")
            if result == 0:
                return result
            self._event("command_failed", vehicle.sysid, command=command, result=name)
            if result == 3:
                raise CommandUnsupported(vehicle.sysid, command, f"unsupported ({name})", result)
            raise CommandDenied(vehicle.sysid, command, f"refused: {name}", result)
        self._event("command_timeout", vehicle.sysid, command=command, attempts=retries + 1)
        raise CommandTimeout(vehicle.sysid, command,
                             f"got no COMMAND_ACK after {retries + 1} attempts", None)

    def _drop_pending(self, key: tuple[int, int], pending: _Pending) -> None:
        waiting = self._pending.get(key, [])
        if pending in waiting:
            waiting.remove(pending)

    # -- loops ------------------------------------------------------------------------
    async def _heartbeat_loop(self) -> None:
        beats = 0
        while True:
            self.broadcast(encode.heartbeat_gcs())
            if beats % round(TIMESYNC_EVERY_S) == 0:
                self._probe_latency()
            beats += 1
            await self.clock.sleep(1.0)

    def _probe_latency(self) -> None:
        """TIMESYNC to the live vehicles; each answer echoes ``ts1`` (our stamp) back.

        One request per link and peer: a TIMESYNC names no target, so every vehicle behind
        a shared port answers each request (one per vehicle there made N x N answers, 32,000
        a mission second for 254 vehicles); each of them expects the one ``ts1``."""
        now = self.clock.now()
        probes: dict[tuple[int, Peer], tuple[int, MavlinkVehicle]] = {}
        for vehicle in self.vehicles.values():
            if not vehicle.link_ok:
                continue
            key = (id(vehicle.transport), vehicle.peer)
            probe = probes.get(key)
            if probe is None:
                self._timesync_seq += 1
                ts1 = max(1, round(now * 1e9)) + self._timesync_seq  # unique, never 0
                probe = probes[key] = (ts1, vehicle)
            sent = vehicle.timesync_sent
            sent[probe[0]] = now
            while len(sent) > 8:  # unanswered probes (lost on the way) are forgotten
                del sent[next(iter(sent))]
        for ts1, vehicle in probes.values():
            vehicle.send(encode.timesync_request(ts1))

    def set_setpoints(self, pairs: list[tuple[MavlinkVehicle, Guidance]]) -> None:
        """New setpoints: sent at once (no wait for the stream's next tick), then streamed."""
        for vehicle, guidance in pairs:
            vehicle.setpoint = guidance
            vehicle.streaming = True
        self.stream_setpoints([v for v, _ in pairs if v.link_ok], self.clock.now())

    async def _stream_loop(self) -> None:
        """Re-send each vehicle's setpoint when it is overdue (not sent for
        :data:`STREAM_OVERDUE` periods: the planner was late or paused), so the autopilot
        hears one at least every 1.55 periods of ``setpoint_rate_hz`` (PX4 leaves OFFBOARD
        without a stream). Checked every half period; a cycle that sends on time is never
        doubled, also when it falls on the same instant (lockstep: always)."""
        period = 1.0 / self.setpoint_rate_hz
        next_t = self.clock.now()
        while True:
            now = self.clock.now()
            self._resend_overdue()
            next_t += 0.5 * period
            if next_t <= now:  # behind
                next_t = now + 0.5 * period
            await self.clock.sleep_until(next_t)

    def _overdue(self) -> list[MavlinkVehicle]:
        now = self.clock.now()
        overdue_s = STREAM_OVERDUE / self.setpoint_rate_hz
        return [v for v in self.vehicles.values()
                if v.streaming and v.setpoint is not None and v.link_ok
                and now - v.last_setpoint_t > overdue_s]

    def _resend_overdue(self) -> None:
        stale = self._overdue()
        if stale:
            self.stream_setpoints(stale, self.clock.now())

    def _stream_tick(self) -> None:
        """Lockstep: :meth:`_stream_loop`'s pass, called by the clock as it advances. A
        re-send waits for the loop's next pass like a woken task would (what the tasks
        woken before it send goes first); nothing overdue (the usual case) costs nothing
        more."""
        if not self._streaming_checks:
            return
        clock = self.clock
        assert isinstance(clock, LockstepClock)
        now = clock.now()
        if self._overdue():
            asyncio.get_running_loop().call_soon(self._resend_overdue)
        half_s = 0.5 / self.setpoint_rate_hz
        next_t = self._stream_next_t + half_s
        if next_t <= now:  # lockstep moves a grant at a time
            next_t = now + half_s
        self._stream_next_t = next_t
        clock.call_at(next_t, self._stream_tick)

    def stream_setpoints(self, vehicles: list[MavlinkVehicle], now: float) -> None:
        """Send every vehicle's current setpoint; one geodetic conversion for all the new
        ones (a re-sent setpoint reuses its conversion: it is the same lead point)."""
        vehicles = [v for v in vehicles if v.setpoint is not None]
        setpoints = [v.setpoint for v in vehicles if v.setpoint is not None]
        new = [i for i, (v, g) in enumerate(zip(vehicles, setpoints, strict=True))
               if v.lead_geodetic is None or v.lead_geodetic[0] is not g]
        if new:
            converted = encode.lead_points_geodetic([setpoints[i] for i in new], self.origin)
            for i, lead in zip(new, converted, strict=True):
                vehicles[i].lead_geodetic = (setpoints[i], lead)
        geodetic = [v.lead_geodetic[1] for v in vehicles if v.lead_geodetic is not None]
        boot_ms = int(now * 1000) % (1 << 32)
        for vehicle, guidance, lead in zip(vehicles, setpoints, geodetic, strict=True):
            for message in encode.setpoint_messages(
                vehicle.flavour, vehicle.sysid, guidance, self.origin,
                time_boot_ms=boot_ms, lead_geodetic=lead,
            ):
                vehicle.send(message)
            self.first_setpoint_t.setdefault(vehicle.sysid, now)
            vehicle.last_setpoint_t = now

    def stream_setpoint(self, vehicle: MavlinkVehicle, now: float) -> None:
        self.stream_setpoints([vehicle], now)

    def refresh_positions(self) -> None:
        """Convert every vehicle's new fix to the planning frame in one vectorised call."""
        stale = [v for v in self.vehicles.values()
                 if v.fix is not None and (v.converted is None or v.converted[0] is not v.fix)]
        fixes = [v.fix for v in stale if v.fix is not None]
        for vehicle, fix, position in zip(stale, fixes,
                                          positions_from_fixes(fixes, self.origin),
                                          strict=True):
            vehicle.converted = (fix, position)

    def snapshots(self) -> dict[int, VehicleSnapshot]:
        self.refresh_positions()
        return {sysid: v.snapshot() for sysid, v in self.vehicles.items()}

    async def _watchdog_loop(self) -> None:
        while True:
            self.check_links(self.clock.now())
            for transport in self.transports:
                transport.expire_idle()
            if self.signing_state is not None:
                self.signing_state.maybe_save()
            await self.clock.sleep(0.25)

    def check_links(self, now: float) -> None:
        """Lost after ``LINK_LOST_S`` without any frame; degraded / recovered from loss."""
        for vehicle in self.vehicles.values():
            silent_s = now - vehicle.last_heard_t
            if vehicle.link_ok and silent_s > LINK_LOST_S:
                vehicle.link_ok = False
                vehicle.quality.reset()
                self._event("link_lost", vehicle.sysid, silent_s=round(silent_s, 2))
                continue
            if not vehicle.link_ok:
                continue
            changed = vehicle.quality.update(now)
            if changed is not None:
                self._event("link_degraded" if changed else "link_recovered", vehicle.sysid,
                            loss_pct=loss_pct(vehicle.quality.loss(now)))

    # -- receiving --------------------------------------------------------------------
    def _receive(self, transport: Transport, data: bytes, peer: Peer) -> None:
        parser = self._parsers.get((id(transport), peer))
        if parser is None:
            parser = self._parsers[(id(transport), peer)] = self._parser()
        if not parser.buf_len():  # nothing left over from an earlier datagram
            # The plain frames directly (gcs_occupy.wire); pymavlink from the first other one on.
            fast, stop = self._splitter.split(data)
            for msg in fast:
                self._dispatch(msg, transport, peer)
            if stop == len(data):
                return
            data = data[stop:]
        try:
            messages = parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed frames despite robust mode
            self.counters["bad_frames"] += 1
            return
        for msg in messages:
            self._dispatch(msg, transport, peer)

    def _dispatch(self, msg: Any, transport: Transport, peer: Peer) -> None:
        name = msg.get_type()
        if name == "BAD_DATA":
            self.counters["bad_frames"] += 1
            return
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        check, tlog = self.signature_check, self.tlog
        if check is not None or tlog is not None:
            buf = bytes(msg.get_msgbuf())
            if check is not None and check.check(
                    buf, msg.get_header().incompat_flags, sysid, compid) != "ok":
                return  # counted by reason in check.counts
            if tlog is not None:
                tlog(buf)
        self.counters["received"] += 1
        vehicle = self.vehicles.get(sysid)
        if vehicle is not None:
            if vehicle.transport is not transport or vehicle.peer != peer:
                self._conflict(vehicle, transport, peer)
                return
            if compid == 1:
                vehicle.last_heard_t = now = self.clock.now()
                vehicle.quality.note(msg.get_seq(), now)
                if not vehicle.link_ok:
                    vehicle.link_ok = True
                    self._event("link_regained", sysid)
        if compid == REFEREE_COMPID and name == "NAMED_VALUE_INT":
            self._on_referee(msg, sysid, transport, peer)
            return
        if vehicle is None and name == "HEARTBEAT" and compid == 1:
            vehicle = self._discover(msg, sysid, transport, peer)
        handler = self._handlers.get(name)
        if handler is None:
            if name not in self._unknown_warned:
                self._unknown_warned.add(name)
                log.debug("ignoring %s messages", name)
            return
        try:
            handler(msg, vehicle, compid)
        except Exception:
            self.counters["handler_errors"] += 1
            log.exception("handler for %s from system %d failed", name, sysid)

    def _discover(self, msg: Any, sysid: int, transport: Transport, peer: Peer
                  ) -> MavlinkVehicle | None:
        if msg.autopilot == AUTOPILOT_INVALID or msg.type in (TYPE_GCS, TYPE_ADSB):
            return None
        flavour = detect_flavour(msg.autopilot, msg.type)
        if flavour is None:
            if f"flavour {sysid}" not in self._unknown_warned:
                self._unknown_warned.add(f"flavour {sysid}")
                self._event("unsupported_vehicle", sysid, autopilot=int(msg.autopilot),
                            type=int(msg.type))
            return None
        vehicle = MavlinkVehicle(self, sysid, transport, peer, flavour)
        vehicle.last_heard_t = self.clock.now()
        vehicle.quality.note(msg.get_seq(), vehicle.last_heard_t)
        self.vehicles[sysid] = vehicle
        transport.pin(peer)  # bound: never forgotten, and where broadcasts go
        self._event("vehicle_discovered", sysid, flavour=flavour, link=str(transport.url),
                    peer=_peer_text(peer))
        self.discovered.set()
        for message_id, rate_hz in STREAMS_HZ.items():
            vehicle.send(encode.message_interval(sysid, message_id, rate_hz))
        return vehicle

    def _conflict(self, vehicle: MavlinkVehicle, transport: Transport, peer: Peer) -> None:
        """A second source claims ``vehicle``'s sysid: reported once, then only counted."""
        self.counters["sysid_conflict_msgs"] += 1
        source = (vehicle.sysid, id(transport), peer)
        if source in self._conflicts or len(self._conflicts) >= MAX_CONFLICT_SOURCES:
            return
        self._conflicts.add(source)
        self.counters["sysid_conflicts"] += 1
        self._event("sysid_conflict", vehicle.sysid, link=str(transport.url),
                    peer=_peer_text(peer), bound_link=str(vehicle.transport.url),
                    bound_peer=_peer_text(vehicle.peer))
        log.warning("system %d claimed from %s on %s, but it is bound to %s on %s: ignored",
                    vehicle.sysid, _peer_text(peer), transport.url, _peer_text(vehicle.peer),
                    vehicle.transport.url)

    def _on_referee(self, msg: Any, sysid: int, transport: Transport, peer: Peer) -> None:
        """The fleet's control plane: step marks and judgements (gcs_occupy.protocol)."""
        ref = referee_message(msg)
        if ref is None:
            self.counters["referee_unknown"] += 1
            return
        if ref.judgement is None:
            key = id(transport)
            # One source of marks per transport: the first (the fleet marks from the same
            # socket as its telemetry); a stranger's marks must not move our clock.
            source = self._mark_source.setdefault(key, (peer, sysid))
            if source != (peer, sysid):
                self.counters["marks_rejected"] += 1
                return
            if ref.t_s >= self.marks.get(key, -1.0):
                self.marks[key] = ref.t_s
                waiting = self._mark_waiter
                if waiting is not None:
                    seen = self.marked_until()
                    if seen is not None and seen >= waiting[0] - 1e-6:
                        self._mark_waiter = None
                        if not waiting[1].done():
                            waiting[1].set_result(None)
            return
        vehicle = self.vehicles.get(sysid)
        # Believed only from the link (and peer) the vehicle was discovered on.
        if vehicle is None or vehicle.transport is not transport or peer != vehicle.peer:
            self.counters["referee_rejected"] += 1
            return
        self.counters["judgements"] += 1
        self.on_judgement(sysid, ref.judgement, ref.t_s, ref.value)

    def _on_heartbeat(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int) -> None:
        if vehicle is None or compid != 1:
            return
        vehicle.base_mode, vehicle.custom_mode = int(msg.base_mode), int(msg.custom_mode)
        vehicle.last_heartbeat_t = self.clock.now()

    def _on_global_position(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int
                            ) -> None:
        if vehicle is not None and compid == 1:
            # Dated by arrival_s: in lockstep a step's fix is of the step's end, not of
            # the last mark (its age would be a period too old).
            arrived = self.clock.arrival_s()
            fresh = arrived - vehicle.velocity_t <= VELOCITY_FRESH_S
            fix = fix_from_global(msg, vehicle.velocity_ned_mps if fresh else None)
            if fix is not None:
                vehicle.fix = fix  # converted to the planning frame when read, in bulk
                vehicle.fix_t = arrived
                waiter = self._fix_waiter
                if waiter is not None and not waiter.done():
                    waiter.set_result(None)

    def _on_local_position(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int
                           ) -> None:
        if vehicle is not None and compid == 1:
            velocity = (float(msg.vx), float(msg.vy), float(msg.vz))
            if all(math.isfinite(v) and abs(v) < 2000.0 for v in velocity):
                vehicle.velocity_ned_mps = velocity
                vehicle.velocity_t = self.clock.arrival_s()

    def _on_command_ack(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int) -> None:
        if vehicle is None:
            return
        target = (int(getattr(msg, "target_system", 0)), int(getattr(msg, "target_component", 0)))
        if compid != 1 or target not in ACK_TARGETS:
            self.counters["acks_not_for_us"] += 1
            return
        result = int(msg.result)
        vehicle.ack_results[RESULT_NAMES.get(result, str(result))] += 1
        waiting = self._pending.get((vehicle.sysid, int(msg.command)))
        while waiting:
            pending = waiting.pop(0)
            if not pending.future.done():
                pending.future.set_result(result)
                return

    def _on_adsb(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int) -> None:
        track = track_from_adsb(msg, self.origin)
        if track is None:
            self.counters["adsb_rejected"] += 1
            return
        self.on_track(track, msg.get_srcSystem())

    def _on_sys_status(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int) -> None:
        if vehicle is not None and compid == 1:
            was = vehicle.gps_ok
            vehicle.gps_health_ok = gps_healthy(msg)
            self._gps_changed(vehicle, was)

    def _on_gps_raw(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int) -> None:
        if vehicle is not None and compid == 1:
            was = vehicle.gps_ok
            vehicle.fix_type = gps_fix_type(msg)
            self._gps_changed(vehicle, was)

    def _gps_changed(self, vehicle: MavlinkVehicle, was: bool) -> None:
        if vehicle.gps_ok != was:
            self._event("gps_health", vehicle.sysid, healthy=vehicle.gps_ok,
                        sensor_healthy=vehicle.gps_health_ok, fix_type=vehicle.fix_type)

    def _on_timesync(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int) -> None:
        """An answer to our probe (``tc1`` set, ``ts1`` one of ours): the round trip."""
        if vehicle is None or compid != 1 or int(msg.tc1) == 0:
            return
        sent_t = vehicle.timesync_sent.pop(int(msg.ts1), None)
        if sent_t is None:
            return
        rtt = max(0.0, self.clock.now() - sent_t)
        vehicle.rtt_s = rtt if vehicle.rtt_s is None else 0.7 * vehicle.rtt_s + 0.3 * rtt

    def _on_extended_sys_state(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int
                               ) -> None:
        if vehicle is not None and compid == 1:
            vehicle.landed_state = int(msg.landed_state)

    def _on_statustext(self, msg: Any, vehicle: MavlinkVehicle | None, compid: int) -> None:
        if vehicle is None:
            return
        text = msg.text if isinstance(msg.text, str) else msg.text.decode("ascii", "replace")
        text = text.rstrip("\x00")
        vehicle.statustexts.append(text)
        del vehicle.statustexts[:-50]
        self._event("statustext", vehicle.sysid, severity=int(msg.severity), text=text)

    def _event(self, kind: str, sysid: int, **fields: Any) -> None:
        self.on_event({"t_s": round(self.clock.now(), 3), "event": kind, "sysid": sysid,
                       **fields})

    # -- figures ----------------------------------------------------------------------
    def trust_counters(self) -> dict[str, int]:
        """What was refused or dropped, by reason (for the report and the dashboard)."""
        c = self.counters
        out = {name: int(c[name]) for name in TRUST_COUNTERS}
        check = self.signature_check
        out["signed_ok"] = check.counts["ok"] if check is not None else 0
        for reason in REJECT_REASONS:
            out[f"signing_{reason}_rejected"] = check.counts[reason] if check else 0
        for name in TRANSPORT_COUNTERS:
            out[name] = sum(int(t.counters[name]) for t in self.transports)
        out["parsers"] = len(self._parsers)
        return out


def _peer_text(peer: Peer) -> str:
    return f"{peer[0]}:{peer[1]}"


ACK_TARGETS = frozenset({(GCS_SYSID, GCS_COMPID), (GCS_SYSID, 0), (0, 0)})
"""COMMAND_ACK targets that are us: 255/190, 255/any component, or 0/0 (fields not filled)."""
TRUST_COUNTERS = ("sysid_conflicts", "sysid_conflict_msgs", "acks_not_for_us",
                  "marks_rejected", "referee_rejected", "bad_frames", "handler_errors")
TRANSPORT_COUNTERS = ("peers_evicted", "peers_expired", "tx_dropped_full")
