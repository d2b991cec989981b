"""Received MAVLink -> SI, exactly once. Nothing past this module reads raw MAVLink fields.

Positions go to the planning frame (east/north metres on the mission origin's tangent
plane, math heading ``theta`` counter-clockwise from east); altitudes to metres above the
origin's altitude (AMSL minus the origin's AMSL), as autopilots report them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..mission import Origin
from ..model import geodetic_to_planning, planning_to_geodetic, yaw_to_theta
from ..model.scalar_frame import ScalarFrame, scalar_planning_frame
from ..protocol import DONE_NAME, JUDGEMENT_BY_WIRE, REFEREE_COMPID, Judgement

# ADSB_VEHICLE flags
ADSB_FLAGS_VALID_COORDS, ADSB_FLAGS_VALID_ALTITUDE, ADSB_FLAGS_VALID_HEADING = 1, 2, 4
ADSB_FLAGS_VALID_VELOCITY = 8
# MAV_LANDED_STATE
LANDED_UNDEFINED, LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = range(5)
SENSOR_GPS = 0x20


@dataclass(frozen=True)
class Position:
    """A GLOBAL_POSITION_INT in SI and in the planning frame."""

    t_boot_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    x_m: float
    y_m: float
    alt_m: float
    v_mps: float
    theta_rad: float
    climb_mps: float


@dataclass(frozen=True)
class Track:
    """A target track in the planning frame."""

    track_id: int
    x_m: float
    y_m: float
    alt_m: float
    theta_rad: float
    v_mps: float
    lat_deg: float
    lon_deg: float
    callsign: str
    source: str


def _enu(origin: Origin, lat_deg: float, lon_deg: float, alt_amsl_m: float
         ) -> tuple[float, float, float]:
    """One point in the planning frame (``geodetic_to_planning``, in plain math)."""
    x, y = scalar_frame(origin).xy(lat_deg, lon_deg)
    return x, y, alt_amsl_m - origin.alt_m


@dataclass(frozen=True)
class Fix:
    """A position report in SI as received (geodetic, NED velocity): cheap to store per
    message; :func:`positions_from_fixes` turns many into the planning frame at once."""

    t_boot_s: float
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    v_north_mps: float
    v_east_mps: float
    v_down_mps: float
    heading_deg: float | None

    def valid(self) -> bool:
        return (math.isfinite(self.lat_deg) and math.isfinite(self.lon_deg)
                and math.isfinite(self.alt_amsl_m) and -90 <= self.lat_deg <= 90
                and -180 <= self.lon_deg <= 180)


SCALAR_POINTS = 16
"""Up to this many points convert one by one with ``ScalarFrame`` (numpy's cost per
call dominates a handful of points, the vehicles of one planning cycle); more at once with
the vectorised frame."""


def scalar_frame(origin: Origin) -> ScalarFrame:
    return scalar_planning_frame(origin.lat_deg, origin.lon_deg, origin.alt_m)


def planning_xy(lats_deg: list[float], lons_deg: list[float], origin: Origin
                ) -> list[tuple[float, float]]:
    """Tangent-plane (x, y) of geodetic points (``geodetic_to_planning``'s horizontal part)."""
    if len(lats_deg) <= SCALAR_POINTS:
        frame = scalar_frame(origin)
        return [frame.xy(lat, lon) for lat, lon in zip(lats_deg, lons_deg, strict=True)]
    xs, ys, _ = geodetic_to_planning(np.array(lats_deg), np.array(lons_deg), origin.alt_m,
                                     origin.lat_deg, origin.lon_deg, origin.alt_m)
    return list(zip(np.atleast_1d(xs).tolist(), np.atleast_1d(ys).tolist(), strict=True))


def geodetic_latlon(xs_m: list[float], ys_m: list[float], origin: Origin
                    ) -> list[tuple[float, float]]:
    """(lat_deg, lon_deg) of planning-frame points (``planning_to_geodetic``'s)."""
    if len(xs_m) <= SCALAR_POINTS:
        frame = scalar_frame(origin)
        out = [frame.latlon(x, y) for x, y in zip(xs_m, ys_m, strict=True)]
        if all(p is not None for p in out):
            return out  # type: ignore[return-value]
    lat, lon, _ = planning_to_geodetic(np.array(xs_m), np.array(ys_m), 0.0, origin.lat_deg,
                                       origin.lon_deg, origin.alt_m)
    return list(zip(np.atleast_1d(lat).tolist(), np.atleast_1d(lon).tolist(), strict=True))


def positions_from_fixes(fixes: list[Fix], origin: Origin) -> list[Position | None]:
    """Fixes -> Positions in the planning frame, one vectorised conversion for all.

    The course comes from the velocity; below 0.5 m/s (on the ground) from the heading.
    None for a fix that is not a position (NaN, out of range).
    """
    good = [f for f in fixes if f.valid()]
    out: dict[int, Position] = {}
    if good:
        xy = planning_xy([f.lat_deg for f in good], [f.lon_deg for f in good], origin)
        for f, (x, y) in zip(good, xy, strict=True):
            alt = f.alt_amsl_m - origin.alt_m
            speed = math.hypot(f.v_east_mps, f.v_north_mps)
            if speed > 0.5:
                theta = math.atan2(f.v_north_mps, f.v_east_mps) % (2 * math.pi)
            elif f.heading_deg is not None and math.isfinite(f.heading_deg):
                theta = float(yaw_to_theta(math.radians(f.heading_deg)))
            else:
                theta = 0.0
            out[id(f)] = Position(
                t_boot_s=f.t_boot_s, lat_deg=f.lat_deg, lon_deg=f.lon_deg,
                alt_amsl_m=f.alt_amsl_m, x_m=x, y_m=y, alt_m=alt,
                v_mps=speed, theta_rad=theta, climb_mps=-f.v_down_mps)
    return [out.get(id(f)) for f in fixes]


def position_from_geodetic(
    origin: Origin, t_boot_s: float, lat_deg: float, lon_deg: float, alt_amsl_m: float,
    v_north_mps: float, v_east_mps: float, v_down_mps: float, heading_deg: float | None,
) -> Position | None:
    """One fix in SI -> Position (see :func:`positions_from_fixes`)."""
    return positions_from_fixes([Fix(t_boot_s, lat_deg, lon_deg, alt_amsl_m, v_north_mps,
                                     v_east_mps, v_down_mps, heading_deg)], origin)[0]


def fix_from_global(msg: Any, velocity_ned_mps: tuple[float, float, float] | None = None
                    ) -> Fix | None:
    """GLOBAL_POSITION_INT -> Fix; None when the fix is absent (lat = lon = 0).

    Its velocity is int16 cm/s, which saturates at 327 m/s: pass the float velocity of a
    fresh LOCAL_POSITION_NED as ``velocity_ned_mps`` for anything faster.
    """
    if msg.lat == 0 and msg.lon == 0:
        return None
    north, east, down = velocity_ned_mps or (msg.vx / 100.0, msg.vy / 100.0, msg.vz / 100.0)
    fix = Fix(msg.time_boot_ms / 1000.0, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000.0,
              north, east, down, None if msg.hdg == 65535 else msg.hdg / 100.0)
    return fix if fix.valid() else None


def position_from_global(msg: Any, origin: Origin,
                         velocity_ned_mps: tuple[float, float, float] | None = None
                         ) -> Position | None:
    """GLOBAL_POSITION_INT -> Position (one message; the station converts in bulk)."""
    fix = fix_from_global(msg, velocity_ned_mps)
    return None if fix is None else positions_from_fixes([fix], origin)[0]


def track_from_report(
    origin: Origin, track_id: int, lat_deg: float, lon_deg: float, alt_amsl_m: float | None,
    heading_deg: float, speed_mps: float, callsign: str, source: str,
) -> Track | None:
    """A target report in SI (compass heading) -> Track; None for an impossible one."""
    values = (lat_deg, lon_deg, heading_deg, speed_mps)
    if not all(math.isfinite(v) for v in values) or speed_mps < 0:
        return None
    if not (-90 <= lat_deg <= 90 and -180 <= lon_deg <= 180):
        return None
    alt = origin.alt_m if alt_amsl_m is None or not math.isfinite(alt_amsl_m) else alt_amsl_m
    x, y, up = _enu(origin, lat_deg, lon_deg, alt)
    return Track(
        track_id=int(track_id), x_m=x, y_m=y, alt_m=up,
        theta_rad=float(yaw_to_theta(math.radians(heading_deg))), v_mps=speed_mps,
        lat_deg=lat_deg, lon_deg=lon_deg, callsign=callsign.rstrip("\x00 "), source=source,
    )


def track_from_adsb(msg: Any, origin: Origin) -> Track | None:
    """ADSB_VEHICLE -> Track; None unless coordinates, heading and velocity are valid."""
    needed = ADSB_FLAGS_VALID_COORDS | ADSB_FLAGS_VALID_HEADING | ADSB_FLAGS_VALID_VELOCITY
    if msg.flags & needed != needed:
        return None
    callsign = msg.callsign
    if isinstance(callsign, bytes):
        callsign = callsign.decode("ascii", "replace")
    return track_from_report(
        origin, msg.ICAO_address, msg.lat / 1e7, msg.lon / 1e7,
        msg.altitude / 1000.0 if msg.flags & ADSB_FLAGS_VALID_ALTITUDE else None,
        msg.heading / 100.0, msg.hor_velocity / 100.0, str(callsign), "adsb",
    )


def gps_healthy(msg: Any) -> bool:
    """SYS_STATUS: the GPS sensor present, enabled and healthy."""
    bits = msg.onboard_control_sensors_present & msg.onboard_control_sensors_enabled
    return bool(bits & msg.onboard_control_sensors_health & SENSOR_GPS)


def gps_fix_type(msg: Any) -> int:
    """GPS_RAW_INT: the fix type (0-1 none, 2 2D, 3 3D, 4+ DGPS/RTK)."""
    return int(msg.fix_type)


@dataclass(frozen=True)
class RefereeMessage:
    """A NAMED_VALUE_INT from the fleet's referee component (gcs_occupy.protocol): a step
    mark (``judgement`` None) or a judgement about system ``sysid``."""

    sysid: int
    t_s: float
    judgement: Judgement | None
    value: int


def referee_message(msg: Any) -> RefereeMessage | None:
    """The referee's message in ``msg``, or None when it is not one (or not understood)."""
    if msg.get_srcComponent() != REFEREE_COMPID or msg.get_type() != "NAMED_VALUE_INT":
        return None
    raw = msg.name
    name = (raw if isinstance(raw, str) else bytes(raw).decode("ascii", "replace")).rstrip("\x00")
    t_s = int(msg.time_boot_ms) / 1000.0
    if name == DONE_NAME:
        return RefereeMessage(msg.get_srcSystem(), t_s, None, int(msg.value))
    kind = JUDGEMENT_BY_WIRE.get(name)
    if kind is None:
        return None
    return RefereeMessage(msg.get_srcSystem(), t_s, kind, int(msg.value))
