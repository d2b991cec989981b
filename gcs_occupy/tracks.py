"""The target track table: ADS-B and external (MQTT) tracks by id, believed only when plausible.

Reports of one aircraft from several vehicles merge by ICAO address (the newest report
wins). A track not refreshed for ``coast_s`` is coasted on its last velocity; one silent
for ``drop_s`` is dropped. Time is mission seconds, passed in: no clock here.

Trust (issue 8):

- **One target.** The table knows the designated target's id (:func:`designated_target`:
  ``occupy run --track-id``, else the mission's ``[enemy] track_id``, else its
  ``icao_address``). Only :meth:`TrackTable.engaged` goes to the planner; every other
  track is shown (:meth:`TrackTable.shown`) and counted, never engaged.
- **Plausible or rejected.** A report is checked against :class:`TrackBounds` (from the
  mission's enemy and airframe, its surveillance range and the track timeout) and rejected
  with a reason (:class:`Rejection`): faster than the fastest aircraft of the mission with
  a 50 % margin, an altitude outside a sane band, beyond surveillance range of every one of
  our vehicles, stamped in the future or older than the track timeout, or, against the
  track's previous report, a position jump or a velocity change its bank limit cannot
  explain. Each rejection is counted by reason; the first of each reason per track is an
  event (``track_rejected``), up to :data:`LOGGED_REJECTIONS` of them (the target's are
  always logged), so a flood cannot flood the log.
- **Ranked sources.** The target's reports are kept per source rank (:data:`RANK_VEHICLE`:
  our own discovered vehicles' ADS-B, :data:`RANK_SURVEILLANCE`: a named surveillance
  source, :data:`RANK_EXTERNAL`: the bus). A report is checked against the latest report of
  its own or a more trusted rank, and the planner gets the most trusted fresh one, so a
  lower-ranked source can neither displace our vehicles' view of the target nor, by being
  first, lock it out (its disagreeing reports are rejected as jumps, counted and logged).
- **Bounded.** At most :data:`TRACK_CAP` tracks. A new foreign track in a full table
  evicts the least recently refreshed foreign track; the target is never evicted.
  Counters say how many were evicted, expired, superseded and rejected.

Every operation costs O(1) per report and O(shown) per planning cycle, however many
foreign tracks arrive.

Filtered (``track_filter``, :func:`gcs_occupy.track_filter.filter_for`): each track (the
target per source rank) keeps a tracking filter fed with its believed reports, and its
estimate is the filter's prediction instead of the last report flown straight on.
"""

from __future__ import annotations

import collections
import logging
import math
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from enum import StrEnum
from typing import Any

from .link.convert import Track
from .mission import Mission
from .track_filter import ImmFilter

log = logging.getLogger(__name__)

TRACK_CAP = 256
"""Tracks held at once (the target included); a new foreign track beyond it evicts one."""
LOGGED_REJECTIONS = 100
"""``track_rejected`` events at most (the first of each reason per track); then only counts."""
FUTURE_TOLERANCE_S = 0.5
"""A report stamped up to this far ahead (rounding, clock skew) is taken as now; later: rejected."""
JUMP_MARGIN_M = 1000.0
"""Position noise allowed on top of ``max_speed x dt`` between two reports of one track."""
SPEED_CHANGE_MARGIN_MPS = 50.0
"""Velocity noise allowed on top of ``max_accel x dt`` between two reports of one track."""
SPEED_FACTOR = 1.5
"""Speed and acceleration margin over the mission's fastest aircraft and the enemy's bank."""
ALT_BAND_AMSL_M = (-500.0, 25_000.0)
"""Altitudes any aircraft of interest flies at (metres above mean sea level)."""
G_MPS2 = 9.80665
RANK_VEHICLE, RANK_SURVEILLANCE, RANK_EXTERNAL = 0, 1, 2
"""Source ranks of a report (lower: more trusted): our vehicles' ADS-B, a named
surveillance source's ADS-B, a track from the bus."""


class Rejection(StrEnum):
    """Why a report was not believed (``track_rejected`` events, the report's counters)."""

    SPEED = "speed"
    ACCELERATION = "acceleration"
    ALTITUDE = "altitude"
    RANGE = "range"
    JUMP = "jump"
    FUTURE = "future"
    STALE = "stale"
    UNTRUSTED_SOURCE = "untrusted_source"


@dataclass(frozen=True)
class TrackBounds:
    """What a believable report looks like (SI, planning frame)."""

    max_speed_mps: float
    max_accel_mps2: float
    min_alt_m: float  # above the origin, like Track.alt_m
    max_alt_m: float
    surveillance_range_m: float
    max_age_s: float
    jump_margin_m: float = JUMP_MARGIN_M
    speed_change_margin_mps: float = SPEED_CHANGE_MARGIN_MPS
    future_tolerance_s: float = FUTURE_TOLERANCE_S

    @classmethod
    def for_mission(cls, mission: Mission) -> TrackBounds:
        """Speed: 1.5x the faster of the enemy and our airframe; acceleration: 1.5x the
        lateral acceleration of the enemy's bank limit (``g tan(bank)``); altitude: a sane
        AMSL band; range: the mission's surveillance range; age: its track timeout."""
        e, a = mission.enemy, mission.airframe
        return cls(
            max_speed_mps=SPEED_FACTOR * max(e.speed_mps, a.v_max_mps),
            max_accel_mps2=SPEED_FACTOR * G_MPS2 * math.tan(e.bank_max_rad),
            min_alt_m=ALT_BAND_AMSL_M[0] - mission.origin.alt_m,
            max_alt_m=ALT_BAND_AMSL_M[1] - mission.origin.alt_m,
            surveillance_range_m=mission.sim.surveillance_range_m,
            max_age_s=mission.planner.track_timeout_s,
        )


def track_id_from_name(name: str) -> int:
    """A track id as MQTT topics and ``--track-id`` name it: decimal, ``0x`` hex (an ICAO
    address), or any other text hashed to 24 bits (stable across runs)."""
    text = name.strip()
    try:
        return int(text, 0) if text.lower().startswith("0x") else int(text)
    except ValueError:
        return zlib.crc32(text.encode()) & 0xFFFFFF


def designated_target(mission: Mission, track_id: str | None = None) -> int:
    """The one track the planner may engage: ``track_id`` (``--track-id``), else the
    mission's ``[enemy] track_id``, else the enemy's ICAO address."""
    name = track_id if track_id is not None else mission.enemy.track_id
    if name is not None:
        return track_id_from_name(name)
    return mission.enemy.icao_address & 0xFFFFFF


@dataclass(frozen=True)
class TrackEstimate:
    """A track predicted to time ``t_s``: position, heading, speed, and how stale it is."""

    track: Track
    t_s: float
    age_s: float
    coasting: bool

    @property
    def row(self) -> tuple[float, float, float, float, float]:
        """``(x_m, y_m, theta_rad, v_mps, alt_m)``, the model's target row."""
        t = self.track
        return (t.x_m, t.y_m, t.theta_rad, t.v_mps, t.alt_m)


EventSink = Callable[[dict[str, Any]], None]


class TrackTable:
    """Tracks by id: the designated target apart, foreign tracks in refresh order.

    Without ``bounds`` every report is believed (the in-process runner feeds the truth);
    without ``target_id`` no track is the target.
    """

    def __init__(self, coast_s: float = 2.0, drop_s: float = 10.0, *,
                 target_id: int | None = None, bounds: TrackBounds | None = None,
                 cap: int = TRACK_CAP, on_event: EventSink | None = None,
                 observers_xy: Iterable[tuple[float, float]] = (),
                 track_filter: Callable[[], ImmFilter] | None = None) -> None:
        if not 0 < coast_s <= drop_s:
            raise ValueError("need 0 < coast_s <= drop_s")
        if cap < 2:
            raise ValueError("need cap >= 2 (the target and one more)")
        self.coast_s = coast_s
        self.drop_s = drop_s
        self.target_id = target_id
        self.bounds = bounds
        self.cap = cap
        self.on_event = on_event or (lambda record: None)
        # The target's latest report of each source rank: rank -> (track, seen_t).
        self._target: dict[int, tuple[Track, float]] = {}
        # Least recently refreshed first: eviction and expiry pop from the front.
        self._foreign: collections.OrderedDict[int, tuple[Track, float]] = (
            collections.OrderedDict())
        self._observers: tuple[tuple[float, float], ...] = tuple(observers_xy)
        self.updates = 0  # reports believed (target and foreign)
        self.target_updates = 0
        self.foreign_updates = 0
        self.foreign_admitted = 0  # new foreign ids taken in (again after an eviction)
        self.evicted = 0
        self.expired = 0
        self.superseded = 0  # older than the report already held for that id
        self.relayed = 0  # the target's report already held, from another of its relays
        self.rejected: collections.Counter[str] = collections.Counter()
        self._logged: set[tuple[int, str]] = set()
        self._suppressed_said = False
        self._full_said = False
        # One filter per (track id, the target's source rank or None for a foreign track).
        self._new_filter = track_filter
        self._filters: dict[tuple[int, int | None], ImmFilter] = {}
        self._last_estimate: tuple[tuple[Track, float], float, TrackEstimate] | None = None

    # -- what comes in ------------------------------------------------------------------
    def observe(self, xy: Iterable[tuple[float, float]]) -> None:
        """Where our vehicles are (planning frame): the surveillance range is measured from
        them. An empty set keeps the last one (telemetry not in yet)."""
        points = tuple(xy)
        if points:
            self._observers = points

    def update(self, track: Track, t_s: float, now_s: float | None = None,
               rank: int = RANK_VEHICLE) -> Rejection | None:
        """A report of ``track`` observed at mission time ``t_s`` and received at ``now_s``
        (default ``t_s``) from a source of ``rank``. Returns why it was rejected, or None
        when it was believed (or merely superseded by a newer report of the same track)."""
        now = t_s if now_s is None else now_s
        is_target = track.track_id == self.target_id
        if is_target:
            # Judged against its own rank or a more trusted one, never a less trusted one.
            trusted = [e for r, e in self._target.items() if r <= rank]
            known = max(trusted, key=_seen) if trusted else None
            same = self._target.get(rank)
        else:
            known = same = self._foreign.get(track.track_id)
        b = self.bounds
        if b is not None:
            reason, detail = self._implausible(track, t_s, now, known, b)
            if reason is not None:
                self.refuse(track, reason, detail)
                return reason
            t_s = min(t_s, now)  # a slightly early stamp never makes a negative age
        if same is not None and same[1] > t_s:
            self.superseded += 1
            return None
        if is_target and same is not None and same[1] == t_s and _same_report(same[0], track):
            # The report the table holds, again, with the same time: every one of our
            # vehicles that hears the target forwards each ADS-B report (in lockstep all in
            # one step). One measurement: the filter takes it once, as the in-process runner
            # does. (The same values later are a new measurement: a target standing still.)
            self.relayed += 1
            return None
        entry = (track, t_s)
        self.updates += 1
        if self._new_filter is not None:
            key = (track.track_id, rank if is_target else None)
            if same is None or key not in self._filters:  # a new contact: a new filter
                self._filters[key] = self._new_filter()
            self._filters[key].update(t_s, track.x_m, track.y_m, track.theta_rad, track.v_mps)
        if is_target:
            self._target[rank] = entry
            self.target_updates += 1
            return None
        self.foreign_updates += 1
        if known is not None:
            self._foreign[track.track_id] = entry
            self._foreign.move_to_end(track.track_id)
            return None
        if len(self._foreign) >= self.cap - 1:  # one place is always the target's
            evicted, _ = self._foreign.popitem(last=False)
            self._filters.pop((evicted, None), None)
            self.evicted += 1
            if not self._full_said:
                self._full_said = True
                self.on_event({"event": "track_table_full", "cap": self.cap})
        self._foreign[track.track_id] = entry
        self.foreign_admitted += 1
        return None

    def _implausible(self, track: Track, t_s: float, now: float,
                     known: tuple[Track, float] | None, b: TrackBounds
                     ) -> tuple[Rejection | None, str]:
        if not t_s <= now + b.future_tolerance_s:
            return Rejection.FUTURE, f"stamped {t_s - now:.3g} s ahead"
        if not t_s >= now - b.max_age_s:
            return Rejection.STALE, f"{now - t_s:.3g} s old"
        if not track.v_mps <= b.max_speed_mps:
            return Rejection.SPEED, f"{track.v_mps:.4g} m/s > {b.max_speed_mps:.4g}"
        if not b.min_alt_m <= track.alt_m <= b.max_alt_m:
            return Rejection.ALTITUDE, f"{track.alt_m:.4g} m"
        x, y = track.x_m, track.y_m
        if not (math.isfinite(x) and math.isfinite(y)):
            return Rejection.RANGE, "position not finite"
        if self._observers:
            reach = b.surveillance_range_m + b.jump_margin_m
            nearest = min(math.hypot(x - ox, y - oy) for ox, oy in self._observers)
            if nearest > reach:
                return Rejection.RANGE, f"{nearest / 1000:.4g} km from our nearest vehicle"
        if known is None:
            return None, ""
        last, last_t = known
        dt = abs(min(t_s, now) - last_t)
        if dt > self.drop_s:
            return None, ""  # a new contact with this id: nothing to compare with
        jump = math.hypot(x - last.x_m, y - last.y_m)
        if jump > b.max_speed_mps * dt + b.jump_margin_m:
            return Rejection.JUMP, f"{jump / 1000:.4g} km in {dt:.3g} s"
        dvx = (track.v_mps * math.cos(track.theta_rad)
               - last.v_mps * math.cos(last.theta_rad))
        dvy = (track.v_mps * math.sin(track.theta_rad)
               - last.v_mps * math.sin(last.theta_rad))
        dv = math.hypot(dvx, dvy)
        if dv > b.max_accel_mps2 * dt + b.speed_change_margin_mps:
            return Rejection.ACCELERATION, f"velocity changed {dv:.4g} m/s in {dt:.3g} s"
        return None, ""

    def refuse(self, track: Track, reason: Rejection, detail: str = "") -> None:
        """Count (and log the first of) a rejection, also one decided outside the table
        (a report from a source we do not take tracks from)."""
        self.rejected[reason.value] += 1
        key = (track.track_id, reason.value)
        if key in self._logged:
            return
        is_target = track.track_id == self.target_id
        if not is_target and len(self._logged) >= LOGGED_REJECTIONS:
            if not self._suppressed_said:
                self._suppressed_said = True
                self.on_event({"event": "track_rejections_suppressed",
                               "logged": LOGGED_REJECTIONS})
            return
        self._logged.add(key)
        log.warning("rejected track %06X from %s: %s %s", track.track_id, track.source,
                    reason.value, detail)
        self.on_event({"event": "track_rejected", "track_id": track.track_id,
                       "target": is_target, "source": track.source, "reason": reason.value,
                       "detail": detail})

    def remove(self, track_id: int) -> None:
        if track_id == self.target_id:
            self._target.clear()
        self._foreign.pop(track_id, None)
        self._filters.pop((track_id, None), None)

    # -- what goes out ------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._foreign) + bool(self._target)

    def _target_entry(self, t_s: float) -> tuple[Track, float] | None:
        """The most trusted fresh report of the target (age <= ``coast_s``), else its
        latest report."""
        if not self._target:
            return None
        for rank in sorted(self._target):
            entry = self._target[rank]
            if t_s - entry[1] <= self.coast_s:
                return entry
        return max(self._target.values(), key=_seen)

    def _estimate(self, entry: tuple[Track, float], t_s: float) -> TrackEstimate:
        # The planner's target and the one shown to people are one estimate for the same
        # time (a cycle asks for both): a report or a new filter comes with a new entry.
        last = self._last_estimate
        if last is not None and last[0] is entry and last[1] == t_s:
            return last[2]
        estimate = self._predict(entry, t_s)
        self._last_estimate = (entry, t_s, estimate)
        return estimate

    def _predict(self, entry: tuple[Track, float], t_s: float) -> TrackEstimate:
        track, seen_t = entry
        age = t_s - seen_t
        # Every estimate is propagated to now; "coasting" flags a stale one.
        dt = max(age, 0.0)
        rank = (next((r for r, e in self._target.items() if e is entry), None)
                if track.track_id == self.target_id else None)
        f = self._filters.get((track.track_id, rank))
        if f is not None:
            x, y, theta, v = f.predict(t_s)
            moved = replace(track, x_m=x, y_m=y, theta_rad=theta, v_mps=v)
        else:
            moved = replace(
                track,
                x_m=track.x_m + dt * track.v_mps * math.cos(track.theta_rad),
                y_m=track.y_m + dt * track.v_mps * math.sin(track.theta_rad),
            )
        return TrackEstimate(moved, t_s, age, coasting=age > self.coast_s)

    def _expire(self, t_s: float) -> None:
        """Drop tracks silent for ``drop_s``: from the front of the refresh order (a
        report stamped out of order may wait behind a newer one until it is reached)."""
        for rank, (_, seen_t) in list(self._target.items()):
            if t_s - seen_t > self.drop_s:
                del self._target[rank]
                if not self._target:
                    self.expired += 1
        foreign = self._foreign
        while foreign:
            track_id, (_, seen_t) = next(iter(foreign.items()))
            if t_s - seen_t <= self.drop_s:
                break
            del foreign[track_id]
            self._filters.pop((track_id, None), None)
            self.expired += 1

    def engaged(self, t_s: float) -> TrackEstimate | None:
        """The designated target at ``t_s`` (coasted), or None: the planner's only track."""
        self._expire(t_s)
        entry = self._target_entry(t_s)
        return None if entry is None else self._estimate(entry, t_s)

    def shown(self, t_s: float, foreign: int = 5) -> list[TrackEstimate]:
        """For people: the target first, then the ``foreign`` most recently refreshed others."""
        self._expire(t_s)
        entry = self._target_entry(t_s)
        out = [] if entry is None else [self._estimate(entry, t_s)]
        for k, entry in enumerate(reversed(self._foreign.values())):
            if k >= foreign:
                break
            out.append(self._estimate(entry, t_s))
        return out

    def estimates(self, t_s: float) -> list[TrackEstimate]:
        """Every live track at ``t_s``, coasted where stale, sorted by id."""
        self._expire(t_s)
        entries = list(self._foreign.items())
        target = self._target_entry(t_s)
        if target is not None and self.target_id is not None:
            entries.append((self.target_id, target))
        return [self._estimate(entry, t_s) for _, entry in sorted(entries, key=_first)
                if t_s - entry[1] <= self.drop_s]

    def counters(self) -> dict[str, Any]:
        """The report's ``tracks``: what the table holds, believed, dropped and rejected."""
        return {
            "cap": self.cap, "held": len(self), "target_id": self.target_id,
            "target_updates": self.target_updates, "foreign_updates": self.foreign_updates,
            "foreign_admitted": self.foreign_admitted, "evicted": self.evicted,
            "expired": self.expired, "superseded": self.superseded, "relayed": self.relayed,
            "rejected": dict(sorted(self.rejected.items())),
        }


def _first(item: tuple[int, Any]) -> int:
    return item[0]


def _same_report(a: Track, b: Track) -> bool:
    """The same report (another relay of it): the same position, altitude and velocity."""
    return (a.x_m, a.y_m, a.alt_m, a.theta_rad, a.v_mps) == (
        b.x_m, b.y_m, b.alt_m, b.theta_rad, b.v_mps)


def _seen(entry: tuple[Track, float]) -> float:
    return entry[1]
