"""The same link interface over MAVSDK 4.x (the native binding, ``mavsdk.asyncio``).

Arming and take-off go through MAVSDK's action plugin; fixed-wing guidance through
``goto_location_fixedwing`` (MAV_CMD_DO_REPOSITION to the lead point), multirotor guidance
through the offboard plugin; weapon release through ``set_actuator``; target tracks from
the transponder plugin (ADSB_VEHICLE). Telemetry arrives from MAVSDK's subscriptions and is
turned into the same SI :class:`~.station.VehicleSnapshot` by :mod:`.convert`.

MAVSDK drives PX4 only here: it maps ArduPlane GUIDED to a mode it reports as UNKNOWN.

Health is MAVSDK's own: ``gps_ok`` is ``health.is_global_position_ok`` (SYS_STATUS's GPS bits,
as MAVSDK reads them) and, once GPS info has arrived, a 3D fix; ``mode`` is its flight mode.
``link_ok`` follows any telemetry update. Over a UDP link with a tlog relay, the relay sees
every frame, so loss comes from sequence gaps as in the pymavlink station (:mod:`.quality`);
over TCP (no relay) the loss is not known.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import AsyncIterator, Callable
from typing import Any

from ..clock import MissionClock
from ..mission import Origin
from . import convert
from .convert import Position, referee_message
from .encode import Guidance
from .flavour import PX4
from .quality import LINK_DEGRADED, LINK_LOST, LINK_OK, LinkQuality, loss_pct
from .relay import TlogRelay
from .station import (
    GPS_FIX_3D,
    LINK_LOST_S,
    CommandDenied,
    CommandTimeout,
    CommandUnsupported,
    EventSink,
    JudgementSink,
    TrackSink,
    VehicleSnapshot,
)
from .transport import parse_link_url

log = logging.getLogger(__name__)

_URL_SCHEMES = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout"}


def mavsdk_url(url: str) -> str:
    """Our connection string -> MAVSDK's (``udpin:H:P`` -> ``udpin://H:P``)."""
    parsed = parse_link_url(url)
    return f"{_URL_SCHEMES[parsed.kind]}://{parsed.host}:{parsed.port}"


def _command_error(sysid: int, exc: Exception) -> Exception:
    result = getattr(getattr(exc, "result", None), "name", str(exc))
    if "TIMEOUT" in result:
        return CommandTimeout(sysid, 0, f"MAVSDK: {result}")
    if "UNSUPPORTED" in result:
        return CommandUnsupported(sysid, 0, f"MAVSDK: {result}")
    return CommandDenied(sysid, 0, f"MAVSDK: {result}")


class MavsdkVehicle:
    """One PX4 system seen through MAVSDK."""

    def __init__(self, station: MavsdkStation, system: Any, sysid: int, fixed_wing: bool):
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
        from mavsdk.asyncio.plugins.transponder import TransponderAsync

        self.station = station
        self.system = system
        self.sysid = sysid
        self.flavour = PX4
        self.fixed_wing = fixed_wing
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.telemetry = TelemetryAsync(system)
        self.transponder = TransponderAsync(system)
        self.position: Position | None = None
        self._geo: tuple[float, float, float] | None = None
        self._velocity_ned = (0.0, 0.0, 0.0)
        self.armed = False
        self.armed_known = False
        self.landed_known = False
        self._speed_sent_mps: float | None = None
        self.mode = "UNKNOWN"
        self.landed_state = 0
        self.last_update_t = station.clock.now()  # discovery counts as hearing from it
        self.position_t = -math.inf
        self.global_position_ok = False  # MAVSDK health; False until it says otherwise
        self.fix_type: int | None = None
        self.quality = LinkQuality()  # fed by the tlog relay, when there is one
        self.relayed = False
        self.setpoint: Guidance | None = None
        self.last_setpoint_t = -math.inf
        self.guided = False
        self.link_ok = True
        self._tasks: list[asyncio.Task[None]] = []
        # MAVSDK calls run in executor threads that a cancelled await cannot stop; they are
        # kept here so close() lets them finish before MAVSDK is destroyed (else they block
        # forever, and so does the interpreter's exit).
        self.inflight: set[asyncio.Future[Any]] = set()

    async def call(self, coro: Any) -> Any:
        """Await a MAVSDK call so that cancelling the caller leaves the call tracked."""
        task = asyncio.ensure_future(coro)
        self.inflight.add(task)
        task.add_done_callback(self.inflight.discard)
        return await asyncio.shield(task)

    async def set_rates(self, rate_hz: float) -> None:
        """Ask for position and velocity at the planner's rate (MAVSDK's default is lower)."""
        for name in ("set_rate_position", "set_rate_position_velocity_ned"):
            with contextlib.suppress(Exception):
                await getattr(self.telemetry, name)(rate_hz)

    def start(self) -> None:
        self._tasks.append(asyncio.create_task(self.set_rates(10.0),
                                               name=f"mavsdk {self.sysid} rates"))
        subscriptions: list[tuple[str, Callable[[Any], None]]] = [
            ("subscribe_position", self._on_position),
            # velocity_ned comes from GLOBAL_POSITION_INT, whose int16 cm/s saturate at
            # 327 m/s; position_velocity_ned carries LOCAL_POSITION_NED's floats.
            ("subscribe_position_velocity_ned", self._on_position_velocity),
            ("subscribe_armed", self._on_armed),
            ("subscribe_flight_mode", self._on_flight_mode),
            ("subscribe_landed_state", self._on_landed),
            ("subscribe_status_text", self._on_status_text),
            ("subscribe_health", self._on_health),
            ("subscribe_gps_info", self._on_gps_info),
        ]
        for name, handler in subscriptions:
            self._tasks.append(asyncio.create_task(
                self._consume(getattr(self.telemetry, name)(), handler),
                name=f"mavsdk {self.sysid} {name}"))
        self._tasks.append(asyncio.create_task(
            self._consume(self.transponder.subscribe_transponder(), self._on_adsb),
            name=f"mavsdk {self.sysid} transponder"))
        self._tasks.append(asyncio.create_task(self._stream(), name=f"mavsdk {self.sysid} stream"))

    async def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task

    async def _consume(self, stream: AsyncIterator[Any], handler: Callable[[Any], None]
                       ) -> None:
        try:
            async for item in stream:
                try:
                    handler(item)
                except Exception:
                    log.exception("MAVSDK telemetry handler failed")
        finally:
            with contextlib.suppress(Exception):
                await stream.aclose()  # type: ignore[attr-defined]

    # -- telemetry -> SI --------------------------------------------------------------
    def _touch(self) -> None:
        self.last_update_t = self.station.clock.now()
        if not self.link_ok:
            self.link_ok = True
            self.station.event("link_regained", self.sysid)

    def _on_position(self, p: Any) -> None:
        self._geo = (p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
        north, east, down = self._velocity_ned
        self.position = convert.position_from_geodetic(
            self.station.origin, self.station.clock.now(), *self._geo, north, east, down, None)
        self.position_t = self.station.clock.now()
        self._touch()

    def _on_position_velocity(self, pv: Any) -> None:
        v = pv.velocity
        self._velocity_ned = (v.north_m_s, v.east_m_s, v.down_m_s)
        self._touch()

    def _on_armed(self, armed: bool) -> None:
        self.armed = bool(armed)
        self.armed_known = True
        self._touch()

    @property
    def ready(self) -> bool:
        """Position, armed and landed state all heard at least once."""
        return self.position is not None and self.armed_known and self.landed_known

    def _on_flight_mode(self, mode: Any) -> None:
        self.mode = getattr(mode, "name", str(mode))
        self._touch()

    @property
    def gps_ok(self) -> bool:
        return self.global_position_ok and (self.fix_type is None
                                            or self.fix_type >= GPS_FIX_3D)

    def _on_health(self, health: Any) -> None:
        was = self.gps_ok
        self.global_position_ok = bool(health.is_global_position_ok)
        self._gps_changed(was)
        self._touch()

    def _on_gps_info(self, info: Any) -> None:
        was = self.gps_ok
        fix = getattr(info.fix_type, "value", info.fix_type)
        self.fix_type = int(fix)
        self._gps_changed(was)

    def _gps_changed(self, was: bool) -> None:
        if self.gps_ok != was:
            self.station.event("gps_health", self.sysid, healthy=self.gps_ok,
                               sensor_healthy=self.global_position_ok, fix_type=self.fix_type)

    @property
    def link_quality(self) -> str:
        if not self.link_ok:
            return LINK_LOST
        return LINK_DEGRADED if self.quality.degraded else LINK_OK

    def _on_landed(self, state: Any) -> None:
        self.landed_state = int(state)
        self.landed_known = True

    def _on_status_text(self, status: Any) -> None:
        severity = getattr(getattr(status, "type", None), "value", 6)
        self.station.event("statustext", self.sysid, severity=int(severity),
                           text=str(status.text).rstrip("\x00"))

    def _on_adsb(self, a: Any) -> None:
        track = convert.track_from_report(
            self.station.origin, a.icao_address, a.latitude_deg, a.longitude_deg,
            a.absolute_altitude_m, a.heading_deg, a.horizontal_velocity_m_s,
            str(a.callsign), "adsb")
        if track is not None:
            self.station.on_track(track, self.sysid)

    def snapshot(self) -> VehicleSnapshot:
        now = self.station.clock.now()
        return VehicleSnapshot(
            sysid=self.sysid, flavour=self.flavour, mode=self.mode, armed=self.armed,
            # MAVSDK does not expose heartbeats: any update stands for one.
            link_ok=self.link_ok, heartbeat_age_s=now - self.last_update_t,
            position=self.position, gps_ok=self.gps_ok, landed_state=self.landed_state,
            guided=self.guided, setpoint_age_s=now - self.last_setpoint_t,
            link_age_s=now - self.last_update_t, link_quality=self.link_quality,
            loss_pct=loss_pct(self.quality.loss(now)) if self.relayed else None,
            fix_age_s=now - self.position_t, fix_type=self.fix_type,
        )

    # -- commands ---------------------------------------------------------------------
    async def _do(self, call: Any) -> None:
        try:
            await self.call(call)
        except Exception as exc:  # ActionError / OffboardError carry a result enum
            raise _command_error(self.sysid, exc) from exc

    async def takeoff(self, alt_m: float) -> None:
        await self._do(self.action.set_takeoff_altitude(float(alt_m)))
        await self._do(self.action.arm())
        await self._do(self.action.takeoff())

    def set_setpoint(self, guidance: Guidance) -> None:
        self.setpoint = guidance

    async def engage(self) -> None:
        """Fixed-wing: repositions keep it in HOLD; multirotor: start offboard."""
        while self.setpoint is None:
            await self.station.clock.sleep(0.1)
        if not self.fixed_wing:
            from mavsdk.asyncio.plugins.offboard import PositionGlobalYaw

            await self.station.clock.sleep(1.0)
            alt_type = PositionGlobalYaw.AltitudeType.AMSL
            lat, lon, alt = self._lead_geodetic(self.setpoint)
            await self._do(self.offboard.set_position_global(
                PositionGlobalYaw(lat, lon, alt, 0.0, alt_type)))
            await self._do(self.offboard.start())
        self.guided = True

    async def hold(self) -> None:
        self.guided = False
        await self._do(self.action.hold())

    async def release(self, channel: int) -> None:
        await self._do(self.action.set_actuator(int(channel), 1.0))

    def _lead_geodetic(self, guidance: Guidance) -> tuple[float, float, float]:
        from ..model import planning_to_geodetic

        o = self.station.origin
        lat, lon, alt = planning_to_geodetic(*guidance.lead_xy_m, guidance.alt_m,
                                             o.lat_deg, o.lon_deg, o.alt_m)
        return float(lat), float(lon), float(alt)

    async def _stream(self) -> None:
        period = 1.0 / self.station.setpoint_rate_hz
        while True:
            started = self.station.clock.now()
            if self.guided and self.setpoint is not None and self.link_ok:
                lat, lon, alt = self._lead_geodetic(self.setpoint)
                try:
                    if self.fixed_wing:
                        speed = self.setpoint.speed_mps
                        if self._speed_sent_mps is None or abs(speed - self._speed_sent_mps) > 0.5:
                            # DO_CHANGE_SPEED
                            await self.call(self.action.set_current_speed(float(speed)))
                            self._speed_sent_mps = speed
                        await self.call(self.action.goto_location_fixedwing(lat, lon, alt, 0.0))
                    else:
                        from mavsdk.asyncio.plugins.offboard import PositionGlobalYaw

                        await self.call(self.offboard.set_position_global(PositionGlobalYaw(
                            lat, lon, alt, 0.0, PositionGlobalYaw.AltitudeType.AMSL)))
                    self.last_setpoint_t = self.station.clock.now()
                except Exception as exc:
                    self.station.counters_failed += 1
                    log.debug("MAVSDK setpoint to %d failed: %s", self.sysid, exc)
            await self.station.clock.sleep_until(started + period)


class MavsdkStation:
    """Backend over MAVSDK: one Mavsdk instance for every link."""

    def __init__(self, origin: Origin, clock: MissionClock, *, setpoint_rate_hz: float = 10.0,
                 on_event: EventSink | None = None, on_track: TrackSink | None = None,
                 signing_passphrase: str | None = None,
                 tlog: Callable[[bytes], None] | None = None,
                 on_judgement: JudgementSink | None = None) -> None:
        if signing_passphrase:
            raise ValueError("MAVSDK has no MAVLink 2 signing (MAVSDK#1060): "
                             "use --backend pymavlink with a signing key")
        self.origin = origin
        self.clock = clock
        self.setpoint_rate_hz = setpoint_rate_hz
        self.on_event = on_event or (lambda event: None)
        self.on_track = on_track or (lambda track, sysid: None)
        self.on_judgement = on_judgement or (lambda sysid, kind, t_s, value: None)
        self._mavsdk: Any = None
        self._vehicles: dict[int, MavsdkVehicle] = {}
        self.counters_failed = 0
        self._watchdog: asyncio.Task[None] | None = None
        self.tlog = tlog
        self._relays: list[TlogRelay] = []

    @property
    def vehicles(self) -> dict[int, MavsdkVehicle]:
        return self._vehicles

    def snapshots(self) -> dict[int, VehicleSnapshot]:
        return {sysid: v.snapshot() for sysid, v in self._vehicles.items()}

    def set_setpoints(self, pairs: list[tuple[MavsdkVehicle, Guidance]]) -> None:
        for vehicle, guidance in pairs:
            vehicle.set_setpoint(guidance)

    def event(self, kind: str, sysid: int, **fields: Any) -> None:
        self.on_event({"t_s": round(self.clock.now(), 3), "event": kind, "sysid": sysid,
                       **fields})

    def _instance(self) -> Any:
        if self._mavsdk is None:
            from mavsdk.asyncio import Configuration, Mavsdk

            self._mavsdk = Mavsdk(Configuration.create_manual(255, 190, True))
        return self._mavsdk

    async def add_link(self, url: str) -> str:
        """Connect MAVSDK; UDP links go through a relay that writes the tlog."""
        parsed = parse_link_url(url)
        target = mavsdk_url(url)
        if self.tlog is not None and parsed.kind in ("udpin", "udpout"):
            relay = TlogRelay(parsed, self.tlog, self._from_relay)
            target = await relay.open()
            self._relays.append(relay)
        elif self.tlog is not None:
            self.event("tlog_unavailable", 0, link=url, reason="MAVSDK over TCP is not relayed")
        await self._instance().add_any_connection(target)
        return target

    def _from_relay(self, msg: Any) -> None:
        """Judgements the relay saw (MAVSDK itself drops NAMED_VALUE_INT), and every
        vehicle frame's sequence number (the link's loss)."""
        if msg.get_srcComponent() == 1:
            vehicle = self._vehicles.get(msg.get_srcSystem())
            if vehicle is not None:
                vehicle.relayed = True
                vehicle.quality.note(msg.get_seq(), self.clock.now())
            return
        ref = referee_message(msg)
        if ref is not None and ref.judgement is not None and ref.sysid in self._vehicles:
            self.on_judgement(ref.sysid, ref.judgement, ref.t_s, ref.value)

    async def start(self) -> None:
        self._watchdog = asyncio.create_task(self._watch(), name="mavsdk watchdog")

    async def _watch(self) -> None:
        while True:
            now = self.clock.now()
            for vehicle in self._vehicles.values():
                if vehicle.link_ok and now - vehicle.last_update_t > LINK_LOST_S:
                    vehicle.link_ok = False
                    vehicle.quality.reset()
                    self.event("link_lost", vehicle.sysid)
                    continue
                changed = vehicle.quality.update(now) if vehicle.link_ok else None
                if changed is not None:
                    self.event("link_degraded" if changed else "link_recovered", vehicle.sysid,
                               loss_pct=loss_pct(vehicle.quality.loss(now)))
            await self.clock.sleep(0.25)

    def trust_counters(self) -> dict[str, int]:
        """MAVSDK refuses and drops inside itself; only the failed setpoints are known."""
        return {"setpoints_failed": self.counters_failed}

    async def wait_for_vehicles(self, count: int, timeout_s: float) -> list[int]:
        from mavsdk.vehicle import Vehicle

        deadline = time.monotonic() + timeout_s
        mavsdk = self._instance()
        while time.monotonic() < deadline:
            for system in await mavsdk.get_systems():
                if not await system.has_autopilot():
                    continue
                sysid = int(await system.get_system_id())
                if sysid in self._vehicles:
                    continue
                fixed_wing = await system.vehicle_type() != Vehicle.MULTICOPTER
                vehicle = MavsdkVehicle(self, system, sysid, fixed_wing)
                self._vehicles[sysid] = vehicle
                vehicle.start()
                self.event("vehicle_discovered", sysid, flavour=PX4, backend="mavsdk")
            ready = [v for v in self._vehicles.values() if v.ready]
            if len(ready) >= count:
                break
            await asyncio.sleep(0.1)
        return sorted(self._vehicles)

    async def close(self) -> None:
        if self._watchdog is not None:
            self._watchdog.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._watchdog
        for vehicle in self._vehicles.values():
            await vehicle.close()
        inflight = set().union(*(v.inflight for v in self._vehicles.values()))
        if inflight:  # let commands already sent time out or finish (MAVSDK retries ~1.5 s)
            await asyncio.wait(inflight, timeout=5.0)
        if self._mavsdk is not None:
            with contextlib.suppress(Exception):
                self._mavsdk.destroy()
            self._mavsdk = None
        for relay in self._relays:
            relay.close()
