"""The vectorised planner makes the same decisions as the per-UAV code it replaced.

Two guards:

* **Lockstep** - the in-process engagement of the paper mission (3 UAVs) and of a 12-UAV
  variant (a spread-out grid, :func:`fleet_toml`) is flown with a planner whose vectorised
  steps (guidance setpoints, deconfliction, the form-up check) are each also computed by the
  per-UAV reference code kept below (``_ref_*``: the previous implementation, verbatim
  but for ``self`` -> ``planner``) on the same inputs; every cycle's results must agree.
* **Frozen** - phases, releases and sums over every setpoint of those runs, recorded with the
  per-UAV code, must come out again (closed loop: a changed decision anywhere shows here).

Plus crowded random scenes for the deconfliction (many course offsets per cycle) and the
form-up slots without a track.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs_occupy import engagement
from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.model import formation_slot, max_turn_rate, wrap_pi
from gcs_occupy.planner import (
    _LANE_CUT_RAD,
    _LANE_LOOKAHEAD_S,
    _RANGE_MARGIN,
    _SEP_OFFSETS_RAD,
    _SEP_T,
    _SLOT_SPEED_GAIN,
    Decision,
    Phase,
    Planner,
    Setpoint,
    TrackState,
    VehicleState,
)

MISSION_PATH = Path(__file__).resolve().parents[1] / "missions" / "paper_6_3.toml"
TOL = 1e-9


def fleet_toml(n: int, spacing_m: float = 2500.0) -> str:
    """The paper mission with ``n`` UAVs in a grid on the leader's left and behind it."""
    text = MISSION_PATH.read_text()
    head, rest = text.split("[[uav]]", 1)
    tail = rest[rest.index("[enemy]"):]
    width = math.ceil(math.sqrt(n))
    c, s = math.cos(math.radians(45.0)), math.sin(math.radians(45.0))
    blocks = []
    for k in range(n):
        row, col = divmod(k, width)
        fwd, left = -spacing_m * row, spacing_m * col
        x, y = c * fwd - s * left, s * fwd + c * left
        blocks.append(
            f'[[uav]]\nname = "UAV{k + 1}"\nposition_km = [{x / 1000.0!r}, {y / 1000.0!r}]\n'
            f'alt_m = 1000\nheading_deg = 45\nspeed_mps = 450\n'
            f'role = "{"leader" if k == 0 else "wingman"}"\n'
            f"formation_offset_m = [{fwd!r}, {left!r}]\nimportance = {2 if k == 0 else 1}\n")
    return head + "\n".join(blocks) + "\n" + tail


def mission_of(n: int, tmp_path: Path) -> Mission:
    if n == 3:
        return load_mission(MISSION_PATH)
    path = tmp_path / f"fleet_{n}.toml"
    path.write_text(fleet_toml(n))
    return load_mission(path)


def assert_same(got: Any, want: Any, path: str = "") -> None:
    """Equal, floats to ``TOL`` (relative above 1), NaN == NaN; recursive over dataclasses."""
    if dataclasses.is_dataclass(got) and not isinstance(got, type):
        assert type(got) is type(want), path
        for f in dataclasses.fields(got):
            assert_same(getattr(got, f.name), getattr(want, f.name), f"{path}.{f.name}")
    elif isinstance(got, tuple | list):
        assert isinstance(want, tuple | list) and len(got) == len(want), path
        for k, (a, b) in enumerate(zip(got, want, strict=True)):
            assert_same(a, b, f"{path}[{k}]")
    elif isinstance(got, float) and isinstance(want, float):
        assert (math.isnan(got) and math.isnan(want)) or abs(got - want) <= TOL * max(
            1.0, abs(want)), f"{path}: {got!r} != {want!r}"
    else:
        assert got == want, f"{path}: {got!r} != {want!r}"


# -- the per-UAV reference code (the implementation before vectorisation) ---------------------
def _ref_slot_xy(planner: Planner, v: VehicleState, leader: VehicleState) -> Any:
    return formation_slot(np.array([leader.x_m, leader.y_m]), leader.theta_rad,
                          planner._offsets[v.sysid])


def _ref_slot_setpoint(planner: Planner, v: VehicleState, leader: VehicleState) -> Setpoint:
    slot = _ref_slot_xy(planner, v, leader)
    lead_vel = leader.v_mps * np.array([math.cos(leader.theta_rad),
                                        math.sin(leader.theta_rad)])
    u = planner._vsg(np.array([[v.x_m, v.y_m, v.theta_rad, v.v_mps]]), slot[None],
                     lead_vel[None])
    along = float((slot[0] - v.x_m) * math.cos(v.theta_rad)
                  + (slot[1] - v.y_m) * math.sin(v.theta_rad))
    speed = leader.v_mps + _SLOT_SPEED_GAIN * along
    return planner._course(v, v.theta_rad + float(u[0]) * planner.mission.planner.course_lead_s,
                           speed, "slot", (float(slot[0]), float(slot[1])))


def _ref_guidance(planner: Planner, live: Sequence[VehicleState], tasks: Sequence[str], li: int,
                  track: TrackState, fleet: Any, rel_t: Any, sc: Any, run: Any,
                  side: float) -> list[Setpoint]:
    p, af = planner.mission.planner, planner.mission.airframe
    n = len(live)
    leader = live[li]
    target = np.array([track.x_m, track.y_m])
    h = np.array([math.cos(track.theta_rad), math.sin(track.theta_rad)])
    left = np.array([-h[1], h[0]])
    lane_y = side * planner._lane_offset_m(track.v_mps)
    lane_theta = planner._lane_theta_rad
    lane_h = np.array([math.cos(lane_theta), math.sin(lane_theta)])
    lane_left = np.array([-lane_h[1], lane_h[0]])
    along = (fleet[:, :2] - target) @ lane_h
    across = (fleet[:, :2] - target) @ lane_left
    aim = sc.pseudo_xy.copy()
    u_track = planner._vsg(fleet[:, :4], aim, (track.v_mps * h)[None, :].repeat(n, 0))
    u_max = max_turn_rate(fleet[:, 3], af.bank_max_rad)
    setpoints: list[Setpoint] = []
    for i, v in enumerate(live):
        task = tasks[i]
        if task in ("hold", "takeoff"):
            setpoints.append(planner._loiter(v, task))
        elif task == "egress":
            away = math.atan2(v.y_m - track.y_m, v.x_m - track.x_m)
            setpoints.append(planner._course(v, away, af.v_max_mps, "egress", None))
        elif task == "slot":
            setpoints.append(_ref_slot_setpoint(planner, v, leader))
        elif task == "occupy":
            course = track.theta_rad + float(run.heading[i])
            error = float(wrap_pi(course - v.theta_rad))
            rate = float(run.fraction[i] * u_max[i])
            step = float(np.clip(error, -rate * p.course_lead_s, rate * p.course_lead_s))
            turning = abs(error) > math.radians(15.0)
            speed = v.v_mps if turning else af.v_max_mps
            hit_w = target[:2] + run.hit_xy[i, 0] * h + run.hit_xy[i, 1] * left
            setpoints.append(planner._course(v, v.theta_rad + step, speed, "occupy",
                                             (float(hit_w[0]), float(hit_w[1]))))
        elif (task == "track" and along[i] > 0.0 and math.hypot(rel_t[i, 0], rel_t[i, 1])
              > planner.mission.enemy.side.radar_range_m * _RANGE_MARGIN):
            # The lane (along the heading a weave swings about): head-on, cut toward it over
            # the look-ahead, at most u_max.
            cut = float(np.clip(math.atan2(lane_y - across[i], _LANE_LOOKAHEAD_S * v.v_mps),
                                -_LANE_CUT_RAD, _LANE_CUT_RAD))
            turn = float(u_max[i]) * p.course_lead_s
            step = float(np.clip(wrap_pi(lane_theta + math.pi - cut - v.theta_rad),
                                 -turn, turn))
            lane_w = target[:2] + along[i] * lane_h + lane_y * lane_left
            setpoints.append(planner._course(v, v.theta_rad + step, planner._cruise[v.sysid],
                                             task, (float(lane_w[0]), float(lane_w[1]))))
        else:
            speed = af.v_max_mps if task == "escape" else planner._cruise[v.sysid]
            setpoints.append(planner._course(
                v, v.theta_rad + float(u_track[i]) * p.course_lead_s, speed, task,
                (float(aim[i, 0]), float(aim[i, 1]))))
    return setpoints


def _ref_turn_path(v: VehicleState, course: float, u_max: float) -> list[tuple[float, float]]:
    """Where ``v`` is at each of ``_SEP_T``, turning at ``u_max`` toward ``course`` then
    flying it straight: one UAV, one sample at a time, on Python floats."""
    err = math.remainder(course - v.theta_rad, 2 * math.pi)
    rate = math.copysign(u_max, err)
    out = []
    for t in _SEP_T.tolist():
        ta = min(t, abs(err) / u_max)
        head = v.theta_rad + rate * ta
        if abs(err) < 1e-6:
            x, y = ta * math.cos(v.theta_rad), ta * math.sin(v.theta_rad)
        else:
            x = (math.sin(head) - math.sin(v.theta_rad)) / rate
            y = (math.cos(v.theta_rad) - math.cos(head)) / rate
        out.append((v.x_m + v.v_mps * (x + (t - ta) * math.cos(head)),
                    v.y_m + v.v_mps * (y + (t - ta) * math.sin(head))))
    return out


def _ref_deconflict(planner: Planner, live: Sequence[VehicleState], setpoints: list[Setpoint],
                    order: Sequence[int], t_s: float, events: list[str]) -> list[Setpoint]:
    if len(live) < 2:
        return setpoints
    safe = 2.0 * planner.params.safe_distance_m
    bank = planner.mission.airframe.bank_max_rad
    u_max = [float(max_turn_rate(v.v_mps, bank)) for v in live]
    paths = [_ref_turn_path(v, sp.course_rad, u) for v, sp, u in zip(live, setpoints, u_max,
                                                                     strict=True)]
    out = list(setpoints)
    moved: set[int] = set()
    settled: list[int] = []
    for i in order:
        if settled and not out[i].loiter:
            c = [setpoints[i].course_rad + float(o) for o in _SEP_OFFSETS_RAD]
            options = [_ref_turn_path(live[i], ck, u_max[i]) for ck in c]
            worst = np.array([min(math.hypot(p[0] - q[0], p[1] - q[1])
                                  for j in settled for p, q in zip(opt, paths[j], strict=True))
                              for opt in options])
            if worst[0] < safe:
                clear = np.flatnonzero(worst >= safe)
                k = int(clear[0]) if clear.size else int(np.argmax(worst))
                if k:
                    sp = out[i]
                    new_course = c[k]
                    lead = planner.mission.planner.carrot_time_s * sp.speed_mps
                    out[i] = dataclasses.replace(
                        sp, course_rad=float(np.mod(new_course, 2 * math.pi)),
                        lead_xy_m=(live[i].x_m + lead * math.cos(new_course),
                                   live[i].y_m + lead * math.sin(new_course)))
                    paths[i] = options[k]
                    moved.add(live[i].sysid)
        settled.append(i)
    for sid in sorted(moved):
        if t_s - planner._deconflict_last_s.get(sid, -math.inf) > 5.0:
            events.append(f"deconflict {sid}")
        planner._deconflict_last_s[sid] = t_s
    return out


def _ref_maybe_end_form_up(planner: Planner, live: Sequence[VehicleState], leader: VehicleState,
                           t_s: float, events: list[str]) -> None:
    cap = planner.mission.planner.capture_distance_m
    joined = all(
        float(np.hypot(*(_ref_slot_xy(planner, v, leader) - np.array([v.x_m, v.y_m])))) <= cap
        for v in live if v.sysid != leader.sysid)
    start = planner._form_up_start_s if planner._form_up_start_s is not None else t_s
    timed_out = t_s - start >= planner.mission.planner.form_up_timeout_s
    if joined or timed_out:
        planner._set_phase(Phase.TRACK, events, "formed up" if joined else "form-up timeout")


class _Checked(Planner):
    """The planner, with each vectorised step checked against its reference every call."""

    def __init__(self, mission: Mission) -> None:
        super().__init__(mission)
        self.checks: Counter[str] = Counter()
        self.decisions: list[Decision] = []

    def plan(self, vehicles: Iterable[VehicleState], tracks: Iterable[TrackState],
             t_s: float) -> Decision:
        decision = super().plan(vehicles, tracks, t_s)
        self.decisions.append(decision)
        return decision

    def _guidance(self, *args: Any) -> list[Setpoint]:
        got = super()._guidance(*args)
        assert_same(got, _ref_guidance(self, *args), "guidance")
        self.checks["guidance"] += 1
        return got

    def _deconflict(self, live: Sequence[VehicleState], setpoints: list[Setpoint],
                    order: Sequence[int], t_s: float, events: list[str]) -> list[Setpoint]:
        last, ref_events = dict(self._deconflict_last_s), list(events)
        want = _ref_deconflict(self, live, setpoints, order, t_s, ref_events)
        ref_last, self._deconflict_last_s = self._deconflict_last_s, last
        got = super()._deconflict(live, setpoints, order, t_s, events)
        assert_same(got, want, "deconflict")
        assert events == ref_events and self._deconflict_last_s == ref_last
        self.checks["deconflict"] += 1
        self.checks["offsets"] += sum(a != b for a, b in zip(got, setpoints, strict=True))
        return got

    def _maybe_end_form_up(self, live: Sequence[VehicleState], leader: VehicleState,
                           t_s: float, events: list[str]) -> None:
        phase, ref_events = self._phase, list(events)
        _ref_maybe_end_form_up(self, live, leader, t_s, ref_events)
        ref_phase, self._phase = self._phase, phase
        super()._maybe_end_form_up(live, leader, t_s, events)
        assert self._phase is ref_phase and events == ref_events
        self.checks["form_up"] += 1


# Recorded with the per-UAV code checking every cycle (re-recorded when the in-process runner
# moved onto the bundled fleet's scene, issue 11, and again when it read the vehicles and the
# target as the scene reports them, with the planner as it was before its speed-up, which the
# optimised planner reproduces exactly; and when the planner generalised, issue 10 item 5:
# the lane, the longer run-in horizon, the release rule; and when the deconfliction predicted
# each UAV's turn instead of a straight line; and when a run-in flown is kept with the keep
# margins, a Schmitt trigger against dithering): phase events, releases (t, sysid,
# range, P), the number of deconflict events, and fsum over every cycle's setpoints of course,
# speed and lead x + y.
FROZEN: dict[int, dict[str, Any]] = {
    3: dict(
        cycles=952, deconflict=2,
        events=[(0.1, 'phase CONNECT->ARM_TAKEOFF'),
                (0.1, 'phase ARM_TAKEOFF->FORM_UP'),
                (0.1, 'attack side left of the track'),
                (30.1, 'phase FORM_UP->TRACK (form-up timeout)'),
                (44.2, 'phase TRACK->OCCUPY (leader 2 run-in clear)'),
                (90.2, 'phase OCCUPY->ATTACK (in missile range)'),
                (90.2, 'release 2 on 14729217 at 2969 m P=0.91'),
                (90.30000000000001, 'phase ATTACK->EGRESS (target destroyed)')],
        releases=[(90.2, 2, 2969.466477588828, 0.9087306299049549)],
        sums=(10103.508994544458, 1228270.074879327, 48298370.193541035),
        tasks={'slot': 882, 'track': 698, 'occupy': 1126, 'egress': 150}),
    12: dict(
        cycles=958, deconflict=13,
        events=[(0.1, 'phase CONNECT->ARM_TAKEOFF'),
                (0.1, 'phase ARM_TAKEOFF->FORM_UP'),
                (0.1, 'attack side right of the track'),
                (0.1, 'phase FORM_UP->TRACK (formed up)'),
                (45.1, 'phase TRACK->OCCUPY (leader 1 run-in clear)'),
                (90.80000000000001, 'phase OCCUPY->ATTACK (in missile range)'),
                (90.80000000000001, 'release 1 on 14729217 at 2975 m P=0.90'),
                (90.9, 'phase ATTACK->EGRESS (target destroyed)')],
        releases=[(90.80000000000001, 1, 2974.8991498932714, 0.9041842942045545)],
        sums=(27286.469673180436, 4976290.086011178, 140103275.6089451),
        tasks={'track': 2380, 'slot': 4950, 'occupy': 3566, 'egress': 600}),
}


@pytest.mark.parametrize("n", [3, 12])
def test_engagement_decisions_match_the_per_uav_code(n: int, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    planners: list[_Checked] = []

    def make(mission: Mission) -> _Checked:
        planners.append(_Checked(mission))
        return planners[-1]

    monkeypatch.setattr(engagement, "Planner", make)
    engagement.run_engagement(mission_of(n, tmp_path))
    (planner,) = planners
    decisions, frozen = planner.decisions, FROZEN[n]
    assert len(decisions) == frozen["cycles"]
    # Every cycle against the target was checked (the egress after the kill has none), and
    # the runs exercise slots, run-ins and course offsets.
    assert planner.checks["guidance"] == sum(1 for d in decisions if d.uavs) > 800
    assert planner.checks["deconflict"] == planner.checks["guidance"]
    assert planner.checks["form_up"] > 0 and planner.checks["offsets"] > 0

    events = [(d.t_s, e) for d in decisions for e in d.events]
    assert [e for e in events if not e[1].startswith("deconflict")] == frozen["events"]
    assert sum(e[1].startswith("deconflict") for e in events) == frozen["deconflict"]
    assert_same([(d.t_s, r.sysid, r.range_m, r.P) for d in decisions for r in d.releases],
                frozen["releases"], "releases")
    setpoints = [sp for d in decisions for sp in d.setpoints]
    sums = (math.fsum(sp.course_rad for sp in setpoints),
            math.fsum(sp.speed_mps for sp in setpoints),
            math.fsum(sp.lead_xy_m[0] + sp.lead_xy_m[1] for sp in setpoints))
    assert_same(sums, frozen["sums"], "sums")
    assert dict(Counter(sp.task for sp in setpoints)) == frozen["tasks"]


def _random_scene(rng: np.random.Generator, mission: Mission, n: int, spread_m: float,
                  one_loiters: bool) -> tuple[list[VehicleState], list[Setpoint], list[int]]:
    """``n`` UAVs within +-``spread_m``, random headings, a random course setpoint each (one
    replaced by a loiter when ``one_loiters``) and a random settling order."""
    live = []
    for s in range(n):
        x_m, y_m = rng.uniform(-spread_m, spread_m, 2).tolist()
        live.append(VehicleState(s + 1, x_m, y_m, 1000.0,
                                 float(rng.uniform(-math.pi, math.pi)), 450.0))
    planner = Planner(mission)
    setpoints = [planner._course(v, float(rng.uniform(0.0, 2 * math.pi)),
                                 float(rng.uniform(300.0, 500.0)), "track", None)
                 for v in live]
    if one_loiters:
        setpoints[int(rng.integers(n))] = planner._loiter(live[0])
    return live, setpoints, [int(i) for i in rng.permutation(n)]


def test_deconflict_matches_the_per_uav_code_in_crowded_scenes(tmp_path: Path) -> None:
    mission = mission_of(12, tmp_path)
    rng = np.random.default_rng(3)
    offsets = 0
    for scene in range(40):
        n = int(rng.integers(2, 13))
        live, setpoints, order = _random_scene(rng, mission, n, 3000.0, scene % 4 == 0)
        planner, ref = Planner(mission), Planner(mission)
        ref_events: list[str] = []
        want = _ref_deconflict(ref, live, setpoints, order, 1.0, ref_events)
        events: list[str] = []
        got = planner._deconflict(live, setpoints, order, 1.0, events)
        assert_same(got, want, f"scene {scene}")
        assert events == ref_events
        offsets += sum(a != b for a, b in zip(got, setpoints, strict=True))
    assert offsets > 40  # the scenes are crowded: many UAVs take course offsets


def test_form_up_slots_without_a_track_match_the_per_uav_code(tmp_path: Path) -> None:
    mission = mission_of(12, tmp_path)
    rng = np.random.default_rng(5)
    vehicles = [VehicleState(u.sysid, u.x_m + float(rng.normal(0, 800)),
                             u.y_m + float(rng.normal(0, 800)), u.alt_m,
                             u.theta_rad + float(rng.normal(0, 0.5)),
                             float(rng.uniform(320.0, 480.0)), missiles_left=2)
                for u in mission.uavs]
    planner = Planner(mission)
    planner.plan(vehicles, [], 0.0)  # CONNECT -> FORM_UP (airborne)
    decision = planner.plan(vehicles, [], 0.1)
    assert decision.phase is Phase.FORM_UP
    leader = vehicles[0]
    want = [_ref_slot_setpoint(planner, v, leader) for v in vehicles[1:]]
    assert_same(list(decision.setpoints[1:]), want, "slots")
    assert decision.setpoints[0].task == "lead"


def test_the_comparison_sees_a_small_difference() -> None:
    sp = Setpoint(1, 1.0, 450.0, 1000.0, (0.0, 0.0), None, "track")
    assert_same(sp, dataclasses.replace(sp, course_rad=1.0 + 0.5 * TOL))
    with pytest.raises(AssertionError):
        assert_same(sp, dataclasses.replace(sp, course_rad=1.0 + 1e-7))
    with pytest.raises(AssertionError):
        assert_same(sp, dataclasses.replace(sp, task="slot"))


@pytest.mark.parametrize("n", [3, 12])
def test_small_fleet_guidance_on_floats_is_the_array_guidance_bit_for_bit(
        n: int, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The Python-float guidance of a small fleet gives the array guidance's setpoints,
    every float equal, on every cycle of a closed-loop run."""
    import gcs_occupy.planner as planner_module
    checked = Counter[str]()

    class Both(Planner):
        def _guidance(self, *args: Any) -> list[Setpoint]:
            fast = Planner._guidance_floats(self, *args)
            with monkeypatch.context() as m:
                m.setattr(planner_module, "_SMALL_FLEET", 0)  # the array path
                slow = Planner._guidance(self, *args)
            assert fast == slow
            checked.update(sp.task for sp in fast)
            return fast

    monkeypatch.setattr(engagement, "Planner", Both)
    engagement.run_engagement(mission_of(n, tmp_path))
    assert {"slot", "track", "occupy"} <= set(checked)


