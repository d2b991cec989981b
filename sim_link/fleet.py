"""The asyncio runner: owns the sockets and the clock around the synchronous :class:`World`.

In-process use (tests, the ground station's tests)::

    from sim_link.fleet import run_fleet

    async with run_fleet("missions/paper_6_3.toml", ports=[p1, p2, p3], speedup=2.0) as fleet:
        fleet.endpoints[0].mavsdk      # "udpin://127.0.0.1:p1"
        fleet.endpoints[0].pymavlink   # "udpin:127.0.0.1:p1"
        fleet.world                    # the World: state, target, referee, events
        await fleet.run_until(lambda: fleet.world.t_s > 5.0, timeout_s=10)

``run_fleet(mission, *, link="udp"|"tcp"|"shared", host="127.0.0.1", ports=None,
base_port=None, flavour=None, speedup=1.0, seed=None, faults=(), signing_key=None,
event_log=None, clock=time.monotonic, wall_epoch_s=None)`` starts the links, runs the
world in a background task and stops everything on exit. ``speedup=0`` (or ``inf``) runs
as fast as the CPU allows. The default ports are the autopilots' habits: UDP 14540 + i,
TCP 5760 + 10 i, shared UDP 14550; pass ``ports`` (one per vehicle, or one for
``shared``) or ``base_port`` to choose; TCP port 0 binds a free port (read it back from
``endpoints``).

As a subprocess, see :func:`sim_link.testing.fleet_process`.
"""

from __future__ import annotations

import asyncio
import contextlib
import heapq
import itertools
import json
import logging
import math
import time
from collections import Counter
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from gcs_occupy.mission import Fault, Mission, load_mission
from gcs_occupy.protocol import (
    DONE_NAME,
    GRANT_NAME,
    JUDGEMENT_WIRE,
    LOCKSTEP_BEACON_S,
    LOCKSTEP_IDLE_EXIT_S,
    REFEREE_COMPID,
    Judgement,
)
from gcs_occupy.wire import FramePacker

from .transport import (
    Batch,
    Encoder,
    EncoderSet,
    Link,
    TcpLink,
    UdpLink,
    encode_batch,
    encode_batch_into,
    signing_key,
    unsigned_batches,
)
from .world import World

log = logging.getLogger(__name__)

LINK_KINDS = ("udp", "tcp", "shared")
DEFAULT_BASE = {"udp": 14540, "tcp": 5760, "shared": 14550}
MAX_CATCHUP_STEPS = 50
"""Physics steps run back to back before yielding to the event loop."""
MAX_QUIET_S = 0.1
"""Free running, the world steps in runs up to the next telemetry due (a wake-up per step
cost more than the steps: 254 vehicles 6 % of a core, 4 % this way), at most this many
mission seconds apart; input first brings it up to the wall clock."""
GCS_SYSID = 255
"""Only this system's grants move a lockstepped fleet (SYSID_MYGCS)."""
_JUDGEMENTS = frozenset(j.value for j in Judgement)
_PACKER = FramePacker()
BATCH_MIN_VEHICLES = 8
"""Fleets this large encode telemetry in batches (numpy per message type); a smaller one
message by message, which costs less there (the paper's 3 vehicles: about 0.15 ms less a
planning period; the same frames)."""


@dataclass(frozen=True)
class Endpoint:
    """How a ground station reaches one vehicle."""

    sysid: int
    name: str
    flavour: str
    start: str
    kind: str
    host: str
    port: int
    mavsdk: str
    pymavlink: str

    def line(self) -> str:
        return (f"{self.name} sysid={self.sysid} flavour={self.flavour} start={self.start} "
                f"link={self.kind} connect={self.mavsdk} pymavlink={self.pymavlink}")


def default_ports(kind: str, n: int, base_port: int | None = None) -> list[int]:
    base = DEFAULT_BASE[kind] if base_port is None else base_port
    if kind == "shared":
        return [base]
    step = 10 if kind == "tcp" else 1
    return [base + step * k for k in range(n)]


class FleetRunner:
    """Links + clock + the world; created by :func:`run_fleet` (or the CLI)."""

    def __init__(
        self,
        world: World,
        *,
        link: str = "udp",
        host: str = "127.0.0.1",
        ports: Sequence[int] | None = None,
        base_port: int | None = None,
        speedup: float = 1.0,
        signing_key_text: str | bytes | None = None,
        clock: Callable[[], float] = time.monotonic,
        lockstep: bool = False,
        idle_exit_s: float = LOCKSTEP_IDLE_EXIT_S,
    ) -> None:
        if link not in LINK_KINDS:
            raise ValueError(f"link must be one of {', '.join(LINK_KINDS)}, got {link!r}")
        self.world = world
        self.kind = link
        self.host = host
        n = world.n
        self.ports = list(ports) if ports is not None else default_ports(link, n, base_port)
        want = 1 if link == "shared" else n
        if len(self.ports) != want:
            raise ValueError(f"{link} link needs {want} port(s), got {len(self.ports)}")
        for p in self.ports:
            if not 0 <= p <= 65535 or (p == 0 and link != "tcp"):
                raise ValueError(f"bad port {p}")
        self.speedup = math.inf if speedup <= 0 else speedup
        self.clock = clock
        self.key = signing_key(signing_key_text) if signing_key_text else None
        self.encoders = EncoderSet(world.sysids, self.key)
        self.links: list[Link] = []
        self.link_of: list[Link] = []
        self.endpoints: list[Endpoint] = []
        self.counters: Counter[str] = Counter()
        self._delay_out: list[tuple[float, int, int, bytes]] = []
        self._delay_in: list[tuple[float, int, int, Any]] = []
        self._seq = itertools.count()
        self._task: asyncio.Task[None] | None = None
        self._paced = False  # free running at a finite speed-up (_advance paces the world)
        self._wall0 = clock()
        self._t0 = 0.0
        self._stopping = asyncio.Event()
        self._wake = asyncio.Event()
        self.cpu_s = 0.0
        self.wall_s = 0.0
        self.overruns = 0
        world.link_stats_fn = self._link_stats
        # Lockstep: mission time advances only as far as the ground station granted.
        self.lockstep = lockstep
        self.idle_exit_s = idle_exit_s
        self.granted_t_s = 0.0
        self.grant_seq = 0
        self.grants = 0
        self.idle_exit = False
        self._granted: asyncio.Future[None] | None = None  # the paused loop waits on it
        self._last_control: Any = None  # the last NAMED_VALUE_INT heard (see _deliver)
        self._last_grant_wall = clock()
        self.referee_encoders = [Encoder(sid, self.key, compid=REFEREE_COMPID)
                                 for sid in world.sysids]
        world.event_sinks.append(self._judgement_out)
        # Called with the mission time after each step mark and each repeat of it while
        # paused (the MQTT radar's marks: sim_link.radar).
        self.mark_sinks: list[Callable[[float], None]] = []

    # -- lifecycle ----------------------------------------------------------------------

    async def start(self) -> None:
        w = self.world
        sysids = w.sysids
        if self.kind == "shared":
            link: Link = UdpLink(list(range(w.n)), sysids, self.host, self.ports[0],
                                 self._deliver, self.key)
            self.links = [link]
            self.link_of = [link] * w.n
        else:
            cls = TcpLink if self.kind == "tcp" else UdpLink
            self.links = [cls([k], sysids, self.host, self.ports[k], self._deliver, self.key)
                          for k in range(w.n)]
            self.link_of = list(self.links)
        try:
            for ln in self.links:
                ln.before_input = self._catch_up
                ln.on_input = self._input_done
                await ln.start()
        except BaseException:
            for ln in self.links:
                await ln.close()
            raise
        for k, u in enumerate(w.mission.uavs):
            ln = self.link_of[k]
            mavsdk, pym = ln.connection_strings()
            self.endpoints.append(Endpoint(u.sysid, u.name, w.autopilots[k].flavour, u.start,
                                           self.kind, self.host, ln.port, mavsdk, pym))
        self._task = asyncio.create_task(self._run(), name="sim_link.fleet")

    async def stop(self) -> None:
        self._stopping.set()
        self._wake.set()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        for ln in self.links:
            await ln.close()

    async def wait(self) -> None:
        """Until the runner stops (its task ends); cancelling the wait leaves it running."""
        if self._task is not None:
            await asyncio.wait({self._task})

    async def run_until(self, predicate: Callable[[], bool], timeout_s: float,
                        poll_s: float = 0.01) -> bool:
        """Wait (wall time) until ``predicate()`` holds; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            await asyncio.sleep(poll_s)
        return predicate()

    # -- data paths -----------------------------------------------------------------------

    def _deliver(self, i: int, msg: Any) -> None:
        w = self.world
        if self.lockstep and msg.get_type() == "NAMED_VALUE_INT":
            # the control plane: never subject to the link's faults; addressed to no one,
            # so delivered to every vehicle of its link: heeded once
            if msg is not self._last_control:
                self._last_control = msg
                self._grant(msg)
            return
        delay = w.faults.judge(w.sysids[i], w.t_s, "in")
        if delay is None:
            return
        if delay > 0.0:
            heapq.heappush(self._delay_in, (w.t_s + delay, next(self._seq), i, msg))
            return
        w.receive(i, msg)

    def _input_done(self) -> None:
        """After a read: send the replies now, unless a granted step is about to run (it
        sends them with its telemetry and mark, in one datagram)."""
        if self.lockstep and self.world.t_s + self.world.dt_s * 0.5 <= self.granted_t_s:
            return
        self.flush()

    def flush(self, mark: bool = False) -> None:
        """Encode and send everything the world has said; ``mark``: then the step mark on
        every link (in the same datagrams)."""
        w = self.world
        faults = w.faults
        lossy = faults.any_link_fault
        # Streamed telemetry stays packed per message type (a header and a CRC per vehicle:
        # transport.encode_batch) unless signing or a link fault needs each message alone.
        batched = (self.key is None and not lossy and unsigned_batches()
                   and w.n >= BATCH_MIN_VEHICLES)
        out = w.drain_items() if batched else w.drain()
        # Links given frames now, in first-use order (the others have nothing buffered:
        # every path that buffers a frame flushes its links).
        used: dict[Link, None] = {}
        if out:
            t = w.t_s
            encoders = self.encoders
            link_of = self.link_of
            sysids = w.sysids
            one_link = self.links[0] if len(self.links) == 1 else None
            for item in out:
                if isinstance(item, Batch):
                    if one_link is not None:  # shared port: the frames in runs
                        encode_batch_into(item, encoders, one_link)
                        used[one_link] = None
                        continue
                    for i, packed in zip(item.vehicles, encode_batch(item, encoders),
                                         strict=True):
                        ln = link_of[i]
                        ln.send_frame(packed)
                        used[ln] = None
                    continue
                i, name, fields = item
                if lossy:
                    # Encoded before the radio loses it: a lost frame used its sequence
                    # number, as on a real link (ground stations see loss as gaps).
                    frame = encoders[i].encode(name, fields)
                    delay = faults.judge(sysids[i], t, "out")
                    if delay is None or frame is None:
                        continue
                    if delay > 0.0:
                        heapq.heappush(self._delay_out, (t + delay, next(self._seq), i, frame))
                        continue
                else:
                    frame = encoders[i].encode(name, fields)
                if frame is not None:
                    ln = link_of[i]
                    ln.send_frame(frame)
                    used[ln] = None
        if mark:
            self.mark()  # flushes every link
            return
        for ln in used:
            ln.flush()

    def _grant(self, msg: Any) -> None:
        name = msg.name if isinstance(msg.name, str) else msg.name.decode("ascii", "replace")
        if msg.get_srcSystem() != GCS_SYSID or name.rstrip("\x00") != GRANT_NAME:
            self.counters["grant_ignored"] += 1
            return
        until_s = int(msg.time_boot_ms) / 1000.0
        self._last_grant_wall = self.clock()
        if until_s > self.granted_t_s:
            self.granted_t_s = until_s
            self.grant_seq = int(msg.value)
            self.grants += 1
            waiter = self._granted
            if waiter is not None and not waiter.done():
                waiter.set_result(None)

    def _judgement_out(self, record: dict[str, Any]) -> None:
        """A referee judgement as structured data (NAMED_VALUE_INT from the referee
        component of the vehicle concerned); the STATUSTEXT beside it is for people."""
        kind = record.get("event")
        sysid = record.get("sysid")
        if kind not in _JUDGEMENTS or not isinstance(sysid, int) or sysid <= 0:
            return
        i = self.world.index_by_sysid.get(sysid)
        if i is None:
            return
        range_m = record.get("range_m")
        value = round(range_m) if isinstance(range_m, int | float) else 0
        frame = self._referee_frame(i, {
            "time_boot_ms": round(float(record["t_s"]) * 1000.0) & 0xFFFFFFFF,
            "name": JUDGEMENT_WIRE[Judgement(kind)].encode("ascii"), "value": value})
        if frame is not None and self.link_of:
            self.link_of[i].send_frame(frame)

    def _referee_frame(self, i: int, fields: dict[str, Any]) -> bytes | None:
        """NAMED_VALUE_INT from vehicle ``i``'s referee component: packed directly
        (gcs_occupy.wire) unless signed."""
        encoder = self.referee_encoders[i]
        if not encoder.signed:
            mav = encoder.mav
            frame = _PACKER.pack("NAMED_VALUE_INT", fields, mav.seq, mav.srcSystem,
                                 REFEREE_COMPID)
            if frame is not None:
                mav.seq = (mav.seq + 1) & 0xFF
                return frame
        return encoder.encode("NAMED_VALUE_INT", fields)

    def mark(self) -> None:
        """The end of a granted step, on every link after all it produced."""
        w = self.world
        for ln in self.links:
            k = ln.indices[0]
            frame = self._referee_frame(k, {
                # rounded, not truncated: 0.1 * 3 steps is 0.30000000000000004 or 0.2999...
                "time_boot_ms": round(w.t_s * 1000.0) & 0xFFFFFFFF,
                "name": DONE_NAME.encode("ascii"),
                "value": self.grant_seq & 0x7FFFFFFF})
            if frame is not None:
                ln.send_frame(frame)
            ln.flush()
        for sink in self.mark_sinks:
            sink(w.t_s)

    def _release_delayed(self) -> None:
        t = self.world.t_s
        while self._delay_in and self._delay_in[0][0] <= t:
            _, _, i, msg = heapq.heappop(self._delay_in)
            self.world.receive(i, msg)
        sent = False
        while self._delay_out and self._delay_out[0][0] <= t:
            _, _, i, frame = heapq.heappop(self._delay_out)
            if self.world.state.alive[i]:
                self.link_of[i].send_frame(frame)
                sent = True
        if sent:
            for ln in self.links:
                ln.flush()

    def _link_stats(self, i: int) -> tuple[int, int]:
        sysid = self.world.sysids[i]
        c = self.world.faults.counters.get(sysid)
        lc = self.link_of[i].counters if self.link_of else Counter()
        errors = sum(v for k, v in lc.items() if k.startswith("rx_") and k not in (
            "rx_bytes", "rx_msgs", "rx_signed_ok"))
        if not c:
            return 0, min(errors, 65535)
        dropped = c["dropped_loss_out"] + c["dropped_cut_out"]
        sent = max(1, lc["tx_msgs"] + dropped)
        return min(10000, int(10000 * dropped / sent)), min(errors, 65535)

    # -- the clock ----------------------------------------------------------------------

    async def _run_lockstep(self) -> None:
        """Step only as far as granted; mark each granted step; repeat the mark while
        paused; exit after ``idle_exit_s`` wall seconds without a new grant."""
        w = self.world
        dt = w.dt_s
        cpu0 = time.process_time()
        wall0 = self.clock()
        try:
            self.flush(mark=True)
            while not self._stopping.is_set():
                if w.t_s + dt * 0.5 <= self.granted_t_s:
                    while w.t_s + dt * 0.5 <= self.granted_t_s:
                        w.step()
                        if self._delay_in or self._delay_out:
                            self._release_delayed()
                        if len(w.outbox) > 200:
                            self.flush()
                    self.flush(mark=True)
                    # No yield here: the next grant needs this step's telemetry, so the wait
                    # below is the loop pass that reads whatever came in meanwhile.
                    continue
                # the grant's datagram resolves the future: one loop pass, no extra task
                self._granted = asyncio.get_running_loop().create_future()
                try:
                    async with asyncio.timeout(LOCKSTEP_BEACON_S):
                        await self._granted
                except TimeoutError:
                    if self.clock() - self._last_grant_wall >= self.idle_exit_s:
                        log.warning("no lockstep grant for %.0f s: exiting", self.idle_exit_s)
                        self.idle_exit = True
                        return
                    self.mark()  # a lost grant or mark must not stall the pair
        finally:
            self.cpu_s = time.process_time() - cpu0
            self.wall_s = self.clock() - wall0

    async def _run(self) -> None:
        if self.lockstep:
            await self._run_lockstep()
            return
        w = self.world
        wall0 = self.clock()
        cpu0 = time.process_time()
        pace = w.speedup
        self._wall0, self._t0 = wall0, w.t_s
        try:
            while not self._stopping.is_set():
                if w.speedup != pace:  # SIM_SPEEDUP set: new pace from here, no jump
                    pace = w.speedup
                    self.speedup = math.inf if pace <= 0 else pace
                    self._wall0, self._t0 = self.clock(), w.t_s
                if math.isinf(self.speedup):
                    self._paced = False
                    for _ in range(MAX_CATCHUP_STEPS // 5):
                        w.step()
                        if self._delay_in or self._delay_out:
                            self._release_delayed()
                        if len(w.outbox) > 20:
                            self.flush()
                    self.flush()
                    await asyncio.sleep(0)
                    continue
                self._paced = True
                if self._advance():
                    self.flush()
                # Asleep until the next step with something to say unprompted (input wakes
                # the loop and first steps the world up to its arrival: _catch_up).
                next_wall = self._wall0 + (self._next_output_t() - self._t0) / self.speedup
                delay = next_wall - self.clock()
                await asyncio.sleep(max(0.0, delay))
        finally:
            self.cpu_s = time.process_time() - cpu0
            self.wall_s = self.clock() - wall0

    def _advance(self, ahead_steps: float = 0.5) -> int:
        """Free running: step the world up to the mission time the wall clock says (at most
        MAX_CATCHUP_STEPS; further behind, the backlog is dropped rather than spiral), a
        step taken when the clock is within ``ahead_steps`` of it (the loop wakes on time,
        so half a step absorbs timer jitter; input takes none: it must not pull telemetry
        ahead of its time)."""
        w = self.world
        dt = w.dt_s
        target = self._t0 + (self.clock() - self._wall0) * self.speedup
        ahead = dt * ahead_steps + 1e-9
        steps = 0
        while w.t_s + dt - ahead <= target and steps < MAX_CATCHUP_STEPS:
            w.step()
            if self._delay_in or self._delay_out:
                self._release_delayed()
            steps += 1
        if steps >= MAX_CATCHUP_STEPS and w.t_s + dt - ahead <= target:
            self.overruns += 1
            self._wall0, self._t0 = self.clock(), w.t_s
        return steps

    def _catch_up(self) -> None:
        """Before input is handed to the world: its steps up to now, so a command takes
        effect at the mission time it arrived (their output goes with the replies)."""
        if self._paced and not self._stopping.is_set():
            self._advance(ahead_steps=0.0)

    def _next_output_t(self) -> float:
        """The mission time of the next step that says something without being asked: the
        next stream due or delayed frame released, at most MAX_QUIET_S ahead (then what
        the steps between decided, a take-off complete or a judgement, goes out)."""
        w = self.world
        wake = min(w.streams.earliest_s, w.t_s + MAX_QUIET_S)
        if self._delay_in:
            wake = min(wake, self._delay_in[0][0])
        if self._delay_out:
            wake = min(wake, self._delay_out[0][0])
        return max(w.t_s + w.dt_s, wake)

    # -- figures ------------------------------------------------------------------------

    def stats(self) -> dict[str, Any]:
        """Counters of the links, the world and the fault plan."""
        links: Counter[str] = Counter()
        for ln in self.links:
            links.update(ln.counters)
        faults: Counter[str] = Counter()
        for c in self.world.faults.counters.values():
            faults.update(c)
        return {
            "t_s": self.world.t_s, "links": dict(links), "world": dict(self.world.counters),
            "faults": dict(faults), "overruns": self.overruns,
            "encode_errors": sum(e.errors for e in self.encoders),
        }


def _load(mission: Mission | str | Path) -> Mission:
    return mission if isinstance(mission, Mission) else load_mission(mission)


class _JsonLines:
    def __init__(self, path: str | Path) -> None:
        self.fh: IO[str] = open(path, "a", encoding="utf-8")  # noqa: SIM115 (closed in close)

    def __call__(self, record: dict[str, Any]) -> None:
        self.fh.write(json.dumps(record, sort_keys=True) + "\n")
        self.fh.flush()

    def close(self) -> None:
        self.fh.close()


@contextlib.asynccontextmanager
async def run_fleet(
    mission: Mission | str | Path,
    *,
    link: str = "udp",
    host: str = "127.0.0.1",
    ports: Sequence[int] | None = None,
    base_port: int | None = None,
    flavour: str | None = None,
    speedup: float = 1.0,
    seed: int | None = None,
    faults: Sequence[Fault] = (),
    signing_key: str | bytes | None = None,
    event_log: str | Path | None = None,
    clock: Callable[[], float] = time.monotonic,
    wall_epoch_s: float | None = None,
    lockstep: bool = False,
    idle_exit_s: float = LOCKSTEP_IDLE_EXIT_S,
) -> AsyncIterator[FleetRunner]:
    """Start a fleet in this event loop; stops it (sockets closed, task ended) on exit."""
    m = _load(mission)
    world = World(m, flavour=flavour, seed=seed, faults=faults,
                  speedup=0.0 if math.isinf(speedup) else speedup, wall_epoch_s=wall_epoch_s)
    sink = _JsonLines(event_log) if event_log is not None else None
    if sink is not None:
        world.event_sinks.append(sink)
    key = signing_key if signing_key is not None else m.signing_key
    runner = FleetRunner(world, link=link, host=host, ports=ports, base_port=base_port,
                         speedup=speedup, signing_key_text=key, clock=clock,
                         lockstep=lockstep, idle_exit_s=idle_exit_s)
    try:
        await runner.start()
        yield runner
    finally:
        await runner.stop()
        if sink is not None:
            sink.close()
