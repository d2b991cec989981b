"""MAVSDK 4.x (native binding, ``mavsdk.asyncio``), unmodified, flies a PX4-flavour fleet of 3."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import AsyncGenerator
from typing import Any, TypeVar

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode

from gcs_occupy.model import wrap_pi
from sim_link.fleet import FleetRunner, run_fleet
from sim_link.testing import PAPER_MISSION, free_udp_ports

pytestmark = [pytest.mark.peer, pytest.mark.slow]
T = TypeVar("T")


async def first(gen: AsyncGenerator[T, None], timeout_s: float = 10.0) -> T:
    try:
        async with asyncio.timeout(timeout_s):
            async for item in gen:
                return item
    finally:
        await gen.aclose()
    raise AssertionError("subscription ended")


async def until(gen: AsyncGenerator[T, None], cond: Any, timeout_s: float = 10.0) -> T:
    try:
        async with asyncio.timeout(timeout_s):
            async for item in gen:
                if cond(item):
                    return item
    finally:
        await gen.aclose()
    raise AssertionError("subscription ended")


def _gcs() -> Mavsdk:
    return Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))


async def _systems(m: Mavsdk, n: int, timeout_s: float = 15.0) -> list[Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        systems: list[Any] = await m.get_systems()
        if len(systems) >= n:
            return systems
        await asyncio.sleep(0.2)
    raise AssertionError(f"discovered {len(await m.get_systems())} of {n} systems")


async def _mission_wait(fleet: FleetRunner, seconds: float) -> None:
    """Let ``seconds`` of mission time pass (the fleet's clock, whatever its speed-up)."""
    w = fleet.world
    end = w.t_s + seconds
    assert await fleet.run_until(lambda: w.t_s >= end, seconds / fleet.speedup + 10.0)


def _offboard_losses(fleet: FleetRunner) -> list[dict[str, Any]]:
    events: list[dict[str, Any]] = fleet.world.events
    return [e for e in events if e["event"] == "offboard_lost"]


@pytest.mark.parametrize("speedup", [1.0, 10.0])
async def test_offboard_from_one_setpoint_and_start_at_once_then_return_when_mavsdk_goes(
        speedup: float) -> None:
    """MAVSDK's own offboard example, unmodified: one setpoint, ``start()`` at once, on each
    of three PX4 vehicles. Its 20 Hz (wall) stream is 2 Hz of mission time at 10x: within
    COM_OF_LOSS_T, so OFFBOARD holds; once MAVSDK is gone, COM_OF_LOSS_T later, Return."""
    ports = free_udp_ports(3)
    hold_s = 30.0 if speedup >= 10.0 else 3.0  # mission seconds: several COM_OF_LOSS_T
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=speedup, flavour="px4") as fleet:
        w = fleet.world
        st = w.state
        m = _gcs()
        alive = True
        try:
            for p in ports:
                await m.add_any_connection(f"udpin://127.0.0.1:{p}")
            systems = await _systems(m, 3)
            targets: dict[int, tuple[float, float]] = {}
            plugins = []  # a plugin streams its setpoints only while it lives
            for s in systems:
                i = await s.get_system_id() - 1
                b = float(st.theta_rad[i]) + math.radians(30.0)
                px = float(st.x_m[i]) + 30_000 * math.cos(b)
                py = float(st.y_m[i]) + 30_000 * math.sin(b)
                targets[i] = (px, py)
                off = OffboardAsync(s)
                plugins.append(off)
                await off.set_position_ned(PositionNedYaw(py, px, -1200.0, 0.0))
                await off.start()  # no wait: PX4 needs one setpoint, not a stream, to enter
            for s in systems:
                tel = TelemetryAsync(s)
                await until(tel.subscribe_flight_mode(), lambda fm: fm == FlightMode.OFFBOARD, 5)
            for i, (px, py) in targets.items():
                assert (st.cmd_x_m[i], st.cmd_y_m[i]) == (pytest.approx(px), pytest.approx(py))
            await _mission_wait(fleet, hold_s)
            assert [a.mode_name() for a in w.autopilots] == ["OFFBOARD"] * 3
            assert not _offboard_losses(fleet)
            m.destroy()  # no more setpoints
            alive = False
            assert await fleet.run_until(lambda: len(_offboard_losses(fleet)) == 3, 5.0)
        finally:
            if alive:
                m.destroy()
        for lost in _offboard_losses(fleet):
            assert lost["action"] == "Return"  # COM_OBL_RC_ACT 0 without RC sticks
            assert 1.0 <= lost["t_s"] - lost["last_setpoint_t_s"] <= 1.0 + 2 * w.dt_s
        for i, a in enumerate(w.autopilots):
            assert a.mode_name() == "RTL"
            assert (st.cmd_x_m[i], st.cmd_y_m[i]) == (w.home_x_m[i], w.home_y_m[i])


async def test_one_mavsdk_for_three_vehicles_offboard_position_then_velocity() -> None:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=4.0, flavour="px4") as fleet:
        m = _gcs()
        try:
            for p in ports:
                await m.add_any_connection(f"udpin://127.0.0.1:{p}")
            systems = await _systems(m, 3)
            ids = sorted([await s.get_system_id() for s in systems])
            assert ids == [1, 2, 3]
            for s in systems:
                tel = TelemetryAsync(s)
                pos = await first(tel.subscribe_position())
                sid = await s.get_system_id()
                lat, _lon, _ = fleet.world.to_geodetic(*(float(v) for v in (
                    fleet.world.state.x_m[sid - 1], fleet.world.state.y_m[sid - 1], 0.0)))
                assert pos.latitude_deg == pytest.approx(lat, abs=0.05)
                assert pos.relative_altitude_m == pytest.approx(1000.0, abs=5.0)
                home = await first(tel.subscribe_home())
                assert home.relative_altitude_m == pytest.approx(0.0, abs=1.0)
                health = await until(tel.subscribe_health(), lambda h: h.is_armable)
                assert health.is_global_position_ok and health.is_home_position_ok
            s = systems[0]
            sid = await s.get_system_id()
            i = sid - 1
            tel, act = TelemetryAsync(s), ActionAsync(s)
            off, par = OffboardAsync(s), ParamAsync(s)
            assert await par.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
            assert await par.get_param_int("MAV_SYS_ID") == sid
            await par.set_param_float("NAV_LOITER_RAD", 150.0)
            assert await par.get_param_float("NAV_LOITER_RAD") == pytest.approx(150.0)
            assert await par.get_param_int("COM_OBL_RC_ACT") == 0  # as PX4 ships it
            await par.set_param_int("COM_OBL_RC_ACT", 5)
            assert await par.get_param_int("COM_OBL_RC_ACT") == 5
            assert await first(tel.subscribe_flight_mode()) == FlightMode.HOLD
            await act.arm()
            assert await first(tel.subscribe_armed())
            # Offboard with a position setpoint 30 km ahead-left of the vehicle, 1200 m up.
            st = fleet.world.state
            b = float(st.theta_rad[i]) + math.radians(50.0)
            px = float(st.x_m[i]) + 30_000 * math.cos(b)
            py = float(st.y_m[i]) + 30_000 * math.sin(b)
            await off.set_position_ned(PositionNedYaw(py, px, -1200.0, 0.0))
            await off.start()
            await until(tel.subscribe_flight_mode(), lambda fm: fm == FlightMode.OFFBOARD, 5)
            assert st.cmd_y_m[i] == pytest.approx(py) and st.cmd_x_m[i] == pytest.approx(px)
            assert st.cmd_alt_m[i] == pytest.approx(1200.0)

            def error_and_distance() -> tuple[float, float]:
                bearing = math.atan2(py - st.y_m[i], px - st.x_m[i])
                return (abs(float(wrap_pi(bearing - st.theta_rad[i]))),
                        math.hypot(py - st.y_m[i], px - st.x_m[i]))
            err0, d0 = error_and_distance()
            await _mission_wait(fleet, 4.0)
            err1, d1 = error_and_distance()
            assert err1 < err0 - 0.15  # turning toward it
            assert d1 < d0 - 1000.0  # and getting closer
            assert st.alt_m[i] > 1010.0  # climbing to 1200 m
            # Velocity setpoints: due west at 350 m/s.
            await off.set_velocity_ned(VelocityNedYaw(0.0, -350.0, 0.0, 270.0))
            theta0 = float(st.theta_rad[i])
            await _mission_wait(fleet, 3.0)
            assert st.cmd_speed_mps[i] == pytest.approx(350.0)
            assert abs(float(wrap_pi(st.theta_rad[i] - math.pi))) < abs(
                float(wrap_pi(theta0 - math.pi))) - 0.1
            assert st.v_mps[i] < 449.0  # slowing toward 350 at the acceleration limit
            vel = await first(tel.subscribe_velocity_ned())
            assert vel.east_m_s < 0.0 or abs(float(wrap_pi(st.theta_rad[i] - math.pi))) > 1.0
            await off.stop()
            assert await until(tel.subscribe_flight_mode(), lambda fm: fm == FlightMode.HOLD, 5)
        finally:
            m.destroy()


async def test_one_mavsdk_per_vehicle() -> None:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=4.0, flavour="px4"):
        instances = [_gcs() for _ in ports]
        try:
            for m, p in zip(instances, ports, strict=True):
                await m.add_any_connection(f"udpin://127.0.0.1:{p}")
            for k, m in enumerate(instances):
                (s,) = await _systems(m, 1)
                assert await s.get_system_id() == k + 1
                tel = TelemetryAsync(s)
                pos = await first(tel.subscribe_position())
                assert pos.relative_altitude_m == pytest.approx(1000.0, abs=5.0)
                assert (await until(tel.subscribe_health(), lambda h: h.is_armable)).is_armable
                assert await ParamAsync(s).get_param_int("MAV_SYS_ID") == k + 1
                await ActionAsync(s).arm()
                assert await first(tel.subscribe_armed())
        finally:
            for m in instances:
                m.destroy()
