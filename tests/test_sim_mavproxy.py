"""MAVProxy 1.8.x, unmodified, drives an ArduPilot-flavour vehicle through its stdin."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import math
import os
import re
import signal
import sys
import time
from collections.abc import AsyncIterator
from pathlib import Path

import pytest

from sim_link.fleet import FleetRunner, run_fleet
from sim_link.testing import PAPER_MISSION, free_udp_ports, group_pids

pytestmark = [pytest.mark.peer, pytest.mark.slow]
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


class MavProxy:
    def __init__(self, proc: asyncio.subprocess.Process) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self.reader = asyncio.create_task(self._read())

    async def _read(self) -> None:
        assert self.proc.stdout is not None
        while True:
            raw = await self.proc.stdout.readline()
            if not raw:
                return
            self.lines.append(raw.decode(errors="replace").rstrip())

    async def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write((command + "\n").encode())
        await self.proc.stdin.drain()

    async def expect(self, pattern: str, timeout_s: float = 10.0, since: int = 0) -> str:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for line in self.lines[since:]:
                if rx.search(line):
                    return line
            await asyncio.sleep(0.05)
        tail = "\n".join(self.lines[-30:])
        raise AssertionError(f"MAVProxy never printed /{pattern}/; last lines:\n{tail}")

    async def close(self) -> None:
        """``exit``, then the whole process group (its own session): SIGTERM, SIGKILL
        (MAVProxy 1.8 fed by a pipe finishes on neither ``exit`` nor SIGTERM promptly)."""
        pgid = self.proc.pid
        if self.proc.returncode is None:
            with contextlib.suppress(Exception):
                await self.send("exit")
            for sig, wait_s in ((None, 0.5), (signal.SIGTERM, 0.5), (signal.SIGKILL, 5.0)):
                if sig is not None:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(pgid, sig)
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(self.proc.wait(), wait_s)
                if self.proc.returncode is not None:
                    break
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pgid, signal.SIGKILL)  # anything it left in its group
        self.reader.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self.reader
        assert not group_pids(pgid), "MAVProxy left processes behind"


@pytest.fixture
async def fleet_and_mavproxy(tmp_path: Path) -> AsyncIterator[tuple[FleetRunner, MavProxy]]:
    """An ArduPlane-flavour fleet at 10x and MAVProxy as a new user starts it: its own
    heartbeat rate (1 Hz of wall time: 10 s of the fleet's mission time between beats)."""
    ports = free_udp_ports(3)
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=10.0, flavour="ardupilot") as fleet:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{ports[0]}", "--no-state",
            "--source-system=255", stdin=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.STDOUT, cwd=str(tmp_path),
            start_new_session=True,
        )
        mp = MavProxy(proc)
        try:
            yield fleet, mp
        finally:
            await mp.close()


async def test_mavproxy_guided_holds_at_10x_and_reaches_the_point(
        fleet_and_mavproxy: tuple[FleetRunner, MavProxy]) -> None:
    fleet, mp = fleet_and_mavproxy
    w, plane = fleet.world, fleet.world.autopilots[0]
    await mp.expect(r"online system 1", 15)
    await mp.expect(r"Mode LOITER|LOITER>", 10)
    n = len(mp.lines)
    await mp.send("mode GUIDED")
    await mp.expect(r"DO_SET_MODE: ACCEPTED", 10, n)
    assert await fleet.run_until(lambda: plane.mode_name() == "GUIDED", 5)
    n = len(mp.lines)
    await mp.send("arm throttle")
    await mp.expect(r"COMPONENT_ARM_DISARM: ACCEPTED", 10, n)
    assert plane.armed
    # 10 km straight ahead, 1200 m above home: about 20 s of flight at 450 m/s.
    s = w.state
    heading = float(s.theta_rad[0])
    x, y = float(s.x_m[0]) + 10_000.0 * math.cos(heading), float(s.y_m[0]) + 10_000.0 * math.sin(
        heading)
    lat, lon, _ = w.to_geodetic(x, y, 0.0)
    n = len(mp.lines)
    await mp.send(f"guided {lat:.7f} {lon:.7f} 1200")
    await mp.expect(r"DO_REPOSITION: ACCEPTED", 10, n)
    assert s.cmd_x_m[0] == pytest.approx(x, abs=20.0) and s.cmd_y_m[0] == pytest.approx(y, abs=20.0)
    assert s.cmd_alt_m[0] == pytest.approx(1200.0, abs=1.0)
    assert math.hypot(x - s.x_m[0], y - s.y_m[0]) > 9_000.0
    t0 = w.t_s
    modes: set[str] = set()
    beats: list[float] = []

    def thirty_seconds() -> bool:
        modes.add(plane.mode_name() + ("" if plane.armed else " disarmed"))
        beat = plane.gcs_heartbeat_s.get(255)
        if beat is not None and (not beats or beat != beats[-1]):
            beats.append(beat)
        return w.t_s >= t0 + 30.0
    assert await fleet.run_until(thirty_seconds, 30.0 / fleet.speedup + 10.0, poll_s=0.005)
    assert modes == {"GUIDED"}  # held and armed the whole time
    assert s.arrived[0] and math.hypot(x - s.x_m[0], y - s.y_m[0]) < 1.2 * s.turn_radius_m(0)
    # The case that used to trip an RTL: MAVProxy's beats are far apart in mission time.
    assert max(b - a for a, b in itertools.pairwise(beats)) > 5.0  # FS_LONG_TIMEOUT
    assert not [e for e in w.events if e["event"] == "gcs_failsafe"]
    # Parameters: MAVProxy fetched them and can show and set them.
    await mp.expect(r"Received \d+ parameters", 30)
    n = len(mp.lines)
    await mp.send("param show FS_GCS_ENABL")
    await mp.expect(r"FS_GCS_ENABL\s+0(\.0)?\b", 10, n)  # off, as ArduPlane ships it
    n = len(mp.lines)
    await mp.send("param show SYSID_THISMAV")
    line = await mp.expect(r"SYSID_THISMAV\s+1(\.0)?\b", 10, n)
    assert "SYSID_THISMAV" in line
    n = len(mp.lines)
    await mp.send("param set WP_LOITER_RAD 250")
    assert await fleet.run_until(lambda: plane.params.get("WP_LOITER_RAD") == 250.0, 10)
