"""``occupy run``: the closed loop over MAVLink, the run folder and the report.

The service wires the parts together and owns the clock; the maths and the decisions live
in the planner (transport-free) and the links convert at the edge. Each planning cycle
(default 10 Hz of mission time): snapshots of every vehicle and the track table become the
planner's plain inputs; its decision becomes setpoints streamed by the links, mode changes,
take-offs and weapon releases (each its own task, so a slow command never stalls the loop);
the cycle is recorded and published to the dashboard and the bus.

With no ``--connect`` the bundled SITL fleet is started as a subprocess on free loopback
ports and stopped at the end.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import functools
import json
import logging
import math
import operator
import os
import signal
import sys
import time
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .clock import AnyClock, LockstepClock, MissionClock, settle
from .latency import TurnRates, fleet_lead_s, max_turn_rate_rps, measured_at, predict
from .link.convert import Track, track_from_report
from .link.station import CommandError, GroundStation, VehicleSnapshot
from .link.transport import LinkUrlError, parse_link_url
from .mission import Mission, load_mission
from .planner import Decision, Phase, Planner, Setpoint, TrackState, VehicleState
from .ports import free_udp_ports
from .protocol import (
    LOCKSTEP_BEACON_S,
    LOSS_BY_JUDGEMENT,
    RELEASE_RESULTS,
    Judgement,
    LossCause,
)
from .record import RunRecorder, default_run_dir
from .runview import WEIGHT_KEYS, Snapshot, Surface
from .scorecard import ExitState, RunScore, decide_outcome, off_boresight_rad
from .scorecard import escaped as target_escaped
from .track_filter import filter_for
from .tracks import (
    RANK_EXTERNAL,
    RANK_SURVEILLANCE,
    RANK_VEHICLE,
    Rejection,
    TrackBounds,
    TrackTable,
    designated_target,
    track_id_from_name,
)

log = logging.getLogger(__name__)

_DISCOVERY_TIMEOUT_S = 30.0


class RunError(Exception):
    """A run that cannot start (bad link, no vehicles); the message says what to fix."""


@dataclass
class RunOptions:
    mission_path: str
    connect: list[str] = field(default_factory=list)
    backend: str = "pymavlink"
    speedup: float = 1.0  # a cap in lockstep (inf: as fast as both sides can)
    lockstep: bool | None = None  # None: lockstep exactly when flying the bundled fleet
    seed: int | None = None  # the bundled fleet's seed (default: the mission's)
    fleet_idle_exit_s: float = 30.0  # a lockstepped bundled fleet without grants exits then
    headless: bool = False
    out_dir: Path | None = None
    signing_key: str | None = None
    flavour: str | None = None
    mqtt: str | None = None
    mqtt_ca: str | None = None
    no_adsb: bool = False
    track_id: str | None = None  # the target's track id (default: the mission's enemy)
    adsb_sources: list[int] = field(default_factory=list)  # besides our own vehicles
    surveillance_sources: list[str] = field(default_factory=list)  # MQTT sources/<name>/
    fleet_args: list[str] = field(default_factory=list)
    max_duration_s: float | None = None
    discovery_timeout_s: float = _DISCOVERY_TIMEOUT_S


@dataclass
class ReleaseEntry:
    sysid: int
    t_s: float
    range_m: float
    P: float
    m: float
    hit: bool | None = None
    error: str | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"sysid": self.sysid, "t_s": round(self.t_s, 2), "range_m": round(self.range_m, 1),
                "P": round(self.P, 4), "m": int(self.m), "hit": self.hit,
                **({"error": self.error} if self.error else {})}


class Engagement:
    """One run: the loop and its bookkeeping. Build with :func:`run_mission`.

    It publishes ``snapshot`` (:class:`~.runview.Snapshot`) to the operator surfaces and
    is their :class:`~.runview.RunControl`.
    """

    def __init__(self, mission: Mission, options: RunOptions, recorder: RunRecorder,
                 clock: AnyClock) -> None:
        self.mission = mission
        self.options = options
        self.recorder = recorder
        self.clock = clock
        self.planner = Planner(mission)
        self.tracks = TrackTable(
            coast_s=2.0, drop_s=max(10.0, mission.planner.track_timeout_s),
            target_id=designated_target(mission, options.track_id),
            bounds=TrackBounds.for_mission(mission), on_event=self.event,
            observers_xy=[(u.x_m, u.y_m) for u in mission.uavs],
            track_filter=filter_for(mission))
        self.snapshot = Snapshot(mission, speedup=clock.speedup, lockstep=clock.lockstep)
        self.listeners: list[Callable[[Snapshot], None]] = []
        self.backend: Any = None
        self.releases: list[ReleaseEntry] = []
        self.losses: list[dict[str, Any]] = []
        self._lost: set[int] = set()
        self._shot_down: dict[int, float] = {}
        # A vehicle silent this long (mission s) is lost; a shorter gap is a link drop.
        self.loss_after_s = 10.0
        self._silent_since: dict[int, float] = {}
        self.link_drops: list[dict[str, Any]] = []
        self.missiles = {u.sysid: self.mission.ours.missiles for u in mission.uavs}
        self.destroyed_tracks: set[int] = set()
        self.kill_t: float | None = None
        self.outcome: str | None = None
        self.score = RunScore.for_mission(mission)  # the ground station's view
        self._uav_index = {u.sysid: k for k, u in enumerate(mission.uavs)}
        self._view_xyz = np.full((len(mission.uavs), 3), np.nan)
        self._view_alive = np.zeros(len(mission.uavs), dtype=bool)
        self._target: TrackState | None = None
        self._engaging: dict[int, asyncio.Task[None]] = {}
        self._engaged: set[int] = set()
        self._engaged_t: dict[int, float] = {}
        self._taking_off: dict[int, asyncio.Task[None]] = {}
        self._tasks: set[asyncio.Task[Any]] = set()
        self._last_cycle_t: float | None = None
        self.cycles = 0
        self.late_cycles = 0
        self.event_count = 0
        self._last_tracks: list[TrackState] = []
        # free running: when each vehicle's fix arrived, as the last plan read them
        self._fix_t_planned: dict[int, float] = {}
        self._fix_arrival: Callable[[], dict[int, float]] | None = None
        self._tracks_t = 0.0  # the time the last cycle asked the track table for
        # planned, not yet recorded: (decision, states, snapshots, t, target)
        self._planned: tuple[Decision, list[VehicleState], dict[int, VehicleSnapshot], float,
                             TrackState | None] | None = None
        # what a link's latency hides, predicted (latency.py): one-way latency per vehicle
        # (TIMESYNC), their turn rates, and how long after planning the fleet flies a plan
        self._latency_s: dict[int, float | None] = {}
        self._turns = TurnRates()
        self.lead_s = 0.0
        # the dashboard's trust panel: refreshed once a mission second; the surfaces' own
        # figures (the bus's drops) from their counters()
        self.counter_sources: list[tuple[str, Callable[[], dict[str, Any]]]] = []
        self._trust_t = -math.inf

    # -- events -----------------------------------------------------------------------
    def event(self, record: dict[str, Any]) -> None:
        record.setdefault("t_s", round(self.clock.now(), 3))
        self.recorder.event(record)
        self.snapshot.events.append(record)
        del self.snapshot.events[:-200]
        self.event_count += 1
        self.snapshot.event_count = self.event_count
        kind, sysid = record.get("event"), record.get("sysid")
        if kind == "link_lost" and isinstance(sysid, int) and sysid in self.missiles:
            self.link_drops.append({"sysid": sysid, "t_s": record["t_s"]})
            if sysid not in self._shot_down:
                self._silent_since.setdefault(sysid, self.clock.now())
        elif kind == "link_regained" and isinstance(sysid, int):
            self._silent_since.pop(sysid, None)

    def on_judgement(self, sysid: int, kind: Judgement, t_s: float, value: int) -> None:
        """A referee judgement (structured, from the link the vehicle was discovered on;
        STATUSTEXT is only logged)."""
        if sysid not in self.missiles:
            return
        fleet_t_s = t_s
        if not self.clock.lockstep:
            t_s = self.clock.now()  # free running: the fleet's clock is not ours
        record: dict[str, Any] = {"event": "judgement", "t_s": round(t_s, 3), "sysid": sysid,
                                  "judgement": kind.value, "fleet_t_s": round(fleet_t_s, 3)}
        if value:
            record["range_m"] = value
        self.event(record)
        self.score.judged(kind.value, sysid, t_s, float(value) if value else None)
        hit = RELEASE_RESULTS.get(kind)
        if hit is not None:
            self._judge_release(sysid, hit)
        if kind is Judgement.TARGET_DESTROYED:
            if self.snapshot.decision is not None and self.snapshot.decision.track_id is not None:
                self.destroyed_tracks.add(self.snapshot.decision.track_id)
                # Stop coasting it; the planner keeps seeing it once, marked destroyed.
                self.tracks.remove(self.snapshot.decision.track_id)
            if self.kill_t is None:
                self.kill_t = t_s
        cause = LOSS_BY_JUDGEMENT.get(kind)
        if cause is not None:
            self._shot_down[sysid] = t_s
            self._record_loss(sysid, cause, t_s)

    def _judge_release(self, sysid: int, hit: bool) -> None:
        for entry in reversed(self.releases):
            if entry.sysid == sysid and entry.hit is None:
                entry.hit = hit
                self.event({"event": "release_judged", "sysid": sysid, "hit": hit})
                return

    def _record_loss(self, sysid: int, cause: LossCause, t_s: float | None = None) -> None:
        """``t_s``: when it was lost (default: since it fell silent, else now)."""
        if sysid in self._lost or sysid not in self.missiles:
            return
        self._lost.add(sysid)
        silent = self._silent_since.pop(sysid, self.clock.now())
        since = silent if t_s is None else t_s
        self.losses.append({"sysid": sysid, "t_s": round(since, 2), "cause": cause.value})
        self.score.loss(sysid, since, cause)

    def on_track(self, track: Track, reporter: int) -> None:
        if self.options.no_adsb and track.source == "adsb":
            return
        if track.track_id in self.destroyed_tracks:
            return
        # ADS-B only from our own discovered vehicles, or a named surveillance source.
        if reporter in self.missiles and reporter in self.backend.vehicles:
            rank = RANK_VEHICLE
        elif reporter in self.options.adsb_sources:
            rank = RANK_SURVEILLANCE
        else:
            self.tracks.refuse(track, Rejection.UNTRUSTED_SOURCE, f"reported by {reporter}")
            return
        # dated when measured: our vehicle relays it a link's latency late
        now = self.clock.arrival_s()
        self.tracks.update(track, measured_at(now, self._latency_s.get(reporter)), now,
                           rank=rank)

    def external_track(self, track_id: str, body: dict[str, Any],
                       source: str | None = None) -> str | None:
        """A track from the bus (``tracks/<id>``, or ``sources/<source>/tracks/<id>`` from a
        surveillance source): JSON with lat/lon/alt and velocity."""
        ident = track_id_from_name(track_id)
        try:
            lat, lon = float(body["lat_deg"]), float(body["lon_deg"])
            alt = None if body.get("alt_m") is None else float(body["alt_m"])
            if "heading_deg" in body and "speed_mps" in body:
                heading, speed = float(body["heading_deg"]), float(body["speed_mps"])
            else:
                v_north, v_east = float(body["v_north_mps"]), float(body["v_east_mps"])
                heading = math.degrees(math.atan2(v_east, v_north)) % 360.0
                speed = math.hypot(v_north, v_east)
        except (KeyError, TypeError, ValueError) as exc:
            return f"track needs lat_deg, lon_deg and heading_deg+speed_mps or " \
                   f"v_north_mps+v_east_mps: {exc}"
        track = track_from_report(self.mission.origin, ident, lat, lon, alt, heading, speed,
                                  str(body.get("callsign", track_id)),
                                  "mqtt" if source is None else f"mqtt/{source}")
        if track is None:
            return "track values out of range"
        # A named source is trusted only when named (--surveillance-source, the bundled
        # fleet's radar); the plain bus ranks below it.
        rank = RANK_EXTERNAL
        if source is not None:
            if source not in self.options.surveillance_sources:
                self.tracks.refuse(track, Rejection.UNTRUSTED_SOURCE, f"source {source!r}")
                return f"untrusted surveillance source {source!r}"
            rank = RANK_SURVEILLANCE
        # The report's own time (mission seconds, the clock `state` publishes), so delivery
        # delay does not become position error; without one, its arrival. The table
        # rejects a time from the future or older than the track timeout. In lockstep what
        # arrives during a step is of the step's end (arrival_s), as ADS-B is dated.
        now = self.clock.arrival_s()
        seen_t = body.get("t_s", now)
        if isinstance(seen_t, bool) or not isinstance(seen_t, int | float):
            return f"t_s must be a number of mission seconds, got {seen_t!r}"
        if track.track_id in self.destroyed_tracks:
            return None
        rejected = self.tracks.update(track, float(seen_t), now, rank=rank)
        return None if rejected is None else f"implausible track: {rejected.value}"

    # -- the operator's control (runview.RunControl) -------------------------------------
    def _operator_command(self, command: str, source: str) -> None:
        self.event({"event": "operator_command", "command": command, "source": source})

    def pause(self, source: str) -> None:
        self.planner.pause()
        self._operator_command("pause", source)

    def resume(self, source: str) -> None:
        self.planner.resume()
        self._operator_command("resume", source)

    def abort(self, source: str) -> None:
        self.planner.abort()
        self._operator_command("abort", source)

    def set_weights(self, weights: Mapping[str, float], source: str) -> str | None:
        unknown = sorted(set(weights) - set(WEIGHT_KEYS))
        if unknown:
            return f"set_weights: unknown weight {unknown[0]!r}; known: {', '.join(WEIGHT_KEYS)}"
        try:
            self.planner.set_weights(**weights)
        except ValueError as exc:
            return f"set_weights: {exc}"
        self._operator_command("set_weights", source)
        return None

    def bus_state(self, state: str, detail: str) -> None:
        self.snapshot.bus_state = state
        self.event({"event": "bus", "state": state, **({"detail": detail} if detail else {})})

    # -- tasks ------------------------------------------------------------------------
    def _spawn(self, coro: Any, name: str) -> asyncio.Task[Any]:
        task = asyncio.create_task(coro, name=name)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    async def _engage(self, vehicle: Any) -> None:
        try:
            await vehicle.engage()
            self._engaged.add(vehicle.sysid)
            self._engaged_t[vehicle.sysid] = self.clock.now()  # heartbeats may lag the ACK
            self.event({"event": "engaged", "sysid": vehicle.sysid})
        except CommandError as exc:
            self.event({"event": "engage_failed", "sysid": vehicle.sysid, "error": str(exc)})
            await self.clock.sleep(2.0)  # retry on a later cycle
        finally:
            self._engaging.pop(vehicle.sysid, None)

    async def _takeoff(self, vehicle: Any) -> None:
        try:
            await vehicle.takeoff(self.mission.uav_by_sysid(vehicle.sysid).alt_m)
            self.event({"event": "takeoff", "sysid": vehicle.sysid})
        except CommandError as exc:
            self.event({"event": "takeoff_failed", "sysid": vehicle.sysid, "error": str(exc)})
            await self.clock.sleep(3.0)
        finally:
            self._taking_off.pop(vehicle.sysid, None)

    async def _release(self, vehicle: Any, entry: ReleaseEntry) -> None:
        try:
            await vehicle.release(self.mission.sim.weapon_channel)
            self.event({"event": "release", **entry.as_dict()})
        except CommandError as exc:
            entry.error = str(exc)
            entry.hit = False
            self.event({"event": "release_failed", "sysid": vehicle.sysid, "error": str(exc)})

    # -- the cycle --------------------------------------------------------------------
    async def until_fresh(self, next_t: float, early_s: float, late_s: float) -> bool:
        """Free running: wait until every live vehicle has a fix newer than those the last
        plan read, from ``early_s`` before ``next_t`` (mission s) to ``late_s`` after it.
        True: fresh telemetry; False: the deadline, or ``next_t`` itself with a backend that
        cannot say (MAVSDK)."""
        clock = self.clock
        next_fix = getattr(self.backend, "next_fix", None)
        earliest_t, deadline_t = next_t - early_s, next_t + late_s
        if next_fix is None or self._fix_arrival is None:
            await asyncio.sleep(max(next_t - clock.now(), 0.0) / clock.speedup)
            return False
        while True:
            now = clock.now()
            if now >= deadline_t:
                return False
            if now < earliest_t:
                await asyncio.sleep((earliest_t - now) / clock.speedup)
                continue
            if self._telemetry_fresh():
                return True
            # resolved by the datagram that brings a fix: no poll, no extra task
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout((deadline_t - now) / clock.speedup):
                    await next_fix()

    def _telemetry_fresh(self) -> bool:
        planned = self._fix_t_planned
        arrived = self._fix_arrival() if self._fix_arrival is not None else {}
        return all(t > planned.get(sysid, -math.inf) for sysid, t in arrived.items()
                   if sysid in self.missiles and sysid not in self._lost)

    def _vehicle_states(self) -> tuple[list[VehicleState], dict[int, VehicleSnapshot]]:
        states, snaps = [], {}
        every = self.backend.snapshots()
        missiles = self.missiles
        lost_for_good = self._lost_for_good()  # once per cycle, not per vehicle
        latency = self._latency_s
        for sysid, snap in every.items():
            if sysid in missiles:
                latency[sysid] = snap.latency_s
        # Each fix flown on to when the fleet flies this plan: its age plus the uplink's
        # latency (course setpoints are increments on the heading; latency.py says why).
        lead_s = self.lead_s = fleet_lead_s(latency.values())
        bank_rad, turns = self.mission.airframe.bank_max_rad, self._turns
        for sysid, snap in every.items():
            if sysid not in missiles:
                continue
            snaps[sysid] = snap
            p = snap.position
            if p is None:
                continue
            turn = turns.rate(sysid, p.t_boot_s, p.theta_rad,
                              max_turn_rate_rps(p.v_mps, bank_rad))
            x_m, y_m, alt_m, theta = predict(p.x_m, p.y_m, p.alt_m, p.theta_rad, p.v_mps,
                                             p.climb_mps, turn, snap.fix_age_s + lead_s)
            states.append(VehicleState(
                sysid, x_m, y_m, alt_m, theta, p.v_mps, snap.armed,
                snap.airborne, snap.link_ok and sysid not in lost_for_good, snap.guided,
                missiles[sysid], gps_ok=snap.gps_ok,
            ))
        return states, snaps

    def _lost_for_good(self) -> set[int]:
        return set(self._shot_down)

    def _track_states(self, t_s: float) -> list[TrackState]:
        # Only the designated target reaches the planner; other tracks are shown and counted.
        engaged = self.tracks.engaged(t_s)
        self._tracks_t = t_s  # the shown tracks are for people: record() takes them
        out = [] if engaged is None else [TrackState(
            engaged.track.track_id, engaged.track.x_m, engaged.track.y_m, engaged.track.alt_m,
            engaged.track.theta_rad, engaged.track.v_mps, engaged.age_s)]
        # A destroyed target stops being reported; the planner is told it is destroyed.
        last = self.snapshot.decision.track_id if self.snapshot.decision else None
        for track_id in self.destroyed_tracks:
            if all(t.track_id != track_id for t in out) and last == track_id:
                prev = next((t for t in self._last_tracks if t.track_id == track_id), None)
                if prev is not None:
                    out.append(TrackState(prev.track_id, prev.x_m, prev.y_m, prev.alt_m,
                                          prev.theta_rad, prev.v_mps, 0.0, destroyed=True))
        out = [TrackState(t.track_id, t.x_m, t.y_m, t.alt_m, t.theta_rad, t.v_mps, t.age_s,
                          destroyed=True) if t.track_id in self.destroyed_tracks else t
               for t in out]
        self._last_tracks = out
        return out

    def cycle(self) -> Decision:
        """One planning cycle: :meth:`plan` (decide and send), then :meth:`record`."""
        decision = self.plan()
        self.record()
        return decision

    def plan(self) -> Decision:
        """Plan for now and send the decision (setpoints now, commands as tasks); what
        :meth:`decide_outcome` reads is up to date. :meth:`record` must follow before the
        next plan (lockstep runs it after the grant, while the fleet steps)."""
        t = self.clock.now()
        if self._fix_arrival is not None:
            self._fix_t_planned = self._fix_arrival()
        states, snaps = self._vehicle_states()
        self.tracks.observe((v.x_m, v.y_m) for v in states if v.link_ok)
        tracks = self._track_states(t + self.lead_s)  # the target when the fleet flies it
        decision = self.planner.plan(states, tracks, t)
        for text in decision.events:
            self.event({"event": "planner", "t_s": round(t, 3), "text": text})
        self._apply(decision, snaps)
        target = next((tr for tr in tracks if tr.track_id == decision.track_id), None)
        self._view(states, target)
        self._planned = (decision, states, snaps, t, target)
        return decision

    def record(self) -> None:
        """The planned cycle's bookkeeping: the scorecard, the snapshot and its listeners,
        cycles.jsonl. Nothing here is sent or changes what the fleet does next."""
        if self._planned is None:
            return
        decision, states, snaps, t, target = self._planned
        self._planned = None
        self._bookkeep(decision, states, t, target)
        self.snapshot.tracks = [(e.track, e.age_s, e.coasting)
                                for e in self.tracks.shown(self._tracks_t)]
        self.snapshot.t_s, self.snapshot.wall_s = t, self.clock.wall_elapsed()
        self.snapshot.decision, self.snapshot.vehicles = decision, snaps
        self.snapshot.release_count, self.snapshot.loss_count = len(self.releases), len(
            self.losses)
        if t - self._trust_t >= 1.0:
            self._trust_t = t
            self.snapshot.trust = self.trust_view()
        self.recorder.cycle(cycle_record(decision, states, target))
        for listener in self.listeners:
            try:
                listener(self.snapshot)
            except Exception:
                log.exception("snapshot listener failed")
        self.cycles += 1

    def _apply(self, decision: Decision, snaps: dict[int, VehicleSnapshot]) -> None:
        vehicles = self.backend.vehicles
        fresh: list[tuple[Any, Setpoint]] = []
        for sp in decision.setpoints:
            vehicle = vehicles.get(sp.sysid)
            if vehicle is None:
                continue
            snap = snaps.get(sp.sysid)
            if (snap is not None and not snap.guided and sp.sysid in self._engaged
                    and snap.link_ok and decision.t_s - self._engaged_t[sp.sysid] > 2.0):
                # The autopilot left our guidance (PX4 offboard loss, a pilot's switch):
                # take it back on this cycle.
                self._engaged.discard(sp.sysid)
                self.event({"event": "guidance_lost", "sysid": sp.sysid, "mode": snap.mode})
            if decision.phase is Phase.ARM_TAKEOFF and snap is not None and not (
                    snap.armed and snap.airborne):
                if sp.sysid not in self._taking_off:
                    self._taking_off[sp.sysid] = self._spawn(self._takeoff(vehicle),
                                                             f"takeoff {sp.sysid}")
                continue
            fresh.append((vehicle, sp))
            if sp.sysid not in self._engaged and sp.sysid not in self._engaging:
                self._engaging[sp.sysid] = self._spawn(self._engage(vehicle), f"engage {sp.sysid}")
        self.backend.set_setpoints(fresh)
        for rel in decision.releases:
            vehicle = vehicles.get(rel.sysid)
            if vehicle is None or self.missiles.get(rel.sysid, 0) <= 0:
                continue
            self.missiles[rel.sysid] -= 1
            entry = ReleaseEntry(rel.sysid, decision.t_s, rel.range_m, rel.P, rel.m)
            self.releases.append(entry)
            self._spawn(self._release(vehicle, entry), f"release {rel.sysid}")

    def _bookkeep(self, decision: Decision, states: list[VehicleState], t: float,
                  target: TrackState | None) -> None:
        """The ground station's view of the run's figures (gcs_occupy.scorecard)."""
        dt = 0.0 if self._last_cycle_t is None else t - self._last_cycle_t
        self._last_cycle_t = t
        tgt = None if target is None or target.destroyed else (
            target.x_m, target.y_m, target.theta_rad, target.alt_m)
        self.score.update(dt, self._view_xyz, self._view_alive, tgt)
        if self.score.time_to_occupy_s is None and target is not None and decision.uavs:
            by_id = {v.sysid: v for v in states}
            uavs = [u for u in decision.uavs if u.sysid in by_id]
            if uavs:
                xy = np.array([(by_id[u.sysid].x_m, by_id[u.sysid].y_m) for u in uavs])
                theta = np.array([by_id[u.sysid].theta_rad for u in uavs])
                off = off_boresight_rad(xy, theta, np.array([target.x_m, target.y_m]))
                self.score.cycle(t, np.array([u.distance_m for u in uavs]),
                                 np.array([u.m for u in uavs]), off,
                                 np.array([u.P for u in uavs]))

    def _view(self, states: list[VehicleState], target: TrackState | None) -> None:
        """Where our vehicles and the target are as this cycle saw them."""
        index = self._uav_index
        xyz, alive = self._view_xyz, self._view_alive
        xyz[:] = np.nan
        alive[:] = False
        for v in states:
            k = index[v.sysid]
            xyz[k] = (v.x_m, v.y_m, v.alt_m)
            alive[k] = v.link_ok
        self._target = target

    def decide_outcome(self, decision: Decision) -> str | None:
        t = decision.t_s
        for sysid, since in list(self._silent_since.items()):
            if t - since >= self.loss_after_s:
                self._record_loss(sysid, LossCause.LINK_LOST)  # also forgets the silence
        live = [s for s in self.missiles if s not in self._lost]
        # Missiles in flight (released, not yet judged) still count: the judgement follows.
        in_flight = sum(1 for r in self.releases if r.hit is None)
        tg = self._target
        escaped = False
        if tg is not None and not tg.destroyed:
            # where the live ones were seen this cycle (rows of plain floats: a few UAVs)
            rows = self._view_xyz.tolist()
            seen = [rows[k][:2] for k in (self._uav_index[s] for s in live)]
            live_xy = np.array([xy for xy in seen if xy[0] == xy[0] and xy[1] == xy[1]],
                               dtype=float).reshape(-1, 2)
            escaped = target_escaped(
                live_xy, (tg.x_m, tg.y_m, tg.theta_rad, tg.v_mps),
                self.mission.airframe.v_max_mps, self.mission.sim.surveillance_range_m,
                self.mission.enemy.motion)
        state = ExitState(
            t_s=t, duration_s=self.options.max_duration_s or self.mission.duration_s,
            aborted=decision.phase is Phase.ABORT, kill_t_s=self.kill_t,
            uavs=len(self.missiles) if self.losses else 0, lost=len(self._lost),
            missiles_left=sum(self.missiles[s] for s in live) + in_flight, escaped=escaped)
        outcome = decide_outcome(state)
        return None if outcome is None else outcome.value

    def report(self, outcome: str) -> dict[str, Any]:
        wall = max(self.clock.wall_elapsed(), 1e-9)
        view = self.score.as_dict()
        return {
            "mission": self.mission.name,
            "outcome": outcome,
            "time_to_occupy_s": view["time_to_occupy_s"],
            "kill_t_s": None if self.kill_t is None else round(self.kill_t, 2),
            "releases": [r.as_dict() for r in self.releases],
            "losses": self.losses,
            "link_drops": self.link_drops,
            **{k: view[k] for k in TRUTH_FIGURES},
            "figures_from": {k: "ground_station" for k in TRUTH_FIGURES},
            "ground_station": view,
            "mission_time_s": round(self.clock.now(), 2),
            "wall_time_s": round(wall, 2),
            "time_factor": round(self.clock.now() / wall, 2),
            "speedup": "max" if math.isinf(self.clock.speedup) else self.clock.speedup,
            "lockstep": self.clock.lockstep,
            "cycles": self.cycles,
            "late_cycles": self.late_cycles,
            "late_fraction": round(self.late_cycles / max(self.cycles, 1), 4),
            "backend": self.options.backend,
            "tracks": self.tracks.counters(),
            "trust": {} if self.backend is None else self.backend.trust_counters(),
        }

    def trust_view(self) -> dict[str, dict[str, Any]]:
        """What was refused or dropped, by whom (the snapshot's ``trust``): the links', the
        track table's and each surface's counters, as the report gives them."""
        view: dict[str, dict[str, Any]] = {
            "link": {} if self.backend is None else self.backend.trust_counters(),
            "tracks": self.tracks.counters()}
        for name, counters in self.counter_sources:
            try:
                view[name] = counters()
            except Exception:  # a surface's figures never cost the run a cycle
                log.exception("the %s's counters failed", name)
        return view


TRUTH_FIGURES = ("min_separation_m", "sector_exposure_s", "max_continuous_sector_exposure_s",
                 "sector_exposure_by_uav_s", "max_continuous_sector_exposure_by_uav_s")
"""Figures both views measure: the referee's (true geometry) is reported when there is one."""


def merge_truth(report: dict[str, Any], truth_path: Path) -> None:
    """Put the referee's scorecard (the bundled fleet's ``truth.json``) in the report: its
    figures replace the ground station's where both exist, and both are kept."""
    try:
        truth = json.loads(truth_path.read_text())
    except (OSError, ValueError):
        return
    if not isinstance(truth, dict):
        return
    report["referee"] = truth
    for key in TRUTH_FIGURES:
        if key in truth:
            report[key] = truth[key]
            report["figures_from"][key] = "referee"


_UAV_FIELDS = ("Ta", "Tr", "Tv", "Tsd", "S", "threat", "W", "P", "F", "best_P", "placeholder_P")
_uav_fields = operator.attrgetter(*_UAV_FIELDS)
_UAV_DIGITS = (4,) * len(_UAV_FIELDS)
_VEHICLE_DIGITS = (1, 1, 1, 4, 1)


def _finite(values: list[float]) -> list[float | None]:
    """``values`` with NaN/inf as None (JSON null); a copy only when there are any."""
    total = sum(values)
    if total - total == 0.0:  # all finite (the sum of finite values is finite here)
        return values  # type: ignore[return-value]
    return [v if v - v == 0.0 else None for v in values]


def _pt(p: tuple[float, float] | None) -> list[float | None] | None:
    if p is None:
        return None
    return _finite([round(p[0], 1), round(p[1], 1)])


def cycle_record(decision: Decision, states: list[VehicleState],
                 target: TrackState | None = None) -> dict[str, Any]:
    """One line of cycles.jsonl; ``target`` is the track the planner used this cycle.

    Values are rounded here and NaN/inf become None (null) as they are built, so the
    recorder's JSON encoding never has to fall back to walking the record (at 10 Hz for
    every UAV this is the loop's largest pure-Python cost after the planner); the
    rounding runs through ``map(round, ...)`` to stay out of Python-level calls.
    """
    uavs: dict[str, Any] = {}
    for u in decision.uavs:
        rec: dict[str, Any] = {"role": u.role, "task": u.task, "m": int(u.m),
                               "distance_m": _finite([round(u.distance_m, 1)])[0]}
        rec.update(zip(_UAV_FIELDS, _finite(list(map(round, _uav_fields(u), _UAV_DIGITS))),
                       strict=True))
        rec["pseudo_point"] = _pt(u.pseudo_xy_m)
        rec["best_point"] = _pt(u.best_xy_m)
        rec["placeholder"] = _pt(u.placeholder_xy_m)
        uavs[str(u.sysid)] = rec
    return {
        "t_s": _finite([round(decision.t_s, 3)])[0], "phase": decision.phase.value,
        "leader": decision.leader_sysid, "track": decision.track_id,
        "target": None if target is None else _finite(list(map(
            round, (target.x_m, target.y_m, target.theta_rad, target.v_mps), (1, 1, 4, 1)))),
        "uavs": uavs,
        "vehicles": {str(s.sysid): _finite(list(map(
            round, (s.x_m, s.y_m, s.alt_m, s.theta_rad, s.v_mps), _VEHICLE_DIGITS)))
            for s in states},
        "setpoints": {str(sp.sysid): {
            "course_rad": _finite([round(sp.course_rad, 4)])[0],
            "speed_mps": _finite([round(sp.speed_mps, 1)])[0],
            "alt_m": _finite([round(sp.alt_m, 1)])[0], "lead": _pt(sp.lead_xy_m),
            "aim": _pt(sp.aim_xy_m), "task": sp.task, "loiter": sp.loiter}
            for sp in decision.setpoints},
        "releases": [{"sysid": rel.sysid, "range_m": _finite([round(rel.range_m, 1)])[0],
                      "P": _finite([round(rel.P, 4)])[0], "m": int(rel.m)}
                     for rel in decision.releases],
    }


# -- free running ------------------------------------------------------------------------
class LateThrottle:
    """Free running against the bundled fleet: when more than ``limit`` of the last
    ``window`` cycles were late, the run slows down (fleet and clock) instead of flying a
    broken mission."""

    def __init__(self, window: int = 20, limit: float = 0.2) -> None:
        self.window = window
        self.limit = limit
        self._late: collections.deque[bool] = collections.deque(maxlen=window)

    def note(self, late: bool) -> bool:
        """Record one cycle; True when the speed-up should be lowered now."""
        self._late.append(late)
        if len(self._late) == self.window and sum(self._late) > self.limit * self.window:
            self._late.clear()
            return True
        return False


def lower_speedup(run: Engagement, clock: MissionClock) -> None:
    """Halve the speed-up (not below 1x): SIM_SPEEDUP on the bundled fleet (one world: one
    vehicle's parameter paces them all), then our clock."""
    new = max(1.0, clock.speedup / 2.0)
    sysid = next(iter(sorted(run.backend.vehicles)), None)
    set_param = getattr(run.backend, "set_param", None)
    if sysid is None or set_param is None or not set_param(sysid, "SIM_SPEEDUP", new):
        return
    run.event({"event": "speedup_lowered", "from": clock.speedup, "to": new,
               "late_fraction": round(run.late_cycles / max(run.cycles, 1), 4)})
    clock.set_speedup(new)
    run.snapshot.speedup = new


# -- lockstep ----------------------------------------------------------------------------
LOCKSTEP_STALL_S = 30.0
"""Wall seconds without a step mark before a lockstepped run gives up on the fleet."""


class Stopped(Exception):
    """The run was told to stop (a signal) while it waited for the fleet."""


class Lockstep:
    """Grants the bundled fleet one planning period at a time (gcs_occupy.protocol).

    ``step(t)`` paces to the speed-up cap, grants ``t``, waits until every link has marked
    ``t`` (everything the fleet produced up to ``t`` has then been received, in order),
    moves the clock there and lets every woken task send before returning.
    """

    def __init__(self, station: GroundStation, clock: LockstepClock, period_s: float,
                 alive: Callable[[], bool], stopped: Callable[[], bool] = lambda: False
                 ) -> None:
        self.station = station
        self.clock = clock
        self.period_s = period_s
        self.alive = alive
        self.stopped = stopped
        self.steps = 0
        # Awaited with each step's time after the fleet's marks, before the clock moves:
        # the MQTT surveillance sources' marks (operator.MqttSurface.lockstep_gate).
        self.gates: list[Callable[[float], Awaitable[None]]] = []

    async def _marked(self, until_s: float, stall_s: float, regrant: bool) -> float:
        station = self.station
        last_progress = time.monotonic()
        seen = station.marked_until()
        while seen is None or seen < until_s - 1e-6:
            try:
                # the mark's datagram resolves the future: one loop pass, no task
                async with asyncio.timeout(LOCKSTEP_BEACON_S):
                    await station.wait_marked(until_s)
            except TimeoutError:
                if self.stopped():  # Ctrl-C reaches the fleet too: that is no error
                    raise Stopped from None
                if not self.alive():
                    raise RunError("the bundled fleet exited") from None
                if time.monotonic() - last_progress > stall_s:
                    raise RunError(f"no lockstep step mark from the fleet for {stall_s:g} s "
                                   f"(is it running with --lockstep?)") from None
                if regrant:
                    station.grant(until_s)  # a lost grant must not stall the pair
            now_seen = station.marked_until()
            if now_seen != seen:
                last_progress = time.monotonic()
            seen = now_seen
        return seen

    async def start(self, timeout_s: float) -> None:
        """Wait for the first mark on every link (the fleet repeats it while paused); from
        then on what the station sends goes out with the next grant."""
        self.station.hold_sends()
        seen = await self._marked(0.0, timeout_s, regrant=False)
        for gate in self.gates:
            await gate(0.0)
        self.clock.advance_to(seen)

    async def step(self, until_s: float) -> None:
        """Grant ``until_s`` and wait for the fleet to get there."""
        await self.pace(until_s)
        self.grant(until_s)
        await self.wait(until_s)

    async def pace(self, until_s: float) -> None:
        """Sleep as long as the speed-up cap asks before granting ``until_s``."""
        cap = self.clock.speedup
        if math.isfinite(cap):
            await asyncio.sleep(max(0.0, until_s / cap - self.clock.wall_elapsed()))

    def grant(self, until_s: float) -> float:
        """Send the grant (with everything queued before it) and return it as granted, on
        the millisecond grid the wire carries. The caller may work until :meth:`wait`:
        the fleet steps meanwhile."""
        until_s = round(until_s * 1000.0) / 1000.0
        self.clock.granted_s = until_s
        self.station.grant(until_s)
        return until_s

    async def wait(self, until_s: float) -> None:
        """Until the fleet has marked ``until_s``: the clock moves there and every task it
        wakes has run (and queued what it sends) before this returns."""
        until_s = round(until_s * 1000.0) / 1000.0
        seen = await self._marked(until_s, LOCKSTEP_STALL_S, regrant=True)
        for gate in self.gates:
            await gate(until_s)
        self.clock.advance_to(seen)
        self.steps += 1
        await settle()

    async def discover(self, count: int, timeout_s: float) -> list[int]:
        """Step until ``count`` vehicles are known, at most ``timeout_s`` mission seconds."""
        vehicles = self.station.vehicles
        while len(vehicles) < count and self.clock.now() < timeout_s:
            await self.step(self.clock.now() + self.period_s)
        return sorted(vehicles)


# -- the bundled fleet -------------------------------------------------------------------
class BundledFleet:
    """``python -m sim_link`` as a subprocess, ready when it says so, stopped at the end."""

    def __init__(self, mission_path: str, ports: list[int], options: RunOptions,
                 folder: Path) -> None:
        self.truth_path = folder / "truth.json"
        self.args = [sys.executable, "-m", "sim_link", mission_path,
                     *(["--shared"] if len(ports) == 1 else []), "--ports",
                     ",".join(map(str, ports)),
                     "--event-log", str(folder / "fleet_events.jsonl"),
                     "--truth", str(self.truth_path)]
        speed = "max" if math.isinf(options.speedup) else repr(options.speedup)
        self.args += (["--lockstep", "--idle-exit", repr(options.fleet_idle_exit_s)]
                      if options.lockstep else ["--speedup", speed])
        if options.seed is not None:
            self.args += ["--seed", str(options.seed)]
        if options.flavour:
            self.args += ["--flavour", options.flavour]
        if options.signing_key:
            self.args += ["--signing-key", options.signing_key]
        self.args += options.fleet_args
        self.proc: asyncio.subprocess.Process | None = None
        self.lines: list[str] = []

    async def start(self, timeout_s: float = 30.0) -> None:
        self.proc = await asyncio.create_subprocess_exec(
            *self.args, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
            env={**os.environ, "PYTHONUNBUFFERED": "1"})
        assert self.proc.stdout is not None
        async with asyncio.timeout(timeout_s):
            while True:
                line = (await self.proc.stdout.readline()).decode(errors="replace")
                if not line:
                    err = b""
                    if self.proc.stderr is not None:
                        err = await self.proc.stderr.read()
                    raise RunError(f"the bundled fleet exited: {err.decode().strip()}")
                self.lines.append(line.rstrip())
                if line.startswith("ready:"):
                    return

    def alive(self) -> bool:
        return self.proc is not None and self.proc.returncode is None

    async def stop(self) -> None:
        if self.proc is None or self.proc.returncode is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            self.proc.send_signal(signal.SIGTERM)
        try:
            await asyncio.wait_for(self.proc.wait(), 10.0)
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                self.proc.kill()
            # Bounded too: never hang the end of a run on a child that is already gone.
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self.proc.wait(), 5.0)


def _summary(report: dict[str, Any]) -> str:
    hits = sum(1 for r in report["releases"] if r["hit"])
    if not report["lockstep"]:
        pace = f"free running, late cycles {report['late_fraction']:.1%}"
    elif report["speedup"] == "max":
        pace = "lockstep, as fast as it goes"
    else:
        pace = f"lockstep, at most x{report['speedup']}"
    view = report["figures_from"]["min_separation_m"].replace("_", " ")
    lines = [
        f"mission {report['mission']}: {report['outcome']}",
        f"time to occupy: {report['time_to_occupy_s']} s; kill at {report['kill_t_s']} s",
        f"releases: {len(report['releases'])} ({hits} hit); losses: {len(report['losses'])}",
        f"minimum separation: {report['min_separation_m']} m; sector exposure "
        f"{report['sector_exposure_s']} s (longest {report['max_continuous_sector_exposure_s']} s)"
        f", the {view}'s view",
        f"mission time {report['mission_time_s']} s in {report['wall_time_s']} s wall "
        f"(x{report['time_factor']}; {pace})",
    ]
    return "\n".join(lines)


async def run_mission(options: RunOptions,
                      on_ready: Callable[[Engagement], None] | None = None,
                      surfaces: Sequence[Surface] = ()) -> dict[str, Any]:
    """Fly one mission to its end; returns report.json's content (also written to disk).

    ``surfaces`` (the MQTT bus) are opened once the links are up and closed at the end."""
    mission = load_mission(options.mission_path)
    for url in options.connect:
        try:
            parse_link_url(url)
        except LinkUrlError as exc:
            raise RunError(f"--connect {exc}") from None
    if options.backend not in ("pymavlink", "mavsdk"):
        raise RunError(f"unknown backend {options.backend!r} (pymavlink or mavsdk)")
    bundled = not options.connect
    if options.lockstep is None:
        # MAVSDK keeps its own wall-clock timers and threads: it flies free running.
        options.lockstep = bundled and options.backend == "pymavlink"
    if not options.lockstep and math.isinf(options.speedup):
        raise RunError("--speedup max needs lockstep with the bundled fleet; "
                       "a free-running run needs a finite speed-up")
    if bundled and mission.sim.radar:
        # The bundled fleet's radar publishes to our broker, a named surveillance source.
        if not options.mqtt:
            raise RunError(f"the mission reports the target by MQTT radar ([sim] "
                           f"target_source = {mission.sim.target_source!r}): give --mqtt URL, "
                           f"the broker the radar publishes to")
        options.fleet_args = [*options.fleet_args, "--radar-mqtt", options.mqtt,
                              *(["--radar-mqtt-ca", options.mqtt_ca] if options.mqtt_ca else [])]
        if mission.sim.radar_name not in options.surveillance_sources:
            options.surveillance_sources = [*options.surveillance_sources,
                                            mission.sim.radar_name]
    folder = options.out_dir or default_run_dir(mission.name)
    recorder = RunRecorder(folder)
    seed = (mission.sim.seed if options.seed is None else options.seed) if bundled else None
    recorder.keep_inputs(Path(options.mission_path), seed=seed, lockstep=options.lockstep,
                         speedup=options.speedup)
    clock: AnyClock = (LockstepClock(options.speedup) if options.lockstep
                       else MissionClock(options.speedup))
    run = Engagement(mission, options, recorder, clock)
    key = options.signing_key or mission.signing_key
    fleet: BundledFleet | None = None
    opened: list[Surface] = []
    outcome = "interrupted"
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    try:
        if options.backend == "mavsdk":
            from .link.mavsdk_backend import MavsdkStation

            if not isinstance(clock, MissionClock):
                raise RunError("MAVSDK keeps its own wall-clock timers: --backend mavsdk "
                               "flies free running (add --no-lockstep)")
            run.backend = MavsdkStation(mission.origin, clock,
                                        setpoint_rate_hz=mission.planner.setpoint_rate_hz,
                                        on_event=run.event, on_track=run.on_track,
                                        signing_passphrase=key, tlog=recorder.tlog,
                                        on_judgement=run.on_judgement)
        else:
            run.backend = GroundStation(mission.origin, clock, signing_passphrase=key,
                                        setpoint_rate_hz=mission.planner.setpoint_rate_hz,
                                        on_event=run.event, on_track=run.on_track,
                                        tlog=recorder.tlog, on_judgement=run.on_judgement)
        urls = list(options.connect)
        if not urls:
            # pymavlink: the whole fleet on one port (one datagram a step each way, told
            # apart by sysid); MAVSDK: a port per vehicle, as PX4 SITL gives them.
            shared = options.backend == "pymavlink"
            ports = free_udp_ports(1 if shared else len(mission.uavs))
            urls = [f"udpin:127.0.0.1:{p}" for p in ports]
            fleet = BundledFleet(options.mission_path, ports, options, folder)
        for url in urls:
            try:
                await run.backend.add_link(url)
            except OSError as exc:
                raise RunError(f"cannot open {url}: {exc.strerror or exc}") from None
        await run.backend.start()
        if not clock.lockstep:  # free running: cycles start on fresh telemetry
            run._fix_arrival = getattr(run.backend, "fix_arrival", None)
        if fleet is not None:
            await fleet.start()
            if isinstance(clock, MissionClock):
                clock.restart()  # free running: mission time 0 is the fleet's start
        for surface in surfaces:
            run.listeners.append(await surface.open(run, run.snapshot))
            opened.append(surface)
            counters = getattr(surface, "counters", None)  # the bus's (not every surface's)
            if counters is not None:
                run.counter_sources.append((surface.name, counters))
        period = 1.0 / mission.planner.rate_hz
        driver: Lockstep | None = None
        if isinstance(clock, LockstepClock):
            driver = Lockstep(run.backend, clock, period,
                              fleet.alive if fleet is not None else lambda: True, stop.is_set)
            sources = tuple(options.surveillance_sources)
            for surface in opened if sources else ():
                gate = getattr(surface, "lockstep_gate", None)  # the bus's (not every surface)
                if gate is not None:
                    driver.gates.append(functools.partial(gate, sources=sources))
            await driver.start(options.discovery_timeout_s)
            found = await driver.discover(len(mission.uavs), options.discovery_timeout_s)
        else:
            found = await run.backend.wait_for_vehicles(len(mission.uavs),
                                                        options.discovery_timeout_s)
        missing = [u.sysid for u in mission.uavs if u.sysid not in found]
        if not found:
            raise RunError(f"no vehicle answered on {', '.join(urls)} within "
                           f"{options.discovery_timeout_s:g} s")
        if missing:
            run.event({"event": "vehicles_missing", "sysids": missing})
        extra = [s for s in found if s not in run.missiles]
        if extra:
            run.event({"event": "unknown_vehicles_ignored", "sysids": extra})
        if on_ready is not None:
            on_ready(run)
        next_t = clock.now()
        throttle = LateThrottle() if fleet is not None and driver is None else None
        while not stop.is_set():
            if driver is not None:
                decision = run.plan()
                result = run.decide_outcome(decision)
                if result is None:
                    next_s = decision.t_s + period
                    await settle()  # what this cycle sends goes with the grant
                    await driver.pace(next_s)
                    driver.grant(next_s)
                run.record()  # while the fleet steps (the other core)
                if result is not None:
                    outcome = result
                    break
                await driver.wait(next_s)
                continue
            decision = run.cycle()
            result = run.decide_outcome(decision)
            if result is not None:
                outcome = result
                break
            next_t += period
            late = clock.now() > next_t + period
            if late:  # fell behind: say so, do not try to catch up
                run.late_cycles += 1
                run.snapshot.late_fraction = run.late_cycles / max(run.cycles, 1)
                next_t = clock.now()
            if (throttle is not None and throttle.note(late) and clock.speedup > 1.0
                    and isinstance(clock, MissionClock)):
                lower_speedup(run, clock)
                next_t = clock.now()
            # The next cycle starts as soon as every vehicle's next fix is in (from a tenth
            # of a period early to a quarter late), so it plans on telemetry just received
            # rather than up to a period old; the cycles then keep the telemetry's phase.
            # Without one by then (a silent link, MAVSDK), on the period. The loop re-checks
            # ``stop`` each cycle.
            if await run.until_fresh(next_t, 0.1 * period, 0.25 * period):
                next_t = clock.now()
    except Stopped:
        pass  # the outcome stays "interrupted"
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError):
                loop.remove_signal_handler(sig)
        report = run.report(outcome)
        report["run_dir"] = str(folder)
        run.snapshot.outcome = outcome
        run.snapshot.trust = run.trust_view()  # the dashboard's last frame: the final counts
        for task in list(run._tasks):
            task.cancel()
        for surface in opened:
            try:
                report[surface.name] = await surface.close(outcome)
            except Exception:  # a surface's failure never costs the run its report
                log.exception("closing the %s failed", surface.name)
        if run.backend is not None:
            with contextlib.suppress(Exception):
                await run.backend.close()
        if fleet is not None:
            await fleet.stop()
            merge_truth(report, fleet.truth_path)
        recorder.finish(report, _summary(report))
    return report

