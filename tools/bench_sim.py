"""Benchmark the bundled SITL fleet against a plain pymavlink loop, both in this run (figures).

1. Fleet vs anchor (issue #9 item 4, goal <= 0.3x): N vehicles (default 254) at 50 Hz
   physics with full telemetry (every default stream) in real time, a sink process
   listening on the fleet's ports: one shared UDP port (as ``occupy run`` flies the bundled
   fleet with its default pymavlink backend), then one UDP port per vehicle (the mavsdk
   backend's, PX4's habit); ``--shared`` or ``--per-vehicle`` for one of them. The fleet's
   CPU (this process, user + system, % of one core) over a window, then the anchor's over a
   window as long: a plain pymavlink loop, one ``mavutil.mavlink_connection("udpout:...")``
   per vehicle to the same ports, ticking at the physics rate and sending, per vehicle, the
   same message types at the same rates as the fleet did in its window (counted from what
   the fleet said; fields as the fleet last filled them, ``time_boot_ms`` advanced), by
   ``conn.mav.send(MAVLink_<name>_message(...))``: pymavlink's own encode and one
   ``sendto`` per message. Printed: each side's CPU and messages per second, the ratio
   fleet / anchor, the load average before each window. The anchor does no physics, so
   the ratio charges the fleet for everything it does.
2. Speed (``--speed``): the paper's 3-vehicle mission with nothing listening, as fast as
   possible: mission time / wall time.

    .venv/bin/python tools/bench_sim.py [--vehicles 254] [--seconds 8]
        [--shared|--per-vehicle] [--repeat 1] [--speed] [--profile]
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import io
import math
import multiprocessing as mp
import os
import pstats
import resource
import selectors
import socket
import statistics
import sys
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from sim_link.fleet import run_fleet
from sim_link.testing import PAPER_MISSION, free_udp_ports, mission_variant
from sim_link.transport import Batch, message_class

PHYSICS_HZ = 50.0
TELEMETRY_HZ = 10.0
WARM_UP_S = 1.5


def fleet_mission(n: int) -> Any:
    """The paper's mission with ``n`` wingmen-like UAVs 2 km apart, 50 Hz physics."""
    def edit(doc: dict[str, Any]) -> None:
        proto = doc["uav"][1]
        uavs = []
        for k in range(n):
            u = dict(proto)
            u.update(name=f"UAV{k + 1}", sysid=k + 1, role="leader" if k == 0 else "wingman",
                     position_km=[(k % 16) * 2.0, (k // 16) * 2.0], formation_offset_m=[0, 0])
            uavs.append(u)
        doc["uav"] = uavs
        doc.setdefault("sim", {}).update(physics_rate_hz=PHYSICS_HZ,
                                         telemetry_rate_hz=TELEMETRY_HZ)
    return mission_variant(PAPER_MISSION, edit)


def _sink(ports: list[int], ready: Any, stop: Any, result: Any) -> None:
    sel = selectors.DefaultSelector()
    for p in ports:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        s.bind(("127.0.0.1", p))
        s.setblocking(False)
        sel.register(s, selectors.EVENT_READ)
    ready.set()
    datagrams = nbytes = 0
    while not stop.is_set():
        for key, _ in sel.select(0.1):
            sock = key.fileobj
            for _ in range(256):
                try:
                    data = sock.recv(65536)  # type: ignore[union-attr]
                except BlockingIOError:
                    break
                datagrams += 1
                nbytes += len(data)
    result.put((datagrams, nbytes))


class Sink:
    """A process reading every datagram sent to ``ports`` (so no sender sees refusals)."""

    def __init__(self, ports: list[int]) -> None:
        self.ready, self.stop_ev = mp.Event(), mp.Event()
        self.result: Any = mp.Queue()
        self.proc = mp.Process(target=_sink, args=(ports, self.ready, self.stop_ev,
                                                   self.result), daemon=True)

    def __enter__(self) -> Sink:
        self.proc.start()
        self.ready.wait(10)
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_ev.set()
        self.proc.join(5)
        if self.proc.is_alive():
            self.proc.kill()


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


@dataclass
class Window:
    label: str
    cpu_s: float
    wall_s: float
    msgs: int
    sendtos: int
    load: float
    realtime: float = 1.0

    @property
    def cpu_pct(self) -> float:
        return 100.0 * self.cpu_s / self.wall_s

    @property
    def msgs_per_s(self) -> float:
        return self.msgs / self.wall_s


@dataclass
class Captured:
    """What the fleet said in its window: counts and the last fields per (vehicle, name)."""

    counts: Counter[str]
    senders: dict[str, set[int]]
    fields: dict[tuple[int, str], Mapping[str, Any]]
    window_s: float = 0.0


async def fleet_window(n: int, seconds: float, shared: bool, ports: list[int],
                       prof: cProfile.Profile | None = None) -> tuple[Window, Captured]:
    mission = fleet_mission(n)
    cap = Captured(Counter(), {}, {})
    async with run_fleet(mission, link="shared" if shared else "udp", ports=ports,
                         speedup=1.0) as fleet:
        w = fleet.world
        await asyncio.sleep(WARM_UP_S)
        drain = w.drain_items
        counting = True
        batches: list[Batch] = []

        def counted_drain() -> list[Any]:
            out = drain()
            if counting:
                for item in out:
                    if isinstance(item, Batch):
                        cap.counts[item.name] += len(item.vehicles)
                        batches.append(item)  # its fields are read after the window
                    else:
                        i, name, fields = item
                        cap.counts[name] += 1
                        cap.senders.setdefault(name, set()).add(i)
                        cap.fields[(i, name)] = fields
            return out

        # What the fleet said, counted as it goes (a few list appends per tick).
        w.drain_items = counted_drain  # type: ignore[method-assign]
        load = os.getloadavg()[0]
        links0 = sum(ln.counters["tx_msgs"] for ln in fleet.links)
        dgrams0 = sum(ln.counters["tx_datagrams"] for ln in fleet.links)
        t0, wall0 = w.t_s, time.monotonic()
        if prof is not None:
            prof.enable()
        cpu0 = _cpu_s()
        await asyncio.sleep(seconds)
        cpu = _cpu_s() - cpu0
        if prof is not None:
            prof.disable()
        wall = time.monotonic() - wall0
        counting = False
        sim = w.t_s - t0
        msgs = sum(ln.counters["tx_msgs"] for ln in fleet.links) - links0
        dgrams = sum(ln.counters["tx_datagrams"] for ln in fleet.links) - dgrams0
    for batch in batches:
        for i, name, fields in batch.messages():
            cap.senders.setdefault(name, set()).add(i)
            cap.fields[(i, name)] = dict(fields)
    cap.window_s = wall
    said = sum(cap.counts.values())
    if abs(said - msgs) > 0.02 * msgs:
        print(f"  (the fleet said {said} messages in its window, its links sent {msgs})")
    return Window("fleet", cpu, wall, msgs, dgrams, load, sim / wall), cap


def anchor_window(cap: Captured, sysids: list[int], seconds: float, ports: list[int]) -> Window:
    """A plain pymavlink loop sending what the fleet sent (types, rates, fields)."""
    conns = [mavutil.mavlink_connection(f"udpout:127.0.0.1:{ports[k % len(ports)]}",
                                        source_system=sid, source_component=1)
             for k, sid in enumerate(sysids)]
    dt = 1.0 / PHYSICS_HZ
    # Per message type: how many of it each sender sent per tick, on average.
    plan = []
    for name, count in sorted(cap.counts.items()):
        who = sorted(cap.senders[name])
        per_tick = count / len(who) / (cap.window_s * PHYSICS_HZ)
        plan.append([name, message_class(name), who, per_tick, 0])
    fields = {key: dict(f) for key, f in cap.fields.items()}
    load = os.getloadavg()[0]
    sent = tick = 0
    wall0 = time.monotonic()
    cpu0 = _cpu_s()
    while (elapsed := time.monotonic() - wall0) < seconds:
        # every tick due by now (a late one is caught up, as the fleet catches up)
        while tick <= elapsed / dt:
            boot_ms = int(tick * dt * 1000.0)
            for row in plan:
                name, cls, who, per_tick, done = row
                for _ in range(int(per_tick * tick + 1.0) - done):  # phase 0, as the fleet
                    for i in who:
                        f = fields[(i, name)]
                        if "time_boot_ms" in f:
                            f["time_boot_ms"] = boot_ms
                        conns[i].mav.send(cls(**f))
                        sent += 1
                    done += 1
                row[4] = done
            tick += 1
        delay = wall0 + tick * dt - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    expected = sum(len(row[2]) * row[3] for row in plan) * tick
    cpu = _cpu_s() - cpu0
    wall = time.monotonic() - wall0
    for c in conns:
        c.close()
    assert abs(sent - expected) <= 2 * len(sysids) * len(plan), (sent, expected)
    return Window("pymavlink", cpu, wall, sent, sent, load)


def compare(n: int, seconds: float, shared: bool, repeat: int, profile: bool) -> None:
    arrangement = "one shared UDP port" if shared else "one UDP port per vehicle"
    print(f"\n{n} vehicles, {arrangement}; {seconds:g} s windows, {repeat} round(s)")
    print(f"{'side':<11}{'load':>6}{'cpu %':>8}{'msg/s':>9}{'sendto/s':>10}{'us/msg':>8}"
          f"{'rt x':>6}")
    ratios = []
    prof = cProfile.Profile() if profile else None
    for _ in range(repeat):
        ports = free_udp_ports(1 if shared else n)
        with Sink(ports):
            fleet, cap = asyncio.run(fleet_window(n, seconds, shared, ports, prof))
            anchor = anchor_window(cap, list(range(1, n + 1)), seconds, ports)
        for win in (fleet, anchor):
            print(f"{win.label:<11}{win.load:>6.2f}{win.cpu_pct:>8.1f}{win.msgs_per_s:>9.0f}"
                  f"{win.sendtos / win.wall_s:>10.0f}{1e6 * win.cpu_s / max(1, win.msgs):>8.2f}"
                  f"{win.realtime:>6.2f}")
        ratios.append(fleet.cpu_pct / anchor.cpu_pct)
        print(f"  ratio fleet / pymavlink = {ratios[-1]:.3f} (fleet {fleet.cpu_pct:.1f} % vs "
              f"anchor {anchor.cpu_pct:.1f} % of a core, same run; goal <= 0.3)")
    if repeat > 1:
        print(f"  median ratio {statistics.median(ratios):.3f} of {repeat}")
    if prof is not None:
        out = io.StringIO()
        pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(25)
        print(out.getvalue())


async def _speed(seconds: float) -> dict[str, Any]:
    ports = free_udp_ports(3)  # nothing listens on these
    async with run_fleet(PAPER_MISSION, ports=ports, speedup=math.inf) as fleet:
        wall0, cpu0 = time.monotonic(), _cpu_s()
        await fleet.run_until(lambda: fleet.world.t_s >= 600.0, seconds, poll_s=0.05)
        wall = time.monotonic() - wall0
        cpu = _cpu_s() - cpu0
        sim = fleet.world.t_s
        msgs = sum(ln.counters["tx_msgs"] for ln in fleet.links)
    return {"mission_s": sim, "wall_s": wall, "factor": sim / wall, "cpu_pct": 100 * cpu / wall,
            "msgs": msgs}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vehicles", type=int, default=254)
    ap.add_argument("--seconds", type=float, default=8.0)
    which = ap.add_mutually_exclusive_group()
    which.add_argument("--shared", action="store_true", help="only: one shared UDP port")
    which.add_argument("--per-vehicle", action="store_true", help="only: a port per vehicle")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--speed", action="store_true", help="also the as-fast-as-possible run")
    ap.add_argument("--profile", action="store_true", help="cProfile the fleet's windows")
    args = ap.parse_args()
    if not 1 <= args.vehicles <= 254:
        ap.error("--vehicles must be 1..254")
    load = os.getloadavg()
    print(f"bench_sim: python {sys.version.split()[0]}, {os.cpu_count()} cpus, load average "
          f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; physics {PHYSICS_HZ:g} Hz, telemetry "
          f"{TELEMETRY_HZ:g} Hz + every default stream")
    arrangements = [True] if args.shared else [False] if args.per_vehicle else [True, False]
    for shared in arrangements:
        compare(args.vehicles, args.seconds, shared, args.repeat, args.profile)
    if args.speed:
        r = asyncio.run(_speed(20.0))
        print(f"paper mission (3 vehicles, nothing listening), as fast as possible: "
              f"{r['mission_s']:.0f} mission s in {r['wall_s']:.2f} wall s = {r['factor']:.0f}x "
              f"(cpu {r['cpu_pct']:.0f} %, {r['msgs']} messages sent)")
    load = os.getloadavg()
    print(f"load average at end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
