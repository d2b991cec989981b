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
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_occupy.mission import Fault, Mission
from gcs_occupy.protocol import Judgement as Kind
from gcs_occupy.scorecard import RunScore

from .faults import ALL, FaultPlan
from .physics import FleetState
from .referee import Judgement, Referee
from .target import Target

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
        seeds = np.random.SeedSequence(self.seed).spawn(2)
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
                self._notify(out, FaultNotice(t, "gps_fault" if bad else "gps_recovered", k))

    # -- the step -------------------------------------------------------------------------

    def step(self, dt_s: float | None = None) -> list[Notice]:
        """Advance by ``dt_s`` (default: one physics period); what was decided meanwhile."""
        dt = self.dt_s if dt_s is None else dt_s
        self.t_s += dt
        out: list[Notice] = []
        self._apply_faults(out)
        s, tg = self.state, self.target
        alive = s.alive
        uav_xy = (np.stack([s.x_m[alive], s.y_m[alive]], axis=-1)
                  if tg.motion == "pursue" else _NO_XY)
        tg.apply(s.step(dt, tg.unicycle_row(uav_xy)), dt)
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
