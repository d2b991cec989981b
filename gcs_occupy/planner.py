"""The attack-occupying planner loop (model-spec 6): a synchronous, transport-free function.

``Planner(mission).plan(vehicles, tracks, t_s) -> Decision`` is called once per planning cycle
(default 10 Hz of mission time) by the MAVLink service, by the in-process engagement runner
(:mod:`gcs_occupy.engagement`) and by tests, always the same way. Inputs and outputs are plain
frozen dataclasses in SI units in the planning frame (ENU metres, math headings). The planner
keeps only its phase-machine state (phase, leader, side, committed run-ins, release clock), so
the same inputs in the same order give the same decisions.

Each cycle, per model-spec 6: relative motion, radar sector and pseudo point per UAV, indices,
candidates, F, P and the best placeholder point (one :func:`score_cycle` call for
the whole fleet), then guidance and setpoints.

Guidance, and why it is not the plain pseudo point (model-spec 7)
------------------------------------------------------------------
Our turn radius at cruise (about 5.5 km) is larger than our missile range (3 km) and the
target is faster than we are, so steering at the pseudo point alone never closes: a UAV that
reaches the edge of the enemy's sector flying head-on cannot turn in before the target has
passed. The attack therefore needs a *lead turn* started well before the sector edge, from a
wide lateral offset. In the target's frame (x along its heading, y to its left) this is plain
geometry, and the planner does it in three steps:

* **TRACK** - every UAV not in a formation slot, while it is ahead of the target and outside
  its radar range, flies the *lane*: head-on, a lateral offset beside the target's track
  (along the heading a weave swings about), cut toward it over a 15 s look-ahead. The offset
  is sized from the speeds and turn radii (:meth:`Planner._lane_offset_m`): the sector edge
  at radar range plus the sideways travel of the turn from head-on to the heading that runs
  in along the sector edge at our top speed against the target's; no constant tuned to one
  target. Where on the lane to turn in is the run-in prediction's decision. Otherwise (close
  in, abeam or behind) a UAV steers (variable-structure guidance, :func:`vsg_turn_rate`) at
  its plain pseudo point, which takes it out of the sector by the shortest way (the paper's
  purpose for it).
* **OCCUPY** - every cycle the planner predicts, in closed form and vectorised over a fan of
  options, the path of a turn toward the target's track (relative headings 30..150 degrees,
  three turn rates) followed by a straight run-in at top speed, over 120 s. The target is
  predicted, not assumed straight: its heading history (1 Hz, 150 s) is fitted with a steady
  turn or a sinusoidal weave (:mod:`gcs_occupy.model.motion`), and a target whose turns
  follow our nearest UAV is taken as pursuing and rolled out turning at its bank limit toward
  the nearest of the option's own path and the others' present velocities; the options are
  then judged in the target's predicted frame at each sample (straight targets keep the
  closed-form fast path). An option is *clear* when its
  predicted path stays out of the enemy's sector within its radar range (with margins) until
  it first reaches a *hit point*: within 0.9 D_M of the target, outside the sector, the target
  within our missile's off-boresight limit and ``P >= P_release`` there. Among clear options
  the UAV takes the one whose hit point has the highest ``F = eta1 W - eta3 X`` (the exposure
  term ``eta3 X`` prefers hit points away from the enemy's envelope; the defence term is left
  out because it is the same for every option of one UAV), with a small preference for the
  option it flew last cycle. A UAV keeps the run-in it flies while it is clear with the margins
  removed (the sector and radar range themselves, 0.95 D_M, 0.95 of the off-boresight limit):
  it commits with the margins and drops only without them, so noise on the margin's edge
  does not flip it between its run-in and the lane every few cycles. That hit point is the
  UAV's *placeholder point* (1.5-3 km beside the target's track, moving with the target);
  ``CycleScores.best_xy`` (the unconstrained best candidate, usually right behind the target
  and unreachable for a slower UAV) is reported beside it. The leader committing to a run-in
  moves the phase from TRACK to OCCUPY.
* **ATTACK** - once any UAV is within D_M (from FORM_UP, TRACK or OCCUPY: a pursuing target
  can bring itself into range before the leader's run-in is clear): release when
  ``D <= D_M`` and ``P >= P_release`` (spec 4), and also only from outside the enemy's
  sector (``m == 0``) and with the target within the missile's off-boresight limit, one
  release per cycle fleet-wide (highest ``P``) and at most one per ``release_interval_s`` on
  a track, so a hit can be reported before the
  next missile is spent. Any UAV whose shot is good releases: the leader's priority is only
  the tie-break between equally good shots (a wingman with P 0.9 inside D_M does not hold
  fire while the leader is still running in: the target may not give a second chance).

Wingmen fly their leader-follower slots (:func:`formation_slot`, VSG at the slot moving with
the leader, speed trimmed on the along-track slot error) in FORM_UP and TRACK, except a wingman
whose GPS has failed (``gps_ok`` False): a slot is a point beside the leader that it cannot find
without a position fix, so it keeps its present course at its cruise speed instead (task
``course``: a heading and a speed need no fix, and it stays roughly with the formation) and does
not hold up the form-up; from OCCUPY on
each UAV, wingmen included, flies its own clear run-in when it has one (each UAV is scored,
the paper's table has P per UAV), else the lane / pseudo point. A UAV without a clear run-in
that is inside the enemy's sector within 1.25 radar ranges steers at its pseudo point (the
fastest way out), whatever its task. Last, a deconfliction pass keeps ``2 D_safe`` between
the predicted paths (each UAV's turn onto its commanded course at its bank limit, then
straight) over the next 20 s: UAVs are settled in priority order (leader, run-ins,
escapes, the rest) and a later one takes the smallest course offset that clears the others.

Turn-rate commands become setpoints the vehicle's own autopilot can fly (spec 1.4): a
commanded course ``theta + u * course_lead_s`` (an autopilot turning toward a course at rate
``error / course_lead_s``, limited to ``u_max``, reproduces ``u``), a ground speed, an altitude
and a carrot point ``carrot_time_s`` ahead on the commanded course.

Phase machine
-------------
``CONNECT`` until every mission UAV has reported; ``ARM_TAKEOFF`` while any is disarmed or on
the ground (airborne missions pass straight through); ``FORM_UP`` until every wingman is within
``capture_distance`` of its slot or ``form_up_timeout_s`` has passed (the leader already flies
its TRACK steering meanwhile: with a 980 m/s closing speed there is no time to wait); ``TRACK``;
``OCCUPY``; ``ATTACK``; ``EGRESS`` (target destroyed, or no missiles left: fly away from the
target at top speed). ``HOLD`` (operator pause, or no fresh track from TRACK on) makes every
vehicle loiter where it is; ``resume()`` or a fresh track returns to the phase held.
``ABORT`` (operator) is final: no releases, every UAV flies away from the target (or loiters
when there is none).

Losses and the leader rule: a UAV is *live* while it is reported with ``link_ok``. A lost UAV
is left out of the next cycle's scoring and guidance, so the cooperative indices, defence and
slots are re-planned with the UAVs that are left. When the leader is lost the next live UAV
becomes leader: the mission's leader if it is back, else the first live UAV in mission order.
A promoted leader keeps the lead until it is lost itself.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from .mission import Mission
from .model import (
    GRAVITY_MPS2,
    CycleScores,
    ScoringParams,
    formation_slot,
    max_turn_rate,
    score_cycle,
    situation_pair_at_target,
    total_advantage,
    vsg_turn_rate,
    wrap_pi,
    wrap_pi_float,
    wrap_pi_inplace,
)
from .model._types import BoolArray, FloatArray, IntArray, positional_maker
from .model.capability import cooperative_indices, relative_capability
from .model.motion import HeadingFit, fit_heading, predict_path


class Phase(StrEnum):
    CONNECT = "CONNECT"
    ARM_TAKEOFF = "ARM_TAKEOFF"
    FORM_UP = "FORM_UP"
    TRACK = "TRACK"
    OCCUPY = "OCCUPY"
    ATTACK = "ATTACK"
    EGRESS = "EGRESS"
    HOLD = "HOLD"
    ABORT = "ABORT"


#: Phases that need a target track; without a fresh one they turn into HOLD.
_NEEDS_TRACK = (Phase.TRACK, Phase.OCCUPY, Phase.ATTACK)


@dataclass(frozen=True)
class VehicleState:
    """One vehicle's state as the link reports it, SI, planning frame."""

    sysid: int
    x_m: float
    y_m: float
    alt_m: float
    theta_rad: float
    v_mps: float
    armed: bool = True
    airborne: bool = True
    link_ok: bool = True
    in_guided_mode: bool = True
    missiles_left: int = 0
    gps_ok: bool = True
    """The vehicle's GPS is healthy (SYS_STATUS / GPS_RAW_INT). Without it its position is not
    to be trusted, so it is not sent to a formation slot (task ``course``, see the module doc)."""


@dataclass(frozen=True)
class TrackState:
    """A target track. ``destroyed`` is set by whoever referees the engagement."""

    track_id: int
    x_m: float
    y_m: float
    alt_m: float
    theta_rad: float
    v_mps: float
    age_s: float = 0.0
    destroyed: bool = False


@dataclass(frozen=True)
class Setpoint:
    """What one vehicle should fly: a course and speed, an altitude and a carrot point.

    ``lead_xy_m`` is a point ``carrot_time_s`` ahead on the commanded course (for autopilots
    that fly to positions). ``aim_xy_m`` is the point guidance is steering at (pseudo point,
    lane point, slot or placeholder), ``None`` for pure course commands. ``loiter`` means: circle
    ``lead_xy_m`` at ``loiter_radius_m`` (HOLD); ``task`` says why (slot, track, escape,
    occupy, egress, hold, takeoff, lead, course).
    """

    sysid: int
    course_rad: float
    speed_mps: float
    alt_m: float
    lead_xy_m: tuple[float, float]
    aim_xy_m: tuple[float, float] | None
    task: str
    loiter: bool = False
    loiter_radius_m: float = 0.0


@dataclass(frozen=True)
class Release:
    """A weapon-release request: the service (or the judge) fires one missile."""

    sysid: int
    track_id: int
    range_m: float
    P: float
    m: float


@dataclass(frozen=True)
class UavDecision:
    """Per-UAV indices this cycle (model-spec 2-4) and the guidance choice."""

    sysid: int
    role: str
    task: str
    distance_m: float
    m: float
    Ta: float
    Tr: float
    Tv: float
    Tsd: float
    S: float
    threat: float
    W: float
    P: float
    F: float
    best_P: float
    best_F: float
    pseudo_xy_m: tuple[float, float]
    best_xy_m: tuple[float, float]
    placeholder_xy_m: tuple[float, float] | None
    placeholder_P: float


#: The per-UAV CycleScores values a UavDecision carries under the same names.
_UAV_COLUMNS = ("distance_m", "m", "Ta", "Tr", "Tv", "Tsd", "S", "threat", "W", "P", "F",
                "best_P", "best_F")


@dataclass(frozen=True)
class Decision:
    """One planning cycle's output."""

    t_s: float
    phase: Phase
    leader_sysid: int | None
    track_id: int | None
    uavs: tuple[UavDecision, ...]
    setpoints: tuple[Setpoint, ...]
    releases: tuple[Release, ...]
    events: tuple[str, ...]

    def uav(self, sysid: int) -> UavDecision:
        return next(u for u in self.uavs if u.sysid == sysid)

    def setpoint(self, sysid: int) -> Setpoint:
        return next(s for s in self.setpoints if s.sysid == sysid)

    @property
    def leader(self) -> UavDecision | None:
        return next((u for u in self.uavs if u.sysid == self.leader_sysid), None)


# Fan of run-in options: relative headings toward the track, and turn-rate fractions of u_max.
_RUN_IN_RAD = np.radians(np.arange(30.0, 150.01, 10.0))
_TURN_FRACTION = np.array([1.0, 0.75, 0.5])
_OPT_HEADING = np.repeat(_RUN_IN_RAD, _TURN_FRACTION.size)  # (J,)
_OPT_FRACTION = np.tile(_TURN_FRACTION, _RUN_IN_RAD.size)  # (J,)
#: The signed turn rates of one UAV's options, rows (fraction, sign +/-) of _run_in's table:
#: option j turns at _TURN_FRACTION[j % 3], its row is _OPT_RATE_ROW[j] (+1 turning right).
_RATE_SIGN = np.array([1.0, -1.0])
_OPT_RATE_ROW = np.tile(np.arange(_TURN_FRACTION.size) * _RATE_SIGN.size, _RUN_IN_RAD.size)
#: Option j's row when the table has the rows of one sign only: its fraction's.
_OPT_FRACTION_ROW = np.tile(np.arange(_TURN_FRACTION.size), _RUN_IN_RAD.size)
_PREDICT_DT_S = 1.0
_PREDICT_HORIZON_S = 120.0
_PREDICT_T = np.arange(0.0, _PREDICT_HORIZON_S, _PREDICT_DT_S)  # (K,)
#: Safety margins of the prediction: sector half-width and radar range are inflated, the hit
#: range is shrunk and the off-boresight limit tightened, so small tracking errors stay safe.
_SECTOR_MARGIN = 1.1
_RANGE_MARGIN = 1.05
_HIT_RANGE_FRACTION = 0.9
_BORESIGHT_MARGIN = 0.9
#: The same margins for keeping a run-in already flown (a Schmitt trigger): a UAV commits to
#: a run-in only with the margins above, and drops it only when it fails these, the sector
#: and radar range themselves. Without the gap a run-in on the margin's edge is taken and
#: dropped every few cycles (tracking noise moves the edge), and the UAV dithers between
#: its run-in and the lane.
_KEEP_MARGINS = (1.0, 1.0, 0.95, 0.95)  # sector, range, hit range, boresight
#: Preference (in F units per radian) for the run-in flown last cycle: stops dithering.
_HYSTERESIS_PER_RAD = 0.05
#: Preference (F units per second) for earlier hit points.
_TIME_WEIGHT_PER_S = 0.002
#: The track's heading history the motion fit sees: one sample a second, the last 150 s.
_HISTORY_DT_S = 1.0
_HISTORY_S = 150.0
#: Pursuit detection over the last _PURSUIT_WINDOW_S: a turn is faster than
#: _PURSUIT_MIN_RATE_RADPS; a UAV within _PURSUIT_ON_NOSE_RAD of the nose is being pursued.
_PURSUIT_WINDOW_S = 15.0
_PURSUIT_MIN_RATE_RADPS = math.radians(0.5)
_PURSUIT_ON_NOSE_RAD = math.radians(5.0)
#: TRACK lane keeping: look-ahead (s at the UAV's speed) and the largest cut toward the lane.
_LANE_LOOKAHEAD_S = 15.0
_LANE_CUT_RAD = math.radians(60.0)
#: A UAV this far inside 1.25 radar ranges and in the sector escapes via its pseudo point.
_ESCAPE_RANGE_FACTOR = 1.25
#: Deconfliction: look-ahead and the course offsets tried, smallest first.
_SEP_HORIZON_S = 20.0
#: The deconfliction's sample times over the look-ahead (s).
_SEP_T = np.linspace(0.0, _SEP_HORIZON_S, 41)
_SEP_OFFSETS_RAD = np.radians([0.0, 20.0, -20.0, 40.0, -40.0, 60.0, -60.0, 90.0, -90.0])
#: Wingman speed trim on the along-track slot error (1/s).
_SLOT_SPEED_GAIN = 0.05
#: Up to this many live UAVs the guidance runs on Python floats (numpy's per-call cost is
#: most of a small fleet's cycle).
_SMALL_FLEET = 16


#: A target's predicted path over _PREDICT_T in its frame now: x, y, heading change (K,) each.
_Path = tuple[FloatArray, FloatArray, FloatArray]
#: A reacting target's predicted path (x, y, heading change; each (s, J, K)) given the UAVs
#: ``sel`` (s,) fly their options' paths x, y (s, J, K), all in the target's frame now.
_PathOf = Callable[[IntArray, FloatArray, FloatArray], _Path]


@dataclass(frozen=True)
class _RunIn:
    ok: FloatArray  # (n,) bool as float: a clear option exists
    heading: FloatArray  # (n,) chosen relative heading (target frame)
    fraction: FloatArray  # (n,) chosen turn-rate fraction
    hit_xy: FloatArray  # (n, 2) hit point in the target frame
    hit_P: FloatArray  # (n,)


def _arc_planes(psi: FloatArray, sin_psi0: FloatArray, cos_psi0: FloatArray,
                radius: FloatArray) -> FloatArray:
    """(..., 4, K) planes of a turn at heading ``psi`` (..., K) from ``psi0`` (its sine and
    cosine given): its x and y offsets ``radius (sin psi - sin psi0)``,
    ``radius (cos psi0 - cos psi)``, cos and sin."""
    out = np.empty((*psi.shape[:-1], 4, psi.shape[-1]))
    cos, sin = out[..., 2, :], out[..., 3, :]
    np.cos(psi, out=cos)
    np.sin(psi, out=sin)
    np.multiply(radius, np.subtract(sin, sin_psi0), out=out[..., 0, :])
    np.multiply(radius, np.subtract(cos_psi0, cos), out=out[..., 1, :])
    return out


def _turn_paths(state: FloatArray, course_rad: FloatArray, u_max_radps: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """Positions x, y (n, O, T) at ``_SEP_T`` of UAVs ``state`` (n, 4: x, y, heading, speed)
    turning from their heading toward each course (n, O) at their turn-rate limit (n,), then
    flying it straight at their present speed: the deconfliction's prediction of what the
    autopilot flies (its ``error / course_lead_s`` law saturates at the limit for any turn
    that matters here). Closed form: an arc, then a line."""
    theta0 = state[:, 2, None, None]
    err = wrap_pi(course_rad - state[:, 2, None])[:, :, None]  # (n, O, 1)
    u = np.maximum(u_max_radps, 1e-9)[:, None, None]
    t = _SEP_T[None, None, :]
    t_turn = np.abs(err) / u  # (n, O, 1)
    ta = np.minimum(t, t_turn)  # time spent turning
    rate = np.sign(err) * u
    small = np.abs(err) < 1e-6
    safe_rate = np.where(small, 1.0, rate)
    head = theta0 + rate * ta
    # Arc displacement (v / rate)(sin(head) - sin(theta0)), straight when there is no turn.
    arc_x = np.where(small, ta * np.cos(theta0), (np.sin(head) - np.sin(theta0)) / safe_rate)
    arc_y = np.where(small, ta * np.sin(theta0), (np.cos(theta0) - np.cos(head)) / safe_rate)
    line = t - ta
    v = state[:, 3, None, None]
    x = state[:, 0, None, None] + v * (arc_x + line * np.cos(head))
    y = state[:, 1, None, None] + v * (arc_y + line * np.sin(head))
    return np.asarray(x), np.asarray(y)


def _xy(a: FloatArray) -> tuple[float, float]:
    return (float(a[0]), float(a[1]))


_new_setpoint = positional_maker(Setpoint)
_new_run_in = positional_maker(_RunIn)
_new_uav_decision = positional_maker(UavDecision)
_new_decision = positional_maker(Decision)


class Planner:
    """The phase machine and guidance of model-spec 6 for one mission; see the module doc."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.params: ScoringParams = mission.scoring_params()
        self._order = tuple(u.sysid for u in mission.uavs)
        self._mission_ids = frozenset(self._order)
        self._offsets = {u.sysid: np.array(u.formation_offset_m) for u in mission.uavs}
        self._offset_floats = {s: (float(d[0]), float(d[1])) for s, d in self._offsets.items()}
        self._cruise = {u.sysid: u.speed_mps for u in mission.uavs}
        self._alt = {u.sysid: u.alt_m for u in mission.uavs}
        self._phase = Phase.CONNECT
        self._held: Phase | None = None  # the phase HOLD returns to
        self._paused = False
        self._leader: int | None = mission.leader.sysid
        self._seen: set[int] = set()
        self._lost: set[int] = set()
        self._side: float | None = None
        self._committed: dict[int, float] = {}  # sysid -> run-in relative heading
        self._form_up_start_s: float | None = None
        self._last_release_s = -math.inf
        self._deconflict_last_s: dict[int, float] = {}
        self._released: set[int] = set()  # UAVs that have released on the current target
        self._pending_events: list[str] = []
        self._relative_Ts: dict[int, FloatArray] = {}
        self._fans: dict[float, tuple[FloatArray, FloatArray, FloatArray]] = {}
        self._fan_xy: dict[float, tuple[FloatArray, FloatArray]] = {}
        self._lanes: dict[float, float] = {}  # target speed -> lane offset, m
        # The current track's heading history (1 Hz, unwrapped) and the motion fitted to it.
        self._hist_track: int | None = None
        self._hist_t: list[float] = []
        self._hist_theta: list[float] = []
        self._hist_error: list[float] = []  # bearing of the nearest UAV off the target's nose
        self._fit = HeadingFit(0.0, 0.0)
        self._pursuit: bool | None = None  # _pursuing() of the history as it is
        self._lane_theta_rad = 0.0  # the heading the TRACK lane runs along
        # max_turn_rate(v, bank_max) = g tan(bank_max) / max(v, 1e-6): its numerator
        self._g_tan = float(GRAVITY_MPS2 * np.tan(mission.airframe.bank_max_rad))
        # The run-in judge's limits, to commit (the prediction's margins) and to keep a
        # run-in (_KEEP_MARGINS): cos of the sector's half-width and of the off-boresight
        # limit, the zone's and the hit's ranges.
        e = mission.enemy
        self._judge_limits, self._keep_limits = (
            (math.cos(min(e.radar_width_rad / 2.0 * sector_k, math.pi)),
             math.cos(bore_k * mission.ours.missile_off_boresight_rad),
             e.side.radar_range_m * range_k, hit_k * mission.ours.missile_range_m)
            for sector_k, range_k, hit_k, bore_k in (
                (_SECTOR_MARGIN, _RANGE_MARGIN, _HIT_RANGE_FRACTION, _BORESIGHT_MARGIN),
                _KEEP_MARGINS))

    # -- operator hooks ------------------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self._phase

    def pause(self) -> None:
        """Operator pause: every vehicle loiters until :meth:`resume`."""
        self._paused = True
        self._pending_events.append("operator pause")

    def resume(self) -> None:
        self._paused = False
        self._pending_events.append("operator resume")

    def abort(self) -> None:
        """Operator abort: final; no more releases, fly away from the target."""
        if self._phase is not Phase.ABORT:
            self._pending_events.append(f"phase {self._phase.value}->ABORT (operator)")
        self._phase = Phase.ABORT

    def set_weights(
        self, *, eta1: float | None = None, eta2: float | None = None, eta3: float | None = None,
        b1: float | None = None, b2: float | None = None,
    ) -> None:
        """Change the objective's weights (eta1 attack, eta2 defence, eta3 exposure; b1, b2).

        ValueError, and nothing changes, for a weight that is negative or not finite, or a set
        that switches off the release gate (b1 = b2 = 0) or the objective (all eta 0)."""
        new = {k: v for k, v in
               {"eta1": eta1, "eta2": eta2, "eta3": eta3, "b1": b1, "b2": b2}.items()
               if v is not None}
        for key, value in new.items():
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{key} must be a finite number >= 0, got {value}")
        pr = self.params
        merged = dataclasses.replace(
            pr, eta1=new.get("eta1", pr.eta1), eta2=new.get("eta2", pr.eta2),
            eta3=new.get("eta3", pr.eta3), b1=new.get("b1", pr.b1), b2=new.get("b2", pr.b2))
        if merged.b1 + merged.b2 <= 0.0:
            # W = b1 T + b2 S would be 0 everywhere: P = 1 at any point, no release gate
            raise ValueError("b1 and b2 cannot both be 0 (P would be 1 everywhere and every "
                             "release allowed)")
        if merged.eta1 + merged.eta2 + merged.eta3 <= 0.0:
            raise ValueError("eta1, eta2 and eta3 cannot all be 0 (F would be 0 everywhere)")
        self.params = merged
        self._pending_events.append(
            "weights " + " ".join(f"{k}={v:g}" for k, v in sorted(new.items())))

    # -- the cycle -----------------------------------------------------------------------
    def plan(
        self, vehicles: Iterable[VehicleState], tracks: Iterable[TrackState], t_s: float
    ) -> Decision:
        """One planning cycle; synchronous, deterministic, no I/O."""
        events = self._pending_events
        self._pending_events = []
        mission_ids = self._mission_ids
        by_id = {v.sysid: v for v in vehicles if v.sysid in mission_ids}
        self._seen.update(by_id)
        live = [by_id[s] for s in self._order if s in by_id and by_id[s].link_ok]
        live_ids = {v.sysid for v in live}
        if self._phase is not Phase.CONNECT:
            for sid in self._order:
                if sid not in live_ids and sid not in self._lost:
                    self._lost.add(sid)
                    events.append(f"lost {sid}")
                elif sid in live_ids and sid in self._lost:
                    self._lost.discard(sid)
                    events.append(f"back {sid}")
        self._update_leader(live_ids, events)
        track = self._pick_track(tracks)
        self._advance(live, track, t_s, events)

        if not live:
            return _new_decision(t_s, self._phase, None,
                                 None if track is None else track.track_id,
                            (), (), (), tuple(events))
        if track is None or track.destroyed:
            setpoints = self._no_target_setpoints(live, track, t_s)
            return _new_decision(t_s, self._phase, self._leader, None if track is None
                            else track.track_id, (), tuple(setpoints), (), tuple(events))
        return self._engage(live, track, t_s, events)

    # -- bookkeeping ---------------------------------------------------------------------
    def _update_leader(self, live_ids: set[int], events: list[str]) -> None:
        if self._leader in live_ids or not live_ids:
            return
        mission_leader = self.mission.leader.sysid
        new = mission_leader if mission_leader in live_ids else next(
            s for s in self._order if s in live_ids)
        if self._phase is not Phase.CONNECT:
            events.append(f"leader {self._leader}->{new}")
        self._leader = new
        self._side = None  # re-plan the side with the fleet that is left

    def _pick_track(self, tracks: Iterable[TrackState]) -> TrackState | None:
        """The freshest track (ties: lowest id); stale tracks do not count."""
        fresh = [t for t in tracks if t.age_s <= self.mission.planner.track_timeout_s]
        if not fresh:
            return None
        return min(fresh, key=lambda t: (t.destroyed, t.age_s, t.track_id))

    def _set_phase(self, phase: Phase, events: list[str], why: str = "") -> None:
        if phase is not self._phase:
            events.append(f"phase {self._phase.value}->{phase.value}" + (f" ({why})" if why
                                                                         else ""))
            self._phase = phase

    def _advance(self, live: Sequence[VehicleState], track: TrackState | None, t_s: float,
                 events: list[str]) -> None:
        """Phase transitions that do not need this cycle's scores (OCCUPY/ATTACK come later)."""
        if self._phase is Phase.ABORT:
            return
        if self._phase is Phase.CONNECT:
            if not set(self._order) <= self._seen:
                return
            self._set_phase(Phase.ARM_TAKEOFF, events)
        if self._phase is Phase.ARM_TAKEOFF:
            if any(not (v.armed and v.airborne) for v in live):
                return
            self._set_phase(Phase.FORM_UP, events)
            self._form_up_start_s = t_s
        if track is not None and track.destroyed:
            if self._phase not in (Phase.EGRESS, Phase.HOLD):
                self._set_phase(Phase.EGRESS, events, "target destroyed")
            return
        if live and all(v.missiles_left <= 0 for v in live) and self._phase in (
                Phase.OCCUPY, Phase.ATTACK):
            self._set_phase(Phase.EGRESS, events, "no missiles left")
            return
        hold_reason = "operator" if self._paused else (
            "no track" if track is None and (self._phase in _NEEDS_TRACK or (
                self._phase is Phase.HOLD and self._held in _NEEDS_TRACK)) else "")
        if hold_reason:
            if self._phase is not Phase.HOLD:
                self._held = self._phase
                self._set_phase(Phase.HOLD, events, hold_reason)
            return
        if self._phase is Phase.HOLD:
            self._set_phase(self._held or Phase.FORM_UP, events, "resumed")
            self._held = None

    # -- setpoints without a target ------------------------------------------------------
    def _loiter(self, v: VehicleState, task: str = "hold") -> Setpoint:
        radius = float(v.v_mps / max_turn_rate(v.v_mps, self.mission.airframe.bank_max_rad))
        return _new_setpoint(v.sysid, v.theta_rad, max(v.v_mps, self.mission.airframe.v_min_mps),
                        self._alt[v.sysid], (v.x_m, v.y_m), None, task, True, radius)

    def _course(self, v: VehicleState, course_rad: float, speed_mps: float, task: str,
                aim: tuple[float, float] | None) -> Setpoint:
        af = self.mission.airframe
        speed = float(np.clip(speed_mps, af.v_min_mps, af.v_max_mps))
        lead = self.mission.planner.carrot_time_s * speed
        course = float(np.mod(course_rad, 2.0 * math.pi))
        return _new_setpoint(v.sysid, course, speed, self._alt[v.sysid],
                        (v.x_m + lead * math.cos(course), v.y_m + lead * math.sin(course)),
                        aim, task)

    def _courses(self, vs: Sequence[VehicleState], course_rad: FloatArray, speed_mps: FloatArray,
                 tasks: Sequence[str], aims: Sequence[tuple[float, float] | None]
                 ) -> list[Setpoint]:
        """:meth:`_course` for many vehicles at once (the same numbers, one numpy pass)."""
        af = self.mission.airframe
        speed = np.minimum(np.maximum(speed_mps, af.v_min_mps), af.v_max_mps)  # np.clip
        lead = self.mission.planner.carrot_time_s * speed
        course = np.mod(course_rad, 2.0 * math.pi)
        lead_x = np.array([v.x_m for v in vs]) + lead * np.cos(course)
        lead_y = np.array([v.y_m for v in vs]) + lead * np.sin(course)
        return [_new_setpoint(v.sysid, c, s, self._alt[v.sysid], (lx, ly), aim, task)
                for v, c, s, lx, ly, task, aim in zip(
                    vs, course.tolist(), speed.tolist(), lead_x.tolist(), lead_y.tolist(),
                    tasks, aims, strict=True)]

    def _no_target_setpoints(self, live: Sequence[VehicleState], track: TrackState | None,
                             t_s: float) -> list[Setpoint]:
        out: list[Setpoint] = []
        slot_rows: list[int] = []
        leader = next((v for v in live if v.sysid == self._leader), live[0])
        for v in live:
            if self._phase in (Phase.EGRESS, Phase.ABORT) and track is not None:
                away = math.atan2(v.y_m - track.y_m, v.x_m - track.x_m)
                out.append(self._course(v, away, self.mission.airframe.v_max_mps, "egress", None))
            elif self._phase is Phase.ARM_TAKEOFF or self._phase is Phase.CONNECT:
                out.append(self._loiter(v, "takeoff" if not v.airborne else "hold"))
            elif self._phase is Phase.FORM_UP:
                if v.sysid == leader.sysid:
                    out.append(self._course(v, v.theta_rad, self._cruise[v.sysid], "lead", None))
                elif not v.gps_ok:  # no slot it could hold: keep the course
                    out.append(self._course(v, v.theta_rad, self._cruise[v.sysid], "course",
                                            None))
                else:
                    slot_rows.append(len(out))
                    out.append(self._loiter(v))  # replaced below, all slots in one call
            else:
                out.append(self._loiter(v))
        if slot_rows:
            for row, sp in zip(slot_rows, self._slot_setpoints([live[r] for r in slot_rows],
                                                               leader), strict=True):
                out[row] = sp
        if self._phase is Phase.FORM_UP:
            self._maybe_end_form_up(live, leader, t_s, [])
        return out

    # -- formation -----------------------------------------------------------------------
    def _slots_xy(self, vs: Sequence[VehicleState], leader: VehicleState) -> FloatArray:
        """The formation slots (m, 2) of ``vs`` behind ``leader``, one vectorised call
        (a small fleet's on floats, :meth:`_slots_list`)."""
        if len(vs) <= _SMALL_FLEET:
            return np.array(self._slots_list(vs, leader)).reshape(-1, 2)
        offsets = np.array([self._offsets[v.sysid] for v in vs]).reshape(-1, 2)
        return formation_slot(np.array([leader.x_m, leader.y_m]), leader.theta_rad, offsets)

    def _slots_list(self, vs: Sequence[VehicleState], leader: VehicleState
                    ) -> list[tuple[float, float]]:
        """:func:`formation_slot`'s operations on floats, per wingman (numpy's cos and sin of
        the leader's heading): the same slots bit for bit, without numpy's per-call cost."""
        c, s = float(np.cos(leader.theta_rad)), float(np.sin(leader.theta_rad))
        px, py = leader.x_m, leader.y_m
        out = []
        for v in vs:
            d0, d1 = self._offset_floats[v.sysid]
            out.append((px + c * d0 - s * d1, py + s * d0 + c * d1))
        return out

    def _slot_setpoints(self, vs: Sequence[VehicleState], leader: VehicleState
                        ) -> list[Setpoint]:
        """Slot-keeping setpoints for wingmen ``vs``: VSG at the slot moving with the leader,
        speed trimmed on the along-track slot error; vectorised over the wingmen."""
        if not vs:
            return []
        slot = self._slots_xy(vs, leader)
        state = np.array([[v.x_m, v.y_m, v.theta_rad, v.v_mps] for v in vs])
        lead_vel = leader.v_mps * np.array([math.cos(leader.theta_rad),
                                            math.sin(leader.theta_rad)])
        u = self._vsg(state, slot, np.broadcast_to(lead_vel, slot.shape))
        theta = state[:, 2]
        along = ((slot[:, 0] - state[:, 0]) * np.cos(theta)
                 + (slot[:, 1] - state[:, 1]) * np.sin(theta))
        speed = leader.v_mps + _SLOT_SPEED_GAIN * along
        course = theta + u * self.mission.planner.course_lead_s
        return self._courses(vs, course, speed, ["slot"] * len(vs),
                             [(x, y) for x, y in slot.tolist()])

    def _maybe_end_form_up(self, live: Sequence[VehicleState], leader: VehicleState, t_s: float,
                           events: list[str]) -> None:
        cap = self.mission.planner.capture_distance_m
        # A wingman without GPS flies no slot (it keeps its course): it cannot join.
        wingmen = [v for v in live if v.sysid != leader.sysid and v.gps_ok]
        joined = True
        if wingmen:
            gap = self._slots_xy(wingmen, leader) - np.array([[v.x_m, v.y_m] for v in wingmen])
            joined = bool((np.hypot(gap[:, 0], gap[:, 1]) <= cap).all())
        start = self._form_up_start_s if self._form_up_start_s is not None else t_s
        timed_out = t_s - start >= self.mission.planner.form_up_timeout_s
        if joined or timed_out:
            self._set_phase(Phase.TRACK, events, "formed up" if joined else "form-up timeout")

    def _vsg(self, state: FloatArray, point: FloatArray, point_vel: FloatArray) -> FloatArray:
        p = self.mission.planner
        u_max = max_turn_rate(state[:, 3], self.mission.airframe.bank_max_rad)
        return vsg_turn_rate(state, point, point_vel, u_max, p.nav_gain, None,
                             p.boundary_layer_rad)

    # -- engagement ----------------------------------------------------------------------
    def _engage(self, live: Sequence[VehicleState], track: TrackState, t_s: float,
                events: list[str]) -> Decision:
        mission, af = self.mission, self.mission.airframe
        fleet = np.array([[v.x_m, v.y_m, v.theta_rad, v.v_mps, v.alt_m] for v in live])
        target = np.array([track.x_m, track.y_m, track.theta_rad, track.v_mps, track.alt_m])
        sc = score_cycle(fleet, target, self.params, af.v_max_mps)
        n = len(live)
        ids = [v.sysid for v in live]
        li = ids.index(self._leader) if self._leader in ids else 0
        leader = live[li]

        # Target frame: x along the target's heading, y to its left.
        h = np.array([math.cos(track.theta_rad), math.sin(track.theta_rad)])
        left = np.array([-h[1], h[0]])
        rel = fleet[:, :2] - target[:2]
        rel_t = np.empty((n, 2))  # np.stack's result, without its overhead
        rel_t[:, 0], rel_t[:, 1] = rel @ h, rel @ left
        psi0 = wrap_pi_inplace(fleet[:, 2] - track.theta_rad)
        if self._side is None:
            # The side of the target's track the fleet attacks from: where its centroid is.
            self._side = 1.0 if float(rel_t[:, 1].mean()) >= 0.0 else -1.0
            events.append(f"attack side {'left' if self._side > 0 else 'right'} of the track")
        side = self._side

        fit = self._observe(track, t_s, rel_t)
        # The lane runs along the heading a weave swings about (the track's heading else).
        self._lane_theta_rad = fit.mean_heading_rad
        path: _Path | _PathOf | None = None
        # A weave that fits is a weave (its swings agree with a pursuit half the time).
        if fit.weaving:
            path = predict_path(fit, track.v_mps, _PREDICT_T)
        elif self._pursuing():
            path = self._pursuit_model(rel_t, psi0, fleet[:, 3], track.v_mps)
        elif not fit.straight:
            path = predict_path(fit, track.v_mps, _PREDICT_T)

        prev = np.array([self._committed.get(s, np.nan) for s in ids])
        # Only the leader's run-in moves the phase before OCCUPY; a UAV farther than the
        # prediction horizon at closing speed cannot have a clear run-in yet.
        reach = (track.v_mps + af.v_max_mps) * _PREDICT_HORIZON_S
        need = (np.hypot(rel_t[:, 0], rel_t[:, 1]) < reach) & np.array(
            [v.missiles_left > 0 for v in live])
        if self._phase not in (Phase.OCCUPY, Phase.ATTACK):
            need &= np.arange(n) == li
        if self._phase not in (Phase.FORM_UP, Phase.TRACK, Phase.OCCUPY, Phase.ATTACK):
            need[:] = False
        run = self._run_in(rel_t, psi0, fleet[:, 3], track.v_mps, side, prev, sc, need, path)
        lost = need & np.isfinite(prev) & (run.ok == 0.0)
        if lost.any():  # a run-in flown last cycle is kept while it clears the keep margins
            kept = self._run_in(rel_t, psi0, fleet[:, 3], track.v_mps, side, prev, sc, lost,
                                path, keep=True)
            take = kept.ok > 0.0
            for name in ("ok", "heading", "fraction", "hit_xy", "hit_P"):
                getattr(run, name)[take] = getattr(kept, name)[take]

        if self._phase is Phase.FORM_UP:
            self._maybe_end_form_up(live, leader, t_s, events)
        if self._phase in (Phase.FORM_UP, Phase.TRACK) and run.ok[li]:
            self._set_phase(Phase.OCCUPY, events, f"leader {leader.sysid} run-in clear")
        in_range = sc.distance_m <= mission.ours.missile_range_m
        # Some UAV in missile range attacks whatever the phase was: a good shot never waits
        # for the leader's run-in (a pursuing target may bring itself into range).
        if (self._phase in (Phase.FORM_UP, Phase.TRACK, Phase.OCCUPY)
                and bool(in_range.any())):
            self._set_phase(Phase.ATTACK, events, "in missile range")

        # Per-UAV task.
        in_danger = (sc.m != 0.0) & (
            sc.distance_m < _ESCAPE_RANGE_FACTOR * mission.enemy.side.radar_range_m)
        attacking = self._phase in (Phase.OCCUPY, Phase.ATTACK)
        tasks: list[str] = []
        for i, v in enumerate(live):
            if self._phase in (Phase.CONNECT, Phase.ARM_TAKEOFF):
                task = "hold" if v.airborne else "takeoff"
            elif self._phase in (Phase.EGRESS, Phase.ABORT):
                task = "egress"
            elif self._phase is Phase.HOLD:
                task = "hold"
            elif attacking and run.ok[i] and v.missiles_left > 0:
                task = "occupy"
            elif in_danger[i]:
                task = "escape"
            elif i != li and self._phase in (Phase.FORM_UP, Phase.TRACK):
                task = "slot" if v.gps_ok else "course"  # no slot without a position fix
            else:
                task = "track"
            tasks.append(task)
        self._committed = {ids[i]: float(run.heading[i]) for i in range(n)
                           if tasks[i] == "occupy"}

        setpoints = self._guidance(live, tasks, li, track, fleet, rel_t, sc, run, side)

        rank = {"occupy": 1, "escape": 2}
        order = sorted(range(n), key=lambda i: (i != li, rank.get(tasks[i], 3), i))
        setpoints = self._deconflict(live, setpoints, order, t_s, events)
        releases = self._releases(live, track, sc, t_s, events, li)

        # Per-UAV values as Python floats: one tolist per array, not a float() per value.
        cols = {name: getattr(sc, name).tolist() for name in _UAV_COLUMNS}
        pseudo, best_xy = sc.pseudo_xy.tolist(), sc.best_xy.tolist()
        ok, hit_p = run.ok.tolist(), run.hit_P.tolist()
        # The placeholders in the world frame, target + x h + y left (numpy's operations).
        hc, hs, ls = float(h[0]), float(h[1]), float(left[0])
        hit_w = [(track.x_m + hx * hc + hy * ls, track.y_m + hx * hs + hy * hc) if ok[i]
                 else None for i, (hx, hy) in enumerate(run.hit_xy.tolist())]
        # Positional, in UavDecision's field order (_UAV_COLUMNS between task and pseudo_xy_m).
        uavs = [_new_uav_decision(*(
            v.sysid, "leader" if i == li else "wingman", tasks[i], *values,
            (pseudo[i][0], pseudo[i][1]), (best_xy[i][0], best_xy[i][1]),
            hit_w[i], hit_p[i] if ok[i] else math.nan))
            for i, (v, values) in enumerate(zip(live, zip(*cols.values(), strict=True),
                                                strict=True))]
        return _new_decision(t_s, self._phase, leader.sysid, track.track_id, tuple(uavs),
                        tuple(setpoints), tuple(releases), tuple(events))

    def _observe(self, track: TrackState, t_s: float, rel_t: FloatArray) -> HeadingFit:
        """Record the track's heading (1 Hz) and the bearing error of its nose to the
        nearest live UAV (``rel_t`` (n, 2) in its frame); return its motion fit, as of now."""
        if track.track_id != self._hist_track:
            self._hist_track, self._hist_t, self._hist_theta = track.track_id, [], []
            self._hist_error = []
        if not self._hist_t or t_s - self._hist_t[-1] >= _HISTORY_DT_S - 1e-9:
            last = self._hist_theta[-1] if self._hist_theta else track.theta_rad
            self._hist_t.append(t_s)
            self._hist_theta.append(last + wrap_pi_float(track.theta_rad - last))
            j = int(np.argmin(np.hypot(rel_t[:, 0], rel_t[:, 1])))
            self._hist_error.append(math.atan2(rel_t[j, 1], rel_t[j, 0]))
            while t_s - self._hist_t[0] > _HISTORY_S:
                del self._hist_t[0], self._hist_theta[0], self._hist_error[0]
            self._fit = fit_heading(np.array(self._hist_t), np.array(self._hist_theta))
            self._pursuit = None  # a new sample: decided again when asked
        unwrapped = self._hist_theta[-1] + wrap_pi_float(track.theta_rad - self._hist_theta[-1])
        return self._fit.advanced(t_s - self._hist_t[-1], unwrapped)

    def _pursuing(self) -> bool:
        """Does the target steer at our nearest UAV? Over the last _PURSUIT_WINDOW_S its turns
        (heading change per second) agree in sign with its nose's bearing error to the
        nearest UAV, or the error is already small, at nearly every sample, and it turned
        at some. A weave agrees about half the time, a straight target never turns.
        Decided once per history sample (the history changes at 1 Hz, the cycle at 10)."""
        if self._pursuit is None:
            self._pursuit = self._pursuing_now()
        return self._pursuit

    def _pursuing_now(self) -> bool:
        t = np.array(self._hist_t)
        recent = t >= t[-1] - _PURSUIT_WINDOW_S if t.size else t.astype(bool)
        if int(recent.sum()) < 6:
            return False
        rate = np.diff(np.array(self._hist_theta)[recent]) / np.diff(t[recent])
        error = np.array(self._hist_error)[recent][:-1]
        turning = np.abs(rate) > _PURSUIT_MIN_RATE_RADPS
        agree = (turning & (np.sign(rate) == np.sign(error))) | (
            np.abs(error) < _PURSUIT_ON_NOSE_RAD)
        return bool(agree.mean() >= 0.85 and turning.sum() >= 3)

    def _pursuit_model(self, rel_t: FloatArray, psi0: FloatArray, v_mps: FloatArray,
                       target_v_mps: float) -> _PathOf:
        """The target's path if it keeps turning at its bank limit toward our nearest UAV:
        the UAV judged flies its option, the others their present velocity. Rolled out at
        _PREDICT_DT_S, vectorised over (UAV, option)."""
        u_t = float(max_turn_rate(target_v_mps, self.mission.enemy.bank_max_rad))
        t = _PREDICT_T
        ox = rel_t[:, 0, None] + v_mps[:, None] * np.cos(psi0)[:, None] * t  # (n, K)
        oy = rel_t[:, 1, None] + v_mps[:, None] * np.sin(psi0)[:, None] * t
        dt = _PREDICT_DT_S

        def path(sel: IntArray, ux: FloatArray, uy: FloatArray) -> _Path:
            s, n_j, n_k = ux.shape
            x, y, th = np.zeros((s, n_j)), np.zeros((s, n_j)), np.zeros((s, n_j))
            tx, ty, dth = np.empty(ux.shape), np.empty(ux.shape), np.empty(ux.shape)
            others = np.ones((s, ox.shape[0]), dtype=bool)
            others[np.arange(s), sel] = False  # the judged UAV flies its option instead
            blocked = np.where(others, 0.0, np.inf)[:, None, :]  # (s, 1, n): not the judged
            for k in range(n_k):
                tx[..., k], ty[..., k], dth[..., k] = x, y, th
                # The nearest UAV at this sample: the option's own point or another's
                # (squared distances; the error off the nose as one arctan2 of cross, dot).
                own_x, own_y = ux[..., k], uy[..., k]
                d_own = (own_x - x) ** 2 + (own_y - y) ** 2
                dx_o, dy_o = ox[:, k] - x[..., None], oy[:, k] - y[..., None]  # (s, J, n)
                d_o = dx_o * dx_o + dy_o * dy_o + blocked
                j = np.argmin(d_o, -1)
                own = d_own <= np.min(d_o, -1)
                dx = np.where(own, own_x, ox[j, k]) - x
                dy = np.where(own, own_y, oy[j, k]) - y
                c, sn = np.cos(th), np.sin(th)
                error = np.arctan2(c * dy - sn * dx, c * dx + sn * dy)
                u = u_t * np.clip(error / _PURSUIT_ON_NOSE_RAD, -1.0, 1.0)
                mid = th + 0.5 * u * dt
                x = x + target_v_mps * dt * np.cos(mid)
                y = y + target_v_mps * dt * np.sin(mid)
                th = th + u * dt
            return tx, ty, dth

        return path

    def _lane_steering(self, tasks: Sequence[str], track: TrackState, fleet: FloatArray,
                       rel_t: FloatArray, side: float
                       ) -> tuple[BoolArray, FloatArray, FloatArray]:
        """Which UAVs fly the TRACK lane (task "track", ahead of the target along the lane's
        heading, outside its radar range), their commanded courses (n,) and lane points
        (n, 2); one numpy pass that both guidance paths take, so they agree bit for bit.

        Head-on along the lane (psi = pi from the lane's heading), cut toward it by the
        lateral error over a look-ahead of _LANE_LOOKAHEAD_S, and turning toward that course
        no faster than u_max (what a turn-rate command does)."""
        af, p = self.mission.airframe, self.mission.planner
        lane_y = side * self._lane_offset_m(track.v_mps)
        lane_theta = self._lane_theta_rad
        lane_h = np.array([math.cos(lane_theta), math.sin(lane_theta)])
        lane_left = np.array([-lane_h[1], lane_h[0]])
        offset = fleet[:, :2] - np.array([track.x_m, track.y_m])
        along, across = offset @ lane_h, offset @ lane_left
        on_lane = (np.array([t == "track" for t in tasks]) & (along > 0.0)
                   & (np.hypot(rel_t[:, 0], rel_t[:, 1])
                      > self.mission.enemy.side.radar_range_m * _RANGE_MARGIN))
        theta = fleet[:, 2]
        cut = np.clip(np.arctan2(lane_y - across, _LANE_LOOKAHEAD_S * fleet[:, 3]),
                      -_LANE_CUT_RAD, _LANE_CUT_RAD)
        turn_max = max_turn_rate(fleet[:, 3], af.bank_max_rad) * p.course_lead_s
        step = np.clip(wrap_pi(lane_theta + math.pi - cut - theta), -turn_max, turn_max)
        lane_aim = (np.array([track.x_m, track.y_m]) + along[:, None] * lane_h
                    + lane_y * lane_left)
        return on_lane, theta + step, lane_aim

    def _lane_steering_floats(self, tasks: Sequence[str], track: TrackState,
                              fleet: FloatArray, rows: list[list[float]], rel_t: FloatArray,
                              side: float, u_max: list[float]
                              ) -> list[tuple[int, float, list[float]]]:
        """:meth:`_lane_steering` for a small fleet (``rows``: ``fleet``'s rows as floats,
        ``u_max`` their turn-rate limits ``g tan(bank_max) / max(v, 1e-6)``): the same
        operations in the same order on Python floats, numpy's own for the products with
        the lane's axes and the transcendental functions, so the same numbers bit for bit
        (the small-fleet guidance test compares the two guidance paths). Returns (row,
        course, lane point) of each UAV on the lane."""
        p = self.mission.planner
        pick = [i for i, t in enumerate(tasks) if t == "track"]
        if not pick:
            return []
        lane_y = side * self._lane_offset_m(track.v_mps)
        lane_theta = self._lane_theta_rad
        hc, hs = math.cos(lane_theta), math.sin(lane_theta)
        lc, ls = -hs, hc
        # the products with the lane's axes over the whole fleet, as _lane_steering takes
        # them (one matmul each: a BLAS kernel need not round a row alone the same way)
        offset = fleet[:, :2] - np.array([track.x_m, track.y_m])
        along = (offset @ np.array([hc, hs])).tolist()
        across = (offset @ np.array([lc, ls])).tolist()
        radar_m = self.mission.enemy.side.radar_range_m * _RANGE_MARGIN
        dist = np.hypot(rel_t[:, 0], rel_t[:, 1]).tolist()
        on = [i for i in pick if along[i] > 0.0 and dist[i] > radar_m]
        if not on:
            return []
        cut = np.arctan2([lane_y - across[i] for i in on],
                         [_LANE_LOOKAHEAD_S * rows[i][3] for i in on]).tolist()
        out = []
        lead_s = p.course_lead_s
        for i, c in zip(on, cut, strict=True):
            c = min(max(c, -_LANE_CUT_RAD), _LANE_CUT_RAD)
            turn_max = u_max[i] * lead_s
            step = wrap_pi_float(lane_theta + math.pi - c - rows[i][2])
            step = min(max(step, -turn_max), turn_max)
            out.append((i, rows[i][2] + step,
                        [track.x_m + along[i] * hc + lane_y * lc,
                         track.y_m + along[i] * hs + lane_y * ls]))
        return out

    def _guidance(self, live: Sequence[VehicleState], tasks: Sequence[str], li: int,
                  track: TrackState, fleet: FloatArray, rel_t: FloatArray, sc: CycleScores,
                  run: _RunIn, side: float) -> list[Setpoint]:
        """Setpoints for this cycle's tasks, vectorised over the UAVs (one VSG call for the
        pseudo point / slot steering, one course-setpoint pass; the lane from
        :meth:`_lane_steering`)."""
        p, af = self.mission.planner, self.mission.airframe
        n = len(live)
        if n <= _SMALL_FLEET:
            return self._guidance_floats(live, tasks, li, track, fleet, rel_t, sc, run, side)
        leader = live[li]
        target = np.array([track.x_m, track.y_m])
        h = np.array([math.cos(track.theta_rad), math.sin(track.theta_rad)])
        left = np.array([-h[1], h[0]])
        # Task masks from the list (comparing a numpy string array costs more).
        is_slot, is_escape, occupy, egress = (np.array([t == name for t in tasks])
                                              for name in ("slot", "escape", "occupy", "egress"))

        # VSG at the pseudo point (track, escape) or at the slot (slot); one call. A "track"
        # UAV still ahead of the target and outside its radar range flies the lane instead.
        on_lane, lane_course, lane_aim = self._lane_steering(tasks, track, fleet, rel_t, side)
        aim = sc.pseudo_xy.copy()
        point_vel = np.empty((n, 2))
        point_vel[:] = track.v_mps * h
        slot_rows = np.flatnonzero(is_slot)
        if slot_rows.size:
            aim[slot_rows] = self._slots_xy([live[i] for i in slot_rows.tolist()], leader)
            point_vel[slot_rows] = leader.v_mps * np.array(
                [math.cos(leader.theta_rad), math.sin(leader.theta_rad)])
        theta, v_now = fleet[:, 2], fleet[:, 3]
        u_vsg = self._vsg(fleet[:, :4], aim, point_vel)
        course = theta + u_vsg * p.course_lead_s
        if on_lane.any():
            course = np.where(on_lane, lane_course, course)
            aim = np.where(on_lane[:, None], lane_aim, aim)
        cruise = np.array([self._cruise[v.sysid] for v in live])
        speed = np.where(is_escape, af.v_max_mps, cruise)
        if slot_rows.size:
            along = ((aim[:, 0] - fleet[:, 0]) * np.cos(theta)
                     + (aim[:, 1] - fleet[:, 1]) * np.sin(theta))
            speed = np.where(is_slot, leader.v_mps + _SLOT_SPEED_GAIN * along, speed)

        # Run-ins: turn toward the option's heading at its rate, hold speed through the turn
        # (the prediction's turn radius), then top speed.
        if occupy.any():
            u_max = max_turn_rate(v_now, af.bank_max_rad)
            with np.errstate(invalid="ignore"):  # NaN run-ins of the other UAVs
                error = wrap_pi(track.theta_rad + run.heading - theta)
                rate = run.fraction * u_max
                step = np.minimum(np.maximum(error, -rate * p.course_lead_s),
                                  rate * p.course_lead_s)  # np.clip, cheaper here
                turning = np.abs(error) > math.radians(15.0)
            course = np.where(occupy, theta + step, course)
            speed = np.where(occupy, np.where(turning, v_now, af.v_max_mps), speed)
            hit_w = target + run.hit_xy[:, :1] * h + run.hit_xy[:, 1:] * left
            aim = np.where(occupy[:, None], hit_w, aim)

        if egress.any():
            away = np.arctan2(fleet[:, 1] - track.y_m, fleet[:, 0] - track.x_m)
            course = np.where(egress, away, course)
            speed = np.where(egress, af.v_max_mps, speed)
        if "course" in tasks:  # no GPS: the present course at cruise speed, no aim point
            keep = np.array([t == "course" for t in tasks])
            course = np.where(keep, theta, course)
            speed = np.where(keep, cruise, speed)

        aims: list[tuple[float, float] | None] = [
            None if t in ("egress", "course") else (x, y)
            for t, (x, y) in zip(tasks, aim.tolist(), strict=True)]
        setpoints = self._courses(live, course, speed, tasks, aims)
        for i, t in enumerate(tasks):
            if t in ("hold", "takeoff"):
                setpoints[i] = self._loiter(live[i], t)
        return setpoints

    def _guidance_floats(self, live: Sequence[VehicleState], tasks: Sequence[str], li: int,
                         track: TrackState, fleet: FloatArray, rel_t: FloatArray,
                         sc: CycleScores, run: _RunIn, side: float) -> list[Setpoint]:
        """:meth:`_guidance` for a small fleet: the same operations in the same order on
        Python floats per UAV (IEEE arithmetic; Python's % is np.mod), numpy's own
        transcendental functions over the UAVs (math's differ from numpy's in the last bit for
        some inputs), so the same setpoints bit for bit at a fraction of the calls."""
        p, af = self.mission.planner, self.mission.airframe
        n = len(live)
        leader = live[li]
        tx, ty = track.x_m, track.y_m
        hc, hs = math.cos(track.theta_rad), math.sin(track.theta_rad)
        lc, ls = -hs, hc  # left = (-h_y, h_x)
        pseudo = sc.pseudo_xy.tolist()
        rows = fleet.tolist()
        aim = [list(xy) for xy in pseudo]
        pvx, pvy = track.v_mps * hc, track.v_mps * hs
        point_vel = [(pvx, pvy)] * n
        slot_rows = [i for i, t in enumerate(tasks) if t == "slot"]
        if slot_rows:
            slots = self._slots_list([live[i] for i in slot_rows], leader)
            lvx = leader.v_mps * math.cos(leader.theta_rad)
            lvy = leader.v_mps * math.sin(leader.theta_rad)
            for i, xy in zip(slot_rows, slots, strict=True):
                aim[i] = list(xy)
                point_vel[i] = (lvx, lvy)
        # VSG (vsg_turn_rate with u_max = max_turn_rate(v, bank_max), k = u_max)
        g_tan = self._g_tan
        u_max = [g_tan / max(r[3], 1e-6) for r in rows]
        dx = [a[0] - r[0] for a, r in zip(aim, rows, strict=True)]
        dy = [a[1] - r[1] for a, r in zip(aim, rows, strict=True)]
        distance = np.hypot(dx, dy).tolist()
        xi = np.arctan2(dy, dx).tolist()
        off = [x - r[2] for x, r in zip(xi, rows, strict=True)]
        sines = np.sin(xi + off).tolist()
        cos_xi = np.cos(xi).tolist()
        two_pi, pi = 2.0 * math.pi, math.pi
        lead_s, gain, layer = p.course_lead_s, p.nav_gain, p.boundary_layer_rad
        course, speed = [0.0] * n, [0.0] * n
        for i, r in enumerate(rows):
            um = u_max[i]
            point_cross = sines[i] * point_vel[i][0] - cos_xi[i] * point_vel[i][1]
            omega = (r[3] * sines[n + i] - point_cross) / distance[i] if distance[i] > 0.0 else 0.0
            error = (off[i] + pi) % two_pi
            error = (0.0 if error >= two_pi else error) - pi
            u = gain * omega + um * min(max(error / layer, -1.0), 1.0)
            course[i] = r[2] + min(max(u, -um), um) * lead_s
            speed[i] = af.v_max_mps if tasks[i] == "escape" else self._cruise[live[i].sysid]
        if "track" in tasks:  # the lane: _lane_steering's operations on floats
            for i, lane_course, lane_aim in self._lane_steering_floats(
                    tasks, track, fleet, rows, rel_t, side, u_max):
                course[i] = lane_course
                aim[i] = lane_aim
        if slot_rows:
            cos_t = np.cos(fleet[:, 2]).tolist()
            sin_t = np.sin(fleet[:, 2]).tolist()
            for i in slot_rows:
                r = rows[i]
                along = (aim[i][0] - r[0]) * cos_t[i] + (aim[i][1] - r[1]) * sin_t[i]
                speed[i] = leader.v_mps + _SLOT_SPEED_GAIN * along
        # Run-ins: turn toward the option's heading at its rate, hold speed through the turn
        # (the prediction's turn radius), then top speed.
        if "occupy" in tasks:
            heading, fraction = run.heading.tolist(), run.fraction.tolist()
            hit = run.hit_xy.tolist()
            for i, t in enumerate(tasks):
                if t != "occupy":
                    continue
                r = rows[i]
                error = (track.theta_rad + heading[i] - r[2] + pi) % two_pi
                error = (0.0 if error >= two_pi else error) - pi
                rate = fraction[i] * u_max[i]
                step = min(max(error, -rate * lead_s), rate * lead_s)
                course[i] = r[2] + step
                speed[i] = r[3] if abs(error) > math.radians(15.0) else af.v_max_mps
                hx, hy = hit[i]
                aim[i] = [tx + hx * hc + hy * lc, ty + hx * hs + hy * ls]
        if "egress" in tasks:
            away = np.arctan2(fleet[:, 1] - track.y_m, fleet[:, 0] - track.x_m).tolist()
            for i, t in enumerate(tasks):
                if t == "egress":
                    course[i], speed[i] = away[i], af.v_max_mps
        for i, t in enumerate(tasks):
            if t == "course":  # no GPS: the present course at cruise speed, no aim point
                course[i], speed[i] = rows[i][2], self._cruise[live[i].sysid]

        # _courses on floats
        v_lo, v_hi = af.v_min_mps, af.v_max_mps
        carrot = p.carrot_time_s
        speed = [min(max(v, v_lo), v_hi) for v in speed]
        course = [c % two_pi for c in course]
        cos_c, sin_c = np.cos(course).tolist(), np.sin(course).tolist()
        setpoints = []
        for i, (v, t) in enumerate(zip(live, tasks, strict=True)):
            if t in ("hold", "takeoff"):
                setpoints.append(self._loiter(v, t))
                continue
            lead = carrot * speed[i]
            a = None if t in ("egress", "course") else (aim[i][0], aim[i][1])
            setpoints.append(_new_setpoint(v.sysid, course[i], speed[i], self._alt[v.sysid],
                                      (rows[i][0] + lead * cos_c[i],
                                       rows[i][1] + lead * sin_c[i]), a, t))
        return setpoints

    def _deconflict(self, live: Sequence[VehicleState], setpoints: list[Setpoint],
                    order: Sequence[int], t_s: float, events: list[str]) -> list[Setpoint]:
        """Keep ``2 D_safe`` between the UAVs' predicted paths over the next ``_SEP_HORIZON_S``.

        UAVs are settled in priority order (leader, run-ins, escapes, the rest); each later
        UAV whose path would pass closer than that to a settled one takes the smallest course
        offset that clears every settled UAV (or, failing that, the one that keeps the most
        distance). A path is the UAV's turn from its present heading onto the commanded course
        at its bank limit, then straight (:func:`_turn_paths`), not a straight line along the
        commanded course: at a 5.5 km turn radius a 90 degree turn takes some 25 s, and a
        wingman heading for its slot crossed a leader turning onto its lane while both
        straight lines looked clear (issue 10 item 5, paper_6_3 batch seed 1).

        Vectorised over (UAV, offset, other UAV, time): only a UAV that takes an offset
        changes its path, and then its column is recomputed before the UAVs after it are
        settled (the same result as settling them one by one).
        """
        n = len(live)
        if n < 2:
            return setpoints
        safe = 2.0 * self.params.safe_distance_m
        loiter = np.array([sp.loiter for sp in setpoints])
        course = np.array([sp.course_rad for sp in setpoints])
        state = np.array([[v.x_m, v.y_m, v.theta_rad, v.v_mps] for v in live])
        # A loitering UAV's setpoint course is its heading: it is predicted straight.
        opt = course[:, None] + _SEP_OFFSETS_RAD  # (n, O)
        u_max = max_turn_rate(state[:, 3], self.mission.airframe.bank_max_rad)
        rank = np.empty(n, dtype=np.int_)
        rank[np.asarray(order, dtype=np.int_)] = np.arange(n)
        before = rank[None, :] < rank[:, None]  # j is settled before i, (n, n)
        # The commanded paths first (the usual case: nobody needs an offset).
        cur_x, cur_y = _turn_paths(state, course[:, None], u_max)  # (n, 1, T)
        cur_x, cur_y = cur_x[:, 0], cur_y[:, 0]  # (n, T)
        d0 = np.hypot(cur_x[None] - cur_x[:, None], cur_y[None] - cur_y[:, None]).min(-1)
        if not ((np.where(before, d0, np.inf).min(-1) < safe) & ~loiter).any():
            return setpoints
        opt_x, opt_y = _turn_paths(state, opt, u_max)  # (n, O, T)

        def closest(i: int) -> FloatArray:
            """Closest approach (O, n) of UAV i flying each offset to every UAV's path."""
            return np.asarray(np.hypot(opt_x[i][:, None] - cur_x[None],
                                       opt_y[i][:, None] - cur_y[None]).min(-1))

        out = list(setpoints)
        moved: set[int] = set()
        for i in order:
            if loiter[i]:
                continue
            w = np.where(before[i][None, :], closest(i), np.inf).min(-1)  # (O,)
            if not w[0] < safe:
                continue
            clear = np.flatnonzero(w >= safe)
            k = int(clear[0]) if clear.size else int(np.argmax(w))
            if not k:
                continue
            sp = out[i]
            new_course = float(opt[i, k])
            lead = self.mission.planner.carrot_time_s * sp.speed_mps
            out[i] = dataclasses.replace(
                sp, course_rad=float(np.mod(new_course, 2 * math.pi)),
                lead_xy_m=(live[i].x_m + lead * math.cos(new_course),
                           live[i].y_m + lead * math.sin(new_course)))
            cur_x[i], cur_y[i] = opt_x[i, k], opt_y[i, k]  # the UAVs after i see its new path
            moved.add(live[i].sysid)
        for sid in sorted(moved):
            # One event per episode (an episode ends after 5 s without a course offset).
            if t_s - self._deconflict_last_s.get(sid, -math.inf) > 5.0:
                events.append(f"deconflict {sid}")
            self._deconflict_last_s[sid] = t_s
        return out

    def _lane_offset_m(self, target_v_mps: float) -> float:
        """How far beside the target's track a UAV flies head-on before its run-in (TRACK).

        Sized from the speeds and turn radii, not tuned to one geometry. The run-in ends on
        the enemy's sector edge (half-width ``b``, the prediction's margins) flying inward
        along it: a relative velocity ``-s (cos b, sin b)`` at our top speed ``V`` against the
        target's ``V_T`` needs ``s = V_T cos b + sqrt(V^2 - V_T^2 sin^2 b)`` and a heading
        ``psi_f`` (target frame) with ``V cos psi_f = V_T - s cos b``. Turning from head-on
        (``psi = pi``) to ``psi_f`` at cruise speed moves a UAV ``R (1 + cos psi_f)`` toward
        the track (``R`` the cruise turn radius); the sector edge at radar range is
        ``D_R sin b`` out. The lane is their sum. A target too fast to fly along the edge
        (no real ``s``) gets the widest turn, ``cos psi_f = 1``. Where on the lane to turn is
        not decided here: the run-in prediction commits when an option is clear.
        """
        lane = self._lanes.get(target_v_mps)
        if lane is None:
            af, e = self.mission.airframe, self.mission.enemy
            half = min(e.radar_width_rad / 2.0 * _SECTOR_MARGIN, math.pi / 2)
            cos_b, sin_b = math.cos(half), math.sin(half)
            v, v_t = af.v_max_mps, target_v_mps
            disc = v * v - (v_t * sin_b) ** 2
            cos_f = 1.0
            if disc > 0.0:
                s_mps = v_t * cos_b + math.sqrt(disc)
                cos_f = min(max((v_t - s_mps * cos_b) / v, -1.0), 1.0)
            cruise = float(np.mean(list(self._cruise.values())))
            radius_m = cruise / float(max_turn_rate(cruise, af.bank_max_rad))
            lane = (e.side.radar_range_m * _RANGE_MARGIN * sin_b + radius_m * (1.0 + cos_f))
            if len(self._lanes) > 64:
                self._lanes.clear()
            self._lanes[target_v_mps] = lane
        return lane

    def _fan_planes(self, side: float) -> tuple[FloatArray, FloatArray]:
        """The run-in options' (cos, sin) of their headings (2, J) and the same times the
        top speed: fixed per side."""
        planes = self._fan_xy.get(side)
        if planes is None:
            _, cos_h, sin_h = self._fans[side]
            cs = np.stack([cos_h, sin_h])
            planes = self._fan_xy[side] = (cs, self.mission.airframe.v_max_mps * cs)
            for a in planes:
                a.flags.writeable = False
        return planes

    def _relative_T(self, n: int) -> FloatArray:
        """``T`` of ``n`` UAVs against one target (constant for a fleet size)."""
        t = self._relative_Ts.get(n)
        if t is None:
            pr = self.params
            f_r, f_b = cooperative_indices(pr.ours_capability_E, n, pr.enemy_capability_E, 1,
                                           pr.count_exponent_x)
            t = self._relative_Ts[n] = relative_capability(f_r, f_b)
        return t

    def _run_in(self, rel_xy: FloatArray, psi0: FloatArray, v_mps: FloatArray,
                target_v_mps: float, side: float, prev: FloatArray, sc: CycleScores,
                need: FloatArray, path: _Path | _PathOf | None = None,
                keep: bool = False) -> _RunIn:
        """Predict the fan of turn-and-run-in options and pick the best clear one per UAV.

        rel_xy (n, 2) target frame, psi0 (n,) headings relative to the target's, ``need`` (n,)
        bool: which UAVs to evaluate (the others come back not ok); ``keep``: judge with the
        keep margins (_KEEP_MARGINS) instead of the commit margins. ``path`` is the target's
        predicted ``(x, y, dtheta)`` over _PREDICT_T in its frame now when it turns or weaves
        (:func:`~gcs_occupy.model.motion.predict_path`): then every (UAV, option, sample) is
        judged in the target's predicted frame at that sample (:meth:`_judge_on_path`).
        Without it the target keeps its course and speed (as the candidates do). Closed form,
        vectorised, no loop over options: each option (J of them) is sampled every
        _PREDICT_DT_S over the horizon (K samples); its first hit and its first sample in
        the enemy's zone decide it. The turning samples are judged once per turn rate (they
        do not depend on the option otherwise), and only from the first a UAV could be in
        the zone or at a hit (closing at most at v + V_T) to the last any turn lasts; the
        straight run-in only where it passes within reach of the target; the same decisions
        as judging all (UAV, J, K) samples.
        """
        n = rel_xy.shape[0]
        # One block for the five outputs (fewer allocations): ok 0, fraction 1, the rest NaN.
        block = np.full((6, n), np.nan)
        block[0], block[2] = 0.0, 1.0
        out = _new_run_in(block[0], block[1], block[2], block[3:5].T, block[5])
        sel = need.nonzero()[0]
        s = sel.size
        if s == 0:
            return out
        if s < n:
            rel_xy, psi0, v_mps, prev = rel_xy[sel], psi0[sel], v_mps[sel], prev[sel]
        fan = self._fans.get(side)
        if fan is None:  # the options' headings toward the track: fixed per side
            heading = -side * _OPT_HEADING  # sin(heading) has the sign of -side
            fan = self._fans[side] = (heading, np.cos(heading), np.sin(heading))
            for a in fan:
                a.flags.writeable = False
        heading, cos_h, sin_h = fan
        v_max = self.mission.airframe.v_max_mps
        cos_half, cos_bore, zone_m, hit_m = self._keep_limits if keep else self._judge_limits
        u_max = self._g_tan / np.maximum(v_mps, 1e-6)  # max_turn_rate(v_mps, bank_max)
        rate = _OPT_FRACTION * u_max[:, None]  # (s, J)
        t = _PREDICT_T[None, None, :]
        turn = wrap_pi_inplace(heading - psi0[:, None])  # (s, J)
        neg = turn < 0.0
        # the signed turn rate, -rate where turn < 0 (np.where(neg, -rate, rate): a wrapped
        # angle is never -0.0, so the sign of turn is neg)
        w = np.copysign(rate, turn)
        n_opt = heading.size
        # Per option (s, J), one block: tau, then the turn's end point x and y (below), so
        # the clear options' values are gathered in one take.
        opt = np.empty((3, s, n_opt))
        tau = np.divide(np.abs(turn), rate, out=opt[0])
        p0 = psi0[:, None, None]

        def judge(x: FloatArray, y: FloatArray, cos_p: FloatArray, sin_p: FloatArray,
                  flags: BoolArray | None = None) -> tuple[BoolArray, BoolArray]:
            """(in the enemy's zone, a hit) at relative positions flying headings ``cos_p,
            sin_p``. Sector tests without arctan2: off-nose < half <=> x > D cos(half);
            off-boresight <= limit <=> LOS . heading >= D cos(limit), LOS = -(x, y).
            ``flags`` (2, ...): written there, hit first, then zone."""
            dist = np.hypot(x, y)
            outside = x <= dist * cos_half
            if flags is None:
                flags = np.empty((2, *dist.shape), dtype=bool)
            zone, hit = flags[1], flags[0]
            np.less(dist, zone_m, out=zone)
            zone &= ~outside
            np.less_equal(dist, hit_m, out=hit)
            hit &= outside
            hit &= -(x * cos_p + y * sin_p) >= dist * cos_bore
            return zone, hit

        if path is not None:
            return self._pick_run_in(out, sel, n, heading, prev, sc, target_v_mps,
                                     *self._judge_on_path(judge, path, sel, rel_xy, psi0,
                                                          v_mps, w, tau, cos_h, sin_h))

        # The arc, psi(t) = psi0 + w min(t, tau). While turning (t < tau) it depends on the
        # option only through its signed rate, one of the R = 2 len(_TURN_FRACTION) rows of
        # a table per UAV, so the sines and cosines (most of the cost) are taken over (s, R,
        # K) and once per option at the end of its turn instead of over (s, J, K): the same
        # numbers. Planes: the arc's x and y offsets, then cos and sin of the heading.
        # Only the rows some option turns at: every option of one relative heading turns
        # the same way at each of the rates, so the rows are all six, or the three of one
        # sign (usually both signs occur: a head-on UAV has options either way round).
        any_neg = bool(neg.any())
        if any_neg and not neg.all():
            rate_row = _OPT_RATE_ROW + neg  # (s, J): w = -rate where turn < 0
            w_rate = (_TURN_FRACTION[None, :, None] * u_max[:, None, None]
                      * _RATE_SIGN[None, None, :]).reshape(s, -1, 1)  # (s, R, 1)
        else:  # one sign: rows of the fractions alone, (s, 3, 1), the same products
            rate_row = np.broadcast_to(_OPT_FRACTION_ROW, neg.shape)
            w_rate = _TURN_FRACTION[None, :, None] * u_max[:, None, None]
            if any_neg:
                w_rate = w_rate * -1.0
        n_k = _PREDICT_T.size
        k_turn = np.minimum(np.ceil(tau), float(n_k))  # (s, J): first sample past the turn
        zone_r, hit_r = zone_m * 1.001 + 10.0, hit_m * 1.001 + 10.0  # with a margin
        # The table is read at turning samples only (k < k_turn of an option on its row):
        # it stops at the last of them. And it starts where a UAV can first be in the zone
        # or at a hit: its distance falls by at most (v + V_T) a second while it turns
        # (the arc's chord is at most its length), so before (D - r) / (v + V_T), less a
        # sample of margin, no sample is flagged. The same numbers in between.
        k_table = int(k_turn.max())
        reach_r = max(zone_r, hit_r)  # (a bound with a sample of margin: floats will do)
        k_start = max(math.floor(min(
            (math.hypot(x, y) - reach_r) / (v + target_v_mps) if v + target_v_mps > 0.0
            else 0.0 for (x, y), v in zip(rel_xy.tolist(), v_mps.tolist(), strict=True)))
                      - 1, 0)
        sin0, cos0 = np.sin(p0), np.cos(p0)
        # Where each option's turn ends: the arc's x and y offsets there (_arc_planes' own
        # operations, in opt[1:3] beside tau); after it the option flies its heading.
        psi_end = p0[..., 0] + w * tau
        radius_end = v_mps[:, None] / w
        end = opt[1:3]  # (2, s, J)
        np.sin(psi_end, out=end[0])
        end[0] -= sin0[..., 0]
        np.cos(psi_end, out=end[1])
        np.subtract(cos0[..., 0], end[1], out=end[1])
        end *= radius_end
        rel_x = rel_xy[:, 0, None, None] - target_v_mps * t  # (s, 1, K)
        rel_y = rel_xy[:, 1, None, None]

        table: FloatArray | None = None
        if k_start < k_table:
            table = planes = _arc_planes(
                p0 + w_rate * t[..., k_start:k_table], sin0, cos0,
                v_mps[:, None, None] / w_rate)  # (s, R, 4, k_table - k_start)
            # While turning (t < tau) a sample depends on the option only through its rate
            # row (the straight part is 0): the turning samples are judged once per row.
            # hit, zone; one sample more, always set: a row without a flag finds k_table,
            # past every turn (so none, below)
            width = planes.shape[-1]
            flags: BoolArray = np.empty((2, *planes.shape[:2], width + 1), dtype=np.bool_)
            flags[..., width] = True
            judge(planes[:, :, 0] + rel_x[..., k_start:k_table], planes[:, :, 1] + rel_y,
                  planes[:, :, 2], planes[:, :, 3], flags[..., :width])
            # The first hit and zone sample of each option while it turns (k < ceil(tau)):
            # its row's first, if that comes before the turn ends (n_k: none).
            row_first = (flags.argmax(-1) + k_start)[:, np.arange(s)[:, None], rate_row]
            firsts = np.where(row_first < k_turn, row_first, n_k).reshape(2, -1)  # (2, s J)
        else:  # no turning sample can be flagged
            firsts = np.full((2, k_turn.size), n_k)

        # After the turn the path is a straight line in the target frame, p(t) = c0 + u t.
        # What decides an option there: its first hit, and any zone sample before it. So
        # only a line through (a margin of) the hit radius has samples that matter, from
        # where it enters the zone's radius to where it leaves the hit radius (a sample of
        # margin either side); those few are judged, exactly as the full grid would be.
        # x and y (and zone and hit) side by side in (2, ...) arrays: the same operations.
        cs, v_cs = self._fan_planes(side)  # (cos_h, sin_h), v_max (cos_h, sin_h): (2, J)
        u = v_cs.copy()
        u[0] -= target_v_mps  # (ux, uy)
        c0 = end + rel_xy.T[:, :, None]
        c0 -= v_cs[:, None, :] * tau  # (2, s, J)
        uu, cu, cc = u * u, c0 * u[:, None, :], c0 * c0
        qa, qb, qc = uu[0] + uu[1], cu[0] + cu[1], cc[0] + cc[1]
        qb2 = qb * qb
        # The discriminants of the zone's and the hit's radius (the hit's is the smaller).
        disc = qb2 - qa * (qc - np.array([zone_r * zone_r, hit_r * hit_r])[:, None, None])
        root = np.sqrt(np.maximum(disc, 0.0))
        mqb = -qb
        k_lo = np.maximum(k_turn, np.floor((mqb - root[0]) / qa) - 1.0)
        k_hi = np.minimum(float(n_k - 1), np.ceil((mqb + root[1]) / qa) + 1.0)
        count = np.where(disc[1] >= 0.0, np.maximum(k_hi - k_lo + 1.0, 0.0),
                         0.0).astype(np.intp)
        per = count.ravel()
        n_post = int(per.sum())
        if n_post:
            # Flat indices: option o = (UAV, option) and sample k of each judged sample.
            o = np.repeat(np.arange(per.size), per)
            start = np.cumsum(per) - per
            k = np.repeat(k_lo.ravel().astype(np.intp) - start, per)
            k += np.arange(n_post)
            us = o // n_opt
            cs_p = np.take(cs, o - us * n_opt, axis=1)  # (cos, sin) of each sample's option
            t_p = np.take(_PREDICT_T, k)
            straight_p = v_max * np.maximum(t_p - np.take(tau, o), 0.0)
            xy = np.take(end.reshape(2, -1), o, axis=1)
            xy += straight_p * cs_p
            rel_p = np.take(rel_xy.T, us, axis=1)
            rel_p[0] -= target_v_mps * t_p  # rel_x at the sample
            xy += rel_p
            flags_p: BoolArray = np.empty((2, n_post), dtype=np.bool_)  # hit, zone
            judge(xy[0], xy[1], cs_p[0], cs_p[1], flags_p)
            # The first hit and zone sample of each option after the turn: the first of its
            # judged samples that is one (each option's samples are one run, in order);
            # those of the turn came earlier.
            judged = per.nonzero()[0]
            first_p = np.minimum.reduceat(np.where(flags_p, k, n_k), start[judged], axis=1)
            firsts[:, judged] = np.minimum(firsts[:, judged], first_p)
        first_hit, first_zone = firsts[0], firsts[1]

        has_hit = (first_hit < n_k).reshape(s, -1)
        first = np.where(has_hit, first_hit.reshape(s, -1), n_k - 1)  # (s, J)
        # Exposure before the first hit: the first in-zone sample must come later (or never).
        exposed = first_zone.reshape(s, -1) <= first
        # Only the options with a clear hit are scored (the rest are never chosen): the
        # indices below run on those alone, one row each.
        rr, jj = np.nonzero(has_hit & ~exposed)
        if rr.size == 0:
            return out
        kk = first[rr, jj]
        # The hit point and heading there, as the prediction's formula gives them: past its
        # turn from the end point along the option's heading, else the table's planes.
        tau_h, end_hx, end_hy = np.take(opt[:3].reshape(3, -1), rr * n_opt + jj, axis=1)
        t_hit = _PREDICT_T[kk]
        straight_h = v_max * np.maximum(t_hit - tau_h, 0.0)
        cs_h = np.take(cs, jj, axis=1)
        flown = np.concatenate(((end_hx, end_hy), cs_h))  # x, y, cos, sin past the turn
        if table is not None:  # one flat take of the four planes
            # (a hit past its turn reads a sample the table has not: clipped, not taken)
            at = np.minimum(np.maximum(kk - k_start, 0), table.shape[-1] - 1)
            at += (rr * table.shape[1] + rate_row[rr, jj]) * (4 * table.shape[-1])
            turning = np.take(table, at + (np.arange(4) * table.shape[-1])[:, None])
            flown = np.where(tau_h <= t_hit, flown, turning)
        # (no table: no turning sample is flagged, every hit is past its turn)
        hx = flown[0] + straight_h * cs_h[0] + rel_x[rr, 0, kk]
        hy = flown[1] + straight_h * cs_h[1] + rel_y[rr, 0, 0]
        hpsi = np.arctan2(flown[3], flown[2])

        return self._pick_run_in(out, sel, n, heading, prev, sc, target_v_mps, has_hit, rr,
                                 jj, kk, hx, hy, hpsi)

    def _judge_on_path(self, judge: Callable[[FloatArray, FloatArray, FloatArray, FloatArray],
                                             tuple[BoolArray, BoolArray]],
                       path: _Path | _PathOf, sel: IntArray, rel_xy: FloatArray,
                       psi0: FloatArray, v_mps: FloatArray, w: FloatArray, tau: FloatArray,
                       cos_h: FloatArray, sin_h: FloatArray
                       ) -> tuple[BoolArray, IntArray, IntArray, IntArray, FloatArray,
                                  FloatArray, FloatArray]:
        """The run-in options against a turning or weaving target's predicted path: every
        (UAV, option, sample) judged in the target's frame at that sample (its position
        ``path`` x, y, its heading turned by dtheta; or what ``path(sel, x, y)`` predicts
        for the options' own paths x, y (s, J, K), for a target that reacts to them).
        Returns has_hit (s, J), the clear
        options' (UAV row, option, first-hit sample) and the hit points and headings there
        in the target's frame at the hit."""
        af = self.mission.airframe
        t = _PREDICT_T[None, None, :]
        p0 = psi0[:, None, None]
        psi = p0 + w[..., None] * np.minimum(t, tau[..., None])  # (s, J, K)
        arc = _arc_planes(psi, np.sin(p0), np.cos(p0),
                          v_mps[:, None, None] / w[..., None])  # (s, J, 4, K)
        straight = af.v_max_mps * np.maximum(t - tau[..., None], 0.0)  # after the turn
        ux = arc[:, :, 0] + straight * cos_h[None, :, None] + rel_xy[:, 0, None, None]
        uy = arc[:, :, 1] + straight * sin_h[None, :, None] + rel_xy[:, 1, None, None]
        tx, ty, dth = path(sel, ux, uy) if callable(path) else path
        px, py = ux - tx, uy - ty
        cd, sd = np.cos(dth), np.sin(dth)  # into the target's frame at each sample
        x, y = px * cd + py * sd, py * cd - px * sd
        cos_p = arc[:, :, 2] * cd + arc[:, :, 3] * sd
        sin_p = arc[:, :, 3] * cd - arc[:, :, 2] * sd
        zone, hit = judge(x, y, cos_p, sin_p)
        n_k = _PREDICT_T.size
        has_hit: BoolArray = np.asarray(hit.any(-1))
        first: IntArray = np.where(has_hit, hit.argmax(-1), n_k - 1)  # (s, J)
        # Exposure before the first hit: any zone sample earlier than it.
        exposed = (zone & (np.arange(n_k) < first[..., None])).any(-1)
        rr, jj = np.nonzero(has_hit & ~exposed)
        kk: IntArray = first[rr, jj]
        hpsi: FloatArray = np.arctan2(sin_p[rr, jj, kk], cos_p[rr, jj, kk])
        return has_hit, rr, jj, kk, x[rr, jj, kk], y[rr, jj, kk], hpsi

    def _pick_run_in(self, out: _RunIn, sel: IntArray, n: int, heading: FloatArray,
                     prev: FloatArray, sc: CycleScores, target_v_mps: float,
                     has_hit: BoolArray, rr: IntArray, jj: IntArray, kk: IntArray,
                     hx: FloatArray, hy: FloatArray, hpsi: FloatArray) -> _RunIn:
        """Score the clear options (rows ``rr`` = UAV of ``sel``, ``jj`` = option, hit at
        sample ``kk``, hit points ``hx, hy, hpsi`` in the target frame) and fill ``out``
        with each UAV's best; see :meth:`_run_in`."""
        if rr.size == 0:
            return out
        af, pr = self.mission.airframe, self.params
        # F and P at the hit point. The indices depend on relative geometry only, so they
        # are evaluated in the target frame (target at the origin, heading 0).
        s_hit, threat_hit = situation_pair_at_target(
            hx, hy, hpsi, af.v_max_mps, target_v_mps,
            (pr.ours_missile_range_m, pr.ours_radar_range_m),
            (pr.enemy_missile_range_m, pr.enemy_radar_range_m), pr.situation_weights,
            pr.enemy_situation_weights)
        w_hit = total_advantage(self._relative_T(n), s_hit, pr.b1, pr.b2)
        # P of the hit point against this cycle's candidates (the same span as sc.P).
        q_rows = sel[rr]
        lo, hi = sc.W_lo[q_rows], sc.W_hi[q_rows]
        span = np.where(hi > lo, hi - lo, 1.0)
        p_hit = np.minimum(np.maximum((w_hit - lo) / span, 0.0), 1.0)  # np.clip
        f_hit = pr.eta1 * w_hit - pr.eta3 * threat_hit

        ok = p_hit >= pr.p_release
        keep: FloatArray | float = 0.0  # no run-in flown last cycle: no preference
        if not np.isnan(prev).all():
            prev_q = prev[rr]
            keep = np.where(np.isfinite(prev_q), _HYSTERESIS_PER_RAD
                            * np.abs(wrap_pi_inplace(heading[jj] - prev_q)), 0.0)
        # A small preference for earlier hit points: the sooner the occupation, the less
        # time the target has to change its mind (and the shorter the mission).
        t_hit = _PREDICT_T[kk]
        score = np.full(has_hit.shape, -np.inf)
        score[rr, jj] = np.where(ok, f_hit - keep - _TIME_WEIGHT_PER_S * t_hit, -np.inf)
        best = np.argmax(score, axis=-1)
        rows = np.arange(sel.size)
        chosen = np.isfinite(score[rows, best])
        if not chosen.any():
            return out
        # The option each UAV took, as a row of the scored ones.
        q = np.full(has_hit.shape, -1)
        q[rr, jj] = np.arange(rr.size)
        take_q = q[rows, best][chosen]
        picked = sel[chosen]
        out.ok[picked] = 1.0
        out.heading[picked] = heading[best[chosen]]
        out.fraction[picked] = _OPT_FRACTION[best[chosen]]
        out.hit_xy[picked, 0], out.hit_xy[picked, 1] = hx[take_q], hy[take_q]
        out.hit_P[picked] = p_hit[take_q]
        return out

    def _releases(self, live: Sequence[VehicleState], track: TrackState, sc: CycleScores,
                  t_s: float, events: list[str], li: int) -> list[Release]:
        """Weapon release (spec 4): D <= D_M and P >= P_release; see the module doc for more.

        Of the UAVs whose shot is good, the one with the highest P releases; the leader wins
        a tie (its priority is a tie-break, never a reason for a good shot to wait).
        """
        if self._phase not in (Phase.OCCUPY, Phase.ATTACK):
            return []
        if t_s - self._last_release_s < self.mission.planner.release_interval_s:
            return []
        ours = self.mission.ours
        if not any(d <= ours.missile_range_m for d in sc.distance_m.tolist()):
            return []  # the usual case: nobody in missile range
        xy_theta = np.array([[v.x_m, v.y_m, v.theta_rad] for v in live])
        los = np.arctan2(track.y_m - xy_theta[:, 1], track.x_m - xy_theta[:, 0])
        boresight = np.abs(wrap_pi(los - xy_theta[:, 2]))
        p_now = sc.P
        can = ((sc.distance_m <= ours.missile_range_m) & (p_now >= self.params.p_release)
               & (sc.m == 0.0) & (boresight <= ours.missile_off_boresight_rad)
               & np.array([v.missiles_left > 0 for v in live]))
        if not can.any():
            return []
        p_can = np.where(can, sc.P, -np.inf)
        best = np.flatnonzero(p_can == p_can.max())
        i = li if li in best else int(best[0])
        self._last_release_s = t_s
        v = live[i]
        self._released.add(v.sysid)
        events.append(f"release {v.sysid} on {track.track_id} at {sc.distance_m[i]:.0f} m "
                      f"P={sc.P[i]:.2f}")
        return [Release(v.sysid, track.track_id, float(sc.distance_m[i]), float(sc.P[i]),
                        float(sc.m[i]))]
