"""The in-process runner: the planner in a closed loop with the bundled fleet's scene.

For tests and batch evaluation. It flies the same world as ``occupy run`` against the bundled
fleet (:class:`sim_link.scene.Scene`: the same physics, target motions, referee, faults and
seeded draws), without MAVLink: everything is synchronous, so a run is a pure function of
``(mission, options, seed)``.

Per planning period (``1 / planner.rate_hz``), as the lockstepped ground station does:

* **What the planner sees** - each vehicle as its latest telemetry sample (taken at the
  fleet's ``telemetry_rate_hz``; its GPS health from the scene's ``gps_fault`` windows), and
  the target only through a
  :class:`~gcs_occupy.tracks.TrackTable` fed with the target as the vehicles report it by
  ADS-B (:data:`sim_link.telemetry.ADSB_RATE_HZ`, while some live UAV is within surveillance
  range), extrapolated to the cycle's time. A killed target is reported to the planner as
  destroyed at its last track.
* **What the planner does** - its setpoints are flown the way the PX4 autopilot flies a
  SET_POSITION_TARGET with a lead point and a velocity (or a bare position to loiter
  around): :meth:`sim_link.physics.FleetState.command_target`, the same method the
  autopilot emulation calls, from :data:`OFFBOARD_AFTER_S` after the first setpoint on (the
  ground station's OFFBOARD switch); its releases are judged by the scene's referee at once.
* **When** - the first cycle comes one planning period in (a lockstepped ground station
  plans once the fleet has stepped and reported), then every period.
* **The physics** - ``scene.step()`` at ``sim.physics_rate_hz`` until the next cycle.

The figures come from :mod:`gcs_occupy.scorecard`: the scene's truth (exposure, separation,
releases, losses, the kill), ``time_to_occupy_s`` from the planner's per-UAV values, and the
outcome from :func:`~gcs_occupy.scorecard.decide_outcome` (a kill ends the run
:data:`~gcs_occupy.scorecard.EGRESS_S` after it, as ``occupy run`` does).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sim_link.faults import make_fault
from sim_link.physics import PX4_LOITER_RADIUS_M
from sim_link.scene import Scene
from sim_link.telemetry import ADSB_RATE_HZ

from .link.convert import Track
from .mission import Mission
from .model import planning_to_geodetic
from .model._types import FloatArray, positional_maker
from .model.scalar_frame import scalar_planning_frame
from .planner import (
    Decision,
    Phase,
    Planner,
    Setpoint,
    TrackState,
    VehicleState,
)
from .protocol import Judgement, LossCause, Outcome
from .scorecard import (
    FIRED,
    ExitState,
    RunScore,
    decide_outcome,
    escaped,
    off_boresight_rad,
)
from .track_filter import filter_for
from .tracks import TrackTable

_EPS_S = 1e-9
OFFBOARD_AFTER_S = 1.0
"""The ground station streams a PX4 vehicle's setpoints this long before it switches it to
OFFBOARD (``gcs_occupy.link.station``: OFFBOARD after >= 1 s of setpoints); until then the
vehicle holds as it started."""


@dataclass(frozen=True)
class ReleaseRecord:
    sysid: int
    t_s: float
    range_m: float
    P: float
    m: float
    hit: bool


@dataclass(frozen=True)
class Loss:
    sysid: int
    t_s: float
    cause: LossCause


@dataclass
class EngagementResult:
    """What one closed-loop run produced; ``summary()`` is the table row.

    ``truth`` is the scene's :meth:`~gcs_occupy.scorecard.RunScore.as_dict` (the keys of
    ``report.json``).
    """

    outcome: Outcome
    end_s: float
    seed: int
    time_to_occupy_s: float | None
    kill_t_s: float | None
    phase_times_s: dict[str, float]
    releases: list[ReleaseRecord]
    losses: list[Loss]
    min_separation_m: float
    exposure_max_s: dict[int, float]
    exposure_total_s: dict[int, float]
    leader_sysids: list[int]
    truth: dict[str, Any] = field(repr=False)
    t_s: FloatArray = field(repr=False)
    P: dict[int, FloatArray] = field(repr=False)
    P_best: dict[int, FloatArray] = field(repr=False)
    distance_m: dict[int, FloatArray] = field(repr=False)
    m: dict[int, FloatArray] = field(repr=False)
    leader: FloatArray = field(repr=False)  # leader sysid per cycle
    xy_m: dict[int, FloatArray] = field(repr=False)
    target_xy_m: FloatArray = field(repr=False)
    events: list[tuple[float, str]] = field(repr=False)

    @property
    def max_exposure_s(self) -> float:
        return max(self.exposure_max_s.values(), default=0.0)

    def summary(self) -> dict[str, object]:
        return {
            "outcome": self.outcome.value,
            "end_s": round(self.end_s, 1),
            "time_to_occupy_s": None if self.time_to_occupy_s is None
            else round(self.time_to_occupy_s, 1),
            "kill_t_s": None if self.kill_t_s is None else round(self.kill_t_s, 2),
            "releases": len(self.releases),
            "hits": sum(r.hit for r in self.releases),
            "losses": [(loss.sysid, loss.cause.value) for loss in self.losses],
            "min_separation_m": round(self.min_separation_m)
            if math.isfinite(self.min_separation_m) else None,
            "max_exposure_s": round(self.max_exposure_s, 1),
            "total_exposure_s": round(sum(self.exposure_total_s.values()), 1),
        }


def fly_setpoint(scene: Scene, i: int, sp: Setpoint) -> None:
    """Fly a planner setpoint on vehicle ``i`` as the PX4 autopilot flies the
    SET_POSITION_TARGET_GLOBAL_INT the ground station sends for it (lead point + velocity
    along the course; a bare position for a loiter)."""
    v_ne = None if sp.loiter else (sp.speed_mps * math.sin(sp.course_rad),
                                   sp.speed_mps * math.cos(sp.course_rad))
    scene.state.command_target(i, xy_m=sp.lead_xy_m, v_ne_mps=v_ne, alt_m=sp.alt_m,
                               loiter=sp.loiter, radius_m=PX4_LOITER_RADIUS_M)


_new_vehicle = positional_maker(VehicleState)


class _View:
    """What the ground station would know: telemetry samples of the vehicles and the
    target's track from ADS-B reports, both in mission time."""

    def __init__(self, scene: Scene, track_timeout_s: float) -> None:
        mission = scene.mission
        self.scene = scene
        self.tracks = TrackTable(coast_s=2.0, drop_s=max(10.0, track_timeout_s),
                                 track_filter=filter_for(mission))
        self.track_id = mission.enemy.icao_address & 0xFFFFFF
        self.surveillance_m = mission.sim.surveillance_range_m
        self.telemetry_dt_s = 1.0 / mission.sim.telemetry_rate_hz
        self.adsb_dt_s = 1.0 / ADSB_RATE_HZ
        self.next_telemetry_s = 0.0
        self.next_adsb_s = 0.0
        self.adsb_seq = -1  # the scene's last target report taken
        self.rows: list[list[float]] = []
        self.alive: list[bool] = []
        self.gps_ok: list[bool] = []
        self.last_track: TrackState | None = None
        self.destroyed = False
        self.sample()

    def sample(self) -> None:
        """Take what the vehicles report at the scene's current time, if due."""
        sc = self.scene
        t = sc.t_s
        if t + _EPS_S >= self.next_telemetry_s:
            # as the telemetry says it: reported position, course and speed over the ground
            self.rows = sc.reported_fleet().tolist()
            self.alive = sc.state.alive.tolist()
            # GPS health as the telemetry reports it (the scene's gps_fault windows)
            self.gps_ok = (~sc.gps_bad).tolist()
            self.next_telemetry_s = max(self.next_telemetry_s + self.telemetry_dt_s, t)
        if t + _EPS_S >= self.next_adsb_s:
            self.next_adsb_s = max(self.next_adsb_s + self.adsb_dt_s, t)
            tg, s = sc.target, sc.state
            if not tg.alive or not np.count_nonzero(s.alive):
                return
            live = s.alive
            d = np.hypot(s.x_m[live] - tg.x_m, s.y_m[live] - tg.y_m)
            if float(d.min()) > self.surveillance_m:
                return
            rep = sc.target_report()  # as the fleet forwards it: each report once
            if rep is None or rep.seq <= self.adsb_seq:
                return
            self.adsb_seq = rep.seq
            # The report's position as ADS-B carries it (the track keeps it; the planner
            # reads x and y): one point, on floats (ScalarFrame), numpy's frame as fallback.
            o = sc.mission.origin
            latlon = scalar_planning_frame(o.lat_deg, o.lon_deg, o.alt_m).latlon(rep.x_m,
                                                                                 rep.y_m)
            if latlon is None:
                lat, lon, _ = planning_to_geodetic(rep.x_m, rep.y_m, rep.alt_m, o.lat_deg,
                                                   o.lon_deg, o.alt_m)
                latlon = (float(lat), float(lon))
            self.tracks.update(Track(self.track_id, rep.x_m, rep.y_m, rep.alt_m, rep.theta_rad,
                                     rep.v_mps, latlon[0], latlon[1], tg.name, "adsb"), t)

    def vehicles(self) -> list[VehicleState]:
        sc = self.scene
        missiles = sc.referee.missiles.tolist()
        # VehicleState(sid, x, y, alt, theta, v, armed=True, airborne=True, link_ok=up,
        # in_guided_mode=True, missiles_left=k, gps_ok=gps), positionally
        return [_new_vehicle(sid, r[0], r[1], r[2], r[3], r[4], True, True, up, True, int(k),
                             gps)
                for sid, r, up, k, gps in zip(sc.sysids, self.rows, self.alive, missiles,
                                              self.gps_ok, strict=True)]

    def target_destroyed(self) -> None:
        """The referee's kill reached the ground station: stop tracking, report destroyed."""
        self.destroyed = True
        self.tracks.remove(self.track_id)

    def track_states(self, t_s: float) -> list[TrackState]:
        if self.destroyed:
            if self.last_track is None:
                return []
            return [replace(self.last_track, age_s=0.0, destroyed=True)]
        out = [TrackState(e.track.track_id, e.track.x_m, e.track.y_m, e.track.alt_m,
                          e.track.theta_rad, e.track.v_mps, e.age_s)
               for e in self.tracks.estimates(t_s)]
        own = next((tr for tr in out if tr.track_id == self.track_id), None)
        if own is not None:
            self.last_track = own
        return out


class _Traces:
    """Per-cycle values for plots and tests."""

    def __init__(self, ids: list[int]) -> None:
        self.ids = ids
        self.t: list[float] = []
        self.values: dict[str, dict[int, list[float]]] = {
            k: {s: [] for s in ids} for k in ("P", "P_best", "D", "m", "x", "y")}
        self.leader: list[float] = []
        self.target: list[tuple[float, float]] = []

    def add(self, decision: Decision, scene: Scene) -> None:
        self.t.append(decision.t_s)
        by_id = {u.sysid: u for u in decision.uavs}
        s, v = scene.state, self.values
        xs, ys, alive = s.x_m.tolist(), s.y_m.tolist(), s.alive.tolist()
        nan = math.nan
        for i, sid in enumerate(self.ids):
            u = by_id.get(sid)
            v["P"][sid].append(u.P if u else nan)
            v["P_best"][sid].append(u.best_P if u else nan)
            v["D"][sid].append(u.distance_m if u else nan)
            v["m"][sid].append(u.m if u else nan)
            v["x"][sid].append(xs[i] if alive[i] else nan)
            v["y"][sid].append(ys[i] if alive[i] else nan)
        self.leader.append(float(decision.leader_sysid or 0))
        self.target.append((scene.target.x_m, scene.target.y_m))


def run_engagement(
    mission: Mission,
    seed: int | None = None,
    *,
    duration_s: float | None = None,
    failures: Mapping[int, float] | None = None,
    on_step: Callable[[float, Planner], None] | None = None,
    planner: Planner | None = None,
) -> EngagementResult:
    """Fly ``mission`` with :class:`Planner` in the loop until an outcome; see the module doc.

    ``seed`` seeds the scene as the bundled fleet does (default: the mission's ``[sim]
    seed``); ``failures`` maps sysid -> time of a permanent vehicle failure (added to the
    mission's faults); ``on_step(t_s, planner)`` is called before each cycle (tests use it
    to pause or abort); ``planner`` flies instead of a fresh ``Planner(mission)``.
    """
    if any(u.start != "airborne" for u in mission.uavs):
        raise ValueError("the in-process runner flies airborne starts only; "
                         "fly ground starts with `occupy run`")
    extra = [make_fault("vehicle_failure", sid, t) for sid, t in (failures or {}).items()]
    scene = Scene(mission, seed=seed, faults=extra)
    planner = Planner(mission) if planner is None else planner
    view = _View(scene, mission.planner.track_timeout_s)
    truth = scene.truth
    ids = scene.sysids
    index = scene.index_by_sysid
    plan_dt = 1.0 / mission.planner.rate_hz
    duration = mission.duration_s if duration_s is None else duration_s
    ours = mission.ours
    v_top = mission.airframe.v_max_mps
    surveillance = mission.sim.surveillance_range_m

    phase_times: dict[str, float] = {}
    events: list[tuple[float, str]] = []
    releases: list[ReleaseRecord] = []
    traces = _Traces(ids)
    outcome: Outcome | None = None
    # The first cycle after one period: the fleet's first telemetry comes with its first
    # step (as it reaches the lockstepped ground station).
    k = 1
    t = plan_dt
    while scene.t_s + scene.dt_s * 0.5 <= t:
        scene.step()
        view.sample()
    engaged_t: float | None = None
    while outcome is None:
        t = k * plan_dt
        if on_step is not None:
            on_step(t, planner)
        vehicles = view.vehicles()
        tracks = view.track_states(t)
        decision = planner.plan(vehicles, tracks, t)
        events.extend((t, e) for e in decision.events)
        phase_times.setdefault(decision.phase.value, t)
        traces.add(decision, scene)
        _score_cycle(truth, decision, vehicles, tracks, ours.missile_range_m)

        for rel in decision.releases:
            i = index[rel.sysid]
            j = scene.release(i)
            if j.kind not in FIRED:
                continue  # refused: no missile left the rail
            hit = j.kind is Judgement.TARGET_DESTROYED
            releases.append(ReleaseRecord(rel.sysid, t, rel.range_m, rel.P, rel.m, hit))
            if hit:
                view.target_destroyed()

        s = scene.state
        alive = s.alive
        tg = scene.target
        outcome = decide_outcome(ExitState(
            t_s=t, duration_s=duration, aborted=decision.phase is Phase.ABORT,
            kill_t_s=truth.kill_t_s, uavs=len(ids), lost=len(ids) - int(alive.sum()),
            missiles_left=int(scene.referee.missiles[alive].sum()),
            escaped=tg.alive and escaped(np.stack([s.x_m[alive], s.y_m[alive]], -1),
                                         (tg.x_m, tg.y_m, tg.theta_rad, tg.v_mps), v_top,
                                         surveillance, tg.motion)))
        if outcome is not None:
            break

        if decision.setpoints and engaged_t is None:
            engaged_t = t + OFFBOARD_AFTER_S
        if engaged_t is not None and t + _EPS_S >= engaged_t:
            for sp in decision.setpoints:
                i = index[sp.sysid]
                if scene.state.alive[i]:
                    fly_setpoint(scene, i, sp)
        k += 1
        t_next = k * plan_dt
        while scene.t_s + scene.dt_s * 0.5 <= t_next:
            scene.step()
            view.sample()

    x = traces.values
    return EngagementResult(
        outcome=outcome, end_s=t, seed=scene.seed, time_to_occupy_s=truth.time_to_occupy_s,
        kill_t_s=truth.kill_t_s, phase_times_s=phase_times, releases=releases,
        losses=[Loss(loss.sysid, loss.t_s, loss.cause) for loss in truth.losses],
        min_separation_m=truth.min_separation_m,
        exposure_max_s=truth.max_stretch_by_sysid(), exposure_total_s=truth.exposure_by_sysid(),
        leader_sysids=sorted({int(v) for v in traces.leader if v > 0}),
        truth=truth.as_dict(),
        t_s=np.array(traces.t),
        P={s: np.array(v) for s, v in x["P"].items()},
        P_best={s: np.array(v) for s, v in x["P_best"].items()},
        distance_m={s: np.array(v) for s, v in x["D"].items()},
        m={s: np.array(v) for s, v in x["m"].items()},
        leader=np.array(traces.leader),
        xy_m={s: np.stack([np.array(x["x"][s]), np.array(x["y"][s])], -1) for s in ids},
        target_xy_m=np.array(traces.target).reshape(-1, 2),
        events=events,
    )


def _score_cycle(truth: RunScore, decision: Decision, vehicles: list[VehicleState],
                 tracks: list[TrackState], missile_range_m: float) -> None:
    """``time_to_occupy_s``: the planner's per-UAV values and the geometry it saw."""
    if truth.time_to_occupy_s is not None or not decision.uavs:
        return
    track = next((tr for tr in tracks if tr.track_id == decision.track_id), None)
    if track is None or track.destroyed:
        return
    by_id = {v.sysid: v for v in vehicles}
    us = [u for u in decision.uavs if u.distance_m <= missile_range_m and u.sysid in by_id]
    if not us:
        return  # the cheap test first: nobody in missile range
    vs = [by_id[u.sysid] for u in us]
    off = off_boresight_rad(np.array([[v.x_m, v.y_m] for v in vs]),
                            np.array([v.theta_rad for v in vs]),
                            np.array([track.x_m, track.y_m]))
    truth.cycle(decision.t_s, np.array([u.distance_m for u in us]),
                np.array([u.m for u in us]), off, np.array([u.P for u in us]))
