"""Autopilot emulation: modes, commands, parameters, setpoints; PX4 and ArduPlane flavours.

One :class:`Autopilot` per vehicle. It receives decoded pymavlink messages (this module
is the simulator's edge: raw MAVLink integers become SI here, once), writes guidance
commands into the fleet's :class:`~sim_link.physics.FleetState`, and emits replies as
data through ``world.emit(index, name, fields)``. One dispatch table maps message names to
handlers and one maps MAV_CMD ids to command handlers; anything else is counted.

Every COMMAND_LONG / COMMAND_INT addressed to the vehicle gets a COMMAND_ACK (UNSUPPORTED
for commands it does not know). Unused command parameters arrive as NaN from real clients,
so every parameter is read through :func:`_num` / :func:`_int`, never ``int()`` directly.

Flavours:

- :class:`Px4Autopilot`: MAV_AUTOPILOT_PX4, ``custom_mode = main << 16 | sub << 24``;
  OFFBOARD as PX4's commander has it: available from the first setpoint, lost after
  COM_OF_LOSS_T without one, then the failsafe of COM_OBL_RC_ACT.
- :class:`ArduPlaneAutopilot`: MAV_AUTOPILOT_ARDUPILOTMEGA, ArduPlane mode numbers;
  GUIDED flies DO_REPOSITION points; SET_POSITION_TARGET_GLOBAL_INT moves altitude only;
  GCS failsafe on SYSID_MYGCS heartbeats (FS_GCS_ENABL, off as shipped; FS_LONG_TIMEOUT,
  FS_LONG_ACTN).

Every parameter a flavour exposes is declared once, in :data:`PX4_PARAMS` /
:data:`ARDUPLANE_PARAMS`: wire type, bounds, the upstream default and the upstream file
that says so, and where the fleet's value comes from (:class:`ParamSpec`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol

import numpy as np

from gcs_occupy.mission import Mission, Uav
from gcs_occupy.model import theta_to_yaw
from gcs_occupy.model.scalar_frame import ScalarFrame, scalar_planning_frame

from . import physics as ph
from .params import INT8, INT16, INT32, REAL32, Param, ParamStore
from .telemetry import DATA_STREAM_GROUPS, NAMES_BY_ID, ONE_SHOT, STREAMS, Streams

log = logging.getLogger(__name__)

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
# MAV_CMD
CMD_NAV_LOITER_UNLIM = 17
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_DO_CHANGE_SPEED = 178
CMD_DO_SET_SERVO = 183
CMD_DO_SET_ACTUATOR = 187
CMD_DO_REPOSITION = 192
CMD_COMPONENT_ARM_DISARM = 400
CMD_GET_MESSAGE_INTERVAL = 510
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
FORCE_MAGIC = 21196
# MAV_MODE_FLAG
FLAG_CUSTOM, FLAG_AUTO, FLAG_GUIDED, FLAG_STABILIZE, FLAG_MANUAL, FLAG_ARMED = 1, 4, 8, 16, 64, 128
# MAV_FRAME
FRAME_GLOBAL, FRAME_LOCAL_NED, FRAME_GLOBAL_RELATIVE_ALT = 0, 1, 3
FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 7, 8, 9
FRAME_GLOBAL_INT, FRAME_GLOBAL_RELATIVE_ALT_INT = 5, 6
FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT = 10, 11
GLOBAL_FRAMES = {FRAME_GLOBAL, FRAME_GLOBAL_INT}
RELATIVE_FRAMES = {FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT,
                   FRAME_GLOBAL_TERRAIN_ALT, FRAME_GLOBAL_TERRAIN_ALT_INT}
# POSITION_TARGET_TYPEMASK
MASK_X, MASK_Y, MASK_Z, MASK_VX, MASK_VY, MASK_VZ = 1, 2, 4, 8, 16, 32
MASK_ACCEL = 64 | 128 | 256
MASK_YAW, MASK_YAW_RATE = 1024, 2048
PX4_MASK_KIND = 0x7000
PX4_TAKEOFF, PX4_LAND, PX4_LOITER, PX4_IDLE = 0x1000, 0x2000, 0x3000, 0x4000
# MAV_LANDED_STATE
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
# MAV_STATE
STATE_STANDBY, STATE_ACTIVE = 3, 4
# MAV_SYS_STATUS_SENSOR bits
S_GYRO, S_ACCEL, S_MAG, S_BARO, S_GPS = 0x1, 0x2, 0x4, 0x8, 0x20
S_RATE, S_ATT, S_YAW, S_Z, S_XY, S_MOTORS = 0x400, 0x800, 0x1000, 0x2000, 0x4000, 0x8000
S_GEOFENCE, S_AHRS, S_BATTERY, S_PREARM = 0x100000, 0x200000, 0x2000000, 0x10000000
SENSORS = (S_GYRO | S_ACCEL | S_MAG | S_BARO | S_GPS | S_RATE | S_ATT | S_YAW | S_Z | S_XY
           | S_MOTORS | S_GEOFENCE | S_AHRS | S_BATTERY | S_PREARM)
# MAV_PROTOCOL_CAPABILITY
CAP_BASE = 1 | 2 | 4 | 8 | 128 | 256 | 8192
CAP_PARAM_BYTEWISE, CAP_PARAM_C_CAST = 16, 131072

ABSURD_M = 1.0e7
ABSURD_ALT_M = 1.0e5
ABSURD_V_MPS = 1.0e4
INT32_MAX = 2**31 - 1

SetpointSource = str  # "local" | "global" | "reposition"


def _num(value: Any) -> float | None:
    """A finite float, or None for NaN/inf/non-numbers (MAVLink's "unused")."""
    if type(value) is float:  # a decoded float field: float() would return it as it is
        return value if math.isfinite(value) else None
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _int(value: Any, default: int | None = None) -> int | None:
    f = _num(value)
    if f is None or abs(f) > 2**53:
        return default
    return round(f)


# Where an exposed parameter's value comes from (ParamSpec.kind).
SHIPPED = "shipped"
"""The upstream default, as the firmware (and, for PX4, the emulated airframe) ships it."""
IDENTITY = "identity"
"""The vehicle's sysid from the mission: upstream ships 1, SITL numbers its instances."""
MISSION = "mission"
"""The mission's [airframe] / [[uav]]: the fleet's airframe file (a 450 m/s jet cannot fly
on a 22 m/s default). ``default`` still names what upstream ships."""
SIM = "sim"
"""The fleet's speed-up (ArduPilot SITL's SIM_SPEEDUP, set from --speedup as
sim_vehicle.py does)."""
PARAM_KINDS = (SHIPPED, IDENTITY, MISSION, SIM)


@dataclass(frozen=True)
class ParamSpec:
    """One exposed parameter: its wire type and bounds, what upstream ships, and the source.

    ``default`` is None when upstream has no such parameter; ``of_mission`` gives the value
    of a MISSION parameter.
    """

    ptype: int
    lo: float
    hi: float
    kind: str
    default: float | None
    source: str
    of_mission: Callable[[Mission, Uav], float] | None = None


def _airframe(field: str, scale: Callable[[float], float] = float
              ) -> Callable[[Mission, Uav], float]:
    return lambda m, u: scale(getattr(m.airframe, field))


def _cruise(m: Mission, u: Uav) -> float:
    return u.speed_mps


TICK_SCALAR_MAX = 8
"""Fleets smaller than this find :func:`tick_conditions` in plain Python."""


def tick_conditions(s: ph.FleetState) -> tuple[list[bool], list[bool]]:
    """What :meth:`Autopilot.tick` reads from the state, for every vehicle at once: climbed
    (TAKEOFF, airborne, within 2 m of the take-off altitude) and landed (on the ground,
    IDLE)."""
    if s.n < TICK_SCALAR_MAX:  # a few vehicles: plain Python (numpy's cost is per call)
        mode, ground = s.mode.tolist(), s.on_ground.tolist()
        alt, cmd = s.alt_m.tolist(), s.cmd_alt_m.tolist()
        takeoff, idle = int(ph.TAKEOFF), int(ph.IDLE)
        return ([m == takeoff and not g and a >= c - 2.0
                 for m, g, a, c in zip(mode, ground, alt, cmd, strict=True)],
                [g and m == idle for m, g in zip(mode, ground, strict=True)])
    climbed = (s.mode == ph.TAKEOFF) & ~s.on_ground & (s.alt_m >= s.cmd_alt_m - 2.0)
    landed = s.on_ground & (s.mode == ph.IDLE)
    return climbed.tolist(), landed.tolist()


class AutopilotHost(Protocol):
    """What an autopilot needs from the world around it (:class:`sim_link.world.World`)."""

    mission: Mission
    speedup: float
    streams: Streams
    home_x_m: np.ndarray
    home_y_m: np.ndarray
    home_alt_m: np.ndarray

    @property
    def t_s(self) -> float: ...
    @property
    def boot_ms(self) -> int: ...
    @property
    def state(self) -> ph.FleetState: ...
    @property
    def gps_bad(self) -> np.ndarray: ...
    def wall_ns(self) -> int: ...
    def emit(self, i: int, name: str, fields: dict[str, Any]) -> None: ...
    def statustext(self, i: int, text: str, severity: int = 6, force: bool = False) -> None: ...
    def event(self, i: int, kind: str, fields: dict[str, Any]) -> None: ...
    def count(self, what: str, n: int = 1) -> None: ...
    def count_unknown(self, name: str) -> None: ...
    def link_stats(self, i: int) -> tuple[int, int]: ...
    def send_now(self, i: int, name: str) -> None: ...
    def release(self, i: int) -> None: ...
    def to_geodetic(self, x_m: float, y_m: float, alt_m: float
                    ) -> tuple[float, float, float]: ...
    def home_geodetic(self, i: int) -> tuple[float, float, float]: ...


@dataclass
class Command:
    """A COMMAND_LONG or COMMAND_INT, unpacked (lat/lon of COMMAND_INT in degrees)."""

    command: int
    params: tuple[Any, ...]  # param1..param7 as sent (may be NaN)
    frame: int
    is_int: bool
    src_system: int
    src_component: int

    def p(self, k: int) -> float | None:
        return _num(self.params[k - 1])


@dataclass
class FlownTarget:
    """The setpoint being flown, for the POSITION_TARGET_* echo (ENU, metres above origin)."""

    type_mask: int
    x_m: float = 0.0
    y_m: float = 0.0
    alt_m: float = 0.0
    vn_mps: float = 0.0
    ve_mps: float = 0.0
    vd_mps: float = 0.0
    yaw_rad: float = 0.0


class Autopilot:
    """Shared behaviour of both flavours; subclasses supply modes and parameters."""

    flavour = "generic"
    mav_autopilot = 0

    def __init__(self, world: AutopilotHost, index: int, uav: Uav) -> None:
        self.world = world
        self.i = index
        self.uav = uav
        self.sysid = uav.sysid
        self.armed = uav.start == "airborne"
        self.state = world.state
        self.params = ParamStore(self.make_params(), bytewise=self.flavour == "px4")
        self.params.on_change.append(self._param_changed)
        self.flown: FlownTarget | None = None
        self._origin_frame: tuple[Any, ScalarFrame] | None = None  # see latlon_to_xy
        self.pending_setpoint: tuple[str, Any] | None = None
        self.last_setpoint_s = -math.inf
        self.gcs_heartbeat_s: dict[int, float] = {}
        self.handlers: dict[str, Callable[[Any], None]] = {
            "HEARTBEAT": self.on_heartbeat,
            "COMMAND_LONG": self.on_command_long,
            "COMMAND_INT": self.on_command_int,
            "SET_MODE": self.on_set_mode,
            "PARAM_REQUEST_LIST": self.on_param_request_list,
            "PARAM_REQUEST_READ": self.on_param_request_read,
            "PARAM_SET": self.on_param_set,
            "SET_POSITION_TARGET_LOCAL_NED": self.on_set_position_target_local_ned,
            "SET_POSITION_TARGET_GLOBAL_INT": self.on_set_position_target_global_int,
            "MISSION_REQUEST_LIST": self.on_mission_request_list,
            "MISSION_COUNT": self.on_mission_count,
            "MISSION_CLEAR_ALL": self.on_mission_clear_all,
            "MISSION_REQUEST_INT": self.on_mission_request,
            "MISSION_REQUEST": self.on_mission_request,
            "MISSION_ACK": self.on_ignore,
            "MISSION_SET_CURRENT": self.on_ignore,
            "TIMESYNC": self.on_timesync,
            "SYSTEM_TIME": self.on_ignore,
            "PING": self.on_ping,
            "REQUEST_DATA_STREAM": self.on_request_data_stream,
            "FILE_TRANSFER_PROTOCOL": self.on_file_transfer_protocol,
            "STATUSTEXT": self.on_ignore,
            "RADIO_STATUS": self.on_ignore,
            "BAD_DATA": self.on_ignore,
        }
        self.commands: dict[int, Callable[[Command], int]] = {
            CMD_COMPONENT_ARM_DISARM: self.cmd_arm_disarm,
            CMD_NAV_TAKEOFF: self.cmd_takeoff,
            CMD_DO_SET_MODE: self.cmd_set_mode,
            CMD_DO_REPOSITION: self.cmd_reposition,
            CMD_DO_CHANGE_SPEED: self.cmd_change_speed,
            CMD_REQUEST_MESSAGE: self.cmd_request_message,
            CMD_SET_MESSAGE_INTERVAL: self.cmd_set_message_interval,
            CMD_GET_MESSAGE_INTERVAL: self.cmd_get_message_interval,
            CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.cmd_request_capabilities,
            CMD_NAV_RETURN_TO_LAUNCH: self.cmd_rtl,
            CMD_NAV_LAND: self.cmd_land,
            self.weapon_command: self.cmd_weapon,
        }
        self.landing = False
        self.takeoff_pending = False
        self.start_mode()

    # -- to be provided by a flavour ----------------------------------------------------

    weapon_command = CMD_DO_SET_ACTUATOR
    param_specs: ClassVar[dict[str, ParamSpec]] = {}
    """Every parameter the flavour exposes, in PARAM_VALUE index order."""

    def start_mode(self) -> None:
        raise NotImplementedError

    def mode_name(self) -> str:
        raise NotImplementedError

    def custom_mode(self) -> int:
        raise NotImplementedError

    def mode_flags(self) -> int:
        return FLAG_CUSTOM

    def cmd_set_mode(self, c: Command) -> int:
        raise NotImplementedError

    def on_set_mode(self, msg: Any) -> None:
        raise NotImplementedError

    def enter_hold(self, reason: str) -> None:
        raise NotImplementedError

    def enter_rtl(self, reason: str) -> None:
        raise NotImplementedError

    def tick_flavour(self, t_s: float) -> None:
        """Flavour-specific timers (failsafes)."""

    def loiter_radius_m(self) -> float:
        return 0.0

    def takeoff_alt_rel_m(self) -> float:
        return 50.0

    def rtl_alt_rel_m(self) -> float:
        return 100.0

    def weapon_release(self, c: Command) -> bool:
        raise NotImplementedError

    # -- plumbing -----------------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.world.t_s

    def send(self, name: str, **fields: Any) -> None:
        self.world.emit(self.i, name, fields)

    def statustext(self, text: str, severity: int = 6) -> None:
        self.world.statustext(self.i, text, severity)

    def handle(self, msg: Any) -> None:
        name = msg.get_type()
        handler = self.handlers.get(name)
        if handler is None:
            self.world.count_unknown(name)
            return
        handler(msg)

    def on_ignore(self, msg: Any) -> None:
        pass

    def _param_changed(self, name: str, value: float) -> None:
        """Airframe-limit parameters change the physics limits at once; SIM_SPEEDUP the
        whole fleet's pace (ArduPilot SITL's name; 0 = as fast as it can)."""
        if name == "SIM_SPEEDUP":
            self.world.speedup = value
            return
        s, i = self.state, self.i
        target = self.limit_params().get(name)
        if target == "v_min":
            s.v_min_mps[i] = min(value, float(s.v_max_mps[i]) - 0.1)
        elif target == "v_max":
            s.v_max_mps[i] = max(value, float(s.v_min_mps[i]) + 0.1)
        elif target == "v_cruise":
            s.command_speed(i, value)
        elif target == "bank_deg":
            s.bank_max_rad[i] = math.radians(value)
        elif target == "climb":
            s.climb_max_mps[i] = value
        elif target == "accel":
            s.accel_max_mps2[i] = value

    def limit_params(self) -> dict[str, str]:
        return {}

    def make_params(self) -> list[Param]:
        return [Param(name, self.param_value(spec), spec.ptype, spec.lo, spec.hi)
                for name, spec in self.param_specs.items()]

    def param_value(self, spec: ParamSpec) -> float:
        """The value this vehicle starts with (see :data:`PARAM_KINDS`)."""
        if spec.kind == IDENTITY:
            return float(self.uav.sysid)
        if spec.kind == SIM:
            return float(self.world.speedup)
        if spec.kind == MISSION and spec.of_mission is not None:
            return float(spec.of_mission(self.world.mission, self.uav))
        if spec.kind != SHIPPED or spec.default is None:
            raise ValueError(f"parameter spec without a value: {spec}")
        return spec.default

    # -- state for telemetry ------------------------------------------------------------

    @property
    def alive(self) -> bool:
        return bool(self.state.alive[self.i])

    def heartbeat_fields(self) -> dict[str, Any]:
        base = self.mode_flags() | (FLAG_ARMED if self.armed else 0)
        return {"type": 1, "autopilot": self.mav_autopilot, "base_mode": base,
                "custom_mode": self.custom_mode(),
                "system_status": STATE_ACTIVE if self.armed else STATE_STANDBY,
                "mavlink_version": 3}

    def sys_status_fields(self) -> dict[str, Any]:
        health = SENSORS
        if self.world.gps_bad[self.i]:
            health &= ~(S_GPS | S_PREARM | S_XY)
        link = self.world.link_stats(self.i)
        return {
            "onboard_control_sensors_present": SENSORS, "onboard_control_sensors_enabled": SENSORS,
            "onboard_control_sensors_health": health, "load": 150, "voltage_battery": 12400,
            "current_battery": 1000 if self.armed else 50,
            "battery_remaining": self.battery_remaining(),
            "drop_rate_comm": link[0], "errors_comm": link[1], "errors_count1": 0,
            "errors_count2": 0, "errors_count3": 0, "errors_count4": 0,
        }

    def battery_remaining(self) -> int:
        return max(0, min(100, int(100 - 100 * self.t_s / 7200.0)))

    def battery_fields(self) -> dict[str, Any]:
        remaining = self.battery_remaining()
        return {
            "id": 0, "battery_function": 1, "type": 1, "temperature": 2500,
            "voltages": [4133, 4133, 4134] + [65535] * 7,
            "current_battery": 1000 if self.armed else 50,
            "current_consumed": int(5000 * (100 - remaining) / 100), "energy_consumed": -1,
            "battery_remaining": remaining, "time_remaining": int(remaining * 72),
            "charge_state": 1,
        }

    def version_fields(self) -> dict[str, Any]:
        bytewise = self.params.bytewise
        caps = CAP_BASE | (CAP_PARAM_BYTEWISE if bytewise else CAP_PARAM_C_CAST)
        version = (1 << 24) | (14 << 16) | 255 if bytewise else (4 << 24) | (5 << 16) | 255
        return {
            "capabilities": caps, "flight_sw_version": version, "middleware_sw_version": version,
            "os_sw_version": 0, "board_version": 0,
            "flight_custom_version": list(b"simlink\x00"), "middleware_custom_version": [0] * 8,
            "os_custom_version": [0] * 8, "vendor_id": 0, "product_id": 0,
            "uid": (0x51 << 56) | self.sysid,
        }

    def home_fields(self) -> dict[str, Any]:
        w = self.world
        lat, lon, amsl = w.home_geodetic(self.i)
        return {
            "latitude": round(lat * 1e7), "longitude": round(lon * 1e7),
            "altitude": round(amsl * 1000),
            "x": float(w.home_y_m[self.i]), "y": float(w.home_x_m[self.i]),
            "z": float(-w.home_alt_m[self.i]), "q": [1.0, 0.0, 0.0, 0.0],
            "approach_x": 0.0, "approach_y": 0.0, "approach_z": 0.0,
            "time_usec": int(self.t_s * 1e6),
        }

    def landed_state(self) -> int:
        s, i = self.state, self.i
        if s.mode[i] == ph.TAKEOFF:
            return LANDED_TAKEOFF if not s.on_ground[i] or self.armed else LANDED_ON_GROUND
        if s.on_ground[i]:
            return LANDED_ON_GROUND
        if s.mode[i] == ph.LAND:
            return LANDED_LANDING
        return LANDED_IN_AIR

    def position_target_local_fields(self) -> dict[str, Any] | None:
        f = self.flown
        if f is None:
            return None
        return {"time_boot_ms": self.world.boot_ms, "coordinate_frame": FRAME_LOCAL_NED,
                "type_mask": f.type_mask, "x": f.y_m, "y": f.x_m, "z": -f.alt_m,
                "vx": f.vn_mps, "vy": f.ve_mps, "vz": f.vd_mps, "afx": 0.0, "afy": 0.0,
                "afz": 0.0, "yaw": f.yaw_rad, "yaw_rate": 0.0}

    def position_target_global_fields(self) -> dict[str, Any] | None:
        f = self.flown
        if f is None:
            return None
        lat, lon, amsl = self.world.to_geodetic(f.x_m, f.y_m, f.alt_m)
        return {"time_boot_ms": self.world.boot_ms, "coordinate_frame": FRAME_GLOBAL_INT,
                "type_mask": f.type_mask, "lat_int": round(lat * 1e7),
                "lon_int": round(lon * 1e7), "alt": float(amsl), "vx": f.vn_mps,
                "vy": f.ve_mps, "vz": f.vd_mps, "afx": 0.0, "afy": 0.0, "afz": 0.0,
                "yaw": f.yaw_rad, "yaw_rate": 0.0}

    # -- timers -------------------------------------------------------------------------

    def tick(self, t_s: float, climbed: bool, landed: bool) -> None:
        """The timers, once a physics step. ``climbed``: in TAKEOFF, airborne and within
        2 m of the take-off altitude; ``landed``: on the ground and IDLE (both as the step
        left the vehicle, :func:`tick_conditions` for the whole fleet at once)."""
        if climbed:
            self.statustext("Takeoff complete", 6)
            self.takeoff_done()
        if landed and self.landing:
            self.landing = False
            if self.armed:
                self.armed = False
                self.statustext("Landing detected, disarmed", 6)
        self.tick_flavour(t_s)

    def takeoff_done(self) -> None:
        self.enter_hold("takeoff complete")

    # -- helpers ------------------------------------------------------------------------

    def hold_position(self, radius_m: float | None = None) -> None:
        self.state.hold_here(self.i, self.loiter_radius_m() if radius_m is None else radius_m,
                             self.loiter_direction())
        self.flown = None

    def loiter_direction(self) -> float:
        return 1.0

    def start_takeoff(self, alt_rel_m: float | None = None) -> bool:
        """Begin a take-off (ground roll then climb-out); False when it cannot."""
        s, i = self.state, self.i
        if not self.armed:
            return False
        rel = self.takeoff_alt_rel_m() if alt_rel_m is None else alt_rel_m
        target = float(self.world.home_alt_m[i]) + max(rel, 1.0)
        if s.on_ground[i]:
            s.mode[i] = ph.TAKEOFF
            s.cmd_alt_m[i] = target
            s.cmd_course_rad[i] = s.theta_rad[i]
            s.command_speed(i, float(s.v_min_mps[i]) * 1.2)
            self.statustext("Takeoff: climbing out", 6)
        else:
            s.command_alt(i, max(target, float(s.alt_m[i])))
        self.landing = False
        return True

    def start_landing(self) -> None:
        s, i = self.state, self.i
        self.flown = None
        if s.on_ground[i]:
            return
        s.mode[i] = ph.LAND
        self.landing = True
        self.statustext("Landing", 6)

    def fly_home(self) -> None:
        w, s, i = self.world, self.state, self.i
        alt = max(float(s.alt_m[i]), float(w.home_alt_m[i]) + self.rtl_alt_rel_m())
        if s.on_ground[i]:
            return
        s.command_point(i, float(w.home_x_m[i]), float(w.home_y_m[i]), self.loiter_radius_m(),
                        self.loiter_direction())
        s.command_alt(i, alt)
        self.flown = None

    def ack(self, c: Command, result: int) -> None:
        self.send("COMMAND_ACK", command=c.command, result=result, progress=0, result_param2=0,
                  target_system=c.src_system, target_component=c.src_component)

    def alt_from_frame(self, frame: int, alt: float | None) -> float | None:
        """Altitude above the mission origin from a global-frame value; None if unusable."""
        i = self.i
        if alt is None:
            return float(self.state.alt_m[i])
        if abs(alt) > ABSURD_ALT_M:
            return None
        if frame in GLOBAL_FRAMES:
            return alt - self.world.mission.origin.alt_m
        if frame in RELATIVE_FRAMES:
            return float(self.world.home_alt_m[i]) + alt
        return None

    def latlon_to_xy(self, lat: float | None, lon: float | None) -> tuple[float, float] | None:
        """ENU x, y of a lat/lon; the current position when both are unset; None if bad."""
        if lat is None and lon is None:
            return float(self.state.x_m[self.i]), float(self.state.y_m[self.i])
        if lat is None or lon is None or not (-90.0 <= lat <= 90.0) or not (-180.0 <= lon <= 180.0):
            return None
        o = self.world.mission.origin
        # one point: plain math (numpy's cost per call is most of a setpoint's handling);
        # the origin's frame kept while the origin is the same object
        kept = self._origin_frame
        if kept is None or kept[0] is not o:
            kept = self._origin_frame = (o, scalar_planning_frame(o.lat_deg, o.lon_deg,
                                                                  o.alt_m))
        x, y = kept[1].xy(lat, lon)
        if abs(x) > ABSURD_M or abs(y) > ABSURD_M:
            return None
        return x, y

    # -- message handlers ---------------------------------------------------------------

    def on_heartbeat(self, msg: Any) -> None:
        if msg.get_srcComponent() == 1 and msg.type != 6:
            return  # another vehicle's autopilot, not a ground station
        self.gcs_heartbeat_s[msg.get_srcSystem()] = self.t_s

    def _addressed(self, msg: Any) -> bool:
        comp = getattr(msg, "target_component", 0)
        if comp not in (0, 1):
            self.world.count("other_component")
            return False
        return True

    def on_command_long(self, msg: Any) -> None:
        if not self._addressed(msg):
            return
        c = Command(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                        msg.param5, msg.param6, msg.param7), FRAME_GLOBAL, False,
                    msg.get_srcSystem(), msg.get_srcComponent())
        self.run_command(c)

    def on_command_int(self, msg: Any) -> None:
        if not self._addressed(msg):
            return
        x = None if msg.x == INT32_MAX else msg.x / 1e7
        y = None if msg.y == INT32_MAX else msg.y / 1e7
        if msg.frame in (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED):
            x, y = msg.x / 1e4, msg.y / 1e4
        c = Command(int(msg.command), (msg.param1, msg.param2, msg.param3, msg.param4,
                                        x if x is not None else math.nan,
                                        y if y is not None else math.nan, msg.z),
                    int(msg.frame), True, msg.get_srcSystem(), msg.get_srcComponent())
        self.run_command(c)

    def run_command(self, c: Command) -> None:
        fn = self.commands.get(c.command)
        if fn is None:
            self.world.count(f"unsupported_command_{c.command}")
            self.ack(c, UNSUPPORTED)
            return
        try:
            result = fn(c)
        except Exception:  # a handler bug must not kill the vehicle; still answer
            log.exception("sysid %d: command %d failed", self.sysid, c.command)
            self.world.count("handler_error")
            result = FAILED
        self.ack(c, result)
        self.after_command(c, result)

    def after_command(self, c: Command, result: int) -> None:
        if result != ACCEPTED:
            return
        if c.command == CMD_REQUEST_MESSAGE:
            msg_id = _int(c.params[0])
            name = NAMES_BY_ID.get(msg_id if msg_id is not None else -1)
            if name is not None:
                self.world.send_now(self.i, name)
        elif c.command == CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.world.send_now(self.i, "AUTOPILOT_VERSION")

    # -- commands shared by both flavours ----------------------------------------------

    def cmd_arm_disarm(self, c: Command) -> int:
        arm = c.p(1)
        force = _int(c.params[1]) == FORCE_MAGIC
        if arm is None or arm not in (0.0, 1.0):
            return DENIED
        s, i = self.state, self.i
        if arm == 1.0:
            if self.armed:
                return ACCEPTED
            if self.world.gps_bad[i] and not force:
                self.statustext("Arming denied: GPS unhealthy (pre-arm check)", 3)
                return DENIED
            self.armed = True
            self.statustext("Armed", 6)
            self.on_armed()
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not s.on_ground[i] and not force:
            self.statustext("Disarming denied: not landed", 4)
            return DENIED
        self.armed = False
        self.statustext("Disarmed", 6)
        if not s.on_ground[i]:
            self.start_landing()
        return ACCEPTED

    def on_armed(self) -> None:
        if self.takeoff_pending:
            self.takeoff_pending = False
            self.start_takeoff()

    def cmd_takeoff(self, c: Command) -> int:
        if not self.armed:
            return TEMPORARILY_REJECTED
        alt = c.p(7)
        rel: float | None = None
        if alt is not None:
            if abs(alt) > ABSURD_ALT_M:
                return DENIED
            # PX4 takes an AMSL altitude, ArduPilot a relative one.
            rel = (alt - self.world.mission.origin.alt_m - float(self.world.home_alt_m[self.i])
                   if self.flavour == "px4" else alt)
            if rel <= 0.0:
                rel = None
        self.enter_takeoff_mode()
        return ACCEPTED if self.start_takeoff(rel) else DENIED

    def enter_takeoff_mode(self) -> None:
        """Show the take-off mode in HEARTBEAT (flavour-specific)."""

    def cmd_reposition(self, c: Command) -> int:
        speed, radius = c.p(1), c.p(3)
        xy = self.latlon_to_xy(c.p(5), c.p(6))
        alt = self.alt_from_frame(c.frame if c.is_int else FRAME_GLOBAL, c.p(7))
        if xy is None or alt is None:
            return DENIED
        if radius is not None and abs(radius) > ABSURD_M:
            return DENIED
        if not self.reposition_allowed(c):
            return FAILED
        s, i = self.state, self.i
        if speed is not None and speed > 0.0:
            s.command_speed(i, speed)
        r = abs(radius) if radius else self.loiter_radius_m()
        direction = (-1.0 if radius is not None and radius < 0 else 1.0) * self.loiter_direction()
        self.reposition_mode()
        s.command_point(i, xy[0], xy[1], r, direction)
        s.command_alt(i, alt)
        self.flown = FlownTarget(MASK_VX | MASK_VY | MASK_VZ | MASK_ACCEL | MASK_YAW
                                 | MASK_YAW_RATE, xy[0], xy[1], alt)
        return ACCEPTED

    def reposition_allowed(self, c: Command) -> bool:
        return True

    def reposition_mode(self) -> None:
        pass

    def cmd_change_speed(self, c: Command) -> int:
        speed = c.p(2)
        if speed is None or speed > ABSURD_V_MPS:
            return DENIED
        if speed <= 0.0:  # -1 / -2: no change
            return ACCEPTED
        self.state.command_speed(self.i, speed)
        return ACCEPTED

    def cmd_request_message(self, c: Command) -> int:
        msg_id = _int(c.params[0])
        if msg_id is None or msg_id not in NAMES_BY_ID:
            return DENIED
        return ACCEPTED

    def cmd_request_capabilities(self, c: Command) -> int:
        return ACCEPTED

    def cmd_set_message_interval(self, c: Command) -> int:
        msg_id = _int(c.params[0])
        interval_us = c.p(2)
        name = NAMES_BY_ID.get(msg_id if msg_id is not None else -1)
        if name is None or name not in STREAMS or interval_us is None:
            return DENIED
        if name == "HEARTBEAT" and (interval_us < 0 or interval_us > 1e6):
            return DENIED  # the heartbeat stays at >= 1 Hz whatever a client asks
        if interval_us < 0:
            interval = math.inf
        elif interval_us == 0:
            interval = 0.0
        else:
            interval = max(interval_us / 1e6, 1.0 / self.world.mission.sim.physics_rate_hz)
        self.world.streams.set_interval(self.i, name, interval, self.t_s)
        return ACCEPTED

    def cmd_get_message_interval(self, c: Command) -> int:
        msg_id = _int(c.params[0])
        name = NAMES_BY_ID.get(msg_id if msg_id is not None else -1)
        if name is None or name in ONE_SHOT:
            return DENIED
        interval = self.world.streams.interval(self.i, name)
        us = -1 if math.isinf(interval) else int(interval * 1e6)
        self.send("MESSAGE_INTERVAL", message_id=msg_id, interval_us=us)
        return ACCEPTED

    def cmd_rtl(self, c: Command) -> int:
        if self.state.on_ground[self.i]:
            return DENIED
        self.enter_rtl("commanded")
        return ACCEPTED

    def cmd_land(self, c: Command) -> int:
        if self.state.on_ground[self.i]:
            return DENIED
        self.enter_land_mode()
        self.start_landing()
        return ACCEPTED

    def enter_land_mode(self) -> None:
        pass

    def cmd_weapon(self, c: Command) -> int:
        if not self.weapon_release(c):
            return ACCEPTED  # an ordinary actuator/servo command
        if not self.armed:
            self.statustext("Release refused: disarmed", 4)
            return DENIED
        self.world.release(self.i)
        return ACCEPTED

    # -- parameters ---------------------------------------------------------------------

    def on_param_request_list(self, msg: Any) -> None:
        if not self._addressed(msg):
            return
        for k in range(len(self.params)):
            self.send("PARAM_VALUE", **self.params.value_fields(k))

    def _param_name(self, raw: Any) -> str | None:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", errors="replace")
        if not isinstance(raw, str):
            return None
        name = raw.split("\x00", 1)[0]
        return name if name else None

    def on_param_request_read(self, msg: Any) -> None:
        if not self._addressed(msg):
            return
        k: int | None = None
        if msg.param_index >= 0:
            k = msg.param_index if msg.param_index < len(self.params) else None
        else:
            name = self._param_name(msg.param_id)
            k = self.params.index.get(name) if name is not None else None
        if k is None:
            self.world.count("unknown_param")
            return
        self.send("PARAM_VALUE", **self.params.value_fields(k))

    def on_param_set(self, msg: Any) -> None:
        if not self._addressed(msg):
            return
        name = self._param_name(msg.param_id)
        k = self.params.index.get(name) if name is not None else None
        if name is None or k is None:
            self.world.count("unknown_param")
            return
        if not self.params.set_from_wire(name, float(msg.param_value), int(msg.param_type)):
            self.world.count("bad_param_value")
        self.send("PARAM_VALUE", **self.params.value_fields(k))

    # -- setpoints ----------------------------------------------------------------------

    def note_setpoint(self) -> None:
        self.last_setpoint_s = self.t_s

    def parse_local_setpoint(self, msg: Any) -> FlownTarget | None:
        """SET_POSITION_TARGET_LOCAL_NED -> an ENU target; None (counted) if unusable."""
        s, i = self.state, self.i
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        if frame not in (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED,
                         FRAME_BODY_OFFSET_NED):
            self.world.count("setpoint_bad_frame")
            return None
        x, y, z = _num(msg.x), _num(msg.y), _num(msg.z)
        vx, vy, vz = _num(msg.vx), _num(msg.vy), _num(msg.vz)
        mask = self._mask_nans(mask, (x, y, z, vx, vy, vz))
        if any(v is not None and abs(v) > ABSURD_M for v in (x, y)) or (
            z is not None and abs(z) > ABSURD_ALT_M) or any(
                v is not None and abs(v) > ABSURD_V_MPS for v in (vx, vy, vz)):
            self.world.count("setpoint_absurd")
            return None
        north, east, down = x or 0.0, y or 0.0, z or 0.0
        vn, ve, vd = vx or 0.0, vy or 0.0, vz or 0.0
        if frame in (FRAME_BODY_NED, FRAME_BODY_OFFSET_NED):
            yaw = float(theta_to_yaw(s.theta_rad[i]))
            c_, s_ = math.cos(yaw), math.sin(yaw)
            vn, ve = c_ * vn - s_ * ve, s_ * vn + c_ * ve
            north, east = c_ * north - s_ * east, s_ * north + c_ * east
        if frame in (FRAME_LOCAL_OFFSET_NED, FRAME_BODY_OFFSET_NED):
            north += float(s.y_m[i])
            east += float(s.x_m[i])
            down -= float(s.alt_m[i])
        yaw_v = _num(msg.yaw)
        return FlownTarget(mask, east, north, -down, vn, ve, vd, yaw_v or 0.0)

    @staticmethod
    def _mask_nans(mask: int, values: tuple[float | None, ...]) -> int:
        # unrolled (every setpoint of every vehicle comes through here)
        x, y, z, vx, vy, vz = values
        if x is None:
            mask |= MASK_X
        if y is None:
            mask |= MASK_Y
        if z is None:
            mask |= MASK_Z
        if vx is None:
            mask |= MASK_VX
        if vy is None:
            mask |= MASK_VY
        if vz is None:
            mask |= MASK_VZ
        if mask & MASK_X or mask & MASK_Y:
            mask |= MASK_X | MASK_Y
        if mask & MASK_VX or mask & MASK_VY:
            mask |= MASK_VX | MASK_VY
        return mask

    def parse_global_setpoint(self, msg: Any) -> FlownTarget | None:
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        if frame not in GLOBAL_FRAMES and frame not in RELATIVE_FRAMES:
            self.world.count("setpoint_bad_frame")
            return None
        lat = msg.lat_int / 1e7 if not mask & MASK_X else None
        lon = msg.lon_int / 1e7 if not mask & MASK_Y else None
        alt_v = _num(msg.alt)
        vx, vy, vz = _num(msg.vx), _num(msg.vy), _num(msg.vz)
        mask = self._mask_nans(mask, (lat, lon, alt_v, vx, vy, vz))
        if ((vx is not None and abs(vx) > ABSURD_V_MPS)
                or (vy is not None and abs(vy) > ABSURD_V_MPS)
                or (vz is not None and abs(vz) > ABSURD_V_MPS)):
            self.world.count("setpoint_absurd")
            return None
        x = y = 0.0
        if not mask & MASK_X:
            xy = self.latlon_to_xy(lat, lon)
            if xy is None:
                self.world.count("setpoint_absurd")
                return None
            x, y = xy
        alt = 0.0
        if not mask & MASK_Z:
            a = self.alt_from_frame(frame, alt_v)
            if a is None:
                self.world.count("setpoint_absurd")
                return None
            alt = a
        yaw_v = _num(msg.yaw)
        return FlownTarget(mask, x, y, alt, vx or 0.0, vy or 0.0, vz or 0.0, yaw_v or 0.0)

    def fly_target(self, f: FlownTarget) -> None:
        """Fly a setpoint: position -> turn toward it and loiter; velocity -> course+speed."""
        s, i = self.state, self.i
        mask = f.type_mask
        kind = mask & PX4_MASK_KIND
        if kind == PX4_TAKEOFF and s.on_ground[i]:
            self.start_takeoff()
            return
        if kind == PX4_LAND:
            self.start_landing()
            return
        if kind == PX4_IDLE:
            self.hold_position()
            return
        alt: float | None = None
        if not mask & MASK_Z:
            alt = f.alt_m
        elif not mask & MASK_VZ:
            alt = float(s.alt_m[i]) - f.vd_mps * ph.ALT_TAU_S
        s.command_target(i, xy_m=None if mask & MASK_X else (f.x_m, f.y_m),
                         v_ne_mps=None if mask & MASK_VX else (f.vn_mps, f.ve_mps), alt_m=alt,
                         loiter=kind == PX4_LOITER, radius_m=self.loiter_radius_m(),
                         direction=self.loiter_direction())
        self.flown = f

    def on_set_position_target_local_ned(self, msg: Any) -> None:
        if not self._addressed(msg):
            return
        f = self.parse_local_setpoint(msg)
        if f is not None:
            self.accept_setpoint(f)

    def on_set_position_target_global_int(self, msg: Any) -> None:
        if not self._addressed(msg):
            return
        f = self.parse_global_setpoint(msg)
        if f is not None:
            self.accept_setpoint(f)

    def accept_setpoint(self, f: FlownTarget) -> None:
        raise NotImplementedError

    # -- mission, time, ping, streams ---------------------------------------------------

    def on_mission_request_list(self, msg: Any) -> None:
        if not self._addressed(msg):
            return
        self.send("MISSION_COUNT", target_system=msg.get_srcSystem(),
                  target_component=msg.get_srcComponent(), count=0,
                  mission_type=int(getattr(msg, "mission_type", 0)) & 0xFF)

    def _mission_ack(self, msg: Any, result: int) -> None:
        self.send("MISSION_ACK", target_system=msg.get_srcSystem(),
                  target_component=msg.get_srcComponent(), type=result,
                  mission_type=int(getattr(msg, "mission_type", 0)) & 0xFF)

    def on_mission_count(self, msg: Any) -> None:
        if self._addressed(msg):
            self._mission_ack(msg, 0 if msg.count == 0 else 4)  # ACCEPTED / NO_SPACE

    def on_mission_clear_all(self, msg: Any) -> None:
        if self._addressed(msg):
            self._mission_ack(msg, 0)

    def on_mission_request(self, msg: Any) -> None:
        if self._addressed(msg):
            self._mission_ack(msg, 13)  # MAV_MISSION_INVALID_SEQUENCE: there are no items

    def on_timesync(self, msg: Any) -> None:
        if msg.tc1 == 0:
            self.send("TIMESYNC", tc1=int(self.world.wall_ns()), ts1=int(msg.ts1))

    def on_ping(self, msg: Any) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            self.send("PING", time_usec=int(msg.time_usec), seq=int(msg.seq),
                      target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent())

    def on_request_data_stream(self, msg: Any) -> None:
        if not self._addressed(msg):
            return
        group = DATA_STREAM_GROUPS.get(int(msg.req_stream_id))
        if group is None:
            self.world.count("unknown_data_stream")
            return
        rate = int(msg.req_message_rate)
        if not msg.start_stop or rate <= 0:
            interval = math.inf
        else:
            interval = max(1.0 / min(rate, 50), 1.0 / self.world.mission.sim.physics_rate_hz)
        for name in group:
            self.world.streams.set_interval(self.i, name, interval, self.t_s)

    def on_file_transfer_protocol(self, msg: Any) -> None:
        """No MAVFTP here: NAK every request so clients fall back to the param protocol."""
        payload = bytes(msg.payload)
        if len(payload) < 12:
            return
        seq = payload[0] | (payload[1] << 8)
        reply = bytearray(251)
        reply[0], reply[1] = (seq + 1) & 0xFF, ((seq + 1) >> 8) & 0xFF
        reply[2] = payload[2]  # session
        reply[3] = 129  # NAK
        reply[4] = 1  # size
        reply[5] = payload[3]  # req_opcode
        reply[12] = 7  # ERR_UnknownCommand
        self.send("FILE_TRANSFER_PROTOCOL", target_network=0, target_system=msg.get_srcSystem(),
                  target_component=msg.get_srcComponent(), payload=list(reply))


# =========================================================================================
# PX4
# =========================================================================================

PX4_MANUAL, PX4_ALTCTL, PX4_POSCTL, PX4_AUTO, PX4_ACRO, PX4_OFFBOARD, PX4_STABILIZED = (
    1, 2, 3, 4, 5, 6, 7)
PX4_AUTO_READY, PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_MISSION = 1, 2, 3, 4
PX4_AUTO_RTL, PX4_AUTO_LAND = 5, 6
OBL_LAND, OBL_HOLD = 4, 5
"""COM_OBL_RC_ACT values with an action of their own; 0-3 end in Return here."""
PX4_MODE_NAMES = {
    (1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (4, 1): "READY", (4, 2): "TAKEOFF",
    (4, 3): "HOLD", (4, 4): "MISSION", (4, 5): "RTL", (4, 6): "LAND", (5, 0): "ACRO",
    (6, 0): "OFFBOARD", (7, 0): "STABILIZED",
}


# PX4 as it ships for the airframe this flavour emulates: SYS_AUTOSTART 2100 "Generic Standard
# Plane" (ROMFS/px4fmu_common/init.d/airframes/2100_standard_plane), which sources
# rc.fw_defaults; module defaults from the PARAM_DEFINE_* lines docs.px4.io's Parameter
# Reference is generated from. Paths are in PX4/PX4-Autopilot (main).
_PX4_FW = "ROMFS/px4fmu_common/init.d/rc.fw_defaults (sourced by airframe 2100)"
_PX4_COMMANDER = "src/modules/commander/commander_params.c"
_PX4_NAV = "src/modules/navigator"
_PX4_FW_PERF = "src/modules/fw_pos_control (FW Performance, FW TECS)"
PX4_PARAMS: dict[str, ParamSpec] = {
    "MAV_SYS_ID": ParamSpec(INT32, 1, 254, IDENTITY, 1.0,
                            "PX4 mavlink params: PARAM_DEFINE_INT32(MAV_SYS_ID, 1); the fleet "
                            "gives each vehicle its mission sysid, one per SITL instance"),
    "MAV_TYPE": ParamSpec(INT32, 0, 100, SHIPPED, 1.0,
                          f"{_PX4_FW}: param set-default MAV_TYPE 1 (MAV_TYPE_FIXED_WING)"),
    "SYS_AUTOSTART": ParamSpec(INT32, 0, 10**7, SHIPPED, 2100.0,
                               "ROMFS/px4fmu_common/init.d/airframes/2100_standard_plane: the "
                               "airframe emulated (module default 0: none chosen)"),
    "COM_OF_LOSS_T": ParamSpec(REAL32, 0.0, 60.0, SHIPPED, 1.0,
                               f"{_PX4_COMMANDER}: PARAM_DEFINE_FLOAT(COM_OF_LOSS_T, 1.0f)"),
    # 6 Terminate and 7 Disarm are refused: a fleet vehicle has no flight termination or
    # unpowered descent to fly.
    "COM_OBL_RC_ACT": ParamSpec(INT32, 0, 5, SHIPPED, 0.0,
                                f"{_PX4_COMMANDER}: PARAM_DEFINE_INT32(COM_OBL_RC_ACT, 0); 0 "
                                "Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, "
                                "6 Terminate, 7 Disarm"),
    "MIS_TAKEOFF_ALT": ParamSpec(REAL32, 0.0, 10000.0, SHIPPED, 25.0,
                                 f"{_PX4_FW}: param set-default MIS_TAKEOFF_ALT 25 (module "
                                 f"default 2.5 m, {_PX4_NAV}/mission_params.c)"),
    "RTL_RETURN_ALT": ParamSpec(REAL32, 0.0, 10000.0, SHIPPED, 100.0,
                                f"{_PX4_FW}: param set-default RTL_RETURN_ALT 100 (module "
                                f"default 60 m, {_PX4_NAV}/rtl_params.c)"),
    "NAV_LOITER_RAD": ParamSpec(REAL32, 25.0, 100000.0, SHIPPED, ph.PX4_LOITER_RADIUS_M,
                                f"{_PX4_NAV}/navigator_params.c: "
                                "PARAM_DEFINE_FLOAT(NAV_LOITER_RAD, 80.0f)"),
    "FW_AIRSPD_MIN": ParamSpec(REAL32, 0.5, 2000.0, MISSION, 10.0,
                               f"{_PX4_FW_PERF}: PARAM_DEFINE_FLOAT(FW_AIRSPD_MIN, 10.0f); the "
                               "fleet: [airframe] v_min_mps", _airframe("v_min_mps")),
    "FW_AIRSPD_MAX": ParamSpec(REAL32, 0.5, 2000.0, MISSION, 20.0,
                               f"{_PX4_FW_PERF}: PARAM_DEFINE_FLOAT(FW_AIRSPD_MAX, 20.0f); the "
                               "fleet: [airframe] v_max_mps", _airframe("v_max_mps")),
    "FW_AIRSPD_TRIM": ParamSpec(REAL32, 0.5, 2000.0, MISSION, 15.0,
                                f"{_PX4_FW_PERF}: PARAM_DEFINE_FLOAT(FW_AIRSPD_TRIM, 15.0f); "
                                "the fleet: the [[uav]] speed_mps", _cruise),
    "FW_R_LIM": ParamSpec(REAL32, 1.0, 89.0, MISSION, 50.0,
                          f"{_PX4_FW_PERF}: PARAM_DEFINE_FLOAT(FW_R_LIM, 50.0f); the fleet: "
                          "[airframe] bank_max_deg", _airframe("bank_max_rad", math.degrees)),
    "FW_T_CLMB_MAX": ParamSpec(REAL32, 0.1, 1000.0, MISSION, 5.0,
                               f"{_PX4_FW_PERF}: PARAM_DEFINE_FLOAT(FW_T_CLMB_MAX, 5.0f); the "
                               "fleet: [airframe] climb_rate_max_mps",
                               _airframe("climb_rate_max_mps")),
    "FW_T_SINK_MAX": ParamSpec(REAL32, 0.1, 1000.0, MISSION, 5.0,
                               f"{_PX4_FW_PERF}: PARAM_DEFINE_FLOAT(FW_T_SINK_MAX, 5.0f); the "
                               "fleet: [airframe] climb_rate_max_mps (one rate both ways)",
                               _airframe("climb_rate_max_mps")),
    "BAT1_N_CELLS": ParamSpec(INT32, 0, 16, SHIPPED, 0.0,
                              "PX4 battery params: PARAM_DEFINE_INT32(BAT1_N_CELLS, 0) "
                              "(Unknown); airframe 2100 does not set it"),
    "SIM_SPEEDUP": ParamSpec(REAL32, 0.0, 1e6, SIM, None,
                             "the fleet's own: PX4 SITL takes its speed factor from "
                             "PX4_SIM_SPEED_FACTOR, not a parameter; ArduPilot SITL's name, "
                             "so one PARAM_SET paces either flavour"),
    "SIM_ACCEL_MAX": ParamSpec(REAL32, 0.1, 1000.0, MISSION, None,
                               "the fleet's own (no upstream parameter): [airframe] "
                               "accel_max_mps2", _airframe("accel_max_mps2")),
}


class Px4Autopilot(Autopilot):
    flavour = "px4"
    mav_autopilot = 12  # MAV_AUTOPILOT_PX4
    weapon_command = CMD_DO_SET_ACTUATOR
    param_specs = PX4_PARAMS

    def limit_params(self) -> dict[str, str]:
        return {"FW_AIRSPD_MIN": "v_min", "FW_AIRSPD_MAX": "v_max", "FW_AIRSPD_TRIM": "v_cruise",
                "FW_R_LIM": "bank_deg", "FW_T_CLMB_MAX": "climb", "SIM_ACCEL_MAX": "accel"}

    def start_mode(self) -> None:
        self.main, self.sub = (PX4_AUTO, PX4_AUTO_LOITER)
        if self.uav.start == "airborne":
            self.hold_position()

    def mode_name(self) -> str:
        return PX4_MODE_NAMES.get((self.main, self.sub), f"{self.main}/{self.sub}")

    def custom_mode(self) -> int:
        return (self.main << 16) | (self.sub << 24)

    def mode_flags(self) -> int:
        if self.main in (PX4_AUTO, PX4_OFFBOARD):
            return FLAG_CUSTOM | FLAG_AUTO | FLAG_GUIDED | FLAG_STABILIZE
        if self.main in (PX4_POSCTL, PX4_ALTCTL):
            return FLAG_CUSTOM | FLAG_MANUAL | FLAG_STABILIZE | FLAG_GUIDED
        return FLAG_CUSTOM | FLAG_MANUAL | FLAG_STABILIZE

    def loiter_radius_m(self) -> float:
        return self.params.get("NAV_LOITER_RAD")

    def takeoff_alt_rel_m(self) -> float:
        return self.params.get("MIS_TAKEOFF_ALT")

    def rtl_alt_rel_m(self) -> float:
        return self.params.get("RTL_RETURN_ALT")

    def set_mode(self, main: int, sub: int, why: str = "") -> int:
        """Switch to PX4 (main, sub); returns a MAV_RESULT."""
        if main == PX4_AUTO and sub == 0:
            sub = PX4_AUTO_LOITER
        if main != PX4_AUTO:
            sub = 0
        if (main, sub) not in PX4_MODE_NAMES:
            return DENIED
        s, i = self.state, self.i
        if (main, sub) == (self.main, self.sub):
            return ACCEPTED
        if main == PX4_OFFBOARD:
            if not self.offboard_available() or self.pending_setpoint is None:
                self.statustext("Switching to Offboard is currently not available", 2)
                return TEMPORARILY_REJECTED
            self.main, self.sub = main, sub
            self.fly_target(self.pending_setpoint[1])
            return ACCEPTED
        if main == PX4_AUTO and sub == PX4_AUTO_TAKEOFF:
            self.main, self.sub = main, sub
            if self.armed:
                self.start_takeoff()
            else:
                self.takeoff_pending = True
            return ACCEPTED
        if main == PX4_AUTO and sub == PX4_AUTO_RTL:
            if s.on_ground[i]:
                return DENIED
            self.main, self.sub = main, sub
            self.fly_home()
            return ACCEPTED
        if main == PX4_AUTO and sub == PX4_AUTO_LAND:
            self.main, self.sub = main, sub
            self.start_landing()
            return ACCEPTED
        self.main, self.sub = main, sub
        self.takeoff_pending = False
        if s.on_ground[i] and s.mode[i] != ph.TAKEOFF:
            return ACCEPTED
        if main == PX4_AUTO and sub == PX4_AUTO_MISSION:
            self.statustext("Mission: no valid mission, holding", 4)
        if main == PX4_AUTO or s.mode[i] == ph.TAKEOFF:
            self.hold_position()
        else:  # manual-style modes: hold the current course and altitude
            s.command_course(i, float(s.theta_rad[i]))
            s.cmd_alt_m[i] = s.alt_m[i]
            self.flown = None
        return ACCEPTED

    def cmd_set_mode(self, c: Command) -> int:
        base = _int(c.params[0])
        main = _int(c.params[1], 0)
        sub = _int(c.params[2], 0)
        if base is None or not base & FLAG_CUSTOM or main is None or sub is None:
            return DENIED
        return self.set_mode(main, sub)

    def on_set_mode(self, msg: Any) -> None:
        custom = int(msg.custom_mode)
        result = self.set_mode((custom >> 16) & 0xFF, (custom >> 24) & 0xFF)
        self.send("COMMAND_ACK", command=11, result=result, progress=0, result_param2=0,
                  target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent())

    def enter_hold(self, reason: str) -> None:
        self.main, self.sub = PX4_AUTO, PX4_AUTO_LOITER
        self.hold_position()

    def enter_rtl(self, reason: str) -> None:
        self.main, self.sub = PX4_AUTO, PX4_AUTO_RTL
        self.fly_home()

    def enter_takeoff_mode(self) -> None:
        self.main, self.sub = PX4_AUTO, PX4_AUTO_TAKEOFF

    def enter_land_mode(self) -> None:
        self.main, self.sub = PX4_AUTO, PX4_AUTO_LAND

    def reposition_mode(self) -> None:
        self.main, self.sub = PX4_AUTO, PX4_AUTO_LOITER

    def accept_setpoint(self, f: FlownTarget) -> None:
        self.note_setpoint()
        self.pending_setpoint = ("setpoint", f)
        if self.main == PX4_OFFBOARD:
            self.fly_target(f)

    def offboard_available(self) -> bool:
        """PX4's offboard signal: a setpoint less than COM_OF_LOSS_T old. One is enough to
        enter OFFBOARD (commander's offboardCheck has no hysteresis on the way in), so
        MAVSDK's set-one-setpoint-then-start() works."""
        return self.t_s - self.last_setpoint_s < self.params.get("COM_OF_LOSS_T")

    def tick_flavour(self, t_s: float) -> None:
        if self.main != PX4_OFFBOARD or self.offboard_available():
            return
        self.offboard_failsafe()

    def offboard_failsafe(self) -> None:
        """The COM_OBL_RC_ACT action, as PX4's failsafe (checkModeFallback) picks it for a
        vehicle without manual control, which a fleet vehicle always is: Position (0),
        Altitude (1) and Stabilized (2) need RC sticks, so they end in Return, like 3.

        At once: a mode fallback has no COM_FAIL_ACT_T hold first. PX4 keeps OFFBOARD as
        the intended mode and goes back to it when setpoints return; the fleet does not (a
        ground station must switch it back, as it must after any other mode change)."""
        action = int(self.params.get("COM_OBL_RC_ACT"))
        on_ground = bool(self.state.on_ground[self.i])
        if action == OBL_LAND and not on_ground:
            self.enter_land_mode()
            self.start_landing()
            what = "Land"
        elif action != OBL_HOLD and not on_ground:
            self.enter_rtl("offboard lost")
            what = "Return"
        else:
            self.enter_hold("offboard lost")
            what = "Hold"
        self.pending_setpoint = None
        self.statustext(f"Failsafe: offboard lost, switching to {what}", 2)
        self.world.event(self.i, "offboard_lost", {
            "action": what, "last_setpoint_t_s": round(self.last_setpoint_s, 3)})

    def weapon_release(self, c: Command) -> bool:
        channel = self.world.mission.sim.weapon_channel
        group, slot = divmod(channel - 1, 6)
        index = _int(c.params[6], 0)
        value = c.p(slot + 1)
        return index == group and value is not None and value >= 0.5


# =========================================================================================
# ArduPlane
# =========================================================================================

AP_MANUAL, AP_CIRCLE, AP_STABILIZE, AP_TRAINING, AP_ACRO, AP_FBWA, AP_FBWB = 0, 1, 2, 3, 4, 5, 6
AP_CRUISE, AP_AUTOTUNE, AP_AUTO, AP_RTL, AP_LOITER, AP_TAKEOFF, AP_GUIDED = 7, 8, 10, 11, 12, 13, 15
AP_MODE_NAMES = {
    0: "MANUAL", 1: "CIRCLE", 2: "STABILIZE", 3: "TRAINING", 4: "ACRO", 5: "FBWA", 6: "FBWB",
    7: "CRUISE", 8: "AUTOTUNE", 10: "AUTO", 11: "RTL", 12: "LOITER", 13: "TAKEOFF", 15: "GUIDED",
}
GCS_FS_OFF, GCS_FS_HB_AUTO = 0, 3  # FS_GCS_ENABL (1 and 2: on any heartbeat loss)
FS_LONG_CONTINUE, FS_LONG_RTL, FS_LONG_GLIDE = 0, 1, 2  # FS_LONG_ACTN
AP_COURSE_MODES = {AP_MANUAL, AP_STABILIZE, AP_TRAINING, AP_ACRO, AP_FBWA, AP_FBWB, AP_CRUISE,
                   AP_AUTOTUNE}


# ArduPlane as it ships (Plane 4.5+ parameter names), from the defaults in the code that
# generates ardupilot.org's Complete Parameter List. Paths are in ArduPilot/ardupilot.
_AP_PARAMS = "ArduPlane/Parameters.cpp"
_AP_CONFIG = "ArduPlane/config.h"
ARDUPLANE_PARAMS: dict[str, ParamSpec] = {
    "SYSID_THISMAV": ParamSpec(INT16, 1, 255, IDENTITY, 1.0,
                               f"{_AP_PARAMS}: GSCALAR(sysid_this_mav, SYSID_THISMAV, "
                               f"MAV_SYSTEM_ID), {_AP_CONFIG}: MAV_SYSTEM_ID 1; the fleet gives "
                               "each vehicle its mission sysid"),
    "SYSID_MYGCS": ParamSpec(INT16, 1, 255, SHIPPED, 255.0,
                             f"{_AP_PARAMS}: GSCALAR(sysid_my_gcs, SYSID_MYGCS, 255)"),
    "FS_GCS_ENABL": ParamSpec(INT8, 0, 3, SHIPPED, 0.0,
                              f"{_AP_PARAMS}: GSCALAR(gcs_heartbeat_fs_enabled, FS_GCS_ENABL, "
                              "GCS_FAILSAFE_OFF), ArduPlane/defines.h: GCS_FAILSAFE_OFF 0; "
                              "1 Heartbeat, 2 Heartbeat and REMRSSI, 3 Heartbeat and AUTO"),
    "FS_LONG_TIMEOUT": ParamSpec(REAL32, 1.0, 300.0, SHIPPED, 5.0,
                                 f"{_AP_PARAMS}: GSCALAR(fs_timeout_long, FS_LONG_TIMEOUT, 5)"),
    # 3 Parachute, 4 AUTO and 5 AUTOLAND are refused: no parachute, mission or landing
    # sequence to fly here.
    "FS_LONG_ACTN": ParamSpec(INT8, 0, 2, SHIPPED, 0.0,
                              f"{_AP_PARAMS}: GSCALAR(fs_action_long, FS_LONG_ACTN, "
                              "FS_ACTION_LONG_CONTINUE); 0 Continue, 1 ReturnToLaunch, "
                              "2 Glide"),
    "TKOFF_ALT": ParamSpec(INT16, 0, 10000, SHIPPED, 50.0,
                           "ArduPlane/mode_takeoff.cpp: AP_GROUPINFO(ALT, 1, ModeTakeoff, "
                           "target_alt, 50) (group TKOFF_)"),
    "RTL_ALTITUDE": ParamSpec(REAL32, -1.0, 10000.0, SHIPPED, 100.0,
                              f"{_AP_PARAMS}: GSCALAR(RTL_altitude, RTL_ALTITUDE, "
                              f"ALT_HOLD_HOME), {_AP_CONFIG}: ALT_HOLD_HOME 100; -1 keeps the "
                              "current altitude"),
    "WP_LOITER_RAD": ParamSpec(INT16, -32767, 32767, SHIPPED, 60.0,
                               f"{_AP_PARAMS}: ASCALAR(loiter_radius, WP_LOITER_RAD, "
                               f"LOITER_RADIUS_DEFAULT), {_AP_CONFIG}: LOITER_RADIUS_DEFAULT 60"),
    "AIRSPEED_MIN": ParamSpec(REAL32, 0.5, 2000.0, MISSION, 9.0,
                              f"{_AP_PARAMS}: ASCALAR(airspeed_min, AIRSPEED_MIN, "
                              f"AIRSPEED_FBW_MIN), {_AP_CONFIG}: 9; the fleet: [airframe] "
                              "v_min_mps", _airframe("v_min_mps")),
    "AIRSPEED_MAX": ParamSpec(REAL32, 0.5, 2000.0, MISSION, 22.0,
                              f"{_AP_PARAMS}: ASCALAR(airspeed_max, AIRSPEED_MAX, "
                              f"AIRSPEED_FBW_MAX), {_AP_CONFIG}: 22; the fleet: [airframe] "
                              "v_max_mps", _airframe("v_max_mps")),
    "AIRSPEED_CRUISE": ParamSpec(REAL32, 0.5, 2000.0, MISSION, 12.0,
                                 f"{_AP_PARAMS}: ASCALAR(airspeed_cruise, AIRSPEED_CRUISE, "
                                 f"AIRSPEED_CRUISE), {_AP_CONFIG}: 12; the fleet: the [[uav]] "
                                 "speed_mps", _cruise),
    "ROLL_LIMIT_DEG": ParamSpec(REAL32, 1.0, 89.0, MISSION, 45.0,
                                f"{_AP_PARAMS}: ASCALAR(roll_limit, ROLL_LIMIT_DEG, "
                                f"ROLL_LIMIT_DEG), {_AP_CONFIG}: 45; the fleet: [airframe] "
                                "bank_max_deg", _airframe("bank_max_rad", math.degrees)),
    "TECS_CLMB_MAX": ParamSpec(REAL32, 0.1, 1000.0, MISSION, 5.0,
                               "libraries/AP_TECS/AP_TECS.cpp: AP_GROUPINFO(CLMB_MAX, 0, AP_TECS, "
                               "_maxClimbRate, 5.0f); the fleet: [airframe] climb_rate_max_mps",
                               _airframe("climb_rate_max_mps")),
    "TECS_SINK_MAX": ParamSpec(REAL32, 0.1, 1000.0, MISSION, 5.0,
                               "libraries/AP_TECS/AP_TECS.cpp: AP_GROUPINFO(SINK_MAX, 11, "
                               "AP_TECS, _maxSinkRate, 5.0f); the fleet: [airframe] "
                               "climb_rate_max_mps (one rate both ways)",
                               _airframe("climb_rate_max_mps")),
    "ARMING_CHECK": ParamSpec(INT32, 0, 2**31 - 1, SHIPPED, 1.0,
                              "libraries/AP_Arming/AP_Arming.cpp: AP_GROUPINFO(CHECK, 8, "
                              "AP_Arming, checks_to_perform, ARMING_CHECK_ALL) (1: all)"),
    "SIM_SPEEDUP": ParamSpec(REAL32, 0.0, 1e6, SIM, 1.0,
                             "libraries/SITL/SITL.cpp: AP_GROUPINFO(SPEEDUP, 52, SIM, speedup, "
                             "1); sim_vehicle.py --speedup sets it, as the fleet's does"),
    "SIM_ACCEL_MAX": ParamSpec(REAL32, 0.1, 1000.0, MISSION, None,
                               "the fleet's own (no upstream parameter): [airframe] "
                               "accel_max_mps2", _airframe("accel_max_mps2")),
}


class ArduPlaneAutopilot(Autopilot):
    flavour = "ardupilot"
    mav_autopilot = 3  # MAV_AUTOPILOT_ARDUPILOTMEGA
    weapon_command = CMD_DO_SET_SERVO
    param_specs = ARDUPLANE_PARAMS

    def limit_params(self) -> dict[str, str]:
        return {"AIRSPEED_MIN": "v_min", "AIRSPEED_MAX": "v_max", "AIRSPEED_CRUISE": "v_cruise",
                "ROLL_LIMIT_DEG": "bank_deg", "TECS_CLMB_MAX": "climb", "SIM_ACCEL_MAX": "accel"}

    def start_mode(self) -> None:
        self.mode = AP_MANUAL
        self.gcs_failsafe = False
        if self.uav.start == "airborne":
            self.mode = AP_LOITER
            self.hold_position()

    def mode_name(self) -> str:
        return AP_MODE_NAMES.get(self.mode, str(self.mode))

    def custom_mode(self) -> int:
        return self.mode

    def mode_flags(self) -> int:
        flags = FLAG_CUSTOM | FLAG_STABILIZE
        if self.mode in (AP_AUTO, AP_RTL, AP_LOITER, AP_GUIDED, AP_TAKEOFF, AP_CIRCLE):
            flags |= FLAG_AUTO | FLAG_GUIDED
        if self.mode == AP_MANUAL:
            flags = FLAG_CUSTOM | FLAG_MANUAL
        return flags

    def loiter_radius_m(self) -> float:
        return abs(self.params.get("WP_LOITER_RAD"))

    def loiter_direction(self) -> float:
        # ArduPlane loiters clockwise for a positive WP_LOITER_RAD.
        return 1.0 if self.params.get("WP_LOITER_RAD") < 0 else -1.0

    def takeoff_alt_rel_m(self) -> float:
        return self.params.get("TKOFF_ALT")

    def rtl_alt_rel_m(self) -> float:
        return self.params.get("RTL_ALTITUDE")

    def set_mode(self, mode: int) -> int:
        if mode not in AP_MODE_NAMES:
            return DENIED
        s, i = self.state, self.i
        self.mode = mode
        self.takeoff_pending = False
        if mode == AP_TAKEOFF:
            if self.armed:
                self.start_takeoff()
            else:
                self.takeoff_pending = True
            return ACCEPTED
        if s.on_ground[i] and s.mode[i] != ph.TAKEOFF:
            return ACCEPTED
        if mode == AP_RTL:
            self.fly_home()
        elif mode in (AP_LOITER, AP_CIRCLE, AP_GUIDED, AP_AUTO):
            self.hold_position()
        else:
            s.command_course(i, float(s.theta_rad[i]))
            s.cmd_alt_m[i] = s.alt_m[i]
            self.flown = None
        return ACCEPTED

    def cmd_set_mode(self, c: Command) -> int:
        base = _int(c.params[0])
        mode = _int(c.params[1])
        if base is None or not base & FLAG_CUSTOM or mode is None:
            return DENIED
        return self.set_mode(mode)

    def on_set_mode(self, msg: Any) -> None:
        result = self.set_mode(int(msg.custom_mode)) if msg.base_mode & FLAG_CUSTOM else DENIED
        self.send("COMMAND_ACK", command=11, result=result, progress=0, result_param2=0,
                  target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent())

    def enter_hold(self, reason: str) -> None:
        if self.mode != AP_TAKEOFF:
            self.mode = AP_LOITER
        self.hold_position()

    def enter_rtl(self, reason: str) -> None:
        self.mode = AP_RTL
        self.fly_home()

    def enter_takeoff_mode(self) -> None:
        self.mode = AP_TAKEOFF

    def enter_land_mode(self) -> None:
        self.mode = AP_AUTO

    def reposition_allowed(self, c: Command) -> bool:
        flags = _int(c.params[1], 0) or 0
        if self.mode == AP_GUIDED or flags & 1:
            self.mode = AP_GUIDED
            return True
        return False

    def cmd_reposition(self, c: Command) -> int:
        if not c.is_int:
            return UNSUPPORTED  # ArduPilot takes positions only in COMMAND_INT
        return super().cmd_reposition(c)

    def accept_setpoint(self, f: FlownTarget) -> None:
        """ArduPlane GUIDED: SET_POSITION_TARGET_GLOBAL_INT changes only the altitude."""
        self.note_setpoint()
        if self.mode != AP_GUIDED or f.type_mask & MASK_Z:
            self.world.count("setpoint_ignored")
            return
        self.state.command_alt(self.i, f.alt_m)
        if self.flown is not None:
            self.flown.alt_m = f.alt_m

    def on_set_position_target_local_ned(self, msg: Any) -> None:
        self.world.count("setpoint_ignored")  # ArduPlane does not fly local setpoints

    def on_heartbeat(self, msg: Any) -> None:
        super().on_heartbeat(msg)
        if msg.get_srcSystem() == int(self.params.get("SYSID_MYGCS")) and self.gcs_failsafe:
            self.gcs_failsafe = False  # the mode is not given back (ArduPlane does not)
            self.statustext("GCS Failsafe Cleared", 4)
            self.world.event(self.i, "gcs_failsafe_off", {})

    def tick_flavour(self, t_s: float) -> None:
        """ArduPlane's GCS failsafe (check_long_failsafe, failsafe_long_on_event): no
        SYSID_MYGCS heartbeat for FS_LONG_TIMEOUT while armed and flying. Off as shipped
        (FS_GCS_ENABL 0), so a ground station heartbeating at 1 Hz of wall time never trips
        it however fast the fleet runs."""
        enabled = int(self.params.get("FS_GCS_ENABL"))
        if (self.gcs_failsafe or enabled == GCS_FS_OFF
                or (enabled == GCS_FS_HB_AUTO and self.mode != AP_AUTO)):
            return
        last = self.gcs_heartbeat_s.get(int(self.params.get("SYSID_MYGCS")))
        if last is None or not self.armed or self.state.on_ground[self.i]:
            return
        if t_s - last <= self.params.get("FS_LONG_TIMEOUT"):
            return
        action = int(self.params.get("FS_LONG_ACTN"))
        if (self.mode == AP_TAKEOFF and self.state.mode[self.i] == ph.TAKEOFF
                and action != FS_LONG_GLIDE):
            return  # not in the initial climb: looked at again once it is done
        self.gcs_failsafe = True
        if self.mode == AP_RTL:
            what = "continue"
        elif action == FS_LONG_GLIDE:
            self.mode = AP_FBWA  # ArduPlane before GLIDE mode: FBWA, wings level
            self.state.command_course(self.i, float(self.state.theta_rad[self.i]))
            self.flown = None
            what = "glide"
        elif self.mode in (AP_AUTO, AP_GUIDED) and action == FS_LONG_CONTINUE:
            what = "continue"  # an auto mode carries on
        else:
            self.enter_rtl("gcs failsafe")
            what = "RTL"
        self.statustext(f"GCS Failsafe On: switched to {self.mode_name()}", 4)
        self.world.event(self.i, "gcs_failsafe", {"action": what})

    def takeoff_done(self) -> None:
        self.hold_position()

    def weapon_release(self, c: Command) -> bool:
        channel = _int(c.params[0])
        pwm = c.p(2)
        return channel == self.world.mission.sim.weapon_channel and pwm is not None and pwm >= 1500


def make_autopilot(world: AutopilotHost, index: int, uav: Uav, flavour: str | None = None
                   ) -> Autopilot:
    kind = flavour or uav.flavour
    if kind == "px4":
        return Px4Autopilot(world, index, uav)
    if kind == "ardupilot":
        return ArduPlaneAutopilot(world, index, uav)
    raise ValueError(f"unknown autopilot flavour {kind!r}")

