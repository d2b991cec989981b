"""The MAVLink shell around the scene, synchronous and socket-free: autopilots + telemetry.

:class:`World` wraps a :class:`~sim_link.scene.Scene` (fleet physics, target, referee,
vehicle faults: ``world.scene``) in what the vehicles say and hear. It is what the asyncio
runner (:mod:`sim_link.fleet`) drives and what tests can drive directly, deterministically:
``world.step(dt)`` advances the scene, then the autopilots' timers and the telemetry
schedule; ``world.receive(i, msg)`` hands a decoded pymavlink message to vehicle ``i``'s
autopilot. Everything the vehicles say accumulates in ``world.outbox`` until the transport
(or a test) takes it with :meth:`World.drain` (as ``(index, name, fields)``) or
:meth:`World.drain_items` (streamed telemetry still packed per message type).

Referee judgements and other notable events go to ``world.events`` (dicts ``{"t_s", "event",
"sysid", ...}``, ``event`` a :class:`gcs_occupy.protocol.Judgement` value for judgements,
also passed to every callable in ``world.event_sinks``) and as STATUSTEXT from the vehicle
concerned. The scene's state (``state``, ``target``, ``referee``, ``t_s``, ``faults``,
``gps_bad``) is readable here as before.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gcs_occupy.mission import Fault, Mission
from gcs_occupy.model import planning_to_geodetic, theta_to_yaw
from gcs_occupy.model.frames import planning_frame

from .autopilot import Autopilot, make_autopilot, tick_conditions
from .faults import FaultPlan
from .physics import FleetState
from .referee import Judgement, Referee
from .scene import FaultNotice, Notice, Scene
from .target import Target
from .telemetry import Builders, Item, Outbound, Streams
from .transport import Batch

log = logging.getLogger(__name__)


class World:
    """The scene as MAVLink vehicles: autopilots, telemetry, judgements said aloud; no I/O."""

    def __init__(
        self,
        mission: Mission,
        *,
        flavour: str | None = None,
        seed: int | None = None,
        faults: Sequence[Fault] = (),
        speedup: float = 1.0,
        wall_epoch_s: float | None = None,
    ) -> None:
        self.mission = mission
        self.scene = Scene(mission, seed=seed, faults=faults)
        self.scene.on_notice = self._report
        self.seed = self.scene.seed
        self.speedup = speedup
        self.wall_epoch_s = time.time() if wall_epoch_s is None else wall_epoch_s
        self.dt_s = self.scene.dt_s
        o = mission.origin
        self.geodetic = planning_frame(o.lat_deg, o.lon_deg, o.alt_m)
        n = self.scene.n
        self.n = n
        self.sysids = self.scene.sysids
        self.index_by_sysid = self.scene.index_by_sysid
        self.home_x_m = self.state.x_m.copy()
        self.home_y_m = self.state.y_m.copy()
        self.home_alt_m = np.zeros(n)
        self.streams = Streams(n, mission.sim.telemetry_rate_hz)
        self.builders = Builders(self)
        self.outbox: list[Item] = []
        self.events: list[dict[str, Any]] = []
        self.event_sinks: list[Callable[[dict[str, Any]], None]] = []
        self.counters: Counter[str] = Counter()
        self._warned: set[str] = set()
        self.link_stats_fn: Callable[[int], tuple[int, int]] | None = None
        self._adsb_t = -1.0
        self._home_geo: dict[int, tuple[tuple[float, float, float],
                                        tuple[float, float, float]]] = {}
        self._adsb: dict[str, Any] = {}
        self.autopilots: list[Autopilot] = [
            make_autopilot(self, k, u, flavour) for k, u in enumerate(mission.uavs)
        ]

    # -- the scene's state ----------------------------------------------------------------

    @property
    def t_s(self) -> float:
        return self.scene.t_s

    @property
    def state(self) -> FleetState:
        return self.scene.state

    @property
    def target(self) -> Target:
        return self.scene.target

    @property
    def referee(self) -> Referee:
        return self.scene.referee

    @property
    def faults(self) -> FaultPlan:
        return self.scene.faults

    @property
    def gps_bad(self) -> np.ndarray:
        return self.scene.gps_bad

    # -- time ---------------------------------------------------------------------------

    @property
    def boot_ms(self) -> int:
        return int(self.t_s * 1000.0) & 0xFFFFFFFF

    def wall_ns(self) -> int:
        return int((self.wall_epoch_s + self.t_s) * 1e9)

    # -- output -------------------------------------------------------------------------

    def emit(self, i: int, name: str, fields: dict[str, Any]) -> None:
        if self.state.alive[i]:
            self.outbox.append((i, name, fields))

    def statustext(self, i: int, text: str, severity: int = 6, force: bool = False) -> None:
        if self.state.alive[i] or force:
            raw = text.encode("ascii", errors="replace")[:50]
            self.outbox.append((i, "STATUSTEXT", {"severity": severity, "text": raw, "id": 0,
                                                  "chunk_seq": 0}))

    def drain(self) -> list[Outbound]:
        """What the vehicles said since the last drain, as ``(index, name, fields)``."""
        out: list[Outbound] = []
        for item in self.drain_items():
            if type(item) is Batch:
                out.extend(item.messages())
            else:
                out.append(item)  # type: ignore[arg-type]
        return out

    def drain_items(self) -> list[Item]:
        """The same, streamed telemetry still packed per message type (:class:`Batch`: the
        fleet's transport encodes it without a fields dict per message)."""
        out, self.outbox = self.outbox, []
        return out

    def send_now(self, i: int, name: str) -> None:
        """Send one instance of a message now (REQUEST_MESSAGE)."""
        self.builders.build(name, np.array([i]), self.outbox)

    def event(self, i: int, kind: str, fields: dict[str, Any]) -> None:
        record = {"t_s": round(self.t_s, 3), "event": kind,
                  "sysid": self.sysids[i] if i >= 0 else 0, **fields}
        self._record(record)

    def _record(self, record: dict[str, Any]) -> None:
        self.events.append(record)
        for sink in self.event_sinks:
            try:
                sink(record)
            except Exception:
                log.exception("event sink failed")

    def _report(self, notice: Notice) -> None:
        """What the scene decided, as the vehicles say it: STATUSTEXT and an event record."""
        if isinstance(notice, Judgement):
            self.statustext(notice.index, notice.text, notice.severity, force=True)
            self._record(notice.record(self.sysids[notice.index]))
            return
        self._fault(notice)

    def _fault(self, f: FaultNotice) -> None:
        if f.kind == "gps_fault":
            self.statustext(f.index, "GPS fault: no fix", 3)
        elif f.kind == "gps_recovered":
            self.statustext(f.index, "GPS recovered: 3D fix", 6)
        self.event(f.index, f.kind, f.fields)

    def count(self, what: str, n: int = 1) -> None:
        self.counters[what] += n

    def count_unknown(self, name: str) -> None:
        self.counters[f"unhandled_{name}"] += 1
        if name not in self._warned:
            self._warned.add(name)
            log.info("ignoring %s messages (not handled by the simulator)", name)

    def link_stats(self, i: int) -> tuple[int, int]:
        """(drop_rate_comm in 0.01 %, errors_comm) for SYS_STATUS."""
        if self.link_stats_fn is None:
            return 0, 0
        return self.link_stats_fn(i)

    # -- input --------------------------------------------------------------------------

    def receive(self, i: int, msg: Any) -> None:
        """Vehicle ``i`` receives a decoded message (already routed and signature-checked)."""
        if not self.state.alive[i]:
            self.count("to_dead_vehicle")
            return
        try:
            self.autopilots[i].handle(msg)
        except Exception:
            name = msg.get_type() if hasattr(msg, "get_type") else type(msg).__name__
            self.count(f"handler_error_{name}")
            if f"error:{name}" not in self._warned:
                self._warned.add(f"error:{name}")
                log.exception("sysid %d: handler for %s failed", self.sysids[i], name)

    def release(self, i: int) -> None:
        self.scene.release(i)  # reported through _report

    # -- geometry helpers ---------------------------------------------------------------

    def to_geodetic(self, x_m: float, y_m: float, alt_m: float) -> tuple[float, float, float]:
        o = self.mission.origin
        lat, lon, amsl = planning_to_geodetic(x_m, y_m, alt_m, o.lat_deg, o.lon_deg, o.alt_m)
        return float(lat), float(lon), float(amsl)

    def home_geodetic(self, i: int) -> tuple[float, float, float]:
        """Vehicle ``i``'s home as (lat, lon, amsl), converted once per home it has."""
        home = (float(self.home_x_m[i]), float(self.home_y_m[i]), float(self.home_alt_m[i]))
        cached = self._home_geo.get(i)
        if cached is None or cached[0] != home:
            cached = self._home_geo[i] = (home, self.to_geodetic(*home))
        return cached[1]

    def adsb_fields(self) -> tuple[int, dict[str, Any]] | None:
        """The scene's report of the target as ADSB_VEHICLE fields (shared by every
        reporting vehicle), with the report's ``seq``; None before the first report."""
        rep = self.scene.target_report()
        if rep is None or not self.mission.sim.adsb:  # [sim] target_source = "radar"
            return None
        if self._adsb_t != rep.seq:
            tg = self.target
            lat, lon, amsl = self.to_geodetic(rep.x_m, rep.y_m, rep.alt_m)
            hdg = round(float(np.degrees(theta_to_yaw(rep.theta_rad))) * 100.0) % 36000
            self._adsb = {
                "ICAO_address": tg.icao_address & 0xFFFFFF, "lat": round(lat * 1e7),
                "lon": round(lon * 1e7), "altitude_type": 1,
                "altitude": round(amsl * 1000.0), "heading": hdg,
                "hor_velocity": min(round(rep.v_mps * 100.0), 65534), "ver_velocity": 0,
                "callsign": tg.name.encode("ascii", errors="replace")[:8], "emitter_type": 7,
                "tslc": 1, "flags": 1 | 2 | 4 | 8 | 16, "squawk": 0,
            }
            self._adsb_t = rep.seq
        return rep.seq, self._adsb

    # -- the step -----------------------------------------------------------------------

    def step(self, dt_s: float | None = None) -> None:
        """Advance the world by ``dt_s`` (default: one physics period)."""
        self.scene.step(dt_s)  # judgements and faults reported through _report
        t = self.t_s
        alive = self.state.alive
        climbed, landed = tick_conditions(self.state)
        for ap, up, c, g in zip(self.autopilots, alive.tolist(), climbed, landed, strict=True):
            if up:
                ap.tick(t, c, g)
        for name, idx in self.streams.due(t, self.state.alive):
            self.builders.build(name, idx, self.outbox)

    def run_for(self, seconds: float) -> None:
        """Step for ``seconds`` of mission time (a test helper)."""
        for _ in range(round(seconds / self.dt_s)):
            self.step()
