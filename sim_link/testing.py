"""Helpers for tests that fly against the fleet (ours and the ground station's).

- :func:`free_udp_ports` / :func:`free_tcp_ports`: ports free right now on 127.0.0.1.
- :func:`mission_variant`: the paper's mission (or another file) with fields changed.
- :class:`AsyncGcs`: a plain pymavlink ground station (sysid 255, component 190) usable
  from the same event loop as an in-process fleet (never blocks the loop).
- :func:`fleet_process`: the fleet as a subprocess (``python -m sim_link``) in its own
  session, parsed endpoints; its whole process group is stopped (SIGTERM, then SIGKILL) on
  exit, also when the test fails.
- :func:`kill_group` / :func:`group_pids`: stop every process of a session a test started;
  list the live ones (from ``/proc``), so a test can prove none is left.
- :func:`busy_load`: one busy-loop process per core (or ``procs``) while the block runs.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import copy
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gcs_occupy.mission import Mission, parse_mission
from gcs_occupy.ports import free_tcp_ports, free_udp_ports

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

REPO = Path(__file__).resolve().parent.parent
PAPER_MISSION = REPO / "missions" / "paper_6_3.toml"


def mission_document(path: str | Path = PAPER_MISSION) -> dict[str, Any]:
    with open(path, "rb") as fh:
        return tomllib.load(fh)


def mission_variant(
    path: str | Path = PAPER_MISSION,
    edit: Callable[[dict[str, Any]], None] | None = None,
    *,
    uavs: Sequence[dict[str, Any]] | None = None,
    **tables: dict[str, Any],
) -> Mission:
    """A mission with tables updated: ``mission_variant(sim={"seed": 3}, enemy={...})``.

    ``uavs``: per-UAV updates (the list may be shorter than the fleet to keep only the
    first UAVs: the fleet is cut to its length, and the leader role kept valid).
    """
    doc = copy.deepcopy(mission_document(path))
    for name, changes in tables.items():
        doc.setdefault(name, {}).update(changes)
    if uavs is not None:
        kept = doc["uav"][: len(uavs)]
        for u, changes in zip(kept, uavs, strict=True):
            u.update(changes)
        if not any(u.get("role") == "leader" for u in kept):
            kept[0]["role"] = "leader"
        doc["uav"] = kept
    if edit is not None:
        edit(doc)
    return parse_mission(doc, f"{path} (variant)")


class AsyncGcs:
    """A pymavlink ground station polled from asyncio (``recv_match(blocking=False)``)."""

    def __init__(self, url: str, *, sysid: int = 255, compid: int = 190,
                 key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid,
                                               autoreconnect=False)
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        self.mav = self.conn.mav
        self.received: list[Any] = []
        self.inbox: collections.deque[Any] = collections.deque(maxlen=50000)
        self.target_system = 1
        self._hb_task: asyncio.Task[None] | None = None

    def close(self) -> None:
        self.stop_heartbeats()
        with contextlib.suppress(Exception):
            self.conn.close()

    def heartbeat(self) -> None:
        self.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                0, 0, 0)

    def start_heartbeats(self, rate_hz: float = 5.0) -> None:
        async def beat() -> None:
            while True:
                self.heartbeat()
                await asyncio.sleep(1.0 / rate_hz)
        self.stop_heartbeats()
        self._hb_task = asyncio.get_running_loop().create_task(beat())

    def stop_heartbeats(self) -> None:
        if self._hb_task is not None:
            self._hb_task.cancel()
            self._hb_task = None

    def poll(self) -> list[Any]:
        """Read what has arrived into ``inbox`` (and ``received``, the last 50000)."""
        out = []
        for _ in range(10000):
            m = self.conn.recv_match(blocking=False)
            if m is None:
                break
            out.append(m)
        self.received.extend(out)
        if len(self.received) > 50000:
            del self.received[:-50000]
        self.inbox.extend(out)
        return out

    def clear(self) -> None:
        """Forget what has arrived so far: later waits see only newer messages."""
        self.poll()
        self.inbox.clear()

    async def wait(self, mtype: str | Sequence[str], cond: Callable[[Any], bool] | None = None,
                   timeout_s: float = 5.0, sysid: int | None = None) -> Any:
        """The next message of ``mtype`` (from ``sysid``) satisfying ``cond``; None on timeout."""
        types = {mtype} if isinstance(mtype, str) else set(mtype)
        deadline = time.monotonic() + timeout_s
        while True:
            self.poll()
            while self.inbox:
                m = self.inbox.popleft()
                if m.get_type() not in types:
                    continue
                if sysid is not None and m.get_srcSystem() != sysid:
                    continue
                if cond is None or cond(m):
                    return m
            if time.monotonic() >= deadline:
                return None
            await asyncio.sleep(0.003)

    async def collect(self, seconds: float) -> list[Any]:
        start = len(self.received)
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.poll()
            await asyncio.sleep(0.005)
        return self.received[start:]

    async def command(self, command: int, *params: float, sysid: int | None = None,
                      compid: int = 1, timeout_s: float = 3.0) -> Any:
        """COMMAND_LONG; returns the COMMAND_ACK (or None)."""
        target = self.target_system if sysid is None else sysid
        p = [*params, *([0.0] * (7 - len(params)))]
        self.clear()
        self.mav.command_long_send(target, compid, command, 0, *p)
        return await self.wait("COMMAND_ACK", lambda m: m.command == command, timeout_s, target)

    async def command_int(self, command: int, frame: int, p1: float, p2: float, p3: float,
                          p4: float, x: int, y: int, z: float, *, sysid: int | None = None,
                          timeout_s: float = 3.0) -> Any:
        target = self.target_system if sysid is None else sysid
        self.clear()
        self.mav.command_int_send(target, 1, frame, command, 0, 0, p1, p2, p3, p4, x, y, z)
        return await self.wait("COMMAND_ACK", lambda m: m.command == command, timeout_s, target)

    async def param_get(self, name: str, sysid: int | None = None, timeout_s: float = 3.0) -> Any:
        target = self.target_system if sysid is None else sysid
        self.clear()
        self.mav.param_request_read_send(target, 1, name.encode(), -1)
        return await self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout_s, target)

    async def param_set(self, name: str, value: float, ptype: int = 9,
                        sysid: int | None = None, timeout_s: float = 3.0) -> Any:
        target = self.target_system if sysid is None else sysid
        self.clear()
        self.mav.param_set_send(target, 1, name.encode(), value, ptype)
        return await self.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout_s, target)


# -- processes a test starts --------------------------------------------------------------
def group_pids(pgid: int) -> list[int]:
    """The live processes of process group ``pgid``, read from ``/proc``.

    A zombie (exited, not yet reaped by whoever inherited it) is not live: it holds no
    resources but its process-table slot.
    """
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:  # gone while we looked
            continue
        # "pid (comm) state ppid pgrp ...": comm may hold spaces and parentheses.
        fields = stat[stat.rindex(")") + 2:].split()
        if int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            pids.append(int(entry.name))
    return pids


def _wait_group(pgid: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while group_pids(pgid):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.02)
    return True


def kill_group(proc: subprocess.Popen[Any], grace_s: float = 5.0) -> None:
    """Stop the whole process group ``proc`` leads (started with ``start_new_session``).

    SIGTERM to every member (the run's own shutdown path: it writes its folder), up to
    ``grace_s`` for all of them to exit, then SIGKILL to whatever is left; the leader is
    reaped. Children the leader left behind are in its group, so they go too.
    """
    pgid = proc.pid
    for sig, wait_s in ((signal.SIGTERM, grace_s), (signal.SIGKILL, 5.0)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(pgid, sig)
        deadline = time.monotonic() + wait_s
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(max(deadline - time.monotonic(), 0.0))
        if proc.returncode is not None and _wait_group(pgid, deadline - time.monotonic()):
            return


@dataclass
class FleetProcess:
    proc: subprocess.Popen[str]
    lines: list[str] = field(default_factory=list)
    endpoints: list[dict[str, str]] = field(default_factory=list)

    def stop(self, timeout_s: float = 5.0) -> int:
        """Stop the fleet and anything in its process group; its exit code."""
        kill_group(self.proc, timeout_s)
        return int(self.proc.returncode)


# A busy loop that checks, a few hundred times a second, whether its time is up or its
# parent is gone (then it was orphaned: SIGKILL of the parent leaves no trap to clean up).
_BUSY_LOOP = """
import os, sys, time
end, parent = time.monotonic() + float(sys.argv[1]), os.getppid()
while time.monotonic() < end and os.getppid() == parent:
    for _ in range(100_000):
        pass
"""


def cores() -> int:
    """The CPUs this process may run on (the container's share, not the host's count)."""
    return len(os.sched_getaffinity(0))


@contextlib.contextmanager
def busy_load(procs: int | None = None, seconds: float = 600.0
              ) -> Iterator[list[subprocess.Popen[bytes]]]:
    """``procs`` busy-loop processes (default: one per core) while the block runs.

    Each is its own session and ends by itself after ``seconds`` or once its parent is gone;
    leaving the block (normally or by an exception) kills and reaps every one.
    """
    children: list[subprocess.Popen[bytes]] = []
    try:
        for _ in range(cores() if procs is None else procs):
            children.append(subprocess.Popen(
                [sys.executable, "-c", _BUSY_LOOP, repr(float(seconds))],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, start_new_session=True))
        yield children
    finally:
        for child in children:
            kill_group(child, grace_s=2.0)


_FIELD = re.compile(r"(\w+)=(\S+)")


@contextlib.contextmanager
def fleet_process(mission: str | Path, *args: str, ready_timeout_s: float = 20.0
                  ) -> Iterator[FleetProcess]:
    """Run ``python -m sim_link MISSION ARGS...`` until ready; on exit (also by an
    exception) its process group is stopped and the pipes closed."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_link", str(mission), *args], stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True, cwd=str(REPO), start_new_session=True,
    )
    fp = FleetProcess(proc)
    try:
        deadline = time.monotonic() + ready_timeout_s
        assert proc.stdout is not None
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                err = proc.stderr.read() if proc.stderr else ""
                raise RuntimeError(f"sim_link exited early ({proc.wait()}): {err.strip()}")
            line = line.rstrip("\n")
            fp.lines.append(line)
            if line.startswith("ready:"):
                break
            if "sysid=" in line:
                fp.endpoints.append(dict(_FIELD.findall(line)) | {"name": line.split()[0]})
        else:
            raise RuntimeError("sim_link did not become ready in time")
        yield fp
    finally:
        fp.stop()
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


_GCS_MAV = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
_PARSER = mavutil.mavlink.MAVLink(None)


def gcs_message(name: str, *, sysid: int = 255, compid: int = 190, **fields: Any) -> Any:
    """A message as a ground station would send it, decoded (header and all), no sockets."""
    from .transport import message_class

    _GCS_MAV.srcSystem, _GCS_MAV.srcComponent = sysid, compid
    frame = message_class(name)(**fields).pack(_GCS_MAV)
    _GCS_MAV.seq = (_GCS_MAV.seq + 1) & 0xFF
    msgs = _PARSER.parse_buffer(frame)
    assert msgs and len(msgs) == 1
    return msgs[0]


def command_long(command: int, *params: float, target: int = 1, **kw: Any) -> Any:
    p = [*params, *([0.0] * (7 - len(params)))]
    return gcs_message("COMMAND_LONG", target_system=target, target_component=1,
                       command=command, confirmation=0, param1=p[0], param2=p[1], param3=p[2],
                       param4=p[3], param5=p[4], param6=p[5], param7=p[6], **kw)


def angle_diff_deg(a: float, b: float) -> float:
    return (a - b + 180.0) % 360.0 - 180.0


__all__ = [
    "PAPER_MISSION",
    "AsyncGcs",
    "FleetProcess",
    "angle_diff_deg",
    "busy_load",
    "command_long",
    "cores",
    "fleet_process",
    "free_tcp_ports",
    "free_udp_ports",
    "gcs_message",
    "group_pids",
    "kill_group",
    "mission_variant",
]
