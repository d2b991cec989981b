"""A plain pymavlink ground station against the fleet, over real UDP/TCP sockets."""

from __future__ import annotations

import asyncio
import itertools
import math
import struct
from collections.abc import AsyncIterator
from typing import Any

import pytest

from sim_link import physics as ph
from sim_link.fleet import FleetRunner, run_fleet
from sim_link.testing import (
    PAPER_MISSION,
    AsyncGcs,
    command_long,
    free_tcp_ports,
    free_udp_ports,
    gcs_message,
    mission_variant,
)
from sim_link.world import World

HOLD = (4 << 16) | (3 << 24)
RTL = (4 << 16) | (5 << 24)
OFFBOARD = 6 << 16
AP_GUIDED, AP_RTL = 15, 11
DO_SET_MODE, ARM, TAKEOFF, REPOSITION = 176, 400, 22, 192
REQUEST_MESSAGE, SET_MESSAGE_INTERVAL = 512, 511
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3


@pytest.fixture
async def px4() -> AsyncIterator[tuple[FleetRunner, AsyncGcs]]:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=2.0, flavour="px4") as fleet:
        gcs = AsyncGcs(fleet.endpoints[0].pymavlink)
        try:
            gcs.start_heartbeats()
            assert await gcs.wait("HEARTBEAT", timeout_s=5) is not None
            yield fleet, gcs
        finally:
            gcs.close()


VELOCITY_ONLY = 0b0000_1101_1100_0111  # ignore position, accel, yaw rate


def _send_velocity(gcs: AsyncGcs, vn: float, ve: float) -> None:
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, 1, VELOCITY_ONLY, 0, 0, 0, vn, ve, 0.0,
                                               0, 0, 0, 0, 0)


async def _stream_setpoints(gcs: AsyncGcs, vn: float, ve: float, rate_hz: float = 20.0) -> None:
    while True:
        _send_velocity(gcs, vn, ve)
        await asyncio.sleep(1.0 / rate_hz)


async def test_px4_heartbeat_and_telemetry_look_like_px4(px4: tuple[FleetRunner, AsyncGcs]) -> None:
    _fleet, gcs = px4
    hb = await gcs.wait("HEARTBEAT", sysid=1)
    assert hb.autopilot == 12 and hb.type == 1 and hb.base_mode & 1 and hb.base_mode & 128
    assert hb.custom_mode == HOLD
    for name in ("SYS_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE",
                 "VFR_HUD", "ALTITUDE", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "SYSTEM_TIME",
                 "HOME_POSITION", "ADSB_VEHICLE", "GPS_RAW_INT"):
        assert await gcs.wait(name, timeout_s=6) is not None, name
    st = await gcs.wait("SYS_STATUS")
    assert st.onboard_control_sensors_health & 0x10000000  # pre-arm check passes
    assert st.onboard_control_sensors_health & 0x20 and st.onboard_control_sensors_health & 0x100000
    pos = await gcs.wait("GLOBAL_POSITION_INT")
    assert pos.relative_alt == pytest.approx(1_000_000, abs=5000)
    lp = await gcs.wait("LOCAL_POSITION_NED")
    assert math.hypot(lp.vx, lp.vy) == pytest.approx(450.0, abs=1.0)
    ext = await gcs.wait("EXTENDED_SYS_STATE")
    assert ext.landed_state == 2  # in air


@pytest.mark.slow
async def test_px4_offboard_from_one_setpoint_then_return_when_the_stream_stops(
        px4: tuple[FleetRunner, AsyncGcs]) -> None:
    fleet, gcs = px4
    ack = await gcs.command(DO_SET_MODE, 129, 6, 0)
    assert ack is not None and ack.result == TEMPORARILY_REJECTED  # no setpoint yet
    assert any("Offboard is currently not available" in m.text for m in gcs.received
               if m.get_type() == "STATUSTEXT")  # said before the ACK
    _send_velocity(gcs, 0.0, 400.0)  # one setpoint (due east at 400 m/s), then at once:
    ack = await gcs.command(DO_SET_MODE, 129, 6, 0)
    assert ack is not None and ack.result == ACCEPTED
    stream = asyncio.create_task(_stream_setpoints(gcs, 0.0, 400.0))
    try:
        assert await gcs.wait("HEARTBEAT", lambda m: m.custom_mode == OFFBOARD, 3, 1)
        assert await fleet.run_until(lambda: abs(fleet.world.state.theta_rad[0]) < 0.05
                                     or fleet.world.state.theta_rad[0] > 2 * math.pi - 0.05, 10)
        tgt = await gcs.wait("POSITION_TARGET_LOCAL_NED", timeout_s=3)
        assert tgt is not None and tgt.vy == pytest.approx(400.0)
    finally:
        stream.cancel()
    text = await gcs.wait("STATUSTEXT", lambda m: "offboard" in m.text.lower(), 5, 1)
    assert text is not None and "Return" in text.text
    assert await gcs.wait("HEARTBEAT", lambda m: m.custom_mode == RTL, 3, 1)
    (lost,) = [e for e in fleet.world.events if e["event"] == "offboard_lost"]
    assert lost["action"] == "Return"  # COM_OBL_RC_ACT 0, no RC: PX4 ends in Return
    assert 1.0 <= lost["t_s"] - lost["last_setpoint_t_s"] <= 1.0 + 2 * fleet.world.dt_s


async def test_px4_parameters_bytewise_ints_and_set(px4: tuple[FleetRunner, AsyncGcs]) -> None:
    _, gcs = px4
    pv = await gcs.param_get("MAV_SYS_ID")
    assert pv is not None and pv.param_type == 6
    import struct
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 1
    pv = await gcs.param_set("COM_OF_LOSS_T", 2.5)
    assert pv is not None and pv.param_value == pytest.approx(2.5)
    pv = await gcs.param_set("COM_OF_LOSS_T", float("nan"))  # refused, value unchanged
    assert pv is not None and pv.param_value == pytest.approx(2.5)
    gcs.clear()
    gcs.mav.param_request_list_send(1, 1)
    names = set()
    for _ in range(100):
        m = await gcs.wait("PARAM_VALUE", timeout_s=2)
        if m is None:
            break
        names.add(m.param_id)
        if len(names) == m.param_count:
            break
    assert {"MAV_SYS_ID", "COM_OF_LOSS_T", "MIS_TAKEOFF_ALT", "SIM_SPEEDUP",
            "FW_AIRSPD_MAX"} <= names


async def test_every_command_is_acked_even_with_nan_parameters(
        px4: tuple[FleetRunner, AsyncGcs]) -> None:
    fleet, gcs = px4
    nan = math.nan
    ack = await gcs.command(ARM, 1.0, nan, nan, nan, nan, nan, nan)
    assert ack is not None and ack.result == ACCEPTED
    ack = await gcs.command(ARM, nan, nan, nan, nan, nan, nan, nan)
    assert ack is not None and ack.result == DENIED
    ack = await gcs.command(TAKEOFF, nan, nan, nan, nan, nan, nan, nan)
    assert ack is not None and ack.result in (ACCEPTED, DENIED)
    ack = await gcs.command(31337, nan, nan)
    assert ack is not None and ack.result == UNSUPPORTED
    ack = await gcs.command(178, 1.0, 480.0, -1.0)  # DO_CHANGE_SPEED
    assert ack is not None and ack.result == ACCEPTED
    assert await fleet.run_until(lambda: fleet.world.state.cmd_speed_mps[0] == 480.0, 2)
    ack = await gcs.command_int(31338, 0, nan, nan, nan, nan, 0, 0, nan)
    assert ack is not None and ack.result == UNSUPPORTED
    ack = await gcs.command(20)  # RTL
    assert ack is not None and ack.result == ACCEPTED
    assert await gcs.wait("HEARTBEAT", lambda m: m.custom_mode == RTL, 3, 1)


async def test_requests_intervals_mission_ping_and_timesync(
        px4: tuple[FleetRunner, AsyncGcs]) -> None:
    _, gcs = px4
    ack = await gcs.command(REQUEST_MESSAGE, 148)
    assert ack is not None and ack.result == ACCEPTED
    av = await gcs.wait("AUTOPILOT_VERSION", timeout_s=2)
    assert av is not None and av.capabilities & 16  # PX4: byte-wise param encoding
    ack = await gcs.command(REQUEST_MESSAGE, 242)
    assert ack is not None and ack.result == ACCEPTED
    assert await gcs.wait("HOME_POSITION", timeout_s=2) is not None
    ack = await gcs.command(SET_MESSAGE_INTERVAL, 33, 500_000)  # GLOBAL_POSITION_INT at 2 Hz
    assert ack is not None and ack.result == ACCEPTED
    stamps = []
    await gcs.wait("GLOBAL_POSITION_INT", timeout_s=2)
    for _ in range(4):
        m = await gcs.wait("GLOBAL_POSITION_INT", timeout_s=3)
        assert m is not None
        stamps.append(m.time_boot_ms)
    gaps = [b - a for a, b in itertools.pairwise(stamps)]
    assert all(480 <= g <= 520 for g in gaps), gaps
    gcs.clear()
    gcs.mav.request_data_stream_send(1, 1, 10, 0, 0)  # stop EXTRA1 (ATTITUDE)
    await gcs.collect(0.3)
    gcs.clear()
    assert not [m for m in await gcs.collect(1.0) if m.get_type() == "ATTITUDE"]
    gcs.mav.mission_request_list_send(1, 1)
    mc = await gcs.wait("MISSION_COUNT", timeout_s=2)
    assert mc is not None and mc.count == 0
    gcs.mav.ping_send(123456, 7, 0, 0)
    ping = await gcs.wait("PING", lambda m: m.seq == 7, 2)
    assert ping is not None and ping.time_usec == 123456 and ping.target_system == 255
    gcs.mav.timesync_send(0, 987654321)
    ts = await gcs.wait("TIMESYNC", lambda m: m.ts1 == 987654321, 2)
    assert ts is not None and ts.tc1 > 0


async def test_px4_ground_start_arms_and_takes_off_physically() -> None:
    m = mission_variant(uavs=[{"start": "ground", "position_km": [0, 0]}])
    ports = free_udp_ports(1)
    async with run_fleet(m, ports=ports, speedup=10.0) as fleet:
        gcs = AsyncGcs(fleet.endpoints[0].pymavlink)
        try:
            gcs.start_heartbeats(10)
            hb = await gcs.wait("HEARTBEAT", timeout_s=5)
            assert hb is not None and not hb.base_mode & 128
            ext = await gcs.wait("EXTENDED_SYS_STATE", timeout_s=3)
            assert ext is not None and ext.landed_state == 1
            ack = await gcs.command(TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan,
                                    math.nan)
            assert ack is not None and ack.result == TEMPORARILY_REJECTED  # not armed
            assert (await gcs.command(ARM, 1.0)).result == ACCEPTED
            assert (await gcs.command(TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan,
                                      math.nan)).result == ACCEPTED
            s = fleet.world.state
            # No altitude given: PX4 climbs to MIS_TAKEOFF_ALT (a fixed-wing ships 25 m).
            assert s.cmd_alt_m[0] == pytest.approx(25.0)
            alts: list[tuple[float, float]] = []

            def climbing() -> bool:
                alts.append((fleet.world.t_s, float(s.alt_m[0])))
                return bool(s.alt_m[0] > 20.0)
            assert await fleet.run_until(climbing, 10, poll_s=0.002)
            lift = next(t for t, a in alts if a > 0)
            assert lift > 15.0  # a ground roll first (300 m/s at 15 m/s^2: 20 s)
            rates = [(a2 - a1) / (t2 - t1)
                     for (t1, a1), (t2, a2) in itertools.pairwise(alts) if t2 > t1]
            assert max(rates) <= m.airframe.climb_rate_max_mps * 1.01
            assert await gcs.wait("STATUSTEXT", lambda m: "Takeoff complete" in m.text, 5)
            assert await gcs.wait("HEARTBEAT", lambda m: m.custom_mode == HOLD, 3)
        finally:
            gcs.close()


async def test_ardupilot_guided_reposition_altitude_and_gcs_failsafe() -> None:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=4.0, flavour="ardupilot") as fleet:
        gcs = AsyncGcs(fleet.endpoints[1].pymavlink)
        other = AsyncGcs(f"udpout:127.0.0.1:{ports[1]}", sysid=200)  # not SYSID_MYGCS
        gcs.target_system = 2
        try:
            gcs.start_heartbeats(10)
            hb = await gcs.wait("HEARTBEAT", sysid=2, timeout_s=5)
            assert hb is not None and hb.autopilot == 3 and hb.custom_mode == 12  # LOITER
            assert (await gcs.command(DO_SET_MODE, 1, AP_GUIDED)).result == ACCEPTED
            assert await gcs.wait("HEARTBEAT", lambda m: m.custom_mode == AP_GUIDED, 3, 2)
            lat, lon, _ = fleet.world.to_geodetic(60_000.0, 0.0, 0.0)  # 60 km east
            ack = await gcs.command_int(REPOSITION, 6, -1, 1, 0, math.nan, int(lat * 1e7),
                                        int(lon * 1e7), 1500.0)
            assert ack is not None and ack.result == ACCEPTED
            s = fleet.world.state
            assert s.cmd_x_m[1] == pytest.approx(60_000.0, abs=5.0)
            assert s.cmd_alt_m[1] == pytest.approx(1500.0, abs=0.5)
            # SET_POSITION_TARGET_GLOBAL_INT moves only the altitude.
            gcs.mav.set_position_target_global_int_send(0, 2, 1, 6, 0b110111111000, 0, 0, 2000.0,
                                                        0, 0, 0, 0, 0, 0, 0, 0)
            assert await fleet.run_until(lambda: s.cmd_alt_m[1] == pytest.approx(2000.0), 2)
            assert s.cmd_x_m[1] == pytest.approx(60_000.0, abs=5.0)
            # Heading turns toward the point (east).
            assert await fleet.run_until(lambda: math.cos(s.theta_rad[1]) > 0.99, 10)
            # Stop the ground station's heartbeat; another GCS keeps beating (ignored).
            other.start_heartbeats(10)
            gcs.stop_heartbeats()
            stopped_t = fleet.world.t_s
            # As shipped (FS_GCS_ENABL 0) nothing happens, well past FS_LONG_TIMEOUT (5 s).
            assert await fleet.run_until(lambda: fleet.world.t_s > stopped_t + 7.0, 5)
            assert fleet.world.autopilots[1].custom_mode() == AP_GUIDED
            assert not [e for e in fleet.world.events if e["event"] == "gcs_failsafe"]
            # Turned on, with RTL as the action, the long-silent GCS trips it at once.
            pv = await gcs.param_set("FS_LONG_ACTN", 1.0, ptype=2)
            assert pv is not None and pv.param_value == 1.0
            pv = await gcs.param_set("FS_GCS_ENABL", 1.0, ptype=2)
            assert pv is not None and pv.param_value == 1.0
            hb = await gcs.wait("HEARTBEAT", lambda m: m.custom_mode == AP_RTL, 5, 2)
            assert hb is not None
            fs = [e for e in fleet.world.events if e["event"] == "gcs_failsafe"]
            assert fs and fs[0]["sysid"] == 2 and fs[0]["action"] == "RTL"
        finally:
            gcs.close()
            other.close()


async def test_ardupilot_params_are_c_cast() -> None:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=4.0, flavour="ardupilot") as fleet:
        gcs = AsyncGcs(fleet.endpoints[2].pymavlink)
        gcs.target_system = 3
        try:
            gcs.start_heartbeats()
            assert await gcs.wait("HEARTBEAT", timeout_s=5) is not None
            pv = await gcs.param_get("SYSID_THISMAV")
            assert pv is not None and pv.param_value == 3.0
            pv = await gcs.param_set("FS_LONG_TIMEOUT", 8.0)
            assert pv is not None and pv.param_value == 8.0
            pv = await gcs.param_set("AIRSPEED_MAX", 480.0)
            assert pv is not None and fleet.world.state.v_max_mps[2] == 480.0
        finally:
            gcs.close()


async def test_tcp_links_and_a_shared_port() -> None:
    ports = free_tcp_ports(3)
    async with run_fleet(PAPER_MISSION, link="tcp", ports=ports, speedup=4.0) as fleet:
        assert [e.port for e in fleet.endpoints] == ports
        gcs = AsyncGcs(fleet.endpoints[2].pymavlink)
        try:
            gcs.start_heartbeats()
            hb = await gcs.wait("HEARTBEAT", timeout_s=5)
            assert hb is not None and hb.get_srcSystem() == 3
            gcs.target_system = 3
            assert (await gcs.param_get("MAV_SYS_ID")) is not None
        finally:
            gcs.close()
    port = free_udp_ports(1)
    async with run_fleet(PAPER_MISSION, link="shared", ports=port, speedup=4.0) as fleet:
        gcs = AsyncGcs(fleet.endpoints[0].pymavlink)
        try:
            gcs.start_heartbeats()
            seen = set()
            for _ in range(60):
                m = await gcs.wait("HEARTBEAT", timeout_s=2)
                if m is None:
                    break
                seen.add(m.get_srcSystem())
                if len(seen) == 3:
                    break
            assert seen == {1, 2, 3}
            gcs.target_system = 2
            pv = await gcs.param_get("MAV_SYS_ID")  # routed by target_system
            assert pv is not None and pv.get_srcSystem() == 2
        finally:
            gcs.close()


# -- the same autopilots without sockets: exact mission-time behaviour ---------------------

def _ack(w: World, command: int) -> int:
    acks = [f for _, name, f in w.drain() if name == "COMMAND_ACK" and f["command"] == command]
    assert acks, f"no COMMAND_ACK for {command}"
    return int(acks[-1]["result"])


def _offboard(w: World) -> int:
    w.receive(0, command_long(DO_SET_MODE, 129, 6, 0))
    return _ack(w, DO_SET_MODE)


def _setpoint(w: World, ve_mps: float = 400.0) -> None:
    w.receive(0, gcs_message("SET_POSITION_TARGET_LOCAL_NED", time_boot_ms=0, target_system=1,
                             target_component=1, coordinate_frame=1, type_mask=VELOCITY_ONLY,
                             x=0.0, y=0.0, z=0.0, vx=0.0, vy=ve_mps, vz=0.0, afx=0.0,
                             afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0))


def _param_set(w: World, name: str, value: float, ptype: int) -> float:
    """PARAM_SET as a ground station encodes it (PX4 integers byte-wise); the echoed value."""
    wire = value
    if ptype != 9 and w.autopilots[0].flavour == "px4":
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
    w.receive(0, gcs_message("PARAM_SET", target_system=w.sysids[0], target_component=1,
                             param_id=name.encode(), param_value=wire, param_type=ptype))
    (echo,) = [f for _, n, f in w.drain() if n == "PARAM_VALUE"]
    return float(w.autopilots[0].params.get(name)) if echo else math.nan


def _run_until(w: World, cond: Any, limit_s: float) -> float:
    end = w.t_s + limit_s
    while not cond() and w.t_s < end:
        w.step()
    assert cond(), f"not within {limit_s} s of mission time"
    return w.t_s


def test_px4_offboard_signal_is_one_setpoint_no_older_than_com_of_loss_t() -> None:
    w = World(mission_variant(), seed=1)
    px4 = w.autopilots[0]
    w.run_for(1.0)
    assert _offboard(w) == TEMPORARILY_REJECTED  # never a setpoint
    _setpoint(w)
    w.run_for(1.2)
    assert _offboard(w) == TEMPORARILY_REJECTED  # one, but older than COM_OF_LOSS_T (1 s)
    _setpoint(w)
    assert _offboard(w) == ACCEPTED  # one fresh setpoint is enough
    assert px4.custom_mode() == OFFBOARD and w.state.cmd_speed_mps[0] == 400.0
    for _ in range(6):  # 0.9 s gaps keep it
        w.run_for(0.9)
        assert px4.custom_mode() == OFFBOARD
        _setpoint(w)
    last_t = w.t_s
    lost_t = _run_until(w, lambda: px4.custom_mode() != OFFBOARD, 2.0)
    assert 1.0 <= lost_t - last_t <= 1.0 + w.dt_s + 1e-9
    assert _param_set(w, "COM_OF_LOSS_T", 2.5, 9) == 2.5
    _setpoint(w)
    assert _offboard(w) == ACCEPTED
    last_t = w.t_s
    lost_t = _run_until(w, lambda: px4.custom_mode() != OFFBOARD, 4.0)
    assert 2.5 <= lost_t - last_t <= 2.5 + w.dt_s + 1e-9
    assert [e["event"] for e in w.events].count("offboard_lost") == 2


@pytest.mark.parametrize(("action", "mode", "what"), [
    (0, RTL, "Return"), (1, RTL, "Return"), (2, RTL, "Return"), (3, RTL, "Return"),
    (4, (4 << 16) | (6 << 24), "Land"), (5, HOLD, "Hold"),
])
def test_px4_offboard_loss_takes_the_com_obl_rc_act_action(action: int, mode: int,
                                                           what: str) -> None:
    w = World(mission_variant(), seed=1)
    px4, s = w.autopilots[0], w.state
    assert _param_set(w, "COM_OBL_RC_ACT", action, 6) == action
    _setpoint(w)
    assert _offboard(w) == ACCEPTED
    _run_until(w, lambda: px4.custom_mode() != OFFBOARD, 1.5)
    assert px4.custom_mode() == mode
    (lost,) = [e for e in w.events if e["event"] == "offboard_lost"]
    assert lost["action"] == what
    texts = [bytes(f["text"]).decode().rstrip("\0") for _, n, f in w.drain() if n == "STATUSTEXT"]
    assert any("offboard lost" in t and what in t for t in texts), texts
    if what == "Return":  # flying home (0, 0 of the vehicle's start), not loitering
        assert (s.cmd_x_m[0], s.cmd_y_m[0]) == (w.home_x_m[0], w.home_y_m[0])
        assert s.mode[0] == ph.POINT
    elif what == "Land":
        assert s.mode[0] == ph.LAND
    else:
        assert math.hypot(s.cmd_x_m[0] - s.x_m[0], s.cmd_y_m[0] - s.y_m[0]) < 500.0


@pytest.mark.parametrize("refused", [6, 7])  # Terminate, Disarm: nothing to fly them with
def test_px4_terminate_and_disarm_are_not_offered(refused: int) -> None:
    w = World(mission_variant(), seed=1)
    assert _param_set(w, "COM_OBL_RC_ACT", refused, 6) == 0.0


def _gcs_heartbeat(w: World) -> None:
    w.receive(0, gcs_message("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0,
                             system_status=4, mavlink_version=3))


@pytest.mark.parametrize(("enabl", "actn", "mode", "after", "what"), [
    (0, 1, AP_GUIDED, AP_GUIDED, None),  # shipped: off
    (1, 0, AP_GUIDED, AP_GUIDED, "continue"),  # an auto mode carries on
    (1, 0, 12, AP_RTL, "RTL"),  # LOITER: continue means RTL
    (1, 1, AP_GUIDED, AP_RTL, "RTL"),
    (1, 2, AP_GUIDED, 5, "glide"),  # FBWA
    (2, 1, AP_GUIDED, AP_RTL, "RTL"),
    (3, 1, AP_GUIDED, AP_GUIDED, None),  # only in AUTO
    (1, 1, AP_RTL, AP_RTL, "continue"),
])
def test_ardupilot_gcs_failsafe_as_arduplane_takes_it(enabl: int, actn: int, mode: int,
                                                     after: int, what: str | None) -> None:
    w = World(mission_variant(), flavour="ardupilot", seed=1)
    plane = w.autopilots[0]
    _gcs_heartbeat(w)
    w.receive(0, command_long(DO_SET_MODE, 1, mode))
    assert _ack(w, DO_SET_MODE) == ACCEPTED
    assert _param_set(w, "FS_LONG_ACTN", actn, 2) == actn
    assert _param_set(w, "FS_GCS_ENABL", enabl, 2) == enabl
    heard_t = w.t_s
    w.run_for(5.0 - w.dt_s)  # FS_LONG_TIMEOUT: not yet
    assert not [e for e in w.events if e["event"] == "gcs_failsafe"]
    w.run_for(10.0)
    events = [e for e in w.events if e["event"] == "gcs_failsafe"]
    assert plane.custom_mode() == after
    if what is None:
        assert not events
        return
    (fs,) = events
    assert fs["action"] == what and 5.0 < fs["t_s"] - heard_t <= 5.0 + 2 * w.dt_s
    _gcs_heartbeat(w)  # the ground station is back: cleared, the mode is not given back
    w.step()
    assert [e["event"] for e in w.events][-1] == "gcs_failsafe_off"
    assert plane.custom_mode() == after
