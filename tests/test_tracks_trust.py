"""Track trust (issue 8): one designated target, plausibility bounds, the cap and its counters.

Unit tests of :class:`gcs_occupy.tracks.TrackTable` on the paper's mission: every rejection
reason with its counter and its one logged event, future and stale timestamps, the cap's
eviction order (the target never evicted), expiry, and the service's ADS-B source check.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest

from gcs_occupy.link.convert import Track
from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.tracks import (
    LOGGED_REJECTIONS,
    RANK_EXTERNAL,
    RANK_SURVEILLANCE,
    RANK_VEHICLE,
    Rejection,
    TrackBounds,
    TrackTable,
    designated_target,
    track_id_from_name,
)
from sim_link.testing import PAPER_MISSION, mission_variant

FOREIGN = 0x400001


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(PAPER_MISSION)


def target_id(mission: Mission) -> int:
    return mission.enemy.icao_address & 0xFFFFFF


def track(track_id: int, x_m: float = 50_000.0, y_m: float = 50_000.0, *,
          theta_rad: float = math.radians(225.0), v_mps: float = 530.0,
          alt_m: float = 1000.0, source: str = "adsb") -> Track:
    return Track(track_id, x_m, y_m, alt_m, theta_rad, v_mps, 47.8, 9.2, "T", source)


def table(mission: Mission, **kw: Any) -> tuple[TrackTable, list[dict[str, Any]]]:
    events: list[dict[str, Any]] = []
    kw.setdefault("observers_xy", [(u.x_m, u.y_m) for u in mission.uavs])
    tt = TrackTable(2.0, 10.0, target_id=target_id(mission),
                    bounds=TrackBounds.for_mission(mission), on_event=events.append, **kw)
    return tt, events


def moved(t: Track, dt_s: float) -> Track:
    """``t`` flown straight on for ``dt_s``: what a real next report says."""
    return replace(t, x_m=t.x_m + t.v_mps * math.cos(t.theta_rad) * dt_s,
                   y_m=t.y_m + t.v_mps * math.sin(t.theta_rad) * dt_s)


def test_bounds_come_from_the_mission(mission: Mission) -> None:
    b = TrackBounds.for_mission(mission)
    assert b.max_speed_mps == pytest.approx(1.5 * max(mission.enemy.speed_mps,
                                                      mission.airframe.v_max_mps))
    assert b.max_accel_mps2 == pytest.approx(1.5 * 9.80665 * math.tan(mission.enemy.bank_max_rad))
    assert b.surveillance_range_m == mission.sim.surveillance_range_m
    assert b.max_age_s == mission.planner.track_timeout_s
    assert b.min_alt_m < 0 < mission.enemy.alt_m < b.max_alt_m


def test_the_true_target_is_believed_report_after_report(mission: Mission) -> None:
    tt, events = table(mission)
    t = track(target_id(mission))
    for k in range(100):  # 50 s at the fleet's 2 Hz ADS-B
        assert tt.update(moved(t, 0.5 * k), 0.5 * k) is None
    assert tt.target_updates == 100 and not tt.rejected and not events
    est = tt.engaged(49.5)
    assert est is not None and est.track.track_id == target_id(mission)
    assert est.age_s == 0.0


@pytest.mark.parametrize("reason, report", [
    (Rejection.SPEED, dict(v_mps=1e5)),
    (Rejection.SPEED, dict(v_mps=1e308)),
    (Rejection.ALTITUDE, dict(alt_m=40_000.0)),
    (Rejection.ALTITUDE, dict(alt_m=-2_000.0)),
    (Rejection.RANGE, dict(x_m=10_000_000.0)),
    (Rejection.RANGE, dict(x_m=math.inf)),
])
def test_a_first_report_out_of_bounds_is_rejected(mission: Mission, reason: Rejection,
                                                  report: dict[str, float]) -> None:
    tt, events = table(mission)
    tid = target_id(mission)
    assert tt.update(track(tid, **report), 1.0) is reason
    assert tt.rejected == {reason.value: 1}
    assert tt.engaged(1.0) is None and len(tt) == 0
    assert [(e["event"], e["reason"], e["track_id"], e["target"]) for e in events] == [
        ("track_rejected", reason.value, tid, True)]


def test_a_jump_against_the_last_report_is_rejected(mission: Mission) -> None:
    """The issue's report placed at the origin, and a jump just over speed x dt + margin."""
    tt, events = table(mission)
    b = tt.bounds
    assert b is not None
    t = track(target_id(mission))
    assert tt.update(t, 10.0) is None
    assert tt.update(track(target_id(mission), 0.0, 0.0), 10.5) is Rejection.JUMP
    dt = 2.0
    edge = b.max_speed_mps * dt + b.jump_margin_m
    assert tt.update(track(t.track_id, t.x_m + edge + 50.0, t.y_m, v_mps=0.0, theta_rad=0.0),
                     10.0 + dt) is Rejection.JUMP
    # Within the bound (and a plausible velocity): believed.
    assert tt.update(moved(t, dt), 10.0 + dt) is None
    assert tt.rejected == {"jump": 2}
    est = tt.engaged(12.0)
    assert est is not None and est.track.x_m == pytest.approx(moved(t, dt).x_m)
    assert [e["reason"] for e in events] == ["jump"]  # the first of a reason is logged


def test_a_velocity_change_beyond_the_bank_limit_is_rejected(mission: Mission) -> None:
    tt, _ = table(mission)
    t = track(target_id(mission))
    assert tt.update(t, 0.0) is None
    # A reversal in half a second: 1060 m/s of change where ~30 m/s (+ noise) can happen.
    there = moved(t, 0.5)
    back = replace(there, theta_rad=t.theta_rad + math.pi)
    assert tt.update(back, 0.5) is Rejection.ACCELERATION
    # A turn at the bank limit for 0.5 s is fine.
    b = tt.bounds
    assert b is not None
    turn_rad = (b.max_accel_mps2 / 1.5) / t.v_mps * 0.5
    assert tt.update(replace(there, theta_rad=t.theta_rad + turn_rad), 0.5) is None
    assert tt.rejected == {"acceleration": 1}


def test_timestamps_from_the_future_and_the_past(mission: Mission) -> None:
    tt, events = table(mission)
    tid = target_id(mission)
    b = tt.bounds
    assert b is not None
    now = 100.0
    assert tt.update(track(tid), now + 60.0, now) is Rejection.FUTURE
    assert tt.update(track(tid), now - b.max_age_s - 0.1, now) is Rejection.STALE
    assert tt.engaged(now) is None
    # Slightly early (rounding, skew): taken as now, so its age is never negative.
    assert tt.update(track(tid), now + 0.2, now) is None
    est = tt.engaged(now)
    assert est is not None and est.age_s == 0.0
    # Delayed but within the timeout: believed, and extrapolated to now.
    tt2, _ = table(mission)
    assert tt2.update(track(tid), now - 2.0, now) is None
    est2 = tt2.engaged(now)
    assert est2 is not None and est2.age_s == pytest.approx(2.0)
    assert est2.track.x_m == pytest.approx(moved(track(tid), 2.0).x_m)
    assert tt.rejected == {"future": 1, "stale": 1}
    assert sorted(e["reason"] for e in events) == ["future", "stale"]


def test_an_older_report_is_superseded_not_believed(mission: Mission) -> None:
    tt, _ = table(mission)
    t = track(target_id(mission))
    assert tt.update(moved(t, 1.0), 1.0) is None
    assert tt.update(t, 0.5, 1.0) is None  # late, older than what is held
    assert tt.superseded == 1 and tt.target_updates == 1
    est = tt.engaged(1.0)
    assert est is not None and est.track.x_m == pytest.approx(moved(t, 1.0).x_m)


def test_only_the_designated_target_is_engaged(mission: Mission) -> None:
    tt, _ = table(mission)
    for k in range(10):
        assert tt.update(track(FOREIGN + k, 20_000.0 + k, 0.0), 5.0) is None
    assert tt.engaged(5.0) is None  # fresher foreign tracks are never the target
    assert tt.update(track(target_id(mission)), 4.0, 5.0) is None
    est = tt.engaged(5.0)
    assert est is not None and est.track.track_id == target_id(mission)
    shown = tt.shown(5.0, foreign=3)
    assert [e.track.track_id for e in shown] == [target_id(mission), FOREIGN + 9, FOREIGN + 8,
                                                 FOREIGN + 7]
    assert tt.foreign_updates == 10 and tt.target_updates == 1
    assert len(tt.estimates(5.0)) == 11


def test_the_cap_evicts_the_least_recently_refreshed_foreign_track(mission: Mission) -> None:
    cap = 8
    tt, events = table(mission, cap=cap)
    assert tt.update(track(target_id(mission)), 0.0) is None
    for k in range(cap - 1):
        assert tt.update(track(FOREIGN + k), 0.1 * k) is None
    assert len(tt) == cap and tt.evicted == 0
    # Refresh the oldest foreign track: the next oldest is evicted first.
    assert tt.update(track(FOREIGN + 0), 1.0) is None
    assert tt.update(track(FOREIGN + 100), 1.1) is None
    assert tt.update(track(FOREIGN + 101), 1.2) is None
    held = {e.track.track_id for e in tt.estimates(1.2)}
    assert len(tt) == cap and tt.evicted == 2
    assert FOREIGN + 1 not in held and FOREIGN + 2 not in held
    assert {FOREIGN + 0, FOREIGN + 100, FOREIGN + 101, target_id(mission)} <= held
    # The target, the oldest of all, is never evicted, however many come.
    for k in range(1000):
        tt.update(track(FOREIGN + 1000 + k), 2.0)
    assert len(tt) == cap and tt.evicted == 2 + 1000
    assert tt.engaged(2.0) is not None
    assert [e["event"] for e in events] == ["track_table_full"]
    assert tt.counters()["foreign_admitted"] == cap - 1 + 2 + 1000


def test_silent_tracks_expire_and_are_counted(mission: Mission) -> None:
    tt, _ = table(mission)
    assert tt.update(track(target_id(mission)), 0.0) is None
    assert tt.update(track(FOREIGN), 5.0) is None
    assert tt.engaged(9.0) is not None
    assert tt.engaged(10.5) is None  # silent for more than drop_s
    assert len(tt) == 1 and tt.expired == 1
    assert tt.shown(15.5) == [] and tt.expired == 2


def test_logged_rejections_are_bounded_and_the_targets_always_logged(mission: Mission) -> None:
    tt, events = table(mission)
    for k in range(LOGGED_REJECTIONS + 500):
        assert tt.update(track(FOREIGN + k, v_mps=1e5), 1.0) is Rejection.SPEED
    assert tt.update(track(target_id(mission), v_mps=1e5), 1.0) is Rejection.SPEED
    assert tt.rejected == {"speed": LOGGED_REJECTIONS + 501}
    kinds = [e["event"] for e in events]
    assert kinds.count("track_rejected") == LOGGED_REJECTIONS + 1
    assert kinds.count("track_rejections_suppressed") == 1
    assert events[-1]["target"] is True
    assert len(tt) == 0  # nothing rejected is held


def test_surveillance_range_is_measured_from_our_vehicles(mission: Mission) -> None:
    tt, _ = table(mission)
    far = track(FOREIGN, 400_000.0, 0.0)
    assert tt.update(far, 1.0) is Rejection.RANGE
    tt.observe([(300_000.0, 0.0)])  # a vehicle flew out there
    assert tt.update(far, 2.0) is None
    tt.observe([])  # no telemetry this cycle: the last positions stand
    assert tt.update(track(FOREIGN + 1, 0.0, 0.0), 3.0) is Rejection.RANGE


def test_no_bounds_believes_everything(mission: Mission) -> None:
    """The in-process runner feeds the truth: no bounds, no target, all tracks kept."""
    tt = TrackTable(2.0, 10.0)
    assert tt.update(track(1, v_mps=1e5), 0.0) is None
    assert [e.track.track_id for e in tt.estimates(0.0)] == [1]


def test_designated_target_and_track_names(mission: Mission) -> None:
    assert designated_target(mission) == target_id(mission)
    assert designated_target(mission, "4242") == 4242
    assert designated_target(mission, "0xE0C001") == 0xE0C001
    assert track_id_from_name("bandit") == track_id_from_name("bandit") < 2 ** 24
    named = mission_variant(enemy={"track_id": "radar-7"})
    assert named.enemy.track_id == "radar-7"
    assert designated_target(named) == track_id_from_name("radar-7")
    assert designated_target(named, "17") == 17  # --track-id wins


class _Backend:
    def __init__(self, vehicles: list[int]) -> None:
        self.vehicles = dict.fromkeys(vehicles)

    def trust_counters(self) -> dict[str, int]:
        return {}


def _engagement(mission: Mission, tmp_path: Any, **options: Any) -> Any:
    from gcs_occupy.clock import LockstepClock
    from gcs_occupy.record import RunRecorder
    from gcs_occupy.service import Engagement, RunOptions

    run = Engagement(mission, RunOptions(str(PAPER_MISSION), **options),
                     RunRecorder(tmp_path / "run"), LockstepClock(math.inf))
    run.backend = _Backend([1, 2, 3, 9])
    return run


def test_adsb_only_from_our_vehicles_or_a_named_source(mission: Mission, tmp_path: Any
                                                       ) -> None:
    run = _engagement(mission, tmp_path, adsb_sources=[77])
    tid = target_id(mission)
    run.on_track(track(tid), 1)  # one of ours, discovered
    run.on_track(track(FOREIGN), 9)  # discovered, but not one of the mission's vehicles
    run.on_track(track(FOREIGN + 1), 200)  # never discovered
    run.on_track(track(FOREIGN + 2), 77)  # the named surveillance source
    run.backend.vehicles.pop(2)
    run.on_track(track(FOREIGN + 3), 2)  # ours, but not (or no longer) discovered
    assert run.tracks.rejected == {"untrusted_source": 3}
    assert {e.track.track_id for e in run.tracks.estimates(0.0)} == {tid, FOREIGN + 2}
    rejected = [e for e in run.snapshot.events if e["event"] == "track_rejected"]
    assert [(e["track_id"], e["reason"]) for e in rejected] == [
        (FOREIGN, "untrusted_source"), (FOREIGN + 1, "untrusted_source"),
        (FOREIGN + 3, "untrusted_source")]
    states = run._track_states(0.0)
    assert [s.track_id for s in states] == [tid]  # the planner sees the target only
    assert run.report("timeout")["tracks"]["rejected"] == {"untrusted_source": 3}
    run.recorder.finish(run.report("timeout"), "")


def test_mqtt_tracks_are_judged_by_the_table(mission: Mission, tmp_path: Any) -> None:
    run = _engagement(mission, tmp_path, track_id="4242")
    body = {"lat_deg": 47.8, "lon_deg": 9.0, "alt_m": 1500.0, "heading_deg": 225.0,
            "speed_mps": 530.0}
    assert run.external_track("4242", {**body, "t_s": 60.0}) == "implausible track: future"
    assert run.external_track("4242", {**body, "speed_mps": 1e5}) == "implausible track: speed"
    assert run.external_track("4242", {**body, "t_s": "soon"}) is not None
    assert run.external_track("4242", body) is None
    assert [s.track_id for s in run._track_states(0.0)] == [4242]
    run.recorder.finish(run.report("timeout"), "")


def test_a_lower_ranked_source_neither_displaces_nor_locks_out_our_vehicles(
        mission: Mission) -> None:
    tt, events = table(mission)
    tid = target_id(mission)
    real = track(tid)
    liar = track(tid, 0.0, 0.0)
    # The liar is first: nothing to judge it against yet, so it is believed ...
    assert tt.update(liar, 0.0, rank=RANK_SURVEILLANCE) is None
    # ... but our own vehicles' report is judged only against their own rank: believed,
    # and engaged over it.
    assert tt.update(real, 0.5, rank=RANK_VEHICLE) is None
    est = tt.engaged(0.5)
    assert est is not None and est.track.x_m == pytest.approx(real.x_m)
    # From now on the liar is judged against our vehicles' track: a jump.
    assert tt.update(liar, 1.0, rank=RANK_SURVEILLANCE) is Rejection.JUMP
    # A plausible lower-ranked report is kept, but not engaged while ours is fresh ...
    assert tt.update(moved(real, 1.0), 1.0, rank=RANK_EXTERNAL) is None
    est = tt.engaged(1.5)
    assert est is not None and est.track.x_m == pytest.approx(moved(real, 1.0).x_m)
    assert tt.update(moved(real, 2.0), 2.0, rank=RANK_EXTERNAL) is None
    est = tt.engaged(2.0)  # our vehicles' report is 1.5 s old: still the fresh one
    assert est is not None and est.age_s == pytest.approx(1.5)
    # ... and taken once our vehicles' reports stop (older than coast_s).
    assert tt.update(moved(real, 4.0), 4.0, rank=RANK_EXTERNAL) is None
    est = tt.engaged(4.0)
    assert est is not None and est.age_s == 0.0
    assert est.track.x_m == pytest.approx(moved(real, 4.0).x_m)
    assert len(tt) == 1 and tt.rejected == {"jump": 1}
    assert [e["reason"] for e in events] == ["jump"]
