"""The ground station's view of a link: lost only when silent, degraded when lossy, GPS
health and fix age, TIMESYNC latency, and the bounds on peers, parsers and TCP buffers.

pymavlink peers on loopback UDP (``tests/peers.py``) send real frames; the station runs on a
lockstep clock the test moves, so "3 s of silence" is exactly 3 mission seconds. The last
test flies the paper mission lockstepped through 20 % loss and 150 ms latency on every link.
"""

from __future__ import annotations

import asyncio
import itertools
import socket
from pathlib import Path
from typing import Any

import pytest
from peers import ORIGIN, MavPeer, at, delivered, station, until
from runs import PAPER_MISSION, mission_with_faults, occupy_run, tlog_messages

from gcs_occupy.clock import LockstepClock, MissionClock
from gcs_occupy.link import transport as link_transport
from gcs_occupy.link.quality import DEGRADED_LOSS, LinkQuality
from gcs_occupy.link.station import LINK_LOST_S, GroundStation
from gcs_occupy.mission import load_mission
from gcs_occupy.record import RunRecorder
from gcs_occupy.service import Engagement, RunOptions
from sim_link.faults import make_fault
from sim_link.fleet import run_fleet
from sim_link.testing import free_udp_ports
from sim_link.transport import TcpLink, UdpLink

LOSSY_FAULTS = [fault for sysid in (1, 2, 3) for fault in (
    {"kind": "packet_loss", "sysid": sysid, "percent": 20.0},
    {"kind": "latency", "sysid": sysid, "latency_ms": 150.0},
)]


def kinds(log: list[dict[str, Any]], kind: str) -> list[dict[str, Any]]:
    return [e for e in log if e["event"] == kind]


async def fly(gcs: GroundStation, clock: LockstepClock, peer: MavPeer, t0: float, t1: float,
              *, rate_hz: float = 40.0, heartbeats: bool = False) -> None:
    """Telemetry from ``t0`` to ``t1`` (mission s), the clock moved 0.1 s at a time."""
    per_step = round(rate_hz * 0.1)
    t = t0
    while t < t1 - 1e-9:
        before = peer.sent
        if heartbeats:
            peer.heartbeat()
        for _ in range(per_step):
            peer.position(t)
        await delivered(gcs, peer.sent - before)
        t = round(t + 0.1, 6)
        await at(clock, t)


async def discovered(gcs: GroundStation, peer: MavPeer) -> None:
    peer.heartbeat()
    assert await until(lambda: peer.sysid in gcs.vehicles)


# -- link loss from all traffic -------------------------------------------------------------
async def test_a_vehicle_whose_heartbeats_are_dropped_but_telemetry_arrives_is_never_lost(
) -> None:
    log: list[dict[str, Any]] = []
    clock = LockstepClock()
    async with station(clock, on_event=log.append) as (gcs, ports):
        peer = await MavPeer.open(ports[0])
        await discovered(gcs, peer)
        await fly(gcs, clock, peer, 0.0, 4 * LINK_LOST_S, rate_hz=10.0)
        snap = gcs.snapshots()[1]
        assert snap.heartbeat_age_s > 3 * LINK_LOST_S  # no heartbeat since the first
        assert snap.link_ok and snap.link_quality == "ok" and snap.link_age_s <= 0.1 + 1e-9
        assert snap.fix_age_s <= 0.1 + 1e-9
        assert not kinds(log, "link_lost")
        # Silence (of everything) is a loss, after LINK_LOST_S ...
        t = 4 * LINK_LOST_S
        while t < 5.5 * LINK_LOST_S:
            t = round(t + 0.25, 6)
            await at(clock, t)
        lost = kinds(log, "link_lost")
        assert len(lost) == 1 and LINK_LOST_S < lost[0]["silent_s"] <= LINK_LOST_S + 0.5
        snap = gcs.snapshots()[1]
        assert not snap.link_ok and snap.link_quality == "lost"
        assert snap.fix_age_s > LINK_LOST_S
        # ... and any frame, not only a heartbeat, brings the vehicle back.
        await fly(gcs, clock, peer, t, t + 0.2, rate_hz=10.0)
        assert kinds(log, "link_regained") and gcs.snapshots()[1].link_ok
        peer.close()


async def test_twenty_percent_loss_is_degraded_not_lost_and_recovers() -> None:
    log: list[dict[str, Any]] = []
    clock = LockstepClock()
    async with station(clock, on_event=log.append) as (gcs, ports):
        peer = await MavPeer.open(ports[0], seed=3)
        await discovered(gcs, peer)
        peer.loss = 0.2  # frames packed (numbered) and lost on the way, as by a radio
        await fly(gcs, clock, peer, 0.0, 10.0)
        snap = gcs.snapshots()[1]
        assert snap.link_ok and snap.link_quality == "degraded"
        assert snap.loss_pct is not None and 12.0 <= snap.loss_pct <= 28.0
        assert len(kinds(log, "link_degraded")) == 1 and not kinds(log, "link_lost")
        peer.loss = 0.0
        await fly(gcs, clock, peer, 10.0, 20.0)
        snap = gcs.snapshots()[1]
        assert snap.link_quality == "ok" and snap.loss_pct == 0.0
        assert len(kinds(log, "link_recovered")) == 1 and not kinds(log, "link_lost")
        peer.close()


async def test_lockstep_streams_a_setpoint_not_renewed_and_never_doubles_a_renewed_one(
) -> None:
    """The setpoint stream under a lockstep clock (a clock callback there, no task): a
    setpoint the planner stops renewing is re-sent once overdue (1.05 periods), which a
    clock moved a period at a time finds every other period; one renewed every period is
    sent once a period."""
    clock = LockstepClock()
    async with station(clock, setpoint_rate_hz=10.0) as (gcs, ports):
        peer = await MavPeer.open(ports[0])
        await discovered(gcs, peer)
        vehicle = gcs.vehicles[1]

        def setpoints_heard() -> list[float]:
            return [m.time_boot_ms / 1000.0 for m in peer.received
                    if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT"]

        async def step(t: float) -> float:  # telemetry keeps the link up
            peer.position(t)
            await delivered(gcs, 1)
            t = round(t + 0.1, 6)
            await at(clock, t)
            return t

        t = 0.0
        for _ in range(40):  # renewed each period (as a lockstepped run does)
            vehicle.set_setpoint(_Setpoint())
            assert await until(lambda t=t: setpoints_heard()[-1:] == [t])  # type: ignore[misc]
            t = await step(t)
        renewed = setpoints_heard()
        assert renewed == [round(0.1 * k, 6) for k in range(40)]
        for _ in range(20):  # not renewed: the stream re-sends it
            t = await step(t)
        assert await until(lambda: len(setpoints_heard()) == len(renewed) + 10)
        streamed = setpoints_heard()[len(renewed) - 1:]
        gaps = [round(b - a, 6) for a, b in itertools.pairwise(streamed)]
        assert gaps == [0.2] * 10
        peer.close()


class _Setpoint:
    course_rad, speed_mps, alt_m, lead_xy_m = 0.5, 20.0, 1000.0, (100.0, 200.0)


def test_loss_counts_gaps_not_reordering_nor_duplicates() -> None:
    q = LinkQuality()
    # 300 frames, every pair swapped (jitter), every tenth repeated, numbers wrapping at 255.
    order = [s for k in range(0, 300, 2) for s in (k + 1, k)]
    seqs = [s for k, s in enumerate(order) for _ in range(2 if k % 10 == 0 else 1)]
    for k, seq in enumerate(seqs):
        q.note(seq & 0xFF, 0.01 * k)
    assert q.loss(0.01 * len(seqs)) == 0.0 and q.update(0.01 * len(seqs)) is None
    # Every fourth frame lost: 25 %.
    q.reset()
    kept = [s for s in range(400) if s % 4]
    for k, seq in enumerate(kept):
        q.note(seq & 0xFF, 0.01 * k)
    loss = q.loss(0.01 * len(kept))
    assert loss is not None and abs(loss - 0.25) < 0.01 and loss > DEGRADED_LOSS
    assert q.update(0.01 * len(kept)) is True and q.degraded


# -- GPS health and the age of a fix ---------------------------------------------------------
async def test_gps_ok_follows_sys_status_and_the_fix_type() -> None:
    log: list[dict[str, Any]] = []
    clock = LockstepClock()
    async with station(clock, on_event=log.append) as (gcs, ports):
        peer = await MavPeer.open(ports[0])
        await discovered(gcs, peer)

        async def say(*frames: str, **kw: Any) -> bool:
            before = peer.sent
            for frame in frames:
                getattr(peer, frame)(**kw)
            await delivered(gcs, peer.sent - before)
            return gcs.snapshots()[1].gps_ok

        assert await say("sys_status", gps_healthy=True)
        assert await say("gps_raw", fix_type=3)
        assert not await say("gps_raw", fix_type=2)  # a 2D fix holds no altitude
        assert gcs.snapshots()[1].fix_type == 2
        assert await say("gps_raw", fix_type=6)  # RTK
        assert not await say("sys_status", gps_healthy=False)
        assert await say("sys_status", gps_healthy=True)
        health = [(e["healthy"], e["fix_type"]) for e in kinds(log, "gps_health")]
        assert health == [(False, 2), (True, 6), (False, 6), (True, 6)]
        peer.close()


@pytest.mark.peer
@pytest.mark.slow
async def test_the_mavsdk_backend_reports_real_gps_health_and_mode() -> None:
    from gcs_occupy.link.mavsdk_backend import MavsdkStation

    mission = load_mission(PAPER_MISSION)
    ports = free_udp_ports(3)
    async with run_fleet(mission, ports=ports, speedup=1.0,
                         faults=[make_fault("gps_fault", sysid=2)]):
        gcs = MavsdkStation(mission.origin, MissionClock(1.0), tlog=lambda frame: None)
        try:
            for port in ports:
                await gcs.add_link(f"udpin:127.0.0.1:{port}")
            await gcs.start()
            assert await gcs.wait_for_vehicles(3, timeout_s=20.0) == [1, 2, 3]

            def settled() -> bool:
                snaps = gcs.snapshots()
                return (snaps[1].gps_ok and not snaps[2].gps_ok
                        and snaps[1].fix_type == 3 and snaps[2].fix_type == 1)

            assert await until(settled, timeout_s=15.0), gcs.snapshots()
            snaps = gcs.snapshots()
            assert all(v.mode not in ("UNKNOWN", "") for v in snaps.values()), snaps
            assert snaps[1].link_quality == "ok" and snaps[1].fix_age_s < 2.0
            assert snaps[1].loss_pct == 0.0  # the tlog relay sees every frame's number
        finally:
            await gcs.close()


# -- free running: cycles on fresh telemetry --------------------------------------------------
async def test_a_fix_wakes_whoever_waits_for_fresh_telemetry() -> None:
    async with station(MissionClock(1.0)) as (gcs, ports):
        peer = await MavPeer.open(ports[0])
        await discovered(gcs, peer)
        assert gcs.fix_arrival() == {}
        waiter = gcs.next_fix()
        assert gcs.next_fix() is waiter
        peer.heartbeat()  # not a fix
        await delivered(gcs, 1)
        assert not waiter.done()
        peer.position(0.5)
        await asyncio.wait_for(waiter, 5.0)
        arrived = gcs.fix_arrival()
        assert list(arrived) == [1] and arrived[1] <= gcs.clock.now()
        assert gcs.next_fix() is not waiter  # a new one for the next fix
        peer.close()


class _Telemetry:
    """What Engagement.until_fresh reads of a backend: fix arrival times and a waiter."""

    def __init__(self, sysids: list[int]) -> None:
        self.arrival = dict.fromkeys(sysids, 0.0)
        self.waiter: asyncio.Future[None] | None = None

    def fix_arrival(self) -> dict[int, float]:
        return dict(self.arrival)

    def next_fix(self) -> asyncio.Future[None]:
        if self.waiter is None or self.waiter.done():
            self.waiter = asyncio.get_running_loop().create_future()
        return self.waiter

    def fix(self, sysid: int, t_s: float) -> None:
        self.arrival[sysid] = t_s
        if self.waiter is not None and not self.waiter.done():
            self.waiter.set_result(None)


async def test_a_free_running_cycle_starts_when_every_live_vehicle_has_a_new_fix(
        tmp_path: Path) -> None:
    mission = load_mission(PAPER_MISSION)
    sysids = [u.sysid for u in mission.uavs]
    clock = MissionClock(50.0)  # a period of 0.1 mission s is 2 ms of wall time
    run = Engagement(mission, RunOptions(str(PAPER_MISSION)), RunRecorder(tmp_path), clock)
    telemetry = _Telemetry(sysids)
    run.backend, run._fix_arrival = telemetry, telemetry.fix_arrival
    loop = asyncio.get_running_loop()

    def plan_read_them() -> None:  # what plan() records
        run._fix_t_planned = telemetry.fix_arrival()

    # Every vehicle's next fix comes before the cycle is due: it starts on them, not later.
    plan_read_them()
    next_t = clock.now() + 0.1
    for sysid in sysids:
        loop.call_soon(telemetry.fix, sysid, clock.now())
    assert await run.until_fresh(next_t, 0.1, 0.5)
    # ... but never earlier than its window opens (no double-rate cycles on fast telemetry).
    plan_read_them()
    next_t = clock.now() + 0.2
    for sysid in sysids:
        telemetry.fix(sysid, clock.now() + 1e-6)
    assert await run.until_fresh(next_t, 0.05, 0.5)
    assert clock.now() >= next_t - 0.05
    # One vehicle silent: the cycle waits for it until the deadline ...
    plan_read_them()
    next_t = clock.now() + 0.1
    for sysid in sysids[1:]:
        loop.call_soon(telemetry.fix, sysid, clock.now())
    assert not await run.until_fresh(next_t, 0.1, 0.1)
    assert clock.now() >= next_t + 0.1
    # ... unless it is lost for good: the others' fixes are enough.
    run._lost.add(sysids[0])
    plan_read_them()
    for sysid in sysids[1:]:
        loop.call_soon(telemetry.fix, sysid, clock.now() + 1e-6)
    assert await run.until_fresh(clock.now() + 0.1, 0.1, 0.5)
    run.recorder.finish({}, "")


# -- latency ---------------------------------------------------------------------------------
async def test_latency_is_half_the_timesync_round_trip_on_our_clock() -> None:
    clock = LockstepClock()
    async with station(clock) as (gcs, ports):
        peer = await MavPeer.open(ports[0])
        await discovered(gcs, peer)
        assert gcs.snapshots()[1].latency_s is None
        await fly(gcs, clock, peer, 0.0, 2.0, rate_hz=10.0, heartbeats=True)
        assert await until(lambda: any(m.get_type() == "TIMESYNC" for m in peer.received))
        probe = next(m for m in peer.received if m.get_type() == "TIMESYNC")
        assert probe.tc1 == 0
        await at(clock, 2.4)  # the answer takes 0.4 s of mission time to come back
        peer.send(peer.mav.timesync_encode(123456789, probe.ts1))
        await delivered(gcs, 1)
        assert gcs.snapshots()[1].latency_s == pytest.approx(0.2)
        peer.position(2.4)  # a fix just arrived is as old as the way it came
        await delivered(gcs, 1)
        assert gcs.snapshots()[1].fix_age_s == pytest.approx(0.2)
        # An answer to a probe we never sent is no measurement.
        peer.send(peer.mav.timesync_encode(1, probe.ts1 + 7))
        await delivered(gcs, 1)
        assert gcs.snapshots()[1].latency_s == pytest.approx(0.2)
        peer.close()


# -- bounds ----------------------------------------------------------------------------------
async def test_peers_and_their_parsers_are_capped_and_idle_ones_freed() -> None:
    cap = link_transport.MAX_PEERS
    async with station() as (gcs, ports):
        vehicle = await MavPeer.open(ports[0])
        await discovered(gcs, vehicle)
        link = gcs.transports[0]
        crowd = [await MavPeer.open(ports[0], sysid=200 + k % 50) for k in range(cap + 36)]
        sent = 0
        for k, p in enumerate(crowd):
            p.send(p.mav.heartbeat_encode(6, 8, 0, 0, 4))  # a GCS: never a vehicle
            sent += 1
            if k % 16 == 0:  # the vehicle keeps talking meanwhile
                vehicle.position(0.0)
                sent += 1
        await delivered(gcs, sent)
        assert len(link.peers) == cap + 1  # the crowd's newest, and the pinned vehicle
        assert link.counters["peers_evicted"] == 36
        assert len(gcs._parsers) <= cap + 1
        assert vehicle.address in link.peers and (id(link), vehicle.address) in gcs._parsers
        link.expire_idle(idle_s=0.0)
        assert list(link.peers) == [vehicle.address] and len(gcs._parsers) == 1
        counts = gcs.trust_counters()
        assert counts["peers_evicted"] == 36 and counts["peers_expired"] == cap
        vehicle.position(1.0)  # still heard, still bound, with a parser of its own again
        await delivered(gcs, 1)
        assert gcs.vehicles[1].peer == vehicle.address and len(gcs._parsers) == 1
        for p in (vehicle, *crowd):
            p.close()


async def test_tcp_writes_to_a_peer_that_stops_reading_are_capped_and_counted() -> None:
    accepted: list[asyncio.StreamWriter] = []

    async def never_reads(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        accepted.append(writer)

    server = await asyncio.start_server(never_reads, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    gcs = GroundStation(ORIGIN, LockstepClock())
    try:
        link = await gcs.add_link(f"tcp:127.0.0.1:{port}")
        assert await until(lambda: bool(accepted))
        chunk = b"\xfd" * 60_000
        for _ in range(400):  # 24 MB: far beyond the kernel's buffers and our cap
            link.send(chunk)
        assert link.counters["tx_dropped_full"] > 0
        writer = link._writer  # type: ignore[attr-defined]
        assert writer is not None
        assert writer.transport.get_write_buffer_size() <= link_transport.MAX_WRITE_BUFFER + len(
            chunk)
    finally:
        await gcs.close()
        for w in accepted:
            w.close()
        server.close()
        await server.wait_closed()


async def test_the_fleets_links_cap_udp_peers_and_tcp_clients() -> None:
    udp = UdpLink([0], [1], "127.0.0.1", 9, lambda k, msg: None, None)
    await udp.start()
    assert udp.sock is not None
    port = udp.sock.getsockname()[1]
    senders = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(12)]
    try:
        for s in senders:
            s.sendto(b"\xfe\x00", ("127.0.0.1", port))
        assert await until(lambda: len(udp.peers) + udp.counters["rx_peers_refused"] == 13)
        assert len(udp.peers) == UdpLink.MAX_PEERS  # its destination and 7 ground stations
        assert udp.counters["rx_peers_refused"] == 12 - (UdpLink.MAX_PEERS - 1)
    finally:
        for s in senders:
            s.close()
        await udp.close()
    tcp = TcpLink([0], [1], "127.0.0.1", 0, lambda k, msg: None, None)
    await tcp.start()
    clients = []
    try:
        for _ in range(TcpLink.MAX_CLIENTS + 3):
            clients.append(await asyncio.open_connection("127.0.0.1", tcp.port))
        assert await until(lambda: tcp.counters["tcp_clients_refused"] == 3)
        assert len(tcp.clients) == TcpLink.MAX_CLIENTS
    finally:
        for _, w in clients:
            w.close()
        await tcp.close()


# -- the degraded-link mission ----------------------------------------------------------------
@pytest.mark.slow
def test_the_paper_mission_through_twenty_percent_loss_and_150_ms_latency(tmp_path: Path
                                                                          ) -> None:
    """Lockstepped against the bundled fleet with 20 % loss and 150 ms latency on every link,
    both ways (the grants and marks of the control plane pass untouched): the faults are in
    force, yet no vehicle is ever declared lost, and the mission succeeds: the target is
    destroyed with no loss (the ground station flies each fix and the track on to when the
    fleet flies its plan, gcs_occupy.latency; without that the target escaped)."""
    mission = mission_with_faults(tmp_path / "paper_lossy.toml", LOSSY_FAULTS, PAPER_MISSION)
    run = occupy_run(mission, tmp_path / "run", "--duration", "300", speedup="max",
                     timeout_s=180.0)
    assert not run.timed_out, run.describe()
    assert "Traceback" not in run.stderr, run.describe()
    assert run.report is not None, run.describe()
    # The loss was in force: of the positions asked for at 10 Hz, about 80 % arrived.
    fixes = tlog_messages(run.folder / "flight.tlog", ["GLOBAL_POSITION_INT"])
    for sysid in (1, 2, 3):
        share = sum(m.get_srcSystem() == sysid for m in fixes) / (
            10.0 * run.report["mission_time_s"])
        assert 0.7 < share < 0.9, (sysid, share)
    assert not [e for e in run.events if e.get("event") == "link_lost"], run.describe()
    # ... and shown as degraded (the fleet numbers frames before its radio loses them).
    degraded = {e["sysid"] for e in run.events if e.get("event") == "link_degraded"}
    assert degraded == {1, 2, 3}, run.describe()
    assert run.report["losses"] == [] and run.report["link_drops"] == [], run.describe()
    # Every cycle saw all three vehicles live.
    live = [sorted(c["vehicles"]) for c in run.cycles]
    assert live and all(v == ["1", "2", "3"] for v in live), run.describe()
    assert run.report["outcome"] == "target_destroyed", run.describe()
    assert any(r["hit"] for r in run.report["releases"]), run.describe()
    assert run.report["referee"]["kill_t_s"] is not None, run.describe()
