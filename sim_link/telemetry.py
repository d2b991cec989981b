"""Packet builders: fleet state -> outbound messages as data, and the stream schedule.

An outbound message is ``(index, name, fields)``: the vehicle's index in the fleet, the
MAVLink message name and a mapping of the pymavlink constructor's keyword arguments. Streamed
telemetry is built for every vehicle due at once and leaves as one
:class:`~sim_link.transport.Batch` per message type (the fields as columns, the payloads
packed as one numpy record array; ``Batch.messages()`` gives the same messages one by one).
The transport encodes them; nothing here touches sockets, so the builders are testable as is.

:class:`Streams` keeps, per vehicle and message, the interval (seconds, ``inf`` = off)
and the next due time as ``(n_streams, n_vehicles)`` numpy arrays, so finding what is due
across a large fleet is one comparison. ``SET_MESSAGE_INTERVAL`` and
``REQUEST_DATA_STREAM`` change these intervals.

Positions and velocities are what the vehicles' navigation says (``Scene.reported_xy``,
``Scene.ground_velocity``): the truth unless a GPS fault degrades it, over the ground in wind
(``hdg``, ATTITUDE's yaw and VFR_HUD's ``heading`` stay the heading, VFR_HUD's ``airspeed``
the airspeed). ADSB_VEHICLE forwards the scene's target report; each vehicle forwards each
report once.

Values are clamped to their MAVLink field types (a 450 m/s vehicle does not fit the
int16 cm/s velocity of GLOBAL_POSITION_INT: it is clipped; use LOCAL_POSITION_NED or
VFR_HUD for speeds above 327 m/s).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from itertools import repeat
from typing import Any, Protocol

import numpy as np

from gcs_occupy.mission import DEFAULT_TARGET_RATE_HZ, Mission
from gcs_occupy.model import theta_to_yaw
from gcs_occupy.model.frames import PlanningFrame
from gcs_occupy.model.scalar_frame import scalar_planning_frame

from .physics import FleetState
from .scene import Scene
from .target import Target
from .transport import Batch, packs_directly

Outbound = tuple[int, str, Mapping[str, Any]]
Item = Outbound | Batch
"""What the world's outbox holds: one message, or one message type said by several
vehicles (:meth:`Batch.messages` gives it as messages)."""

INT16_MAX = 32767
UINT16_MAX = 65535

# Message ids of the streams we schedule (MAVLink common).
MSG_IDS: dict[str, int] = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "SYSTEM_TIME": 2, "GPS_RAW_INT": 24, "ATTITUDE": 30,
    "LOCAL_POSITION_NED": 32, "GLOBAL_POSITION_INT": 33, "VFR_HUD": 74,
    "POSITION_TARGET_LOCAL_NED": 85, "POSITION_TARGET_GLOBAL_INT": 87, "ALTITUDE": 141,
    "BATTERY_STATUS": 147, "AUTOPILOT_VERSION": 148, "HOME_POSITION": 242,
    "EXTENDED_SYS_STATE": 245, "ADSB_VEHICLE": 246, "MISSION_CURRENT": 42,
}
NAMES_BY_ID = {v: k for k, v in MSG_IDS.items()}

#: Messages whose fields each vehicle's autopilot builds: message -> Autopilot method.
PER_VEHICLE_FIELDS = {
    "HEARTBEAT": "heartbeat_fields", "SYS_STATUS": "sys_status_fields",
    "BATTERY_STATUS": "battery_fields", "AUTOPILOT_VERSION": "version_fields",
    "HOME_POSITION": "home_fields",
    "POSITION_TARGET_LOCAL_NED": "position_target_local_fields",
    "POSITION_TARGET_GLOBAL_INT": "position_target_global_fields",
}

STREAMS = (
    "HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "GPS_RAW_INT", "ATTITUDE", "LOCAL_POSITION_NED",
    "GLOBAL_POSITION_INT", "VFR_HUD", "POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_GLOBAL_INT",
    "ALTITUDE", "BATTERY_STATUS", "HOME_POSITION", "EXTENDED_SYS_STATE", "ADSB_VEHICLE",
    "MISSION_CURRENT",
)
STREAM_INDEX = {name: k for k, name in enumerate(STREAMS)}
ONE_SHOT = ("AUTOPILOT_VERSION",)
"""Messages sent only on request (REQUEST_MESSAGE), never streamed."""

# REQUEST_DATA_STREAM groups (ArduPilot's assignment of messages to MAV_DATA_STREAM ids).
DATA_STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    1: ("GPS_RAW_INT",),  # RAW_SENSORS
    2: ("SYS_STATUS", "GPS_RAW_INT", "MISSION_CURRENT", "POSITION_TARGET_GLOBAL_INT",
        "POSITION_TARGET_LOCAL_NED"),  # EXTENDED_STATUS
    6: ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"),  # POSITION
    10: ("ATTITUDE",),  # EXTRA1
    11: ("VFR_HUD",),  # EXTRA2
    12: ("SYSTEM_TIME", "BATTERY_STATUS", "EXTENDED_SYS_STATE", "ALTITUDE", "HOME_POSITION",
         "ADSB_VEHICLE"),  # EXTRA3
}
DATA_STREAM_GROUPS[0] = tuple(dict.fromkeys(m for g in DATA_STREAM_GROUPS.values() for m in g))


ADSB_RATE_HZ = DEFAULT_TARGET_RATE_HZ
"""How often each vehicle forwards the target as ADSB_VEHICLE (the in-process runner feeds
its track table at the same rate): the newest report it has not forwarded yet."""


def default_rates_hz(telemetry_rate_hz: float) -> dict[str, float]:
    """Default stream rates; position and attitude at the mission's telemetry rate."""
    return {
        "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "SYSTEM_TIME": 1.0, "GPS_RAW_INT": 1.0,
        "ATTITUDE": telemetry_rate_hz, "LOCAL_POSITION_NED": telemetry_rate_hz / 2.0,
        "GLOBAL_POSITION_INT": telemetry_rate_hz, "VFR_HUD": 2.0,
        "POSITION_TARGET_LOCAL_NED": 2.0, "POSITION_TARGET_GLOBAL_INT": 2.0,
        "ALTITUDE": 1.0, "BATTERY_STATUS": 0.5, "HOME_POSITION": 0.2,
        "EXTENDED_SYS_STATE": 1.0, "ADSB_VEHICLE": ADSB_RATE_HZ, "MISSION_CURRENT": 0.5,
    }


class Streams:
    """Per-vehicle stream intervals and due times, ``(len(STREAMS), n)`` arrays."""

    def __init__(self, n: int, telemetry_rate_hz: float) -> None:
        rates = default_rates_hz(telemetry_rate_hz)
        self.default_interval_s = np.array([1.0 / rates[s] for s in STREAMS])
        self.interval_s = np.repeat(self.default_interval_s[:, None], n, axis=1)
        # Every vehicle on the same phase: position-derived messages share one geodetic
        # conversion per tick (cheaper than staggering for a large fleet).
        self.next_due_s = np.zeros((len(STREAMS), n))
        self.earliest_s = 0.0
        # Small fleets (_due_rows): each stream's earliest due time over the vehicles sent
        # to, under the send mask it was taken with (None: to be taken again), so a step
        # looks only at the streams due.
        self._row_send: list[bool] | None = None
        self._row_min_s: list[float] = []

    def set_interval(self, i: int, name: str, interval_s: float, now_s: float) -> None:
        """``interval_s``: seconds, ``inf`` = off, ``0`` = default."""
        k = STREAM_INDEX[name]
        value = self.default_interval_s[k] if interval_s == 0 else interval_s
        self.interval_s[k, i] = value
        self.next_due_s[k, i] = now_s
        self.earliest_s = min(self.earliest_s, now_s)
        self._row_send = None

    def interval(self, i: int, name: str) -> float:
        return float(self.interval_s[STREAM_INDEX[name], i])

    def due(self, now_s: float, send_mask: np.ndarray) -> list[tuple[str, np.ndarray]]:
        """Streams due now, each with the indices of the vehicles due; advances the schedule."""
        if now_s + 1e-9 < self.earliest_s:
            return []
        if self.next_due_s.shape[1] < SCALAR_MAX_VEHICLES:
            return self._due_rows(now_s, send_mask)
        due = (self.next_due_s <= now_s + 1e-9) & send_mask[None, :]
        if not due.any():
            self.earliest_s = float(np.min(np.where(send_mask[None, :], self.next_due_s, np.inf)))
            return []
        out = []
        for k in np.flatnonzero(due.any(axis=1)):
            idx = np.flatnonzero(due[k])
            nxt = self.next_due_s[k, idx] + self.interval_s[k, idx]
            # After a stall, restart from now rather than bursting to catch up.
            self.next_due_s[k, idx] = np.where(nxt < now_s, now_s + self.interval_s[k, idx], nxt)
            out.append((STREAMS[k], idx))
        self.earliest_s = float(np.min(np.where(send_mask[None, :], self.next_due_s, np.inf)))
        return out

    def _due_rows(self, now_s: float, send_mask: np.ndarray) -> list[tuple[str, np.ndarray]]:
        """:meth:`due` for a small fleet: the same schedule in Python floats (numpy's cost
        per call is most of it for a few vehicles), the same float operations."""
        lim = now_s + 1e-9
        send = send_mask.tolist()
        if send != self._row_send:
            self._row_send = send
            self._row_min_s = [min((t for t, on in zip(row, send, strict=True) if on),
                                   default=math.inf) for row in self.next_due_s.tolist()]
        row_min_s = self._row_min_s
        out: list[tuple[str, np.ndarray]] = []
        for k, first_s in enumerate(row_min_s):
            if first_s > lim:  # no vehicle sent to is due: the row stays as it is
                continue
            row, step = self.next_due_s[k].tolist(), self.interval_s[k].tolist()
            idx = [i for i, (t, on) in enumerate(zip(row, send, strict=True))
                   if on and t <= lim]
            for i in idx:
                nxt = row[i] + step[i]
                # After a stall, restart from now rather than bursting to catch up.
                row[i] = now_s + step[i] if nxt < now_s else nxt
                self.next_due_s[k, i] = row[i]
            if idx:
                out.append((STREAMS[k], np.array(idx, dtype=np.intp)))
            row_min_s[k] = min((t for t, on in zip(row, send, strict=True) if on),
                               default=math.inf)
        self.earliest_s = min(row_min_s, default=math.inf)
        return out


SCALAR_MAX_VEHICLES = 8
"""Fleets smaller than this schedule their streams and build their telemetry in plain
Python floats, one vehicle at a time (numpy's cost per call dominates a few vehicles); the
same values (tests/test_sim_regression.py); from this size on, numpy over the fleet."""


_DEGREES = 180.0 / math.pi
"""numpy's degrees factor (np.degrees multiplies by it; math.degrees divides by pi/180)."""
_TWO_PI = 2.0 * math.pi


def _yaw(theta_rad: float) -> float:
    """``theta_to_yaw`` of one float, bit for bit (Python's float ``%`` is numpy's mod)."""
    yaw = (math.pi / 2.0 - theta_rad) % _TWO_PI
    return 0.0 if yaw >= _TWO_PI else yaw


def _clip(value: int, lo: int, hi: int) -> int:
    """:func:`_clip_int` of one rounded value."""
    return lo if value < lo else hi if value > hi else value


def _clip_int(values: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """Whole numbers (already rounded) clipped to a MAVLink integer field's range."""
    clipped: np.ndarray = np.minimum(np.maximum(values, lo), hi).astype(np.int64)
    return clipped


def _emit(name: str, idx: np.ndarray, values: dict[str, Any], out: list[Item]) -> None:
    """Message ``name`` for vehicles ``idx``: ``values`` maps each field to a column (one
    value per vehicle) or to one value for all; packed at once (:class:`Batch`)."""
    out.append(Batch(name, idx, values))


class VehicleFields(Protocol):
    """What a builder reads from one vehicle's autopilot (beside the field methods named in
    :data:`PER_VEHICLE_FIELDS`, looked up by name)."""

    @property
    def armed(self) -> bool: ...
    def landed_state(self) -> int: ...


class TelemetrySource(Protocol):
    """What the builders read from the world (:class:`sim_link.world.World` is one)."""

    mission: Mission
    wall_epoch_s: float
    home_alt_m: np.ndarray
    geodetic: PlanningFrame

    @property
    def scene(self) -> Scene: ...
    @property
    def t_s(self) -> float: ...
    @property
    def boot_ms(self) -> int: ...
    @property
    def state(self) -> FleetState: ...
    @property
    def target(self) -> Target: ...
    @property
    def gps_bad(self) -> np.ndarray: ...
    @property
    def autopilots(self) -> Sequence[VehicleFields]: ...
    def adsb_fields(self) -> tuple[int, dict[str, Any]] | None: ...


class Builders:
    """Builds messages for a set of vehicle indices from the world's state."""

    def __init__(self, world: TelemetrySource) -> None:
        self.world = world
        self._geo_t = -1.0
        self._geo: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._adsb_seq = np.full(world.state.n, -1)  # the last report each vehicle forwarded
        o = world.mission.origin
        self._scalar_frame = scalar_planning_frame(o.lat_deg, o.lon_deg, o.alt_m)

    def geodetic(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """lat_deg, lon_deg, alt_amsl_m of every vehicle, cached per physics step."""
        w = self.world
        if self._geo is None or self._geo_t != w.t_s or self._geo[0].shape[0] != w.state.n:
            s = w.state
            x, y = w.scene.reported_xy()
            geo = self._geodetic_rows(x, y, s.alt_m) if s.n < SCALAR_MAX_VEHICLES else None
            self._geo = geo if geo is not None else w.geodetic(
                np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(s.alt_m))
            self._geo_t = w.t_s
        return self._geo

    def _geodetic_rows(self, x_m: np.ndarray, y_m: np.ndarray, alt_m: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """:meth:`geodetic` one vehicle at a time (ScalarFrame: the planning frame's
        formulas in floats, a few vehicles several times faster); None where it hands over
        to the vectorised frame."""
        frame = self._scalar_frame
        lat, lon = [], []
        for x, y in zip(np.atleast_1d(x_m).tolist(), np.atleast_1d(y_m).tolist(),
                        strict=True):
            point = frame.latlon(x, y)
            if point is None:
                return None
            lat.append(point[0])
            lon.append(point[1])
        return np.array(lat), np.array(lon), frame.alt0 + np.atleast_1d(alt_m)

    def build(self, name: str, idx: np.ndarray, out: list[Item]) -> None:
        method = PER_VEHICLE_FIELDS.get(name)
        if method is not None:
            self.b_per_vehicle(name, method, idx, out)
            return
        fn = getattr(self, "b_" + name.lower(), None)
        if fn is not None:
            fn(idx, out)

    # -- per-vehicle messages from the autopilots --------------------------------------

    def b_per_vehicle(self, name: str, method: str, idx: np.ndarray, out: list[Item]
                      ) -> None:
        """A message whose fields each vehicle's autopilot builds (None: nothing to send);
        packed as one batch when every vehicle gave the same fields, each value kept as the
        autopilot gave it (lists as columns)."""
        autopilots = self.world.autopilots
        rows: list[int] = []
        given: list[Mapping[str, Any]] = []
        for i in idx.tolist():
            fields = getattr(autopilots[i], method)()
            if fields is not None:
                rows.append(i)
                given.append(fields)
        # A few vehicles' scalar messages go one by one (the encoder packs a dict as fast
        # as a batch's row, without the batch); arrays always through the record.
        if len(rows) > 1 and (len(rows) >= SCALAR_MAX_VEHICLES or not packs_directly(name)):
            keys = given[0].keys()
            if all(f.keys() == keys for f in given):
                try:
                    out.append(Batch(name, np.array(rows), {k: [f[k] for f in given]
                                                            for k in keys}))
                    return
                except (TypeError, ValueError, OverflowError):
                    pass  # a value numpy cannot pack as pymavlink would: one by one
        out.extend(zip(rows, repeat(name), given))

    def b_mission_current(self, idx: np.ndarray, out: list[Item]) -> None:
        _emit("MISSION_CURRENT", idx, {"seq": 0, "total": 0, "mission_state": 1,
                                       "mission_mode": 0}, out)

    # -- vectorised state messages ------------------------------------------------------

    def b_system_time(self, idx: np.ndarray, out: list[Item]) -> None:
        w = self.world
        _emit("SYSTEM_TIME", idx, {"time_unix_usec": int((w.wall_epoch_s + w.t_s) * 1e6),
                                   "time_boot_ms": w.boot_ms}, out)

    def b_global_position_int(self, idx: np.ndarray, out: list[Item]) -> None:
        w = self.world
        s = w.state
        lat, lon, alt = self.geodetic()
        if idx.size < SCALAR_MAX_VEHICLES and self._gpi_rows(idx, lat, lon, alt, out):
            return
        th, v = s.theta_rad[idx], s.v_mps[idx]
        gv = w.scene.ground_velocity()
        v_n, v_e = (v * np.sin(th), v * np.cos(th)) if gv is None else (gv[1][idx], gv[0][idx])
        _emit("GLOBAL_POSITION_INT", idx, {
            "time_boot_ms": w.boot_ms,
            "lat": _clip_int(np.round(lat[idx] * 1e7), -900000000, 900000000),
            "lon": _clip_int(np.round(lon[idx] * 1e7), -1800000000, 1800000000),
            "alt": _clip_int(np.round(alt[idx] * 1000.0), -(2**31), 2**31 - 1),
            "relative_alt": _clip_int(np.round((s.alt_m[idx] - w.home_alt_m[idx]) * 1000.0),
                                      -(2**31), 2**31 - 1),
            "vx": _clip_int(np.round(100.0 * v_n), -INT16_MAX, INT16_MAX),
            "vy": _clip_int(np.round(100.0 * v_e), -INT16_MAX, INT16_MAX),
            "vz": _clip_int(np.round(-100.0 * s.climb_mps[idx]), -INT16_MAX, INT16_MAX),
            "hdg": _clip_int(np.round(np.degrees(theta_to_yaw(th)) * 100.0) % 36000, 0, 35999),
        }, out)

    # -- the same for a few vehicles, in Python floats (SCALAR_MAX_VEHICLES) -----------

    def _gpi_rows(self, idx: np.ndarray, lat: np.ndarray, lon: np.ndarray, alt: np.ndarray,
                  out: list[Item]) -> bool:
        """:meth:`b_global_position_int` vehicle by vehicle, as one message each (the same
        operations on floats: numpy's and Python's rounding, mod and sin/cos agree bit for
        bit); False (nothing emitted) for a value that is not finite, left to numpy."""
        w = self.world
        s = w.state
        gv = w.scene.ground_velocity()
        boot_ms = w.boot_ms
        th_all, v_all, climb = s.theta_rad.tolist(), s.v_mps.tolist(), s.climb_mps.tolist()
        alt_m, home = s.alt_m.tolist(), w.home_alt_m.tolist()
        lat_l, lon_l, alt_l = lat.tolist(), lon.tolist(), alt.tolist()
        gv_e, gv_n = (None, None) if gv is None else (gv[0].tolist(), gv[1].tolist())
        rows: list[Outbound] = []
        try:
            for i in idx.tolist():
                th, v = th_all[i], v_all[i]
                if gv_e is None or gv_n is None:
                    v_n, v_e = v * math.sin(th), v * math.cos(th)
                else:
                    v_n, v_e = gv_n[i], gv_e[i]
                rows.append((i, "GLOBAL_POSITION_INT", {
                    "time_boot_ms": boot_ms,
                    "lat": _clip(round(lat_l[i] * 1e7), -900000000, 900000000),
                    "lon": _clip(round(lon_l[i] * 1e7), -1800000000, 1800000000),
                    "alt": _clip(round(alt_l[i] * 1000.0), -(2**31), 2**31 - 1),
                    "relative_alt": _clip(round((alt_m[i] - home[i]) * 1000.0), -(2**31),
                                          2**31 - 1),
                    "vx": _clip(round(100.0 * v_n), -INT16_MAX, INT16_MAX),
                    "vy": _clip(round(100.0 * v_e), -INT16_MAX, INT16_MAX),
                    "vz": _clip(round(-100.0 * climb[i]), -INT16_MAX, INT16_MAX),
                    "hdg": _clip(round(_yaw(th) * _DEGREES * 100.0) % 36000, 0, 35999),
                }))
        except (ValueError, OverflowError):  # NaN or inf: numpy clips them its own way
            return False
        out.extend(rows)
        return True

    def _lpn_rows(self, idx: np.ndarray, out: list[Item]) -> None:
        """:meth:`b_local_position_ned` vehicle by vehicle, as one message each."""
        scene = self.world.scene
        s = scene.state
        east, north = (a.tolist() for a in scene.reported_xy())
        th_all, v_all = s.theta_rad.tolist(), s.v_mps.tolist()
        alt_m, climb = s.alt_m.tolist(), s.climb_mps.tolist()
        gv = scene.ground_velocity()
        gv_e, gv_n = (None, None) if gv is None else (gv[0].tolist(), gv[1].tolist())
        boot_ms = self.world.boot_ms
        for i in idx.tolist():
            if gv_e is None or gv_n is None:
                th, v = th_all[i], v_all[i]
                vx, vy = v * math.sin(th), v * math.cos(th)
            else:
                vx, vy = gv_n[i], gv_e[i]
            out.append((i, "LOCAL_POSITION_NED", {
                "time_boot_ms": boot_ms, "x": north[i], "y": east[i], "z": -alt_m[i],
                "vx": vx, "vy": vy, "vz": -climb[i]}))

    def b_gps_raw_int(self, idx: np.ndarray, out: list[Item]) -> None:
        w = self.world
        s = w.state
        lat, lon, alt = self.geodetic()
        speed, course = s.v_mps[idx], s.theta_rad[idx]
        gv = w.scene.ground_velocity()
        if gv is not None:
            speed, course = np.hypot(gv[0][idx], gv[1][idx]), np.arctan2(gv[1][idx], gv[0][idx])
        bad = w.gps_bad[idx]
        _emit("GPS_RAW_INT", idx, {
            "time_usec": int(w.t_s * 1e6), "fix_type": np.where(bad, 1, 3),
            "lat": _clip_int(np.round(lat[idx] * 1e7), -900000000, 900000000),
            "lon": _clip_int(np.round(lon[idx] * 1e7), -1800000000, 1800000000),
            "alt": _clip_int(np.round(alt[idx] * 1000.0), -(2**31), 2**31 - 1),
            "eph": np.where(bad, 9999, 80), "epv": np.where(bad, 9999, 120),
            "vel": _clip_int(np.round(100.0 * speed), 0, UINT16_MAX - 1),
            "cog": _clip_int(np.round(np.degrees(theta_to_yaw(course)) * 100.0) % 36000, 0,
                             35999),
            "satellites_visible": np.where(bad, 3, 14),
        }, out)

    def b_local_position_ned(self, idx: np.ndarray, out: list[Item]) -> None:
        scene = self.world.scene
        s = scene.state
        if idx.size < SCALAR_MAX_VEHICLES:
            self._lpn_rows(idx, out)
            return
        th, v = s.theta_rad[idx], s.v_mps[idx]
        east, north = scene.reported_xy()
        gv = scene.ground_velocity()
        vx, vy = (v * np.sin(th), v * np.cos(th)) if gv is None else (gv[1][idx], gv[0][idx])
        _emit("LOCAL_POSITION_NED", idx, {
            "time_boot_ms": self.world.boot_ms, "x": north[idx], "y": east[idx],
            "z": -s.alt_m[idx], "vx": vx, "vy": vy, "vz": -s.climb_mps[idx]}, out)

    def b_attitude(self, idx: np.ndarray, out: list[Item]) -> None:
        s = self.world.state
        v = np.maximum(s.v_mps[idx], 0.1)
        roll = np.arctan(s.v_mps[idx] * s.turn_rate_radps[idx] / 9.80665)
        yaw = theta_to_yaw(s.theta_rad[idx])
        # A positive (CCW) math turn rate is a left turn: negative roll, negative yaw rate.
        _emit("ATTITUDE", idx, {
            "time_boot_ms": self.world.boot_ms, "roll": -roll,
            "pitch": np.arctan2(s.climb_mps[idx], v),
            "yaw": np.where(yaw > math.pi, yaw - 2 * math.pi, yaw),
            "rollspeed": 0.0, "pitchspeed": 0.0, "yawspeed": -s.turn_rate_radps[idx]}, out)

    def b_vfr_hud(self, idx: np.ndarray, out: list[Item]) -> None:
        w = self.world
        s = w.state
        _, _, alt = self.geodetic()
        speeds = s.v_mps[idx]
        gv = w.scene.ground_velocity()
        aps = w.autopilots
        idle = [bool(s.on_ground[i]) and not aps[i].armed for i in idx.tolist()]
        _emit("VFR_HUD", idx, {
            "airspeed": speeds,
            "groundspeed": speeds if gv is None else np.hypot(gv[0][idx], gv[1][idx]),
            "heading": _clip_int(np.round(np.degrees(theta_to_yaw(s.theta_rad[idx]))) % 360,
                                 0, 359),
            "throttle": np.where(idle, 0, 60), "alt": alt[idx], "climb": s.climb_mps[idx],
        }, out)

    def b_altitude(self, idx: np.ndarray, out: list[Item]) -> None:
        w = self.world
        s = w.state
        _, _, alt = self.geodetic()
        amsl = alt[idx]
        rel = s.alt_m[idx] - w.home_alt_m[idx]
        _emit("ALTITUDE", idx, {
            "time_usec": int(w.t_s * 1e6), "altitude_monotonic": amsl, "altitude_amsl": amsl,
            "altitude_local": s.alt_m[idx], "altitude_relative": rel, "altitude_terrain": rel,
            "bottom_clearance": rel}, out)

    def b_extended_sys_state(self, idx: np.ndarray, out: list[Item]) -> None:
        aps = self.world.autopilots
        _emit("EXTENDED_SYS_STATE", idx, {
            "vtol_state": 0,
            "landed_state": np.array([aps[i].landed_state() for i in idx.tolist()])}, out)

    def b_adsb_vehicle(self, idx: np.ndarray, out: list[Item]) -> None:
        w = self.world
        tgt = w.target
        if not tgt.alive:
            return
        s = w.state
        d = np.hypot(s.x_m[idx] - tgt.x_m, s.y_m[idx] - tgt.y_m)
        seen = idx[d <= w.mission.sim.surveillance_range_m]
        if seen.size == 0:
            return
        report = w.adsb_fields()
        if report is None:
            return
        seq, fields = report
        seen = seen[self._adsb_seq[seen] < seq]  # each report forwarded once per vehicle
        self._adsb_seq[seen] = seq
        if seen.size:
            out.append(Batch("ADSB_VEHICLE", seen, fields, shared=True))
