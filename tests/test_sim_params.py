"""Every parameter the fleet exposes has the value upstream ships, and names its source.

The table is :data:`sim_link.autopilot.PX4_PARAMS` / :data:`~sim_link.autopilot.ARDUPLANE_PARAMS`
(one entry per parameter: wire type, bounds, kind, upstream default, source). Values are read
the way a ground station reads them: PARAM_REQUEST_LIST, then PARAM_VALUE decoded with the
flavour's encoding (PX4 byte-wise integers, ArduPilot C-cast), no sockets.
"""

from __future__ import annotations

import math
import re
import struct
from typing import Any

import numpy as np
import pytest

from gcs_occupy.mission import Mission
from sim_link import autopilot as ap
from sim_link.params import INT8, INT16, INT32, REAL32, UINT8, UINT16, UINT32
from sim_link.testing import gcs_message, mission_variant
from sim_link.world import World

TABLES = {"px4": ap.PX4_PARAMS, "ardupilot": ap.ARDUPLANE_PARAMS}
_STRUCT = {UINT8: "<B", INT8: "<b", UINT16: "<H", INT16: "<h", UINT32: "<I", INT32: "<i"}
# How a source names the line that sets the default, in each firmware's own words.
_DEFINITION = re.compile(r"PARAM_DEFINE_|SCALAR\(|AP_GROUPINFO\(|param set-default|airframes/")


def _wire_value(fields: dict[str, Any], bytewise: bool) -> float:
    value, ptype = float(fields["param_value"]), int(fields["param_type"])
    if ptype == REAL32 or not bytewise:
        return value
    fmt = _STRUCT[ptype]
    return float(struct.unpack(fmt, struct.pack("<f", value)[:struct.calcsize(fmt)])[0])


def _read_params(w: World, i: int) -> dict[str, float]:
    """Vehicle ``i``'s whole parameter list, as a ground station decodes it."""
    w.drain()
    w.receive(i, gcs_message("PARAM_REQUEST_LIST", target_system=w.sysids[i],
                             target_component=1))
    bytewise = w.autopilots[i].flavour == "px4"
    out: dict[str, float] = {}
    for k, name, fields in w.drain():
        if k == i and name == "PARAM_VALUE":
            out[bytes(fields["param_id"]).decode("ascii")] = _wire_value(fields, bytewise)
    return out


def _f32(x: float) -> float:
    return float(np.float32(x))


def _mentions(source: str, value: float) -> bool:
    """The source text carries the number (``5`` matches 5, 5.0, 5.0f; not 15 or 0.5)."""
    text = f"{value:g}"
    return re.search(rf"(?<![\d.]){re.escape(text)}(\.0+)?f?(?![\d.])", source) is not None


@pytest.mark.parametrize("flavour", list(TABLES))
def test_every_exposed_parameter_is_in_the_table_with_its_source(flavour: str) -> None:
    table = TABLES[flavour]
    w = World(mission_variant(), flavour=flavour, seed=1)
    for i in range(w.n):
        wire = _read_params(w, i)
        assert list(wire) == list(table)  # every one exposed is in the table, in index order
    for name, spec in table.items():
        assert spec.kind in ap.PARAM_KINDS, name
        assert len(spec.source) > 20, name
        if spec.default is None:  # not an upstream parameter: the fleet says so
            assert spec.kind in (ap.MISSION, ap.SIM) and "fleet's own" in spec.source, name
            continue
        assert _DEFINITION.search(spec.source), (name, spec.source)
        assert _mentions(spec.source, spec.default), (name, spec.default, spec.source)
        if spec.kind in (ap.SHIPPED, ap.IDENTITY):
            assert spec.lo <= spec.default <= spec.hi, name  # the default can be set back
        if spec.ptype != REAL32:
            assert spec.default == round(spec.default), name  # survives an integer type


@pytest.mark.parametrize("flavour", list(TABLES))
def test_the_fleet_ships_the_upstream_defaults(flavour: str) -> None:
    table = TABLES[flavour]
    w = World(mission_variant(), flavour=flavour, seed=1)
    for i, u in enumerate(w.mission.uavs):
        wire = _read_params(w, i)
        for name, spec in table.items():
            if spec.kind == ap.SHIPPED:
                assert spec.default is not None
                assert wire[name] == _f32(spec.default), name
            elif spec.kind == ap.IDENTITY:
                assert wire[name] == u.sysid, name
    first = _read_params(w, 0)
    # The defaults the issue names, stated once more by hand.
    if flavour == "ardupilot":
        assert (first["FS_GCS_ENABL"], first["FS_LONG_ACTN"]) == (0.0, 0.0)
        assert (first["SYSID_MYGCS"], first["FS_LONG_TIMEOUT"]) == (255.0, 5.0)
        assert first["SIM_SPEEDUP"] == 1.0  # ArduPilot SITL's default, at 1x
    else:
        assert (first["COM_OF_LOSS_T"], first["COM_OBL_RC_ACT"]) == (1.0, 0.0)
        assert first["NAV_LOITER_RAD"] == 80.0


def _distinct_airframe() -> Mission:
    return mission_variant(airframe={"v_min_mps": 123, "v_max_mps": 654, "accel_max_mps2": 7,
                                     "bank_max_deg": 33, "climb_rate_max_mps": 21},
                           uavs=[{"speed_mps": 321}, {"speed_mps": 432}])


@pytest.mark.parametrize("flavour", list(TABLES))
def test_airframe_parameters_come_from_the_mission_and_sim_speedup_from_the_fleet(
        flavour: str) -> None:
    m = _distinct_airframe()
    w = World(m, flavour=flavour, seed=1, speedup=7.5)
    af = m.airframe
    table = TABLES[flavour]
    for i, u in enumerate(m.uavs):
        want = {  # what an airframe file for this mission would say, written out by hand
            "FW_AIRSPD_MIN": af.v_min_mps, "AIRSPEED_MIN": af.v_min_mps,
            "FW_AIRSPD_MAX": af.v_max_mps, "AIRSPEED_MAX": af.v_max_mps,
            "FW_AIRSPD_TRIM": u.speed_mps, "AIRSPEED_CRUISE": u.speed_mps,
            "FW_R_LIM": 33.0, "ROLL_LIMIT_DEG": 33.0,
            "FW_T_CLMB_MAX": 21.0, "FW_T_SINK_MAX": 21.0, "TECS_CLMB_MAX": 21.0,
            "TECS_SINK_MAX": 21.0, "SIM_ACCEL_MAX": 7.0,
        }
        wire = _read_params(w, i)
        mission_kind = {n for n, s in table.items() if s.kind == ap.MISSION}
        assert mission_kind <= set(want)
        for name in mission_kind:
            assert math.isclose(wire[name], want[name], rel_tol=1e-6), (name, wire[name])
        sim_kind = [n for n, s in table.items() if s.kind == ap.SIM]
        assert sim_kind == ["SIM_SPEEDUP"] and wire["SIM_SPEEDUP"] == 7.5
