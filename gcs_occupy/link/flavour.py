"""Autopilot flavours: detection from HEARTBEAT and their mode numbers."""

from __future__ import annotations

import functools
from dataclasses import dataclass

# MAV_AUTOPILOT
AUTOPILOT_GENERIC, AUTOPILOT_ARDUPILOTMEGA, AUTOPILOT_INVALID, AUTOPILOT_PX4 = 0, 3, 8, 12
# MAV_TYPE
TYPE_FIXED_WING, TYPE_QUADROTOR, TYPE_GCS, TYPE_ADSB = 1, 2, 6, 27
COPTER_TYPES = frozenset({2, 3, 4, 13, 14, 15})
# MAV_MODE_FLAG
MODE_FLAG_CUSTOM_MODE_ENABLED, MODE_FLAG_SAFETY_ARMED = 1, 128

PX4, ARDUPLANE, ARDUCOPTER = "px4", "arduplane", "arducopter"

# PX4 main modes and AUTO sub-modes: custom_mode = main << 16 | sub << 24.
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
            "STABILIZED": 7}
PX4_AUTO_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}
ARDUPLANE_MODES = {"MANUAL": 0, "CIRCLE": 1, "STABILIZE": 2, "FBWA": 5, "FBWB": 6,
                   "AUTO": 10, "RTL": 11, "LOITER": 12, "TAKEOFF": 13, "GUIDED": 15}
ARDUCOPTER_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5,
                    "RTL": 6, "LAND": 9}


def detect_flavour(autopilot: int, vehicle_type: int) -> str | None:
    """The flavour a HEARTBEAT announces, or None for one we cannot fly."""
    if autopilot == AUTOPILOT_PX4:
        return PX4
    if autopilot == AUTOPILOT_ARDUPILOTMEGA:
        return ARDUCOPTER if vehicle_type in COPTER_TYPES else ARDUPLANE
    return None


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


@functools.lru_cache(maxsize=1024)  # read for every vehicle every cycle; a handful of modes
def mode_name(flavour: str, base_mode: int, custom_mode: int) -> str:
    """A readable mode name from a HEARTBEAT (``UNKNOWN(n)`` for numbers we do not know)."""
    if not base_mode & MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "UNKNOWN"
    if flavour == PX4:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        main_name = next((k for k, v in PX4_MAIN.items() if v == main), f"MAIN{main}")
        if main_name == "AUTO":
            return next((k for k, v in PX4_AUTO_SUB.items() if v == sub), f"AUTO{sub}")
        return main_name
    table = ARDUCOPTER_MODES if flavour == ARDUCOPTER else ARDUPLANE_MODES
    return next((k for k, v in table.items() if v == custom_mode), f"UNKNOWN({custom_mode})")


@dataclass(frozen=True)
class ModeRequest:
    """DO_SET_MODE parameters for a named mode in a flavour."""

    base_mode: int
    custom_main: int
    custom_sub: int


def mode_request(flavour: str, name: str) -> ModeRequest:
    """How to ask a flavour for a mode; KeyError names what is known when it has none."""
    if flavour == PX4:
        if name in PX4_AUTO_SUB:
            return ModeRequest(MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN["AUTO"], PX4_AUTO_SUB[name])
        if name == "HOLD":
            return ModeRequest(MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN["AUTO"],
                               PX4_AUTO_SUB["LOITER"])
        if name in PX4_MAIN:
            return ModeRequest(MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN[name], 0)
        raise KeyError(f"PX4 has no mode {name!r}")
    table = ARDUCOPTER_MODES if flavour == ARDUCOPTER else ARDUPLANE_MODES
    if name == "HOLD":
        name = "LOITER"
    if name not in table:
        raise KeyError(f"{flavour} has no mode {name!r} (known: {', '.join(table)})")
    return ModeRequest(MODE_FLAG_CUSTOM_MODE_ENABLED, table[name], 0)


def guided_mode_name(flavour: str) -> str:
    return "OFFBOARD" if flavour == PX4 else "GUIDED"
