"""Lockstep: the bundled fleet advances mission time only as far as the ground station grants.

The grant and the step mark are NAMED_VALUE_INT (gcs_occupy.protocol): here a plain pymavlink
ground station drives an in-process fleet, a SIGKILLed ``occupy run`` leaves its fleet
paused until it exits by itself, and the paper mission flown twice, once with one busy-loop
process per core, gives the same outcome, releases and losses.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

import pytest
from runs import PAPER_MISSION, REPO, Run, occupy_run

from gcs_occupy.link.convert import referee_message
from gcs_occupy.protocol import DONE_NAME, GRANT_NAME, REFEREE_COMPID, Judgement
from sim_link.fleet import FleetRunner, run_fleet
from sim_link.testing import AsyncGcs, busy_load, free_udp_ports, kill_group

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil


def _marks(msgs: list[Any]) -> list[int]:
    return [m.time_boot_ms for m in msgs if m.get_type() == "NAMED_VALUE_INT"
            and m.get_srcComponent() == REFEREE_COMPID and m.name == DONE_NAME]


def grant(gcs: AsyncGcs, until_ms: int, seq: int = 1) -> None:
    gcs.mav.named_value_int_send(until_ms, GRANT_NAME.encode(), seq)


async def wait_mark(gcs: AsyncGcs, at_least_ms: int, timeout_s: float = 10.0) -> Any:
    return await gcs.wait("NAMED_VALUE_INT", lambda m: m.get_srcComponent() == REFEREE_COMPID
                          and m.name == DONE_NAME and m.time_boot_ms >= at_least_ms, timeout_s)


@pytest.fixture
async def lockstepped() -> AsyncIterator[tuple[FleetRunner, AsyncGcs]]:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, lockstep=True, idle_exit_s=60.0) as fleet:
        gcs = AsyncGcs(fleet.endpoints[0].pymavlink)
        try:
            yield fleet, gcs
        finally:
            gcs.close()


async def test_a_lockstepped_fleet_waits_for_grants_and_marks_each_step(
        lockstepped: tuple[FleetRunner, AsyncGcs]) -> None:
    fleet, gcs = lockstepped
    # Paused at 0 with nothing granted: it only repeats its mark (every 0.5 s of wall time).
    first = await wait_mark(gcs, 0)
    assert first is not None and first.time_boot_ms == 0
    await gcs.collect(1.2)
    assert fleet.world.t_s == 0.0
    assert set(_marks(gcs.received)) == {0} and len(_marks(gcs.received)) >= 2
    # A grant moves it exactly that far, whatever the wall clock does meanwhile.
    gcs.clear()
    grant(gcs, 1000)
    mark = await wait_mark(gcs, 1000)
    assert mark is not None and mark.time_boot_ms == 1000 and mark.value == 1
    await gcs.collect(0.3)
    assert abs(fleet.world.t_s - 1.0) < 1e-9
    # everything the step produced came before its mark, on the same link
    msgs = gcs.received
    at = next(i for i, m in enumerate(msgs) if m is mark)
    boots = [m.time_boot_ms for m in msgs[:at] if m.get_type() == "GLOBAL_POSITION_INT"]
    assert boots and max(boots) <= 1000
    assert not [m for m in msgs[at:] if m.get_type() == "GLOBAL_POSITION_INT"]
    # grants are absolute: a repeated or older one does nothing
    grant(gcs, 1000, 2)
    grant(gcs, 500, 3)
    await gcs.collect(0.6)
    assert abs(fleet.world.t_s - 1.0) < 1e-9 and fleet.grants == 1


async def test_only_the_ground_station_system_grants(
        lockstepped: tuple[FleetRunner, AsyncGcs]) -> None:
    fleet, gcs = lockstepped
    port = int(fleet.endpoints[1].pymavlink.rsplit(":", 1)[1])
    stranger = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=42,
                                          source_component=190)
    try:
        deadline = time.monotonic() + 10.0
        while stranger.recv_match(blocking=False) is None and time.monotonic() < deadline:
            await asyncio.sleep(0.01)  # learn the vehicle's address from its mark
        stranger.mav.named_value_int_send(5000, GRANT_NAME.encode(), 1)
        stranger.mav.named_value_int_send(5000, b"SOMETHING", 1)  # not a grant
        await gcs.collect(1.0)
        assert fleet.world.t_s == 0.0
        assert fleet.counters["grant_ignored"] == 2
    finally:
        stranger.close()


async def test_without_lockstep_the_fleet_runs_free_and_ignores_grants() -> None:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=20.0) as fleet:
        gcs = AsyncGcs(fleet.endpoints[0].pymavlink)
        try:
            gcs.heartbeat()
            await gcs.collect(0.3)
            grant(gcs, 100)
            await gcs.collect(1.0)
            assert fleet.world.t_s > 1.0  # it did not stop at the grant
            assert fleet.grants == 0
        finally:
            gcs.close()


async def test_judgements_travel_as_structured_messages(
        lockstepped: tuple[FleetRunner, AsyncGcs]) -> None:
    fleet, gcs = lockstepped
    gcs.clear()
    fleet.world.release(0)  # UAV 1, 50 km from the target: a miss, out of range
    fleet.flush()
    msg = await gcs.wait("NAMED_VALUE_INT", lambda m: m.get_srcComponent() == REFEREE_COMPID
                         and m.name != DONE_NAME, 5.0)
    assert msg is not None
    ref = referee_message(msg)
    assert ref is not None and ref.judgement is Judgement.RELEASE_OUT_OF_RANGE
    assert ref.sysid == 1 and ref.value > 40_000 and ref.t_s == 0.0
    # and the STATUSTEXT for people still says it
    text = await gcs.wait("STATUSTEXT", lambda m: "out of range" in m.text, 5.0)
    assert text is not None and text.get_srcSystem() == 1


async def test_a_fleet_with_no_grants_exits_by_itself() -> None:
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, lockstep=True, idle_exit_s=1.0) as fleet:
        await asyncio.wait_for(fleet.wait(), 15.0)
        assert fleet.idle_exit and fleet.world.t_s == 0.0


def _gcs_ports(events: Path) -> list[int]:
    ports = []
    for line in events.read_text().splitlines():
        e = json.loads(line)
        if e.get("event") == "vehicle_discovered":
            ports.append(int(e["link"].rsplit(":", 1)[1]))
    return ports


@pytest.mark.slow
def test_a_sigkilled_ground_station_leaves_its_fleet_paused_then_it_exits(tmp_path: Path
                                                                          ) -> None:
    out = tmp_path / "run"
    args = [sys.executable, "-m", "gcs_occupy", "run", str(PAPER_MISSION), "--headless",
            "--speedup", "max", "--fleet-idle-exit", "4", "--out", str(out)]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            cwd=str(REPO), start_new_session=True)
    fleet_pid = None
    try:
        cycles = out / "cycles.jsonl"
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and proc.poll() is None:
            lines = cycles.read_text().splitlines() if cycles.exists() else []
            if len(lines) > 100:
                break
            time.sleep(0.1)
        assert proc.poll() is None, "the run ended before it was killed"
        children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()
        fleet_pid = next(int(c) for c in children
                         if b"sim_link" in Path(f"/proc/{c}/cmdline").read_bytes())
        ports = _gcs_ports(out / "events.jsonl")
        proc.send_signal(signal.SIGKILL)  # the ground station alone, not its group
        proc.wait(10)
        # The fleet keeps sending its mark to the ground station's (now free) ports: listen
        # on one, and see the same mission time repeated: paused, not running ahead.
        listener = mavutil.mavlink_connection(f"udpin:127.0.0.1:{ports[0]}")
        try:
            marks: list[int] = []
            deadline = time.monotonic() + 2.5
            while time.monotonic() < deadline:
                m = listener.recv_match(type="NAMED_VALUE_INT", blocking=True, timeout=0.5)
                if m is not None and m.name == DONE_NAME:
                    marks.append(m.time_boot_ms)
        finally:
            listener.close()
        assert len(marks) >= 2 and len(set(marks)) == 1, marks
        assert marks[0] > 0
        # ... and it exits by itself after the idle time (4 s here)
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and Path(f"/proc/{fleet_pid}").exists():
            status = Path(f"/proc/{fleet_pid}/status").read_text()
            if "State:\tZ" in status:
                break
            time.sleep(0.2)
        else:
            pytest.fail("the paused fleet did not exit by itself")
    finally:
        kill_group(proc)


def _verdict(report: dict[str, Any]) -> tuple[Any, ...]:
    return (report["outcome"], [(r["sysid"], r["hit"]) for r in report["releases"]],
            [(x["sysid"], x["cause"]) for x in report["losses"]])


@pytest.mark.slow
def test_same_mission_and_seed_same_result_on_a_loaded_machine(
        tmp_path: Path, paper_lockstep_run: Run) -> None:
    quiet = paper_lockstep_run  # the session's run of the paper mission (conftest)
    with busy_load() as load:
        assert load and all(p.poll() is None for p in load)
        loaded = occupy_run(PAPER_MISSION, tmp_path / "loaded", "--duration", "300",
                            speedup="max", timeout_s=300.0)
        assert all(p.poll() is None for p in load), "the load ended before the run"
    for run in (quiet, loaded):
        assert run.report is not None and run.returncode == 0, run.describe()
    a, b = quiet.report, loaded.report
    assert a is not None and b is not None
    assert a["outcome"] == "target_destroyed"
    assert _verdict(a) == _verdict(b)
    for ra, rb in zip(a["releases"], b["releases"], strict=True):
        assert abs(ra["t_s"] - rb["t_s"]) <= 0.1, (ra, rb)
    for la, lb in zip(a["losses"], b["losses"], strict=True):
        assert abs(la["t_s"] - lb["t_s"]) <= 0.1, (la, lb)
    assert a["min_separation_m"] == b["min_separation_m"]
    assert a["cycles"] == b["cycles"]
