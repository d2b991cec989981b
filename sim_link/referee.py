"""The referee: judges weapon releases and the enemy's fire from the true geometry.

Pure and synchronous: it reads the fleet state (:class:`~sim_link.physics.FleetState`)
and the :class:`~sim_link.target.Target`, and returns :class:`Judgement` records; the
fleet turns each into a STATUSTEXT and a line of the event log. Random draws come from
the ``numpy.random.Generator`` it is given (seeded by the fleet), so runs repeat.

Our release (one missile from the releasing UAV) kills the target with the mission's
kill probability when the target is alive, within our missile range (slant range) and
within the missile's off-boresight limit of the UAV's velocity vector.

The enemy tracks a UAV while it is inside its radar sector (``radar_sector != 0``) and
within its radar range; after ``lock_time_s`` of continuous track it is locked, and a
locked UAV within the enemy's missile range and off-boresight limit is shot at (one
missile, then ``ENEMY_REATTACK_S`` before the next shot). A hit destroys the UAV.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs_occupy.mission import Mission
from gcs_occupy.model import radar_sector, wrap_pi
from gcs_occupy.model._types import BoolArray
from gcs_occupy.protocol import Judgement as Kind

from .physics import FleetState
from .target import Target

_SMALL_FLEET = 16
"""Up to this many vehicles the ranges are taken on Python floats."""

ENEMY_REATTACK_S = 2.0
"""Seconds between two enemy shots."""

# MAV_SEVERITY
SEV_ALERT, SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 1, 2, 4, 5, 6


@dataclass
class Judgement:
    """One referee decision: a STATUSTEXT on vehicle ``index`` and an event-log record.

    ``kind`` is a :class:`gcs_occupy.protocol.Judgement` (a ``str``): the record's ``event``.
    """

    t_s: float
    kind: Kind
    index: int
    text: str
    severity: int
    fields: dict[str, Any] = field(default_factory=dict)

    def record(self, sysid: int) -> dict[str, Any]:
        return {"t_s": round(self.t_s, 3), "event": self.kind.value, "sysid": sysid,
                "text": self.text, **self.fields}


class Referee:
    """Missile inventories, the enemy's track/lock timers and the kill decisions."""

    def __init__(self, mission: Mission, rng: np.random.Generator) -> None:
        self.mission = mission
        self.rng = rng
        n = len(mission.uavs)
        self.missiles = np.full(n, mission.ours.missiles, dtype=np.int64)
        self.enemy_missiles = mission.enemy.side.missiles
        self.track_s = np.zeros(n)
        self.locked = np.zeros(n, dtype=bool)
        self._nobody = np.zeros(n, dtype=bool)
        self.tracked = self._nobody
        """Which UAVs the enemy's radar held at the last step: live, inside its sector and
        within its radar range (the scorecard's sector exposure). Read-only."""
        self.next_enemy_shot_s = 0.0

    # -- geometry -------------------------------------------------------------------------

    @staticmethod
    def _slant(state: FleetState, i: int, target: Target) -> float:
        return math.sqrt((target.x_m - state.x_m[i]) ** 2 + (target.y_m - state.y_m[i]) ** 2
                         + (target.alt_m - state.alt_m[i]) ** 2)

    def release(self, t_s: float, i: int, state: FleetState, target: Target) -> Judgement:
        """UAV ``i`` releases a missile at the target."""
        ours = self.mission.ours
        base = {"uav": self.mission.uavs[i].name}
        if not state.alive[i]:
            return Judgement(t_s, Kind.RELEASE_IGNORED, i, "Release: vehicle destroyed",
                             SEV_WARNING, base)
        if self.missiles[i] <= 0:
            return Judgement(t_s, Kind.RELEASE_EMPTY, i, "Release refused: no missiles left",
                             SEV_WARNING, base)
        if not target.alive:
            return Judgement(t_s, Kind.RELEASE_NO_TARGET, i, "Release refused: no live target",
                             SEV_WARNING, base)
        self.missiles[i] -= 1
        d = self._slant(state, i, target)
        xi = math.atan2(target.y_m - state.y_m[i], target.x_m - state.x_m[i])
        off = abs(float(wrap_pi(xi - state.theta_rad[i])))
        info = {**base, "range_m": round(d, 1), "off_boresight_deg": round(math.degrees(off), 1),
                "missiles_left": int(self.missiles[i])}
        if d > ours.missile_range_m:
            return Judgement(t_s, Kind.RELEASE_OUT_OF_RANGE, i,
                             f"Missile missed: out of range {d / 1000:.1f} km", SEV_WARNING, info)
        if off > ours.missile_off_boresight_rad:
            return Judgement(t_s, Kind.RELEASE_OFF_BORESIGHT, i,
                             f"Missile missed: off boresight {math.degrees(off):.0f} deg",
                             SEV_WARNING, info)
        draw = float(self.rng.random())
        info["draw"] = round(draw, 4)
        if draw < ours.kill_probability:
            target.alive = False
            return Judgement(t_s, Kind.TARGET_DESTROYED, i,
                             f"Target {target.name} destroyed at {d / 1000:.1f} km", SEV_ALERT,
                             info)
        return Judgement(t_s, Kind.RELEASE_MISSED, i, "Missile missed the target", SEV_WARNING,
                         info)

    def _track_floats(self, dt_s: float, state: FleetState, target: Target,
                      ranges: list[float]) -> tuple[BoolArray, BoolArray]:
        """The radar's track of a small fleet (tracked, now locked), its timers advanced: the
        operations of radar_sector and the array step on Python floats per UAV, numpy's
        arctan2 over the fleet (the same values)."""
        enemy = self.mission.enemy
        bearing = np.arctan2(state.y_m - target.y_m, state.x_m - target.x_m).tolist()
        theta, half = target.theta_rad, enemy.radar_width_rad / 2.0
        radar_m, lock_s = enemy.side.radar_range_m, enemy.lock_time_s - 1e-9
        two_pi = 2.0 * math.pi
        tracked, locked, timers = [], [], []
        for b, d, up, held in zip(bearing, ranges, state.alive.tolist(), self.track_s.tolist(),
                                  strict=True):
            off = (b - theta + math.pi) % two_pi  # wrap_pi(b - theta)
            off = (0.0 if off >= two_pi else off) - math.pi
            on = abs(off) < half and d <= radar_m and up  # in the sector (m != 0), in range
            held = held + dt_s if on else 0.0
            tracked.append(on)
            timers.append(held)
            locked.append(on and held >= lock_s)
        self.track_s = np.array(timers)
        return np.array(tracked), np.array(locked)

    def step(self, t_s: float, dt_s: float, state: FleetState, target: Target) -> list[Judgement]:
        """Advance the enemy's track timers by ``dt_s`` and judge its fire."""
        out: list[Judgement] = []
        enemy = self.mission.enemy
        self.tracked = self._nobody
        if not target.alive:
            self.track_s[:] = 0.0
            self.locked[:] = False
            return out
        tx, ty, talt = target.x_m, target.y_m, target.alt_m
        if state.x_m.shape[0] <= _SMALL_FLEET:
            # The 3-D ranges on Python floats (IEEE arithmetic and a correctly rounded
            # square root: numpy's values, without its per-call cost).
            ranges = [math.sqrt((x - tx) * (x - tx) + (y - ty) * (y - ty)
                                + (z - talt) * (z - talt))
                      for x, y, z in zip(state.x_m.tolist(), state.y_m.tolist(),
                                         state.alt_m.tolist(), strict=True)]
            nearest = min(ranges, default=math.inf)
        else:
            d = np.sqrt((state.x_m - tx) ** 2 + (state.y_m - ty) ** 2
                        + (state.alt_m - talt) ** 2)
            nearest = float(d.min())
        if not np.count_nonzero(self.locked) and nearest > enemy.side.radar_range_m:
            self.track_s[:] = 0.0  # nobody within radar range: nothing to track
            return out
        if state.x_m.shape[0] <= _SMALL_FLEET:
            d = np.array(ranges)
            tracked, now_locked = self._track_floats(dt_s, state, target, ranges)
        else:
            uav_xy = np.stack([state.x_m, state.y_m], axis=-1)
            m = radar_sector(uav_xy, np.array([target.x_m, target.y_m]), target.theta_rad,
                             enemy.radar_width_rad)
            tracked = (m != 0.0) & (d <= enemy.side.radar_range_m) & state.alive
            self.track_s = np.where(tracked, self.track_s + dt_s, 0.0)
            now_locked = tracked & (self.track_s >= enemy.lock_time_s - 1e-9)
        self.tracked = tracked
        for i in np.flatnonzero(now_locked & ~self.locked):
            out.append(Judgement(t_s, Kind.ENEMY_LOCK, int(i), "Enemy radar lock", SEV_CRITICAL,
                                 {"uav": self.mission.uavs[i].name,
                                  "range_m": round(float(d[i]), 1)}))
        for i in np.flatnonzero(self.locked & ~now_locked & state.alive):
            out.append(Judgement(t_s, Kind.ENEMY_LOCK_LOST, int(i), "Enemy radar lock lost",
                                 SEV_NOTICE, {"uav": self.mission.uavs[i].name}))
        self.locked = now_locked
        if (self.enemy_missiles <= 0 or t_s < self.next_enemy_shot_s
                or not np.count_nonzero(now_locked)):
            return out  # (nobody locked: nobody to shoot)
        bearing = np.arctan2(state.y_m - target.y_m, state.x_m - target.x_m)
        off = np.abs(wrap_pi(bearing - target.theta_rad))
        shootable = (self.locked & (d <= enemy.side.missile_range_m)
                     & (off <= enemy.side.missile_off_boresight_rad))
        if not shootable.any():
            return out
        k = int(np.flatnonzero(shootable)[np.argmin(d[shootable])])
        self.enemy_missiles -= 1
        self.next_enemy_shot_s = t_s + ENEMY_REATTACK_S
        draw = float(self.rng.random())
        info = {"uav": self.mission.uavs[k].name, "range_m": round(float(d[k]), 1),
                "draw": round(draw, 4), "enemy_missiles_left": self.enemy_missiles}
        if draw < enemy.side.kill_probability:
            state.alive[k] = False
            self.locked[k] = False
            self.track_s[k] = 0.0
            out.append(Judgement(t_s, Kind.UAV_DESTROYED, k, "Hit by enemy missile: destroyed",
                                 SEV_ALERT, info))
        else:
            out.append(Judgement(t_s, Kind.ENEMY_MISSED, k, "Enemy missile missed", SEV_WARNING,
                                 info))
        return out
