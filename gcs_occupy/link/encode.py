"""Guidance -> the messages each autopilot flavour accepts, as data (name + fields).

The transport encodes them; nothing here touches sockets, so every builder is testable.
Fixed-wing vehicles cannot hover, so guidance is a course and speed plus a lead ("carrot")
point ahead on that course, and an altitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

from ..mission import Origin
from ..protocol import GRANT_NAME
from .convert import geodetic_latlon
from .flavour import ARDUCOPTER, ARDUPLANE, PX4, ModeRequest

# MAV_CMD
CMD_NAV_TAKEOFF, CMD_NAV_LAND, CMD_NAV_RTL = 22, 21, 20
CMD_DO_CHANGE_SPEED, CMD_DO_SET_MODE, CMD_DO_SET_SERVO, CMD_DO_SET_ACTUATOR = 178, 176, 183, 187
CMD_DO_REPOSITION, CMD_COMPONENT_ARM_DISARM = 192, 400
CMD_SET_MESSAGE_INTERVAL, CMD_REQUEST_MESSAGE = 511, 512
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
REPOSITION_FLAG_CHANGE_MODE = 1
# POSITION_TARGET_TYPEMASK: ignore acceleration, force, yaw and yaw rate.
TYPEMASK_POSITION_VELOCITY = 64 | 128 | 256 | 1024 | 2048
# ... and velocity too: a fixed-wing loiters around a bare position target.
TYPEMASK_POSITION = TYPEMASK_POSITION_VELOCITY | 8 | 16 | 32
ARMING_FORCE = 21196
SERVO_RELEASE_PWM = 1900


@dataclass(frozen=True)
class Outbound:
    """One MAVLink message as data: its name (``HEARTBEAT``) and its fields."""

    name: str
    fields: dict[str, Any]


class Guidance(Protocol):
    """What a setpoint must carry (the planner's ``Setpoint`` does).

    A guidance object may also have ``loiter`` (bool) and ``loiter_radius_m``: circle the
    lead point instead of flying through it.
    """

    @property
    def course_rad(self) -> float: ...
    @property
    def speed_mps(self) -> float: ...
    @property
    def alt_m(self) -> float: ...
    @property
    def lead_xy_m(self) -> tuple[float, float]: ...


def command_long(target: int, command: int, *params: float, confirmation: int = 0,
                 component: int = 1) -> Outbound:
    values = [float(p) for p in params] + [0.0] * (7 - len(params))
    return Outbound("COMMAND_LONG", {
        "target_system": target, "target_component": component, "command": command,
        "confirmation": confirmation, **{f"param{i + 1}": v for i, v in enumerate(values)},
    })


def heartbeat_gcs() -> Outbound:
    return Outbound("HEARTBEAT", {"type": 6, "autopilot": 8, "base_mode": 0, "custom_mode": 0,
                                  "system_status": 4})


def lockstep_grant(until_s: float, seq: int) -> Outbound:
    """Let a lockstepped fleet advance to ``until_s`` mission seconds (gcs_occupy.protocol)."""
    return Outbound("NAMED_VALUE_INT", {
        "time_boot_ms": round(until_s * 1000.0) & 0xFFFFFFFF,
        "name": GRANT_NAME.encode("ascii"), "value": seq & 0x7FFFFFFF})


def arm(target: int, armed: bool = True) -> Outbound:
    return command_long(target, CMD_COMPONENT_ARM_DISARM, 1.0 if armed else 0.0)


def set_mode(target: int, request: ModeRequest) -> Outbound:
    return command_long(target, CMD_DO_SET_MODE, request.base_mode, request.custom_main,
                        request.custom_sub)


def takeoff(target: int, alt_m: float, origin: Origin) -> Outbound:
    # Altitude AMSL; NaN position and yaw let the autopilot take off where it stands.
    nan = math.nan
    return command_long(target, CMD_NAV_TAKEOFF, nan, 0.0, 0.0, nan, nan, nan,
                        origin.alt_m + alt_m)


def message_interval(target: int, message_id: int, rate_hz: float) -> Outbound:
    return command_long(target, CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)


def timesync_request(ts1_ns: int) -> Outbound:
    """TIMESYNC asking for an answer (``tc1`` 0); the answer echoes ``ts1`` back."""
    return Outbound("TIMESYNC", {"tc1": 0, "ts1": int(ts1_ns)})


def param_set_real(target: int, name: str, value: float) -> Outbound:
    """PARAM_SET of a REAL32 parameter (answered by PARAM_VALUE)."""
    return Outbound("PARAM_SET", {
        "target_system": target, "target_component": 1, "param_id": name.encode("ascii"),
        "param_value": float(value), "param_type": 9})


def weapon_release(target: int, flavour: str, channel: int) -> Outbound:
    """PX4: DO_SET_ACTUATOR (actuator ``channel`` of 1..6 to +1); ArduPilot: DO_SET_SERVO."""
    if flavour == PX4:
        values = [math.nan] * 6
        values[(channel - 1) % 6] = 1.0
        return command_long(target, CMD_DO_SET_ACTUATOR, *values, float((channel - 1) // 6))
    return command_long(target, CMD_DO_SET_SERVO, float(channel), float(SERVO_RELEASE_PWM))


def lead_points_geodetic(guidances: list[Guidance], origin: Origin
                         ) -> list[tuple[int, int, float]]:
    """Every lead point as (lat x1e7, lon x1e7, alt AMSL) in one vectorised conversion."""
    if not guidances:
        return []
    latlon = geodetic_latlon([g.lead_xy_m[0] for g in guidances],
                             [g.lead_xy_m[1] for g in guidances], origin)
    return [(round(lat * 1e7), round(lon * 1e7), origin.alt_m + float(g.alt_m))
            for (lat, lon), g in zip(latlon, guidances, strict=True)]


def setpoint_messages(flavour: str, target: int, guidance: Guidance, origin: Origin,
                      time_boot_ms: int = 0, loiter_radius_m: float = 0.0,
                      lead_geodetic: tuple[int, int, float] | None = None) -> list[Outbound]:
    """The messages that fly one setpoint on a flavour (see architecture.md's table).

    PX4 and ArduCopter: SET_POSITION_TARGET_GLOBAL_INT with the lead point and the velocity
    along the course (AMSL altitude). ArduPlane: COMMAND_INT DO_REPOSITION to the lead
    point at the commanded ground speed (it moves only altitude on position targets).
    """
    lat, lon, alt_amsl = lead_geodetic or lead_points_geodetic([guidance], origin)[0]
    loiter = bool(getattr(guidance, "loiter", False))
    if loiter:
        loiter_radius_m = float(getattr(guidance, "loiter_radius_m", loiter_radius_m))
    if flavour in (PX4, ARDUCOPTER):
        v_east = guidance.speed_mps * math.cos(guidance.course_rad)
        v_north = guidance.speed_mps * math.sin(guidance.course_rad)
        return [Outbound("SET_POSITION_TARGET_GLOBAL_INT", {
            "time_boot_ms": time_boot_ms, "target_system": target, "target_component": 1,
            "coordinate_frame": FRAME_GLOBAL_INT,
            "type_mask": TYPEMASK_POSITION if loiter else TYPEMASK_POSITION_VELOCITY,
            "lat_int": lat, "lon_int": lon, "alt": alt_amsl,
            "vx": 0.0 if loiter else v_north, "vy": 0.0 if loiter else v_east, "vz": 0.0,
            "afx": 0.0, "afy": 0.0, "afz": 0.0,
            "yaw": 0.0, "yaw_rate": 0.0,
        })]
    if flavour == ARDUPLANE:
        return [Outbound("COMMAND_INT", {
            "target_system": target, "target_component": 1, "frame": FRAME_GLOBAL_INT,
            "command": CMD_DO_REPOSITION, "current": 0, "autocontinue": 0,
            "param1": guidance.speed_mps, "param2": float(REPOSITION_FLAG_CHANGE_MODE),
            "param3": loiter_radius_m, "param4": math.nan,
            "x": lat, "y": lon, "z": alt_amsl,
        })]
    raise ValueError(f"no setpoint encoding for flavour {flavour!r}")
