"""Benchmark the ``occupy run`` loop against the bundled fleet and its anchor (figures, no test).

Issue #9 item 4: the ground station flying N = 50 vehicles at 10 Hz against MAVProxy 1.8
merely listening to the same fleet on the same machine, measured in the same run (the
anchor: ``mavproxy.py`` with one ``--master udpin:`` per vehicle, ``--daemon``, no console or
map, ``--no-state``, ``--streamrate=-1`` so the fleet's rates stay the ones the ground station
gets; its CPU from ``/proc`` after a warm-up); printed as the ratio with both figures and
the load average. The "to send" part of the latency (p99, goal <= 5 ms at 3 vehicles,
<= 20 ms at 50) is printed with the "to cycle" part.

Every run is ``gcs_occupy.service.run_mission`` in this process (headless, its own event
loop, a temporary run folder) flying the bundled fleet, which ``run_mission`` starts as a
``python -m sim_link`` subprocess on free 127.0.0.1 UDP ports and stops at the end. The
run is instrumented from the outside: a few methods of ``GroundStation`` and
``Engagement`` are wrapped (class attributes, restored after each run) in this process
only; production code is not changed. Measurements start when every vehicle has been
discovered (``on_ready``) and stop when the loop decides its outcome; each run flies a
fixed wall duration (``max_duration_s`` is moved to ``now + seconds * speedup`` at
``on_ready``) unless the mission ends first, and is cancelled after a hard wall limit.

Figures
-------
latency, telemetry arrival -> setpoint sent (wall ms)
    For each vehicle and each GLOBAL_POSITION_INT that updates its position: ``t_arrival``
    is the wall time (``time.perf_counter``) at which the datagram carrying it entered
    ``GroundStation._receive`` (the transport's datagram callback), i.e. before parsing.
    The first planning cycle (``Engagement.cycle``) that starts after it, with that sample
    still the vehicle's newest, "sees" it; if that cycle gave the vehicle a new setpoint
    (``MavlinkVehicle.set_setpoint``), ``t_sent`` is the wall time just after the first
    ``GroundStation.stream_setpoints`` call for that vehicle that follows the cycle start (the
    setpoint datagram has been handed to the socket). latency = ``t_sent - t_arrival``.
    Samples overwritten by a newer one before any cycle read them ("superseded"), and
    samples whose cycle gave no setpoint (take-off, link lost) are counted, not timed.
    The latency splits into ``to cycle`` (arrival -> start of the cycle that saw it) and
    ``to send`` (cycle start -> setpoint sent). The fleet's telemetry, the planning cycle
    are two free-running 10 Hz schedules and a new setpoint is sent as soon as the cycle
    has computed it (the stream only re-sends stale ones), so ``to cycle`` is up to one
    period (100 ms of mission time) by design and where a run lands in it is set mostly by
    their phases, fixed at start-up: one run's p50 shows that phase, its
    p99 - p50 the jitter the loop adds.
cycle (wall ms)
    The duration of one ``Engagement.cycle`` (snapshots, planner, setpoints, recording).
time factor
    ``sim x``: the fleet's mission time (``time_boot_ms`` of the GLOBAL_POSITION_INT
    received) advanced per wall second over the measured window; the loop's own clock
    is wall time x speed-up by construction, so this is what says whether the pair kept
    up. ``cyc/ms``: planning cycles per mission second (goal 10); ``late``: cycles the
    loop reported as late (it fell more than one period behind). "10 Hz met" means
    >= 9.8 cycles per mission second, <= 1 % late cycles and the fleet within 5 % of K.
CPU
    The ground station's process CPU (``time.process_time``: user + system, all threads
    of this process) over the window, as % of one core and per vehicle; the fleet's CPU
    (``/proc/PID/stat`` utime + stime of the subprocess) over the same window, separately.

    .venv/bin/python tools/bench_loop.py [--quick] [--vehicles 50] [--seconds 25]
        [--speedups 10,15,20,30,40] [--profile] [--no-mavproxy] [--warm-up 15]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import cProfile
import io
import logging
import math
import os
import pstats
import signal
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcs_occupy import service
from gcs_occupy.batch import toml_text
from gcs_occupy.link.station import GroundStation
from gcs_occupy.service import Engagement, RunOptions, run_mission
from sim_link.testing import PAPER_MISSION, mission_document

_CLK_TCK = os.sysconf("SC_CLK_TCK")
_HARD_LIMIT_EXTRA_S = 90.0  # discovery, start-up and shutdown on top of the flown seconds


# -- a mission with N UAVs, as a TOML file ------------------------------------------------
def fleet_mission_doc(n: int, spacing_m: float = 1500.0) -> dict[str, Any]:
    """The paper's mission with ``n`` UAVs: the leader ahead, wingmen in rows behind it.

    Formation offsets are (behind, beside) in metres; each UAV starts at its slot, so the
    formation is spread out (``spacing_m`` apart) from the first cycle.
    """
    doc = mission_document(PAPER_MISSION)
    proto = next(u for u in doc["uav"] if u.get("role") == "leader")
    heading = math.radians(float(proto["heading_deg"]))
    ux, uy = math.cos(heading), math.sin(heading)  # forward
    lx, ly = -uy, ux  # left
    cols = max(1, math.ceil(math.sqrt(n - 1))) if n > 1 else 1
    uavs = []
    for k in range(n):
        u = dict(proto)
        if k == 0:
            back, side = 0.0, 0.0
        else:
            row, col = divmod(k - 1, cols)
            back = -(row + 1) * spacing_m
            side = (col - (cols - 1) / 2.0) * spacing_m
        x_m, y_m = back * ux + side * lx, back * uy + side * ly
        u.update(name=f"UAV{k + 1}", sysid=k + 1, role="leader" if k == 0 else "wingman",
                 position_km=[round(x_m / 1000.0, 4), round(y_m / 1000.0, 4)],
                 formation_offset_m=[back, side], importance=2 if k == 0 else 1)
        uavs.append(u)
    doc["uav"] = uavs
    doc["mission"] = {**doc["mission"], "name": f"bench_{n}_uavs"}
    return doc


# -- instrumentation ------------------------------------------------------------------------
def _proc_cpu_s(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rpartition(")")[2].split()
        return (int(fields[11]) + int(fields[12])) / _CLK_TCK  # utime, stime
    except (OSError, IndexError, ValueError):
        return None


@dataclass
class Probe:
    """What the wrapped methods record during one run."""

    active: bool = False
    rx_t: float = 0.0  # wall time the datagram being parsed arrived
    fresh: dict[int, float] = field(default_factory=dict)  # sysid -> newest unseen arrival
    waiting: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    total_ms: list[float] = field(default_factory=list)
    to_cycle_ms: list[float] = field(default_factory=list)
    to_send_ms: list[float] = field(default_factory=list)
    cycle_ms: list[float] = field(default_factory=list)
    cycle_starts: list[float] = field(default_factory=list)
    stream_s: float = 0.0  # wall seconds inside stream_setpoint
    stream_calls: int = 0
    positions: int = 0
    superseded: int = 0
    no_setpoint: int = 0
    boot: dict[int, tuple[float, int, float, int]] = field(default_factory=dict)
    fleet: Any = None
    engagement: Engagement | None = None
    t0: float = 0.0
    t1: float | None = None
    cpu0: float = 0.0
    cpu1: float = 0.0
    sim_cpu0: float | None = None
    sim_cpu1: float | None = None
    cycles0: int = 0
    mission0: float = 0.0
    received0: int = 0
    received1: int = 0

    def start(self, run: Engagement) -> None:
        self.engagement = run
        self.active = True
        self.fresh.clear()
        self.waiting.clear()
        self.t0, self.cpu0 = time.perf_counter(), time.process_time()
        self.cycles0, self.mission0 = run.cycles, run.clock.now()
        self.received0 = self.received()
        if self.fleet is not None and self.fleet.proc is not None:
            self.sim_cpu0 = _proc_cpu_s(self.fleet.proc.pid)

    def received(self) -> int:
        """MAVLink messages the ground station has received (its station's counter)."""
        counters = getattr(getattr(self.engagement, "backend", None), "counters", None)
        return int(counters.get("received", 0)) if counters is not None else 0

    def stop(self) -> None:
        if not self.active:
            return
        self.active = False
        self.t1, self.cpu1 = time.perf_counter(), time.process_time()
        self.received1 = self.received()
        if self.fleet is not None and self.fleet.proc is not None:
            self.sim_cpu1 = _proc_cpu_s(self.fleet.proc.pid)


@contextlib.contextmanager
def instrumented(probe: Probe) -> Iterator[None]:
    """Wrap the loop's methods (class attributes) for the duration of one run."""
    originals: list[tuple[Any, str, Any]] = []

    def wrap(owner: Any, name: str, make: Callable[[Any], Any]) -> None:
        orig = getattr(owner, name)
        originals.append((owner, name, orig))
        setattr(owner, name, make(orig))

    def receive(orig: Any) -> Any:
        def inner(self: GroundStation, transport: Any, data: bytes, peer: Any) -> None:
            probe.rx_t = time.perf_counter()
            orig(self, transport, data, peer)
        return inner

    def on_global_position(orig: Any) -> Any:
        def inner(self: GroundStation, msg: Any, vehicle: Any, compid: int) -> None:
            # The raw fix, not .position: reading that would convert it (cost the loop
            # itself does not pay per message).
            before = None if vehicle is None else vehicle.fix
            orig(self, msg, vehicle, compid)
            if not probe.active or vehicle is None or vehicle.fix is before:
                return
            sysid = vehicle.sysid
            probe.positions += 1
            if sysid in probe.fresh:
                probe.superseded += 1
            probe.fresh[sysid] = probe.rx_t
            first = probe.boot.get(sysid)
            sample = (probe.rx_t, int(msg.time_boot_ms))
            probe.boot[sysid] = (first[0], first[1], *sample) if first else (*sample, *sample)
        return inner

    def cycle(orig: Any) -> Any:
        def inner(self: Engagement) -> Any:
            if not probe.active:
                return orig(self)
            vehicles = self.backend.vehicles
            seen = dict(probe.fresh)
            probe.fresh.clear()
            before = {sysid: v.setpoint for sysid, v in vehicles.items()}
            c0 = time.perf_counter()
            probe.cycle_starts.append(c0)
            # The cycle sends its new setpoints itself: register the waiters first.
            for sysid, arrived in seen.items():
                probe.waiting.setdefault(sysid, []).append((arrived, c0))
            decision = orig(self)
            probe.cycle_ms.append((time.perf_counter() - c0) * 1e3)
            for sysid in seen:
                v = vehicles.get(sysid)
                if v is None or v.setpoint is before.get(sysid):
                    probe.waiting.pop(sysid, None)
                    probe.no_setpoint += 1
            return decision
        return inner

    def stream_setpoints(orig: Any) -> Any:
        def inner(self: GroundStation, vehicles: list[Any], now: float) -> None:
            s0 = time.perf_counter()
            orig(self, vehicles, now)
            sent = time.perf_counter()
            if not probe.active or not vehicles:
                return
            probe.stream_s += sent - s0
            probe.stream_calls += len(vehicles)
            for vehicle in vehicles:
                for arrived, c0 in probe.waiting.pop(vehicle.sysid, ()):
                    probe.total_ms.append((sent - arrived) * 1e3)
                    probe.to_cycle_ms.append((c0 - arrived) * 1e3)
                    probe.to_send_ms.append((sent - c0) * 1e3)
        return inner

    def decide_outcome(orig: Any) -> Any:
        def inner(self: Engagement, decision: Any) -> Any:
            result = orig(self, decision)
            if result is not None:
                probe.stop()
            return result
        return inner

    def fleet_start(orig: Any) -> Any:
        async def inner(self: Any, *args: Any, **kwargs: Any) -> None:
            probe.fleet = self
            await orig(self, *args, **kwargs)
        return inner

    def fleet_stop(orig: Any) -> Any:
        async def inner(self: Any) -> None:
            probe.stop()  # interrupted runs: the window ends before the fleet goes
            await orig(self)
        return inner

    wrap(GroundStation, "_receive", receive)
    wrap(GroundStation, "_on_global_position", on_global_position)
    wrap(GroundStation, "stream_setpoints", stream_setpoints)
    wrap(Engagement, "cycle", cycle)
    wrap(Engagement, "decide_outcome", decide_outcome)
    wrap(service.BundledFleet, "start", fleet_start)
    wrap(service.BundledFleet, "stop", fleet_stop)
    try:
        yield
    finally:
        for owner, name, orig in reversed(originals):
            setattr(owner, name, orig)


# -- one run --------------------------------------------------------------------------------
@dataclass
class Result:
    label: str
    vehicles: int
    speedup: float
    seconds: float
    probe: Probe
    report: dict[str, Any]
    load: tuple[float, float, float]
    profile: str = ""

    @property
    def wall_s(self) -> float:
        p = self.probe
        return max((p.t1 or p.t0) - p.t0, 1e-9)

    @property
    def gcs_cpu_pct(self) -> float:
        return 100.0 * (self.probe.cpu1 - self.probe.cpu0) / self.wall_s

    @property
    def sim_cpu_pct(self) -> float | None:
        p = self.probe
        if p.sim_cpu0 is None or p.sim_cpu1 is None:
            return None
        return 100.0 * (p.sim_cpu1 - p.sim_cpu0) / self.wall_s

    @property
    def received_per_s(self) -> float:
        return (self.probe.received1 - self.probe.received0) / self.wall_s

    @property
    def mission_s(self) -> float:
        return float(self.report["mission_time_s"]) - self.probe.mission0

    @property
    def cycles(self) -> int:
        return int(self.report["cycles"]) - self.probe.cycles0

    @property
    def cycles_per_mission_s(self) -> float:
        return self.cycles / max(self.mission_s, 1e-9)

    @property
    def sim_factor(self) -> float | None:
        spans = [((b1 - b0) / 1000.0, w1 - w0) for w0, b0, w1, b1 in self.probe.boot.values()
                 if w1 - w0 > 0.5 and b1 >= b0]
        if not spans:
            return None
        return sum(s[0] for s in spans) / sum(s[1] for s in spans)


async def _fly(mission_path: str, speedup: float, seconds: float, out_dir: Path,
               probe: Probe) -> dict[str, Any]:
    # Free running, as with real vehicles (lockstep, the default with the bundled fleet,
    # would pace the pair by grants: bench_fleet.py measures that).
    options = RunOptions(mission_path=mission_path, headless=True, speedup=speedup,
                         out_dir=out_dir, max_duration_s=1e9, lockstep=False)

    def ready(run: Engagement) -> None:
        options.max_duration_s = run.clock.now() + seconds * speedup
        probe.start(run)

    return await asyncio.wait_for(run_mission(options, on_ready=ready),
                                  seconds + _HARD_LIMIT_EXTRA_S)


def run_once(label: str, mission_path: str, vehicles: int, speedup: float, seconds: float,
             profile: bool = False) -> Result:
    probe = Probe()
    load = os.getloadavg()
    prof = cProfile.Profile() if profile else None
    with tempfile.TemporaryDirectory(prefix="bench_loop_") as tmp, instrumented(probe):
        if prof is not None:
            prof.enable()
        try:
            report = asyncio.run(_fly(mission_path, speedup, seconds, Path(tmp), probe))
        finally:
            if prof is not None:
                prof.disable()
    text = ""
    if prof is not None:
        out = io.StringIO()
        stats = pstats.Stats(prof, stream=out)
        stats.sort_stats("tottime").print_stats(20)
        stats.sort_stats("cumulative")
        for pattern in (r"service.py:\d+\(cycle\)", r"planner.py:\d+\(_engage\)",
                        r"station.py:\d+\(stream_setpoints\)"):
            stats.print_callees(pattern)
        text = out.getvalue()
    return Result(label, vehicles, speedup, seconds, probe, report, load, text)


# -- the anchor: MAVProxy merely listening to the same fleet ---------------------------------
MAVPROXY = Path(sys.executable).with_name("mavproxy.py")


@dataclass
class Anchor:
    """MAVProxy's CPU over a window while it listens to the fleet (nothing else)."""

    vehicles: int
    cpu_pct: float
    fleet_msgs_per_s: float
    online: int
    load: float
    wall_s: float


async def _listen(mission_path: str, n: int, seconds: float, warm_up_s: float,
                  folder: Path) -> Anchor:
    """The mission's fleet (this process, real time, on one UDP port as ``occupy run``
    uses it) sending what the ground station asks of it (its ``STREAMS_HZ``, set as the
    station's SET_MESSAGE_INTERVALs set them), and MAVProxy 1.8 as a user starts it:
    ``--master udpin:`` on that port, ``--daemon`` (no shell), no console or map,
    ``--no-state`` (no tlog), ``--streamrate=-1`` so it asks for no other rates. CPU from
    ``/proc`` after ``warm_up_s`` (discovery and its parameter download)."""
    from gcs_occupy.link.station import STREAMS_HZ
    from sim_link.fleet import run_fleet
    from sim_link.telemetry import NAMES_BY_ID
    from sim_link.testing import free_udp_ports

    ports = free_udp_ports(1)
    log_path = folder / "mavproxy.log"
    async with run_fleet(mission_path, link="shared", ports=ports, speedup=1.0) as fleet:
        w = fleet.world
        for msg_id, rate_hz in STREAMS_HZ.items():
            for i in range(w.n):
                w.streams.set_interval(i, NAMES_BY_ID[msg_id], 1.0 / rate_hz, w.t_s)
        with open(log_path, "wb") as log_fh:
            proc = await asyncio.create_subprocess_exec(
                sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{ports[0]}",
                "--daemon", "--no-state", "--streamrate=-1", "--source-system=255",
                stdin=asyncio.subprocess.DEVNULL, stdout=log_fh,
                stderr=asyncio.subprocess.STDOUT, cwd=str(folder), start_new_session=True)
            try:
                await asyncio.sleep(warm_up_s)
                load = os.getloadavg()[0]
                tx0 = sum(ln.counters["tx_msgs"] for ln in fleet.links)
                cpu0, t0 = _proc_cpu_s(proc.pid), time.perf_counter()
                await asyncio.sleep(seconds)
                cpu1, t1 = _proc_cpu_s(proc.pid), time.perf_counter()
                tx1 = sum(ln.counters["tx_msgs"] for ln in fleet.links)
            finally:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGTERM)
                try:
                    await asyncio.wait_for(proc.wait(), 5.0)
                except TimeoutError:
                    with contextlib.suppress(ProcessLookupError):
                        os.killpg(proc.pid, signal.SIGKILL)
                    await proc.wait()
    if cpu0 is None or cpu1 is None:
        raise RuntimeError(f"MAVProxy exited early; see {log_path}")
    online = log_path.read_text(errors="replace").count("Detected vehicle")
    wall = t1 - t0
    return Anchor(n, 100.0 * (cpu1 - cpu0) / wall, (tx1 - tx0) / wall, online, load, wall)


def mavproxy_anchor(mission_path: str, n: int, seconds: float, warm_up_s: float) -> Anchor:
    with tempfile.TemporaryDirectory(prefix="bench_loop_mavproxy_") as tmp:
        return asyncio.run(_listen(mission_path, n, seconds, warm_up_s, Path(tmp)))


# -- printing -------------------------------------------------------------------------------
def _pct(values: list[float], q: float) -> float:
    if not values:
        return math.nan
    ordered = sorted(values)
    k = min(len(ordered) - 1, max(0, math.ceil(q / 100.0 * len(ordered)) - 1))
    return ordered[k]


def _f(value: float | None, fmt: str = ".1f") -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) \
        else format(value, fmt)


def print_latency(results: list[Result]) -> None:
    print("\nLatency telemetry arrival -> setpoint sent (wall ms; see the docstring)")
    print(f"{'run':<22}{'veh':>4}{'K':>5}{'samples':>9}{'p50':>8}{'p99':>8}{'max':>8}"
          f"{'cyc p50':>9}{'send p50':>9}{'send p99':>9}{'supers.':>8}{'no sp':>7}")
    for r in results:
        p = r.probe
        print(f"{r.label:<22}{r.vehicles:>4}{r.speedup:>5g}{len(p.total_ms):>9}"
              f"{_f(_pct(p.total_ms, 50)):>8}{_f(_pct(p.total_ms, 99)):>8}"
              f"{_f(max(p.total_ms, default=math.nan)):>8}"
              f"{_f(_pct(p.to_cycle_ms, 50)):>9}{_f(_pct(p.to_send_ms, 50)):>9}"
              f"{_f(_pct(p.to_send_ms, 99), '.2f'):>9}{p.superseded:>8}{p.no_setpoint:>7}")
    print("  (cyc = arrival -> start of the cycle that saw it; send = cycle start -> sent;"
          " floor by design: up to 1 cycle + 1 stream period = 200 ms mission time)")


def print_loop(results: list[Result]) -> None:
    print("\nLoop: planning cycle duration (wall ms), cycle rate, CPU")
    print(f"{'run':<22}{'veh':>4}{'K':>5}{'wall s':>7}{'cycles':>7}{'cyc/ms':>7}{'late':>5}"
          f"{'cyc p50':>8}{'cyc p99':>8}{'budget':>7}{'GCS %':>7}{'%/veh':>7}{'sim %':>7}"
          f"{'sim x':>7}")
    for r in results:
        p = r.probe
        budget = 100.0 / r.speedup  # one 10 Hz period of mission time, in wall ms
        print(f"{r.label:<22}{r.vehicles:>4}{r.speedup:>5g}{r.wall_s:>7.1f}{r.cycles:>7}"
              f"{r.cycles_per_mission_s:>7.2f}{int(r.report['late_cycles']):>5}"
              f"{_f(_pct(p.cycle_ms, 50), '.2f'):>8}{_f(_pct(p.cycle_ms, 99), '.2f'):>8}"
              f"{budget:>7.1f}{r.gcs_cpu_pct:>7.1f}{r.gcs_cpu_pct / r.vehicles:>7.2f}"
              f"{_f(r.sim_cpu_pct):>7}{_f(r.sim_factor, '.2f'):>7}")
    print("  (cyc/ms = cycles per mission second, goal 10; budget = one cycle period in wall "
          "ms; GCS % = this process, % of one core; sim x = fleet mission s per wall s)")
    for r in results:
        p = r.probe
        if p.stream_calls:
            per_vehicle_us = 1e6 * p.stream_s / p.stream_calls
            print(f"  {r.label}: stream_setpoints {per_vehicle_us:.0f} us/vehicle"
                  f" ({p.stream_calls} sends); outcome {r.report['outcome']}, mission "
                  f"{r.mission_s:.1f} s measured of {r.report['mission_time_s']} s")


def _cycle_met(r: Result) -> bool:
    """10 Hz met: >= 9.8 cycles per mission s, <= 1 % late, the fleet within 5 % of K."""
    return (r.cycles_per_mission_s >= 9.8 and int(r.report["late_cycles"]) <= 0.01 * r.cycles
            and (r.sim_factor or 0.0) >= 0.95 * r.speedup)


def print_goals(small: Result, big: Result, factors: list[Result],
                anchor: Anchor | None) -> None:
    print("\nGoals (issue #9 item 4; #4 for the time factor)")
    print(f"{'figure':<58}{'goal':>10}{'measured':>30}")

    def row(name: str, goal: str, measured: str) -> None:
        print(f"{name:<58}{goal:>10}{measured:>30}")

    for r, goal in ((small, "<= 5 ms"), (big, "<= 20 ms" if big.vehicles >= 50 else "-")):
        p = r.probe
        row(f"'to send' p99, {r.vehicles} vehicles (wall ms, K={r.speedup:g}, load "
            f"{r.load[0]:.2f})", goal, f"{_f(_pct(p.to_send_ms, 99), '.2f')} ms")
        row("  with 'to cycle' p50 / p99 (by design up to 100 ms)", "",
            f"{_f(_pct(p.to_cycle_ms, 50))} / {_f(_pct(p.to_cycle_ms, 99))} ms")
        row("  total latency p50 / p99", "",
            f"{_f(_pct(p.total_ms, 50))} / {_f(_pct(p.total_ms, 99))} ms")
    ok = [r for r in factors if _cycle_met(r)]
    best = max(ok, key=lambda r: r.sim_factor or 0.0, default=None)
    if factors:
        row("mission/wall factor with the 10 Hz cycle met", ">= 20x",
            "none met" if best is None else
            f"{_f(best.sim_factor, '.1f')}x (K={best.speedup:g})")
    for r in factors:
        row(f"  K={r.speedup:g}: sim x / cycles per mission s / late", "",
            f"{_f(r.sim_factor, '.1f')} / {r.cycles_per_mission_s:.2f} / "
            f"{r.report['late_cycles']} {'met' if _cycle_met(r) else 'NOT met'}")
    for r in (small, big):
        row(f"GCS CPU, {r.vehicles} vehicles at K=1, 10 Hz (% of one core)", "",
            f"{r.gcs_cpu_pct:.1f} % ({r.gcs_cpu_pct / r.vehicles:.2f}/veh, "
            f"{r.received_per_s:.0f} msg/s in)")
        row(f"fleet (sim) CPU, {r.vehicles} vehicles at K=1 (not GCS)", "",
            f"{_f(r.sim_cpu_pct)} %")
    if anchor is not None:
        row(f"anchor: MAVProxy 1.8 listening to the same {anchor.vehicles} (load "
            f"{anchor.load:.2f})", "", f"{anchor.cpu_pct:.1f} % ({anchor.fleet_msgs_per_s:.0f}"
            f" msg/s sent, {anchor.online} seen)")
        row(f"GCS flying {big.vehicles} / MAVProxy listening to {anchor.vehicles}", "<= 0.35",
            f"{big.gcs_cpu_pct / anchor.cpu_pct:.2f} ({big.gcs_cpu_pct:.1f} / "
            f"{anchor.cpu_pct:.1f} %)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (about a minute)")
    ap.add_argument("--vehicles", type=int, default=50, help="the large fleet (default 50)")
    ap.add_argument("--seconds", type=float, help="wall seconds per K=1 run (25; quick 8)")
    ap.add_argument("--speedups", default="10,15,20,30,40",
                    help="speed-ups for the time-factor runs (default 10,15,20,30,40)")
    ap.add_argument("--profile", action="store_true",
                    help="one more large-fleet run under cProfile; print the top entries")
    ap.add_argument("--no-mavproxy", action="store_true",
                    help="skip the anchor (MAVProxy listening to the large fleet)")
    ap.add_argument("--warm-up", type=float, default=15.0,
                    help="seconds MAVProxy connects before its window (default 15)")
    args = ap.parse_args(argv)
    if not 1 <= args.vehicles <= 254:
        ap.error("--vehicles must be 1..254")
    seconds = args.seconds or (8.0 if args.quick else 25.0)
    factor_s = max(3.0, seconds / 2.5)
    speedups = [float(k) for k in args.speedups.split(",") if k.strip()]
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")

    load = os.getloadavg()
    print(f"bench_loop: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} "
          f"{load[2]:.2f} at start; python {sys.version.split()[0]}; "
          f"{seconds:g} s per K=1 run, {factor_s:g} s per time-factor run")
    with tempfile.TemporaryDirectory(prefix="bench_loop_mission_") as tmp:
        big_path = Path(tmp) / f"bench_{args.vehicles}.toml"
        big_path.write_text(toml_text(fleet_mission_doc(args.vehicles)))
        paper = str(PAPER_MISSION)
        plan: list[tuple[str, str, int, float, float]] = [
            ("paper K=1", paper, 3, 1.0, seconds),
            (f"{args.vehicles} UAVs K=1", str(big_path), args.vehicles, 1.0, seconds),
        ] + [(f"paper K={k:g}", paper, 3, k, factor_s) for k in speedups]
        results = []
        anchor = None
        for label, path, n, k, secs in plan:
            print(f"  running {label} ({secs:g} s wall, load {os.getloadavg()[0]:.2f}) ...",
                  flush=True)
            results.append(run_once(label, path, n, k, secs))
            if n == args.vehicles and k == 1.0 and not args.no_mavproxy and anchor is None:
                print(f"  running the anchor, MAVProxy listening to {n} vehicles ({secs:g} s "
                      f"after {args.warm_up:g} s, load {os.getloadavg()[0]:.2f}) ...",
                      flush=True)
                anchor = mavproxy_anchor(str(big_path), n, secs, args.warm_up)
        prof = None
        if args.profile:
            print(f"  running {args.vehicles} UAVs K=1 under cProfile ({seconds:g} s) ...",
                  flush=True)
            prof = run_once(f"{args.vehicles} UAVs K=1 prof", str(big_path), args.vehicles,
                            1.0, seconds, profile=True)
    print_latency(results)
    print_loop(results + ([prof] if prof else []))
    print_goals(results[0], results[1], results[2:], anchor)
    if prof is not None:
        print(f"\ncProfile of the {args.vehicles}-vehicle run (whole run incl. start-up; "
              f"GCS CPU under the profiler {prof.gcs_cpu_pct:.1f} %):")
        print(prof.profile)
    load = os.getloadavg()
    print(f"load average at end {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
          f"median cycle of the large run {statistics.median(results[1].probe.cycle_ms or [0]):.2f}"
          " ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
