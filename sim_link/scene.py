"""The scene: what happens in the air, with no sockets and no MAVLink.

:class:`Scene` holds the fleet's physics (:class:`~sim_link.physics.FleetState`), the target
with its scripted motion (straight, turn, weave, pursue), the referee and the vehicle faults
(failures, GPS-fault state), in mission time ``t_s``. ``scene.step(dt)`` advances all of it;
``scene.release(i)`` fires UAV ``i``'s missile. Both return what the referee or the faults
decided (:class:`Notice`) for a shell to report, and pass each to ``scene.on_notice`` (when
set) the moment it happens; the scene itself reports nothing.

Two shells drive it: :class:`sim_link.world.World` (the bundled fleet: autopilots, telemetry,
STATUSTEXT and event records around it) and the in-process runner
(:mod:`gcs_occupy.engagement`, which applies the planner's setpoints directly). Both get the
same physics, the same rules and, for the same seed, the same random draws.

``scene.truth`` is the run's :class:`~gcs_occupy.scorecard.RunScore` from the true geometry,
updated every physics step: exposure, separation, releases, losses, the kill.

What the vehicles report (both shells read it here, so they report the same):
``scene.reported_xy()`` and ``scene.ground_velocity()`` (the vehicles' navigation: the truth,
degraded while a GPS fault lasts, over the ground in wind), ``scene.reported_fleet()`` (the
same as planner rows) and ``scene.target_report()`` (the target as ADS-B gives it).

Random draws, each from its own generator spawned from the seed (so a knob's draws never
shift another's): the referee's, the faults', the GPS degradation's, the target sensor's and
the gusts'. The mission's realism (``mission.sim.realism``) is off by default; see
:class:`gcs_occupy.mission.Realism`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_occupy.mission import Fault, Mission
from gcs_occupy.protocol import Judgement as Kind
from gcs_occupy.scorecard import RunScore

from .faults import ALL, FaultPlan
from .physics import FleetState, FloatArray, WindField
from .referee import Judgement, Referee
from .target import Target, TargetReport, TargetSensor, report_of

_NO_XY = np.zeros((0, 2))


@dataclass(frozen=True)
class FaultNotice:
    """A vehicle fault that took effect: ``kind`` is ``vehicle_failure``, ``gps_fault`` or
    ``gps_recovered``."""

    t_s: float
    kind: str
    index: int
    fields: dict[str, Any] = field(default_factory=dict)


Notice = Judgement | FaultNotice
"""What a step or a release decided, in the order it happened."""


class Scene:
    """Fleet physics, target, referee and vehicle faults in mission time; no I/O."""

    def __init__(self, mission: Mission, *, seed: int | None = None,
                 faults: Sequence[Fault] = ()) -> None:
        self.mission = mission
        self.seed = mission.sim.seed if seed is None else seed
        # referee, faults, GPS degradation, target sensor, gusts (the first two as before)
        seeds = np.random.SeedSequence(self.seed).spawn(5)
        self.dt_s = 1.0 / mission.sim.physics_rate_hz
        self.t_s = 0.0
        self.state = FleetState.from_mission(mission)
        self.n = self.state.n
        self.sysids = [u.sysid for u in mission.uavs]
        self.index_by_sysid = {sid: k for k, sid in enumerate(self.sysids)}
        self.target = Target.from_enemy(mission.enemy)
        self.referee = Referee(mission, np.random.default_rng(seeds[0]))
        self.faults = FaultPlan([*mission.faults, *faults],
                                seed=int(seeds[1].generate_state(1)[0]))
        self.failures = sorted(self.faults.failures(), key=lambda f: f[1])
        self._gps_faults = "gps_fault" in self.faults._by_kind
        self.gps_bad = np.zeros(self.n, dtype=bool)
        self.truth = RunScore.for_mission(mission)
        self._xyz = np.empty((self.n, 3))
        self.on_notice: Callable[[Notice], None] | None = None
        self._steps = 0
        r = self.realism = mission.sim.realism
        # GPS degradation: the reported position's error per vehicle (None: status bits only).
        self.gps_error_xy_m: FloatArray | None = (
            np.zeros((self.n, 2)) if self._gps_faults and r.gps_fault_mode != "status" else None)
        self._gps_rng = np.random.default_rng(seeds[2])
        self._gps_drift_xy_mps = np.zeros((self.n, 2))
        self._gps_frozen_xy_m = np.zeros((self.n, 2))
        self.sensor = (TargetSensor(r, np.random.default_rng(seeds[3]))
                       if r.target_sensor else None)
        self._truth_report: TargetReport | None = None
        self.wind = (WindField(r.wind_xy_mps, r.gust_sigma_mps, r.gust_tau_s, self.n,
                               np.random.default_rng(seeds[4])) if r.windy else None)
        self.target_wind_xy_mps = (0.0, 0.0)
        if self.wind is not None and r.wind_speed_mps > 0.0:
            self.state.wind_est_xy_mps = r.wind_xy_mps

    def _notify(self, out: list[Notice], notice: Notice) -> None:
        out.append(notice)
        if self.on_notice is not None:
            self.on_notice(notice)

    # -- the rules ------------------------------------------------------------------------

    def release(self, i: int) -> Judgement:
        """UAV ``i`` fires one missile at the target now; the referee's judgement."""
        j = self.referee.release(self.t_s, i, self.state, self.target)
        self._score(j)
        if self.on_notice is not None:
            self.on_notice(j)
        return j

    def _score(self, j: Judgement) -> None:
        range_m = j.fields.get("range_m")
        self.truth.judged(j.kind, self.sysids[j.index], j.t_s,
                          None if range_m is None else float(range_m))

    def _apply_faults(self, out: list[Notice]) -> None:
        t = self.t_s
        while self.failures and self.failures[0][1] <= t:
            sysid, _ = self.failures.pop(0)
            for k, sid in enumerate(self.sysids):
                if (sysid in (ALL, sid)) and self.state.alive[k]:
                    self.state.alive[k] = False
                    self.faults.count(sid, "vehicle_failure")
                    self.truth.judged(Kind.VEHICLE_FAILURE, sid, t, None)
                    self._notify(out, FaultNotice(t, Kind.VEHICLE_FAILURE.value, k,
                                                  {"uav": self.mission.uavs[k].name}))
        if not self._gps_faults:
            return
        for k, sid in enumerate(self.sysids):
            bad = self.faults.gps_fault(sid, t)
            if bad != self.gps_bad[k]:
                self.gps_bad[k] = bad
                self._gps_onset(k, bad)
                self._notify(out, FaultNotice(t, "gps_fault" if bad else "gps_recovered", k))

    def _gps_onset(self, k: int, bad: bool) -> None:
        """A GPS fault on vehicle ``k`` starts (draw its drift, freeze its fix) or ends (the
        reported position snaps back to the truth)."""
        err = self.gps_error_xy_m
        if err is None:
            return
        err[k] = 0.0
        if not bad:
            return
        r, s = self.realism, self.state
        if r.gps_fault_mode == "drift":
            course = float(self._gps_rng.uniform(0.0, 2.0 * np.pi))
            self._gps_drift_xy_mps[k] = (r.gps_fault_drift_mps * np.cos(course),
                                         r.gps_fault_drift_mps * np.sin(course))
        elif r.gps_fault_mode == "frozen":
            self._gps_frozen_xy_m[k] = (s.x_m[k], s.y_m[k])

    def _degrade_gps(self, dt: float) -> None:
        """The reported position's error, this step, of every vehicle with a GPS fault."""
        err = self.gps_error_xy_m
        bad = self.gps_bad
        if err is None or not np.count_nonzero(bad):
            return
        mode = self.realism.gps_fault_mode
        if mode == "noise":
            err[bad] = self.realism.gps_fault_sigma_m * self._gps_rng.standard_normal(
                (int(bad.sum()), 2))
        elif mode == "drift":
            err[bad] += self._gps_drift_xy_mps[bad] * dt
        else:  # frozen: the last fix before the fault
            s = self.state
            err[bad] = self._gps_frozen_xy_m[bad] - np.stack([s.x_m[bad], s.y_m[bad]], -1)

    # -- what the vehicles report -----------------------------------------------------------

    def reported_xy(self) -> tuple[FloatArray, FloatArray]:
        """Every vehicle's position as its navigation reports it: the truth, plus the GPS
        error while a fault degrades it."""
        s, err = self.state, self.gps_error_xy_m
        if err is None or not np.count_nonzero(self.gps_bad):
            return s.x_m, s.y_m
        return s.x_m + err[:, 0], s.y_m + err[:, 1]

    def ground_velocity(self) -> tuple[FloatArray, FloatArray] | None:
        """Every vehicle's velocity over the ground (east, north), m/s, in wind; None when
        calm (then heading and speed say it)."""
        s = self.state
        if s.wind_xy_mps is None:
            return None
        airborne = ~s.on_ground
        return (s.v_mps * np.cos(s.theta_rad) + np.where(airborne, s.wind_xy_mps[:, 0], 0.0),
                s.v_mps * np.sin(s.theta_rad) + np.where(airborne, s.wind_xy_mps[:, 1], 0.0))

    def reported_fleet(self) -> FloatArray:
        """(n, 5) rows ``x_m, y_m, alt_m, theta_rad, v_mps`` as the telemetry says them:
        reported position, course and speed over the ground."""
        s = self.state
        x, y = self.reported_xy()
        gv = self.ground_velocity()
        if gv is None:
            theta, v = s.theta_rad, s.v_mps
        else:
            theta, v = np.mod(np.arctan2(gv[1], gv[0]), 2.0 * np.pi), np.hypot(gv[0], gv[1])
        rows: FloatArray = np.stack([x, y, s.alt_m, theta, v], -1)
        return rows

    def target_report(self) -> TargetReport | None:
        """The target as the vehicles report it now (None before its first report): the
        sensor's latest when the mission's realism has one, else the truth of this step
        (a new ``seq`` each step)."""
        if self.sensor is not None:
            return self.sensor.current
        rep = self._truth_report
        if rep is None or rep.seq != self._steps:
            tg = self.target
            if self.wind is None:
                rep = TargetReport(self._steps, self.t_s, tg.x_m, tg.y_m, tg.alt_m,
                                   tg.theta_rad, tg.v_mps)
            else:
                vx, vy = self._target_ground_velocity()
                rep = report_of(self._steps, self.t_s, tg.x_m, tg.y_m, tg.alt_m, vx, vy)
            self._truth_report = rep
        return rep

    def _target_ground_velocity(self) -> tuple[float, float]:
        tg = self.target
        wx, wy = self.target_wind_xy_mps
        return (tg.v_mps * math.cos(tg.theta_rad) + wx, tg.v_mps * math.sin(tg.theta_rad) + wy)

    # -- the step -------------------------------------------------------------------------

    def step(self, dt_s: float | None = None) -> list[Notice]:
        """Advance by ``dt_s`` (default: one physics period); what was decided meanwhile."""
        dt = self.dt_s if dt_s is None else dt_s
        self.t_s += dt
        self._steps += 1
        out: list[Notice] = []
        self._apply_faults(out)
        s, tg = self.state, self.target
        alive = s.alive
        uav_xy = (np.stack([s.x_m[alive], s.y_m[alive]], axis=-1)
                  if tg.motion == "pursue" else _NO_XY)
        row = tg.unicycle_row(uav_xy)
        if self.wind is not None:
            wind = self.wind.step(dt)
            s.wind_xy_mps = wind[:-1]
            self.target_wind_xy_mps = (float(wind[-1, 0]), float(wind[-1, 1]))
            if row is not None:
                row.wind_xy_mps = self.target_wind_xy_mps
        tg.apply(s.step(dt, row), dt)
        self._degrade_gps(dt)
        if self.sensor is not None:
            self.sensor.step(self.t_s, tg, self._target_ground_velocity())
        for j in self.referee.step(self.t_s, dt, s, tg):
            self._score(j)
            self._notify(out, j)
        xyz = self._xyz
        xyz[:, 0], xyz[:, 1], xyz[:, 2] = s.x_m, s.y_m, s.alt_m
        # The referee's track is the sector exposure (live, in the sector, in radar range).
        self.truth.update(dt, xyz, s.alive,
                          (tg.x_m, tg.y_m, tg.theta_rad, tg.alt_m) if tg.alive else None,
                          self.referee.tracked)
        return out
