"""Several vehicles behind one shared UDP port (the way ``occupy run`` flies the bundled
fleet) with the ground station's link probes: no N x N traffic.

A TIMESYNC names no target, so every vehicle behind a shared port answers every request it
hears, as real autopilots behind one router do. The station therefore asks once per link
and peer per probe round (one ``ts1`` expected back from each vehicle there), not once per
vehicle: 8 vehicles answer 8 times a round, not 64.
"""

from __future__ import annotations

import asyncio
import time
from collections import Counter
from typing import Any

from gcs_occupy.clock import MissionClock
from gcs_occupy.link.station import GroundStation
from gcs_occupy.mission import parse_mission
from sim_link.fleet import run_fleet
from sim_link.testing import PAPER_MISSION, free_udp_ports, mission_document

N = 8
SPEEDUP = 4.0


def _mission() -> Any:
    doc = mission_document(PAPER_MISSION)
    proto = doc["uav"][1]
    doc["uav"] = [dict(proto, name=f"UAV{k + 1}", sysid=k + 1,
                       role="leader" if k == 0 else "wingman",
                       position_km=[float(k), 0.0], formation_offset_m=[0, 0])
                  for k in range(N)]
    return parse_mission(doc, "shared-port test")


async def test_one_timesync_per_shared_port_and_every_vehicle_measured() -> None:
    mission = _mission()
    ports = free_udp_ports(1)
    async with run_fleet(mission, link="shared", ports=ports, speedup=SPEEDUP) as fleet:
        heard: Counter[int] = Counter()  # ts1 -> vehicles that heard the request
        receive = fleet.world.receive

        def counting(i: int, msg: Any) -> None:
            if msg.get_type() == "TIMESYNC" and int(msg.tc1) == 0:
                heard[int(msg.ts1)] += 1
            receive(i, msg)

        fleet.world.receive = counting  # type: ignore[method-assign]
        gcs = GroundStation(mission.origin, MissionClock(SPEEDUP), tlog=lambda frame: None)
        rounds = 0
        probe = gcs._probe_latency

        def counted_probe() -> None:
            nonlocal rounds
            rounds += 1
            probe()

        gcs._probe_latency = counted_probe  # type: ignore[method-assign]
        try:
            await gcs.add_link(f"udpin:127.0.0.1:{ports[0]}")
            await gcs.start()
            assert await gcs.wait_for_vehicles(N, timeout_s=20.0) == list(range(1, N + 1))
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline and not all(
                    s.latency_s is not None for s in gcs.snapshots().values()):
                await asyncio.sleep(0.05)
            snaps = gcs.snapshots()
            assert all(s.latency_s is not None for s in snaps.values()), snaps
        finally:
            await gcs.close()
    assert rounds >= 1 and heard
    # one request per probe round, heard by every vehicle behind the port
    assert len(heard) <= rounds
    assert all(count == N for count in list(heard.values())[:-1])
