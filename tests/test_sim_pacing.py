"""Free running, the fleet steps in runs (up to the next telemetry due) yet input lands at
the mission time it arrived: the runner first steps the world up to the wall clock.

No wall-clock figures are asserted: the mission time a message is handled at is compared
with the runner's own pacing clock at that moment (one physics step of slack).
"""

from __future__ import annotations

import asyncio
from typing import Any

from pymavlink import mavutil

from sim_link.fleet import run_fleet
from sim_link.testing import PAPER_MISSION, free_udp_ports


async def test_input_is_handled_at_its_arrival_mission_time() -> None:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=2.0) as fleet:
        w = fleet.world
        lags: list[float] = []
        receive = w.receive

        def timed(i: int, msg: Any) -> None:
            if msg.get_type() == "COMMAND_LONG":
                due = fleet._t0 + (fleet.clock() - fleet._wall0) * fleet.speedup
                lags.append(due - w.t_s)  # mission time the wall clock says, minus the world's
            receive(i, msg)

        w.receive = timed  # type: ignore[method-assign]
        gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports[0]}", source_system=255,
                                         source_component=190)
        try:
            loop = asyncio.get_running_loop()
            hb = await loop.run_in_executor(None, lambda: gcs.recv_match(
                type="HEARTBEAT", blocking=True, timeout=10))
            assert hb is not None
            for k in range(12):  # at odd moments between two telemetry ticks
                await asyncio.sleep(0.013 * (k % 5) + 0.031)
                gcs.mav.command_long_send(1, 1, 512, 0, 33, 0, 0, 0, 0, 0, 0)  # REQUEST_MESSAGE
            await fleet.run_until(lambda: len(lags) >= 12, timeout_s=10.0)
        finally:
            gcs.close()
    assert len(lags) == 12, lags
    # the world within a step of the arrival (it rounds to the nearer step, as it paces),
    # never a run of steps behind (the next telemetry may be up to MAX_QUIET_S away)
    assert all(-0.5 * w.dt_s - 1e-9 <= lag <= 1.5 * w.dt_s for lag in lags), lags
