"""Baselines the occupying planner is measured against (issue 10): pursuit, PN, naive occupy.

Each is a :class:`~gcs_occupy.planner.Planner` (a subclass: the same ``plan(vehicles,
tracks, t_s) -> Decision``, ``phase``, ``pause``/``resume``/``abort``), so
:func:`gcs_occupy.engagement.run_engagement` flies it with ``planner=`` exactly as it flies
the occupy planner: the same telemetry, the same track table, the same setpoint flying and
referee. Only the guidance and the release choice differ.

* :class:`PurePursuit` (``pursuit``): every UAV's commanded course is its line of sight to
  the target, at top speed.
* :class:`ProportionalNavigation` (``pn``): every UAV turns at ``N'`` times its line-of-sight
  rate (``N'`` = ``gain``, 3 to 4; :func:`~gcs_occupy.model.relative_motion`'s ``omega``), at
  top speed. With the target behind the beam (off-boresight above 90 degrees, where the PN
  law has no intercept to offer, e.g. after a pass) it turns toward the line of sight at its
  turn limit until the target is ahead again.
* :class:`NaiveOccupy` (``naive``): every UAV steers (variable-structure guidance,
  :func:`~gcs_occupy.model.vsg_turn_rate`) at its pseudo point
  (:func:`~gcs_occupy.model.pseudo_point`) at cruise speed; once it is outside the enemy's
  radar sector and within its radar range it steers, at top speed, at a point beside the
  target's track: abeam the target, half our missile range out on the UAV's side, moving
  with the target. No scoring, no formation, no deconfliction, no prediction.

The setpoints are built as the occupy planner builds them (a commanded course, a speed, the
mission altitude and a carrot point ``carrot_time_s`` ahead, :meth:`Planner._course`): a
turn-rate command ``u`` becomes the course ``theta + u * course_lead_s``, which an autopilot
turning at ``error / course_lead_s`` flies as ``u``.

**Release** - the occupy planner's rule without ``P`` (the baselines score nothing, so they
have no ``P``): a UAV with a missile left releases when it is within our missile range of
the target, outside the enemy's radar sector (``m = 0``) and has the target within its
missile's off-boresight limit (:func:`gcs_occupy.scorecard.occupying` with the ``P`` test
disabled); one release per cycle fleet-wide (the closest such UAV) and at most one per
``release_interval_s``, as the planner. No leader priority. Because they report no ``P``
(NaN in their :class:`~gcs_occupy.planner.UavDecision`), ``time_to_occupy_s`` stays None
for them.

**Phases** - ``CONNECT``, ``ARM_TAKEOFF`` (both as the planner), ``TRACK`` (steering;
``OCCUPY`` for naive occupy once some UAV steers at its beside point), ``ATTACK`` (from the
first UAV within missile range on), ``EGRESS`` (target destroyed or no missile left: every UAV
flies away from the target at top speed), ``HOLD`` (operator pause or no fresh track:
loiter), ``ABORT`` (operator: final, egress).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .mission import Mission
from .model import (
    max_turn_rate,
    pseudo_point,
    radar_sector,
    relative_motion,
    vsg_turn_rate,
    wrap_pi,
)
from .model._types import BoolArray, FloatArray
from .planner import (
    Decision,
    Phase,
    Planner,
    Release,
    Setpoint,
    TrackState,
    UavDecision,
    VehicleState,
)
from .scorecard import occupying, off_boresight_rad

METHODS: tuple[str, ...] = ("occupy", "pursuit", "pn", "naive")
"""Method names of ``occupy batch --methods``: the occupy planner and the three baselines."""

PN_GAIN_DEFAULT = 4.0
BESIDE_RANGE_FRACTION = 0.5
"""Naive occupy's beside point: this fraction of our missile range abeam the target."""

_NAN_XY = (math.nan, math.nan)
_STEERING = (Phase.TRACK, Phase.OCCUPY, Phase.ATTACK)


@dataclass(frozen=True)
class Geometry:
    """This cycle's relative geometry of the live UAVs (n,) to the target."""

    fleet: FloatArray  # (n, 4) x, y, theta, v
    target: FloatArray  # (4,) x, y, theta, v
    distance_m: FloatArray
    los_rad: FloatArray  # line-of-sight angle UAV -> target
    los_rate_radps: FloatArray
    m: FloatArray  # radar-sector side, 0 outside
    off_boresight_rad: FloatArray
    pseudo_xy_m: FloatArray  # (n, 2)
    u_max_radps: FloatArray


@dataclass(frozen=True)
class Steering:
    """A baseline's guidance for the live UAVs: commanded course and speed per UAV."""

    course_rad: FloatArray
    speed_mps: FloatArray
    tasks: list[str]
    aims: list[tuple[float, float] | None]
    placeholders: list[tuple[float, float] | None]


class Baseline(Planner):
    """What the three baselines share: the phase machine, release rule, egress and hold.

    A subclass gives its name, its steering (:meth:`steer`) and, optionally, the phase its
    steering is in (:meth:`steering_phase`).
    """

    method = "baseline"

    def __init__(self, mission: Mission) -> None:
        super().__init__(mission)
        self._b_phase = Phase.CONNECT
        self._b_held: Phase | None = None
        self._b_paused = False
        self._b_events: list[str] = []
        self._b_seen: set[int] = set()
        self._b_last_release_s = -math.inf
        self._b_attacking = False

    # -- the Planner interface -----------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self._b_phase

    def pause(self) -> None:
        self._b_paused = True
        self._b_events.append("operator pause")

    def resume(self) -> None:
        self._b_paused = False
        self._b_events.append("operator resume")

    def abort(self) -> None:
        if self._b_phase is not Phase.ABORT:
            self._b_events.append(f"phase {self._b_phase.value}->ABORT (operator)")
        self._b_phase = Phase.ABORT

    def plan(self, vehicles: Iterable[VehicleState], tracks: Iterable[TrackState],
             t_s: float) -> Decision:
        events = self._b_events
        self._b_events = []
        order = [u.sysid for u in self.mission.uavs]
        by_id = {v.sysid: v for v in vehicles if v.sysid in set(order)}
        self._b_seen.update(by_id)
        live = [by_id[s] for s in order if s in by_id and by_id[s].link_ok]
        leader_id = self.mission.leader.sysid
        leader = leader_id if any(v.sysid == leader_id for v in live) else (
            live[0].sysid if live else None)
        fresh = [tr for tr in tracks if tr.age_s <= self.mission.planner.track_timeout_s]
        track = min(fresh, key=lambda tr: (tr.destroyed, tr.age_s, tr.track_id)) if fresh \
            else None
        self._phases(live, track, events)
        track_id = None if track is None else track.track_id
        if not live:
            return Decision(t_s, self._b_phase, None, track_id, (), (), (), tuple(events))
        if track is None or track.destroyed or self._b_phase not in _STEERING:
            setpoints = [self._idle_setpoint(v, track) for v in live]
            return Decision(t_s, self._b_phase, leader, track_id, (), tuple(setpoints), (),
                            tuple(events))

        g = self.geometry(live, track)
        steer = self.steer(live, g)
        in_range = g.distance_m <= self.mission.ours.missile_range_m
        self._b_attacking = self._b_attacking or bool(in_range.any())
        self._to(Phase.ATTACK if self._b_attacking else self.steering_phase(), events)
        setpoints = self._courses(live, steer.course_rad, steer.speed_mps, steer.tasks,
                                  steer.aims)
        releases = self._release_rule(live, track, g, t_s, events)
        nan = math.nan
        uavs = tuple(UavDecision(
            sysid=v.sysid, role="leader" if v.sysid == leader else "wingman",
            task=steer.tasks[i], distance_m=float(g.distance_m[i]), m=float(g.m[i]),
            Ta=nan, Tr=nan, Tv=nan, Tsd=nan, S=nan, threat=nan, W=nan, P=nan, F=nan,
            best_P=nan, best_F=nan, pseudo_xy_m=(float(g.pseudo_xy_m[i, 0]),
                                                 float(g.pseudo_xy_m[i, 1])),
            best_xy_m=_NAN_XY, placeholder_xy_m=steer.placeholders[i], placeholder_P=nan,
        ) for i, v in enumerate(live))
        return Decision(t_s, self._b_phase, leader, track.track_id, uavs, tuple(setpoints),
                        tuple(releases), tuple(events))

    # -- for subclasses ------------------------------------------------------------------
    def steer(self, live: Sequence[VehicleState], g: Geometry) -> Steering:
        raise NotImplementedError

    def steering_phase(self) -> Phase:
        return Phase.TRACK

    def geometry(self, live: Sequence[VehicleState], track: TrackState) -> Geometry:
        """The relative geometry, from the model's functions (the planner's maths)."""
        e, p = self.mission.enemy, self.mission.planner
        fleet = np.array([[v.x_m, v.y_m, v.theta_rad, v.v_mps] for v in live])
        target = np.array([track.x_m, track.y_m, track.theta_rad, track.v_mps])
        distance, xi, _, omega = relative_motion(fleet, target)
        m = radar_sector(fleet[:, :2], target[:2], track.theta_rad, e.radar_width_rad)
        px, py, _ = pseudo_point(fleet, target, e.radar_width_rad, p.sector_margin_beta,
                                 p.pseudo_range_factor_K, e.side.radar_range_m,
                                 self.mission.ours.missile_range_m)
        return Geometry(
            fleet=fleet, target=target, distance_m=np.asarray(distance), los_rad=np.asarray(xi),
            los_rate_radps=np.asarray(omega), m=m,
            off_boresight_rad=off_boresight_rad(fleet[:, :2], fleet[:, 2], target[:2]),
            pseudo_xy_m=np.stack([px, py], -1),
            u_max_radps=max_turn_rate(fleet[:, 3], self.mission.airframe.bank_max_rad))

    def turn_to_course(self, g: Geometry, u_radps: FloatArray) -> FloatArray:
        """The commanded course that an autopilot turning at ``error / course_lead_s`` flies
        as the turn rate ``u`` (clipped to the turn limit)."""
        u = np.clip(u_radps, -g.u_max_radps, g.u_max_radps)
        out: FloatArray = g.fleet[:, 2] + u * self.mission.planner.course_lead_s
        return out

    # -- shared machinery ----------------------------------------------------------------
    def _to(self, phase: Phase, events: list[str], why: str = "") -> None:
        if phase is not self._b_phase:
            events.append(f"phase {self._b_phase.value}->{phase.value}"
                          + (f" ({why})" if why else ""))
            self._b_phase = phase

    def _phases(self, live: Sequence[VehicleState], track: TrackState | None,
                 events: list[str]) -> None:
        if self._b_phase is Phase.ABORT:
            return
        if self._b_phase is Phase.CONNECT:
            if not {u.sysid for u in self.mission.uavs} <= self._b_seen:
                return
            self._to(Phase.ARM_TAKEOFF, events)
        if self._b_phase is Phase.ARM_TAKEOFF:
            if any(not (v.armed and v.airborne) for v in live):
                return
            self._to(Phase.TRACK, events)
        if track is not None and track.destroyed:
            if self._b_phase not in (Phase.EGRESS, Phase.HOLD):
                self._to(Phase.EGRESS, events, "target destroyed")
            return
        if live and all(v.missiles_left <= 0 for v in live) and self._b_phase in _STEERING:
            self._to(Phase.EGRESS, events, "no missiles left")
            return
        held = self._b_phase if self._b_phase is not Phase.HOLD else self._b_held
        hold = "operator" if self._b_paused else (
            "no track" if track is None and held in _STEERING else "")
        if hold:
            if self._b_phase is not Phase.HOLD:
                self._b_held = self._b_phase
                self._to(Phase.HOLD, events, hold)
            return
        if self._b_phase is Phase.HOLD:
            self._to(self._b_held or Phase.TRACK, events, "resumed")
            self._b_held = None

    def _idle_setpoint(self, v: VehicleState, track: TrackState | None) -> Setpoint:
        if self._b_phase in (Phase.EGRESS, Phase.ABORT) and track is not None:
            away = math.atan2(v.y_m - track.y_m, v.x_m - track.x_m)
            return self._course(v, away, self.mission.airframe.v_max_mps, "egress", None)
        return self._loiter(v, "hold" if v.airborne else "takeoff")

    def _release_rule(self, live: Sequence[VehicleState], track: TrackState, g: Geometry,
                 t_s: float, events: list[str]) -> list[Release]:
        """The occupy planner's release rule without P (see the module doc)."""
        if t_s - self._b_last_release_s < self.mission.planner.release_interval_s:
            return []
        ours = self.mission.ours
        can: BoolArray = occupying(g.distance_m, g.m, g.off_boresight_rad,
                                   np.ones(len(live)), ours.missile_range_m,
                                   ours.missile_off_boresight_rad, 0.0)
        can &= np.array([v.missiles_left > 0 for v in live])
        if not can.any():
            return []
        i = int(np.argmin(np.where(can, g.distance_m, np.inf)))
        self._b_last_release_s = t_s
        v = live[i]
        events.append(f"release {v.sysid} on {track.track_id} at {g.distance_m[i]:.0f} m")
        return [Release(v.sysid, track.track_id, float(g.distance_m[i]), math.nan,
                        float(g.m[i]))]


class PurePursuit(Baseline):
    """Each UAV's commanded course is its line of sight to the target, at top speed."""

    method = "pursuit"

    def steer(self, live: Sequence[VehicleState], g: Geometry) -> Steering:
        n = len(live)
        aim = (float(g.target[0]), float(g.target[1]))
        return Steering(g.los_rad.copy(), np.full(n, self.mission.airframe.v_max_mps),
                        ["pursuit"] * n, [aim] * n, [None] * n)


class ProportionalNavigation(Baseline):
    """Each UAV turns at ``gain`` times its line-of-sight rate, at top speed."""

    method = "pn"

    def __init__(self, mission: Mission, gain: float = PN_GAIN_DEFAULT) -> None:
        if not (math.isfinite(gain) and gain > 0.0):
            raise ValueError(f"PN gain must be > 0, got {gain}")
        super().__init__(mission)
        self.gain = gain

    def turn_rate(self, g: Geometry) -> FloatArray:
        """``N' * omega``; with the target behind the beam, the turn limit toward it."""
        behind = g.off_boresight_rad > math.pi / 2.0
        toward = np.sign(wrap_pi(g.los_rad - g.fleet[:, 2])) * g.u_max_radps
        u: FloatArray = np.where(behind, toward, self.gain * g.los_rate_radps)
        return u

    def steer(self, live: Sequence[VehicleState], g: Geometry) -> Steering:
        n = len(live)
        aim = (float(g.target[0]), float(g.target[1]))
        return Steering(self.turn_to_course(g, self.turn_rate(g)),
                        np.full(n, self.mission.airframe.v_max_mps), ["pn"] * n, [aim] * n,
                        [None] * n)


class NaiveOccupy(Baseline):
    """The pseudo point, then a point beside the target's track; no scoring."""

    method = "naive"

    def __init__(self, mission: Mission) -> None:
        super().__init__(mission)
        self._beside: set[int] = set()  # UAVs steering at their beside point

    def steering_phase(self) -> Phase:
        return Phase.OCCUPY if self._beside else Phase.TRACK

    def beside_points(self, g: Geometry) -> FloatArray:
        """(n, 2): abeam the target on each UAV's side of its track, moving with it."""
        tx, ty, tth, _ = g.target
        left = np.array([-math.sin(tth), math.cos(tth)])
        rel = g.fleet[:, :2] - g.target[:2]
        side = np.where(rel @ left >= 0.0, 1.0, -1.0)
        offset = BESIDE_RANGE_FRACTION * self.mission.ours.missile_range_m
        out: FloatArray = np.array([tx, ty]) + (side * offset)[:, None] * left
        return out

    def steer(self, live: Sequence[VehicleState], g: Geometry) -> Steering:
        af, e, p = self.mission.airframe, self.mission.enemy, self.mission.planner
        for i, v in enumerate(live):
            if g.m[i] != 0.0:
                self._beside.discard(v.sysid)  # back in the sector: out by the pseudo point
            elif g.distance_m[i] <= e.side.radar_range_m:
                self._beside.add(v.sysid)
        beside = np.array([v.sysid in self._beside for v in live])
        bp = self.beside_points(g)
        point = np.where(beside[:, None], bp, g.pseudo_xy_m)
        tth, tv = float(g.target[2]), float(g.target[3])
        point_vel = np.broadcast_to(np.array([tv * math.cos(tth), tv * math.sin(tth)]),
                                    point.shape)
        u = vsg_turn_rate(g.fleet, point, point_vel, g.u_max_radps, p.nav_gain, None,
                          p.boundary_layer_rad)
        cruise = np.array([self.mission.uav_by_sysid(v.sysid).speed_mps for v in live])
        speed = np.where(beside, af.v_max_mps, cruise)
        tasks = ["occupy" if b else "track" for b in beside.tolist()]
        aims: list[tuple[float, float] | None] = [(x, y) for x, y in point.tolist()]
        holders: list[tuple[float, float] | None] = [
            (x, y) if b else None for b, (x, y) in zip(beside.tolist(), bp.tolist(), strict=True)]
        return Steering(self.turn_to_course(g, u), speed, tasks, aims, holders)


def make_planner(method: str, mission: Mission, *, pn_gain: float = PN_GAIN_DEFAULT
                 ) -> Planner:
    """A fresh planner of ``method`` (one of :data:`METHODS`) for ``mission``."""
    if method == "occupy":
        return Planner(mission)
    if method == "pursuit":
        return PurePursuit(mission)
    if method == "pn":
        return ProportionalNavigation(mission, pn_gain)
    if method == "naive":
        return NaiveOccupy(mission)
    raise ValueError(f"unknown method {method!r} (known: {', '.join(METHODS)})")
