"""One scorecard: every measure of a run (model-spec 6.1), computed here and nowhere else.

Pure: numpy and the shared vocabulary (:mod:`gcs_occupy.protocol`), no I/O, no clocks. The
bundled fleet's scene (``sim_link.scene``) feeds a :class:`RunScore` from the true geometry
every physics step (the referee's view, written by the fleet at exit); the ground station
feeds another from its own view every planning cycle; the in-process runner
(:mod:`gcs_occupy.engagement`) reads the scene's and adds the planner's figures. Each
figure has one definition:

* ``time_to_occupy_s`` (:func:`occupying`): the first mission time at which some live UAV is
  within our missile range of the target, outside the enemy's radar sector (``m = 0``),
  within our missile's off-boresight limit, and has ``P >= p_release``: the moment a
  release is allowed. It needs the planner's ``P``, so only a view with a planner has it.
* ``sector_exposure_s`` (per UAV and the fleet's sum) and
  ``max_continuous_sector_exposure_s`` (the longest unbroken stretch of any one UAV): time a
  live UAV spends inside the enemy's radar sector *and* within its radar range (slant
  range) while the target is alive.
* ``min_separation_m``: the smallest distance (3-D) between two live UAVs.
* releases (``sysid, t_s, range_m, hit``), losses (``sysid, t_s, cause`` from
  :class:`~gcs_occupy.protocol.LossCause`) and ``kill_t_s``.
* the outcome (:func:`decide_outcome`): a few small exit checks combined in a fixed order,
  the first that fires wins (abort beats a kill, a kill beats the loss of the fleet).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .mission import Mission
from .model import radar_sector, wrap_pi
from .model._types import BoolArray, FloatArray
from .protocol import Judgement, LossCause, Outcome

EGRESS_S = 5.0
"""Mission seconds flown away from the target after a kill before the run ends
``target_destroyed`` (every runner: the ground station and the in-process runner)."""

ESCAPE_MARGIN_M = 10_000.0
"""A faster target is out of reach once every live UAV is this far behind its beam."""

_SMALL_FLEET = 6
_SWEEP_FLEET = 48  # above: min_separation_m sweeps instead of building the n x n matrix
_SWEEP_OFFSETS = 64

FIRED: frozenset[Judgement] = frozenset({
    Judgement.TARGET_DESTROYED, Judgement.RELEASE_MISSED, Judgement.RELEASE_OUT_OF_RANGE,
    Judgement.RELEASE_OFF_BORESIGHT,
})
"""Judgements of a release that spent a missile (the others refused it)."""


# -- single measures ------------------------------------------------------------------------
def off_boresight_rad(uav_xy_m: FloatArray, uav_theta_rad: FloatArray,
                      target_xy_m: FloatArray) -> FloatArray:
    """Angle between each UAV's heading and its line of sight to the target, in [0, pi].

    uav_xy_m (n, 2), uav_theta_rad (n,), target_xy_m (2,).
    """
    los = np.arctan2(target_xy_m[1] - uav_xy_m[:, 1], target_xy_m[0] - uav_xy_m[:, 0])
    return np.abs(wrap_pi(los - uav_theta_rad))


def occupying(distance_m: FloatArray, m: FloatArray, off_boresight: FloatArray, P: FloatArray,
              missile_range_m: float, off_boresight_limit_rad: float,
              p_release: float) -> BoolArray:
    """Per UAV (n,): holds an occupied position, a release is allowed (model-spec 6.1)."""
    ok: BoolArray = ((np.asarray(distance_m) <= missile_range_m) & (np.asarray(m) == 0.0)
                     & (np.asarray(off_boresight) <= off_boresight_limit_rad)
                     & (np.asarray(P) >= p_release))
    return ok


def exposed(xyz_m: FloatArray, alive: BoolArray, target: Sequence[float], radar_range_m: float,
            radar_width_rad: float) -> BoolArray:
    """Per UAV (n,): live, inside the enemy's radar sector and within its radar range.

    xyz_m (n, 3) positions (alt as the third column); ``target`` ``(x_m, y_m, theta_rad,
    alt_m)``.
    """
    tx, ty, tth, talt = target
    d2 = ((xyz_m[:, 0] - tx) ** 2 + (xyz_m[:, 1] - ty) ** 2 + (xyz_m[:, 2] - talt) ** 2)
    near = alive & (d2 <= radar_range_m * radar_range_m)
    if not np.count_nonzero(near):
        return near  # the usual case, and no sector test needed
    m = radar_sector(xyz_m[:, :2], np.array([tx, ty]), tth, radar_width_rad)
    inside: BoolArray = near & (np.asarray(m) != 0.0)
    return inside


def min_separation_m(xyz_m: FloatArray, alive: BoolArray) -> float:
    """Smallest 3-D distance between two live UAVs (inf with fewer than two)."""
    p = xyz_m if np.count_nonzero(alive) == alive.shape[0] else xyz_m[alive]
    n = p.shape[0]
    if n < 2:
        return math.inf
    if n <= _SMALL_FLEET:  # a few pairs: plain floats beat numpy's per-call cost
        rows = p.tolist()
        best = math.inf
        for a in range(n - 1):
            ax, ay, az = rows[a]
            for bx, by, bz in rows[a + 1:]:
                d2 = (ax - bx) * (ax - bx) + (ay - by) * (ay - by) + (az - bz) * (az - bz)
                if d2 < best:
                    best = d2
        return math.sqrt(best)
    if n > _SWEEP_FLEET and np.isfinite(p).all():
        swept = _min_separation_sweep(p)
        if swept is not None:
            return swept
    d = p[:, None, :] - p[None, :, :]
    d2 = (d * d).sum(-1)
    np.fill_diagonal(d2, np.inf)
    return float(np.sqrt(d2.min()))


def _min_separation_sweep(p: FloatArray) -> float | None:
    """:func:`min_separation_m` of a large fleet without its n x n matrix (254 UAVs: 50x
    cheaper, the same value bit for bit: the same squared distances, fewer of them).

    Sorted along the wider axis, UAV ``j`` is paired with the next ``k`` (a strided view, one
    array op for all); the gaps along the axis only grow with the offset, so once
    the smallest gap at offset ``k + 1`` squared reaches the best squared distance no later
    pair can beat it, else ``k`` doubles. None beyond :data:`_SWEEP_OFFSETS` (a fleet
    bunched along both axes): the caller computes the matrix instead.
    """
    n = p.shape[0]
    spread = p.max(axis=0) - p.min(axis=0)
    axis = 0 if spread[0] >= spread[1] else 1
    q = p[np.argsort(p[:, axis], kind="stable")].T.copy()  # (3, n): x, y, z rows
    along = q[axis]
    k = 16
    while True:
        k = min(k, n - 1)
        # (3, n, k): UAV j's next k partners per axis, past the end an infinitely far one
        padded = np.concatenate((q, np.full((3, k), np.inf)), axis=1)
        row, item = padded.strides
        ahead = np.lib.stride_tricks.as_strided(padded[:, 1:], (3, n, k), (row, item, item),
                                                writeable=False)
        d = ahead - q[:, :, None]
        d *= d
        best = float((d[0] + d[1] + d[2]).min())
        if k == n - 1:
            return math.sqrt(best)
        gap = float((along[k + 1:] - along[:-(k + 1)]).min())
        if gap * gap >= best:
            return math.sqrt(best)
        if k >= _SWEEP_OFFSETS:
            return None
        k *= 2


OUTRUNS: frozenset[str] = frozenset({"straight", "weave"})
"""Target motions that keep their mean course: a faster one behind which the fleet has fallen
never comes back (a turning or pursuing target does)."""


def escaped(xy_m: FloatArray, target: Sequence[float], v_top_mps: float,
            surveillance_range_m: float, motion: str = "straight",
            margin_m: float = ESCAPE_MARGIN_M) -> bool:
    """The target is out of reach of every live UAV (``xy_m`` (n, 2) are the live ones).

    Beyond surveillance range of all of them; or, for a target whose ``motion`` is in
    :data:`OUTRUNS`, faster than our top speed with every UAV more than ``margin_m`` behind
    its beam (so the range only opens). ``target`` ``(x_m, y_m, theta_rad, v_mps)``.
    """
    if xy_m.shape[0] == 0:
        return False
    tx, ty, tth, tv = target
    dx, dy = xy_m[:, 0] - tx, xy_m[:, 1] - ty
    if bool((np.hypot(dx, dy) > surveillance_range_m).all()):
        return True
    if tv <= v_top_mps or motion not in OUTRUNS:
        return False
    # Behind the beam and opening: the target's velocity points away from every UAV.
    along = dx * math.cos(tth) + dy * math.sin(tth)
    return bool((along < -margin_m).all())


# -- the outcome ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ExitState:
    """What the exit checks read at one moment of a run."""

    t_s: float
    duration_s: float
    interrupted: bool = False
    aborted: bool = False
    kill_t_s: float | None = None
    uavs: int = 0
    lost: int = 0
    missiles_left: int = 1
    """Missiles left on the live UAVs."""
    escaped: bool = False


ExitCheck = Callable[[ExitState], Outcome | None]


def _interrupted(s: ExitState) -> Outcome | None:
    return Outcome.INTERRUPTED if s.interrupted else None


def _aborted(s: ExitState) -> Outcome | None:
    return Outcome.ABORTED if s.aborted else None


def _destroyed(s: ExitState) -> Outcome | None:
    if s.kill_t_s is not None and s.t_s - s.kill_t_s >= EGRESS_S - 1e-9:
        return Outcome.TARGET_DESTROYED
    return None


def _fleet_lost(s: ExitState) -> Outcome | None:
    return Outcome.FLEET_LOST if s.uavs > 0 and s.lost >= s.uavs else None


def _missiles_spent(s: ExitState) -> Outcome | None:
    if s.kill_t_s is None and s.missiles_left <= 0:
        return Outcome.MISSILES_SPENT
    return None


def _escaped(s: ExitState) -> Outcome | None:
    return Outcome.TARGET_ESCAPED if s.kill_t_s is None and s.escaped else None


def _timeout(s: ExitState) -> Outcome | None:
    if s.t_s >= s.duration_s - 1e-9:
        return Outcome.TARGET_DESTROYED if s.kill_t_s is not None else Outcome.TIMEOUT
    return None


EXIT_CHECKS: tuple[ExitCheck, ...] = (
    _interrupted, _aborted, _destroyed, _fleet_lost, _missiles_spent, _escaped, _timeout)
"""In order: the first check that fires decides the outcome."""


def decide_outcome(state: ExitState, checks: Sequence[ExitCheck] = EXIT_CHECKS
                   ) -> Outcome | None:
    """How the run ended at ``state``, or None while it goes on."""
    for check in checks:
        outcome = check(state)
        if outcome is not None:
            return outcome
    return None


# -- the accumulator ------------------------------------------------------------------------
@dataclass(frozen=True)
class ReleaseFigure:
    sysid: int
    t_s: float
    range_m: float
    hit: bool

    def as_dict(self) -> dict[str, Any]:
        return {"sysid": self.sysid, "t_s": round(self.t_s, 2), "range_m": round(self.range_m, 1),
                "hit": self.hit}


@dataclass(frozen=True)
class LossFigure:
    sysid: int
    t_s: float
    cause: LossCause

    def as_dict(self) -> dict[str, Any]:
        return {"sysid": self.sysid, "t_s": round(self.t_s, 2), "cause": self.cause.value}


@dataclass
class RunScore:
    """Every figure of one run, accumulated from geometry samples and judgements.

    ``update`` once per sample (the scene: every physics step, with the true geometry; the
    ground station: every planning cycle, with its view); ``judged`` for each referee
    judgement; ``cycle`` for each planning cycle's per-UAV values (``time_to_occupy_s``).
    """

    sysids: tuple[int, ...]
    radar_range_m: float
    radar_width_rad: float
    missile_range_m: float
    off_boresight_limit_rad: float
    p_release: float
    exposure_s: FloatArray = field(init=False)
    stretch_s: FloatArray = field(init=False)
    max_stretch_s: FloatArray = field(init=False)
    min_separation_m: float = field(init=False, default=math.inf)
    time_to_occupy_s: float | None = field(init=False, default=None)
    kill_t_s: float | None = field(init=False, default=None)
    releases: list[ReleaseFigure] = field(init=False, default_factory=list)
    losses: list[LossFigure] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        n = len(self.sysids)
        self.exposure_s = np.zeros(n)
        self.stretch_s = np.zeros(n)
        self.max_stretch_s = np.zeros(n)
        self._index = {s: k for k, s in enumerate(self.sysids)}

    @classmethod
    def for_mission(cls, mission: Mission) -> RunScore:
        e = mission.enemy
        return cls(tuple(u.sysid for u in mission.uavs), e.side.radar_range_m,
                   e.radar_width_rad, mission.ours.missile_range_m,
                   mission.ours.missile_off_boresight_rad, mission.planner.p_release)

    # -- feeding --------------------------------------------------------------------------
    def update(self, dt_s: float, xyz_m: FloatArray, alive: BoolArray,
               target: Sequence[float] | None, exposed_now: BoolArray | None = None) -> None:
        """One sample ``dt_s`` after the previous: positions (n, 3) of every mission UAV in
        mission order, which are live, and the target ``(x, y, theta, alt)`` (None when
        destroyed or unknown: nothing is exposed). ``exposed_now`` (n,): :func:`exposed`
        already evaluated for this sample (the scene's referee tracks the same condition)."""
        sep = min_separation_m(xyz_m, alive)
        if sep < self.min_separation_m:
            self.min_separation_m = sep
        if target is None:
            if np.count_nonzero(self.stretch_s):
                self.stretch_s[:] = 0.0
            return
        now = (exposed(xyz_m, alive, target, self.radar_range_m, self.radar_width_rad)
               if exposed_now is None else exposed_now)
        if not np.count_nonzero(now):
            if np.count_nonzero(self.stretch_s):
                self.stretch_s[:] = 0.0
            return
        self.exposure_s[now] += dt_s
        self.stretch_s = np.where(now, self.stretch_s + dt_s, 0.0)
        np.maximum(self.max_stretch_s, self.stretch_s, out=self.max_stretch_s)

    def cycle(self, t_s: float, distance_m: FloatArray, m: FloatArray,
              off_boresight: FloatArray, P: FloatArray) -> None:
        """One planning cycle's per-UAV values (live UAVs only): sets ``time_to_occupy_s``."""
        if self.time_to_occupy_s is None and bool(occupying(
                distance_m, m, off_boresight, P, self.missile_range_m,
                self.off_boresight_limit_rad, self.p_release).any()):
            self.time_to_occupy_s = t_s

    def release(self, sysid: int, t_s: float, range_m: float, hit: bool) -> None:
        self.releases.append(ReleaseFigure(sysid, t_s, range_m, hit))
        if hit and self.kill_t_s is None:
            self.kill_t_s = t_s

    def loss(self, sysid: int, t_s: float, cause: LossCause) -> None:
        if all(x.sysid != sysid for x in self.losses):
            self.losses.append(LossFigure(sysid, t_s, cause))

    def judged(self, kind: str, sysid: int, t_s: float, range_m: float | None) -> None:
        """A referee judgement (its ``protocol.Judgement`` value) about ``sysid``."""
        j = Judgement(kind)
        if j in FIRED:
            self.release(sysid, t_s, math.nan if range_m is None else range_m,
                         j is Judgement.TARGET_DESTROYED)
        elif j is Judgement.UAV_DESTROYED:
            self.loss(sysid, t_s, LossCause.SHOT_DOWN)
        elif j is Judgement.VEHICLE_FAILURE:
            self.loss(sysid, t_s, LossCause.FAILURE)

    # -- reading --------------------------------------------------------------------------
    @property
    def sector_exposure_s(self) -> float:
        return float(self.exposure_s.sum())

    @property
    def max_continuous_sector_exposure_s(self) -> float:
        return float(self.max_stretch_s.max(initial=0.0))

    def exposure_by_sysid(self) -> dict[int, float]:
        return {s: float(self.exposure_s[k]) for k, s in enumerate(self.sysids)}

    def max_stretch_by_sysid(self) -> dict[int, float]:
        return {s: float(self.max_stretch_s[k]) for k, s in enumerate(self.sysids)}

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready figures, keyed as ``report.json``'s."""
        return {
            "time_to_occupy_s": None if self.time_to_occupy_s is None
            else round(self.time_to_occupy_s, 2),
            "kill_t_s": None if self.kill_t_s is None else round(self.kill_t_s, 2),
            "releases": [r.as_dict() for r in self.releases],
            "losses": [x.as_dict() for x in self.losses],
            "min_separation_m": None if not math.isfinite(self.min_separation_m)
            else round(self.min_separation_m, 1),
            "sector_exposure_s": round(self.sector_exposure_s, 2),
            "max_continuous_sector_exposure_s": round(self.max_continuous_sector_exposure_s, 2),
            "sector_exposure_by_uav_s": {str(s): round(v, 2)
                                         for s, v in self.exposure_by_sysid().items()},
            "max_continuous_sector_exposure_by_uav_s": {
                str(s): round(v, 2) for s, v in self.max_stretch_by_sysid().items()},
        }
