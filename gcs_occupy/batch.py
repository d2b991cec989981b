"""``occupy batch``: does occupying win? Every method over the same randomised engagements.

``occupy batch MISSION --runs N --seed S --methods occupy,pursuit,pn,naive`` draws N
scenarios around the mission (the distribution below), flies each with every method
in-process (:func:`gcs_occupy.engagement.run_engagement` on the bundled fleet's scene; the
baselines of :mod:`gcs_occupy.baselines`) and writes to ``--out DIR``:

* ``batch.json`` - the configuration (mission, seed, runs, methods, the resolved
  distribution), and per method and per motion category (``all``, ``straight``, ``turn``,
  ``weave``, ``pursue``): ``kill_rate`` (engagements ending ``target_destroyed`` / all) and
  ``loss_rate`` (UAVs lost / UAVs flown), each with its Wilson 95 % interval; time to kill;
  sector exposure (the fleet's total and the longest continuous stretch); the share of
  engagements in which some UAV was continuously exposed for at least the enemy's lock time
  (with its interval); missiles used; the smallest separation; outcome counts. ``complete``
  is false when the batch was stopped (Ctrl-C): what finished is kept. ``timing`` (wall
  time, engagement time, workers, chunking, overhead) is the only part that depends on the
  machine; ``over_mavlink`` the agreement of ``--over-mavlink M``.
* ``batch.csv`` - one row per engagement and method, sorted by scenario then method: the
  scenario's index, its parameters and the scene's seed, and the outcome and figures.
* ``rates.png`` (kill and loss rates with intervals per method and motion), and
  ``kill_vs_target.png`` (kill rate against target speed and heading offset).
* ``batch_mission.toml`` - the mission with the batch resolved into its ``[batch]`` table:
  the one input that reproduces every scenario.

**Re-flying a row.** Scenario ``k`` is a pure function of the mission, the distribution, the
seed and ``k`` (common random numbers: every method flies the same N scenarios, whatever the
workers). ``occupy batch DIR/batch_mission.toml --emit K`` writes scenario K's own mission
file (``scenario-K.toml``, its ``[sim] seed`` the scene's) and flies it in-process with each
of ``--methods``, printing the same outcome as the CSV's rows; ``occupy run
scenario-K.toml`` flies it over MAVLink with the occupy planner (``occupy run`` flies only
that one; the baselines re-fly in-process).

**Scale-out.** ``--workers K`` runs chunks of engagements on a process pool,
``--dask ADDRESS`` on an existing Dask distributed cluster; chunks hold several engagements
so scheduling stays a small share of the work (``timing.overhead_share``). The rows are
sorted by scenario index and no random state is shared, so the results are identical
whatever the workers.

**Over MAVLink.** ``--over-mavlink M`` flies M of the scenarios (spread over the batch) with
``occupy run --headless --speedup max`` (lockstepped against the bundled fleet) and compares
each with the in-process occupy row: outcome, losses, kill time.

The distribution (``[batch]`` table, then flags; a range is ``[lo, hi]`` or one number):

=========================  ==================================================  =============
key (flag ``--key-name``)  meaning                                             default
=========================  ==================================================  =============
``target_speed_mps``       the target's speed                                  350..600
``heading_spread_deg``     the target's heading: the mission's +- this         45
``start_offset_km``        the target's start: the mission's + U(+-dx, +-dy)   [5, 5]
``motion_mix``             weights of straight, turn, weave, pursue            1 each
``turn_rate_deg_s``        turn: rate magnitude (either sense)                 1..3
``weave_rate_deg_s``       weave: turn-rate amplitude                          2..4
``weave_period_s``         weave: period                                       30..60
``pursue_bank_deg``        pursue: the target's bank limit                     the mission's
``uavs``                   number of UAVs (extra wingmen join the formation)   the mission's
``lock_time_s``            the enemy's radar lock time                         the mission's
``ours_missile_range_km``  our missile range                                   the mission's
``enemy_missile_range_km`` the enemy's missile range                           the mission's
``duration_s``             each engagement's time limit                        the mission's
=========================  ==================================================  =============

plus ``runs``, ``seed``, ``methods`` and ``pn_gain`` (PN's N', 4) as defaults of the flags.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import csv
import dataclasses
import functools
import hashlib
import importlib
import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from .baselines import METHODS, PN_GAIN_DEFAULT, make_planner
from .catalog import resolve_mission
from .engagement import run_engagement
from .mission import TARGET_MOTIONS, Mission, MissionError, _Table, parse_mission
from .model import formation_slot
from .protocol import LossCause, Outcome

EXIT_OK, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 2, 130
MAX_RUNS = 100_000
WILSON_Z = 1.959963984540054  # the 97.5 % normal quantile: a two-sided 95 % interval
MAX_CHUNK = 16
CHUNKS_PER_WORKER = 20
"""Chunks per worker at least (load balance at the end), within 1..MAX_CHUNK engagements."""
AGREE_S = 2.0
"""Over MAVLink vs in-process: kill times within this many seconds agree (the agreement
test's tolerance)."""


# -- the distribution ------------------------------------------------------------------------
@dataclass(frozen=True)
class Span:
    """A uniform range ``[lo, hi]`` (``lo == hi``: fixed)."""

    lo: float
    hi: float

    def draw(self, u: float) -> float:
        return self.lo + (self.hi - self.lo) * u

    def as_toml(self) -> list[float]:
        return [self.lo, self.hi]


@dataclass(frozen=True)
class Distribution:
    """What scenarios are drawn from; every mission-dependent default resolved."""

    target_speed_mps: Span
    heading_spread_deg: float
    start_offset_km: tuple[float, float]
    motion_mix: dict[str, float]
    turn_rate_deg_s: Span
    weave_rate_deg_s: Span
    weave_period_s: Span
    pursue_bank_deg: Span
    uavs: tuple[int, int]
    lock_time_s: Span
    ours_missile_range_km: Span
    enemy_missile_range_km: Span
    duration_s: float

    def as_toml(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.as_toml() if isinstance(v, Span) else (
                list(v) if isinstance(v, tuple) else v)
        return out


@dataclass(frozen=True)
class BatchSpec:
    """Everything a worker needs to draw and fly scenarios (small, picklable)."""

    document: dict[str, Any]  # the mission's TOML document, without [batch]
    source: str
    distribution: Distribution
    seed: int
    methods: tuple[str, ...]
    pn_gain: float = PN_GAIN_DEFAULT


_SPAN_KEYS = ("target_speed_mps", "turn_rate_deg_s", "weave_rate_deg_s", "weave_period_s",
              "pursue_bank_deg", "lock_time_s", "ours_missile_range_km",
              "enemy_missile_range_km")
FLAG_KEYS = (*_SPAN_KEYS, "heading_spread_deg", "start_offset_km", "motion_mix", "uavs",
             "duration_s")


def _span(t: _Table, key: str, default: Span, *, ge: float | None = None,
          gt: float | None = None) -> Span:
    t.used.add(key)
    raw = t.data.get(key)
    if raw is None:
        return default
    values = raw if isinstance(raw, list) else [raw]
    if (not 1 <= len(values) <= 2 or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            for v in values)):
        t.fail(f"must be a number or [lo, hi], got {raw!r}", key)
    lo, hi = float(values[0]), float(values[-1])
    if lo > hi:
        t.fail(f"lo must not be above hi, got [{lo:g}, {hi:g}]", key)
    if (ge is not None and lo < ge) or (gt is not None and lo <= gt):
        t.fail(f"must be {'>=' if ge is not None else '>'} {ge if ge is not None else gt:g}, "
               f"got {lo:g}", key)
    return Span(lo, hi)


def parse_distribution(table: dict[str, Any], mission: Mission, source: str) -> Distribution:
    """Validate a ``[batch]`` table's distribution keys (the others are read by the caller
    and must already be marked used) against the mission; MissionError names the field."""
    t = _Table(table, "batch", source)
    for key in ("runs", "seed", "methods", "pn_gain"):
        t.used.add(key)
    e = mission.enemy
    spread = t.number("heading_spread_deg", 45.0, ge=0, le=180)
    t.used.add("start_offset_km")
    off = t.data.get("start_offset_km", [5.0, 5.0])
    if isinstance(off, int | float) and not isinstance(off, bool):
        off = [off, off]
    if (not isinstance(off, list) or len(off) != 2 or not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
            and v >= 0 for v in off)):
        t.fail(f"must be [dx, dy] half-widths >= 0 (or one number), got {off!r}",
               "start_offset_km")
    t.used.add("motion_mix")
    mix_raw = t.data.get("motion_mix", dict.fromkeys(TARGET_MOTIONS, 1.0))
    if not isinstance(mix_raw, dict) or not mix_raw:
        t.fail(f"must be a table of weights, e.g. {{straight = 1, weave = 2}}, got {mix_raw!r}",
               "motion_mix")
    mix: dict[str, float] = {}
    for name, w in mix_raw.items():
        if name not in TARGET_MOTIONS:
            t.fail(f"unknown motion {name!r} (known: {', '.join(TARGET_MOTIONS)})",
                   "motion_mix")
        if isinstance(w, bool) or not isinstance(w, int | float) or not (w >= 0 and
                                                                         math.isfinite(w)):
            t.fail(f"{name}: weight must be a number >= 0, got {w!r}", "motion_mix")
        if w > 0:
            mix[name] = float(w)
    if not mix:
        t.fail("at least one motion needs a weight above 0", "motion_mix")
    mix = {m: mix[m] for m in TARGET_MOTIONS if m in mix}  # a fixed order: the draws use it
    uav_span = _span(t, "uavs", Span(len(mission.uavs), len(mission.uavs)), ge=1)
    if uav_span.lo != int(uav_span.lo) or uav_span.hi != int(uav_span.hi) or uav_span.hi > 64:
        t.fail(f"must be whole numbers of UAVs in 1..64, got {uav_span.as_toml()}", "uavs")
    dist = Distribution(
        target_speed_mps=_span(t, "target_speed_mps", Span(350.0, 600.0), gt=0),
        heading_spread_deg=spread,
        start_offset_km=(float(off[0]), float(off[1])),
        motion_mix=mix,
        turn_rate_deg_s=_span(t, "turn_rate_deg_s", Span(1.0, 3.0), ge=0),
        weave_rate_deg_s=_span(t, "weave_rate_deg_s", Span(2.0, 4.0), ge=0),
        weave_period_s=_span(t, "weave_period_s", Span(30.0, 60.0), gt=0),
        pursue_bank_deg=_span(t, "pursue_bank_deg", Span(*(2 * [math.degrees(
            e.bank_max_rad)])), gt=0),
        uavs=(int(uav_span.lo), int(uav_span.hi)),
        lock_time_s=_span(t, "lock_time_s", Span(e.lock_time_s, e.lock_time_s), ge=0),
        ours_missile_range_km=_span(t, "ours_missile_range_km", Span(
            *(2 * [mission.ours.missile_range_m / 1000.0])), gt=0),
        enemy_missile_range_km=_span(t, "enemy_missile_range_km", Span(
            *(2 * [e.side.missile_range_m / 1000.0])), gt=0),
        duration_s=t.number("duration_s", mission.duration_s, gt=0),
    )
    if dist.pursue_bank_deg.hi >= 90:
        t.fail("must be below 90", "pursue_bank_deg")
    for key, radar_km in (("ours_missile_range_km", mission.ours.radar_range_m / 1000.0),
                          ("enemy_missile_range_km", e.side.radar_range_m / 1000.0)):
        if getattr(dist, key).hi >= radar_km:
            t.fail(f"must stay below that side's radar range ({radar_km:g} km)", key)
    t.done()
    return dist


# -- scenarios -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """Scenario ``k``'s parameters (rounded to what the CSV and its mission file say)."""

    scenario: int
    seed: int  # the scene's seed ([sim] seed of its mission file)
    motion: str
    target_speed_mps: float
    heading_offset_deg: float
    target_heading_deg: float
    target_x_km: float
    target_y_km: float
    turn_rate_deg_s: float  # turn: the rate (signed); weave: the amplitude; else 0
    weave_period_s: float
    target_bank_deg: float
    uavs: int
    lock_time_s: float
    ours_missile_range_km: float
    enemy_missile_range_km: float


SCENARIO_COLUMNS = tuple(f.name for f in dataclasses.fields(Scenario))


def draw_scenario(spec: BatchSpec, k: int) -> Scenario:
    """Scenario ``k``: a pure function of ``(spec, k)`` (its own generator, seeded by
    ``(seed, k)``; every draw is always taken, in a fixed order, whatever the motion)."""
    d, e = spec.distribution, spec.document["enemy"]
    rng = np.random.default_rng([spec.seed, k])
    (u_motion, u_heading, u_speed, u_x, u_y, u_turn, u_sense, u_weave, u_period, u_bank,
     u_uavs, u_lock, u_ours, u_enemy) = rng.random(14).tolist()
    scene_seed = int(rng.integers(0, 2**31 - 1))
    cum = np.cumsum(list(d.motion_mix.values()))
    motion = list(d.motion_mix)[min(int(np.searchsorted(cum / cum[-1], u_motion, side="right")),
                                    len(cum) - 1)]
    offset = round(d.heading_spread_deg * (2.0 * u_heading - 1.0), 2)
    pos = e["position_km"]
    turn = d.turn_rate_deg_s.draw(u_turn) * (1.0 if u_sense < 0.5 else -1.0)
    rate = {"turn": turn, "weave": d.weave_rate_deg_s.draw(u_weave)}.get(motion, 0.0)
    lo, hi = d.uavs
    return Scenario(
        scenario=k, seed=scene_seed, motion=motion,
        target_speed_mps=round(d.target_speed_mps.draw(u_speed), 1),
        heading_offset_deg=offset,
        target_heading_deg=round(float(e["heading_deg"]) + offset, 2),
        target_x_km=round(float(pos[0]) + d.start_offset_km[0] * (2.0 * u_x - 1.0), 3),
        target_y_km=round(float(pos[1]) + d.start_offset_km[1] * (2.0 * u_y - 1.0), 3),
        turn_rate_deg_s=round(rate, 3),
        weave_period_s=round(d.weave_period_s.draw(u_period), 2) if motion == "weave"
        else float(e.get("weave_period_s", 60.0)),
        target_bank_deg=round(d.pursue_bank_deg.draw(u_bank), 2) if motion == "pursue"
        else float(e.get("bank_max_deg", 75.0)),
        uavs=min(lo + int(u_uavs * (hi - lo + 1)), hi),
        lock_time_s=round(d.lock_time_s.draw(u_lock), 2),
        ours_missile_range_km=round(d.ours_missile_range_km.draw(u_ours), 3),
        enemy_missile_range_km=round(d.enemy_missile_range_km.draw(u_enemy), 3),
    )


def _fleet(uavs: list[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """``n`` UAVs, each with its sysid written out (the mission's own): the first ``n`` (the
    leader always kept), or the mission's plus extra wingmen at formation slots behind the
    leader (rows of two, 2 km apart), airborne like it."""
    fleet = [{**u, "sysid": int(u.get("sysid", i + 1))} for i, u in enumerate(uavs)]
    leader = next(u for u in fleet if u.get("role") == "leader")
    if n <= len(fleet):
        keep = {leader["sysid"], *[u["sysid"] for u in fleet if u is not leader][:n - 1]}
        return [u for u in fleet if u["sysid"] in keep]
    heading = math.radians(float(leader["heading_deg"]))
    lxy = np.array(leader["position_km"], dtype=float) * 1000.0
    for j in range(n - len(uavs)):
        row = 2 + j // 2
        offset = [-2000.0 * row, (2000.0 if j % 2 == 0 else -2000.0) * row]
        xy = formation_slot(lxy, heading, np.array(offset)) / 1000.0
        sysid = max(u["sysid"] for u in fleet) + 1
        extra = {k: v for k, v in leader.items() if k != "name"}
        extra.update(name=f"UAV{sysid}", sysid=sysid, role="wingman",
                     position_km=[round(float(xy[0]), 3), round(float(xy[1]), 3)],
                     formation_offset_m=offset, importance=1)
        fleet.append(extra)
    return fleet


def scenario_document(spec: BatchSpec, s: Scenario) -> dict[str, Any]:
    """Scenario ``s``'s mission document (no ``[batch]``): ``occupy run`` flies it."""
    doc = copy.deepcopy(spec.document)
    name = doc["mission"]["name"]
    doc["mission"]["name"] = f"{name}-b{spec.seed}-{s.scenario}"
    doc["mission"]["duration_s"] = spec.distribution.duration_s
    doc["enemy"].update(
        speed_mps=s.target_speed_mps, heading_deg=s.target_heading_deg,
        position_km=[s.target_x_km, s.target_y_km], motion=s.motion,
        turn_rate_deg_s=s.turn_rate_deg_s, weave_period_s=s.weave_period_s,
        bank_max_deg=s.target_bank_deg, lock_time_s=s.lock_time_s,
        missile_range_km=s.enemy_missile_range_km)
    doc["ours"]["missile_range_km"] = s.ours_missile_range_km
    if s.uavs != len(doc["uav"]):
        doc["uav"] = _fleet(doc["uav"], s.uavs)
        kept = {u["sysid"] for u in doc["uav"]}
        if "fault" in doc:  # the faults of UAVs left out go with them
            doc["fault"] = [f for f in doc["fault"] if int(f["sysid"]) in kept]
    doc.setdefault("sim", {})["seed"] = s.seed
    return doc


def scenario_mission(spec: BatchSpec, s: Scenario) -> Mission:
    return parse_mission(scenario_document(spec, s), f"{spec.source}#scenario-{s.scenario}")


# -- flying ----------------------------------------------------------------------------------
RESULT_COLUMNS = ("outcome", "end_s", "kill_t_s", "time_to_occupy_s", "missiles_used", "hits",
                  "uavs_lost", "shot_down", "losses", "loss_t_s", "min_separation_m",
                  "sector_exposure_s",
                  "max_continuous_sector_exposure_s", "lock_exposed")
CSV_COLUMNS = ("scenario", "method", *SCENARIO_COLUMNS[1:], *RESULT_COLUMNS)

Row = dict[str, Any]


def fly(spec: BatchSpec, s: Scenario, method: str, mission: Mission | None = None) -> Row:
    """One engagement of scenario ``s`` with ``method``: its CSV row."""
    mission = scenario_mission(spec, s) if mission is None else mission
    r = run_engagement(mission, planner=make_planner(method, mission, pn_gain=spec.pn_gain))
    truth = r.truth
    longest = float(truth["max_continuous_sector_exposure_s"])
    row: Row = {"scenario": s.scenario, "method": method}
    row.update({k: getattr(s, k) for k in SCENARIO_COLUMNS[1:]})
    row.update(
        outcome=r.outcome.value, end_s=round(r.end_s, 2),
        kill_t_s=None if r.kill_t_s is None else round(r.kill_t_s, 2),
        time_to_occupy_s=truth["time_to_occupy_s"],
        missiles_used=len(r.releases), hits=sum(x.hit for x in r.releases),
        uavs_lost=len(r.losses), shot_down=sum(x.cause is LossCause.SHOT_DOWN for x in r.losses),
        losses=" ".join(f"{x.sysid}:{x.cause.value}" for x in r.losses),
        loss_t_s=" ".join(f"{x.t_s:.2f}" for x in r.losses),
        min_separation_m=truth["min_separation_m"],
        sector_exposure_s=truth["sector_exposure_s"],
        max_continuous_sector_exposure_s=longest,
        lock_exposed=bool(longest >= s.lock_time_s),
    )
    return row


@dataclass
class ChunkResult:
    rows: list[Row]
    compute_s: float  # wall time of the chunk on its worker
    cpu_s: float  # CPU time of the thread that flew it (below compute_s: a busy machine)
    code: str  # the worker's code_fingerprint()


@functools.cache
def code_fingerprint() -> str:
    """A digest of this process's gcs_occupy and sim_link sources: the same results need the
    same code on every worker (a cluster running another version would fly other numbers)."""
    h = hashlib.sha256()
    for package in ("gcs_occupy", "sim_link"):
        root = Path(importlib.import_module(package).__file__ or ".").parent
        for path in sorted(root.rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def run_chunk(spec: BatchSpec, items: Sequence[tuple[int, str]]) -> ChunkResult:
    """Fly ``(scenario, method)`` pairs (a worker's unit of work); each scenario's mission
    is built once for its methods."""
    code = code_fingerprint()
    t0, c0 = time.perf_counter(), time.thread_time()
    rows = []
    cache: dict[int, tuple[Scenario, Mission]] = {}
    for k, method in items:
        if k not in cache:
            s = draw_scenario(spec, k)
            cache = {k: (s, scenario_mission(spec, s))}
        s, mission = cache[k]
        rows.append(fly(spec, s, method, mission))
    return ChunkResult(rows, time.perf_counter() - t0, time.thread_time() - c0, code)


def chunk_size(engagements: int, workers: int) -> int:
    """Engagements per chunk: at least :data:`CHUNKS_PER_WORKER` chunks per worker (so the
    last chunks balance), at most :data:`MAX_CHUNK` (an engagement takes ~1 s: a chunk costs
    the scheduler milliseconds, well under 2 % of its work)."""
    return max(1, min(MAX_CHUNK, engagements // max(1, workers * CHUNKS_PER_WORKER)))


def _quiet_worker() -> None:
    """Pool workers leave Ctrl-C to the parent (which stops them and keeps what finished)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _Runner:
    """Runs chunks somewhere: ``submit`` them, iterate ``results`` as they finish, ``stop``
    early (returns the chunks that finished meanwhile), ``close``. This one: in-process."""

    workers = 1
    where = "in-process"

    def submit(self, spec: BatchSpec, chunks: list[list[tuple[int, str]]]) -> None:
        self._spec, self._chunks = spec, chunks

    def results(self) -> Iterator[ChunkResult]:
        for c in self._chunks:
            yield run_chunk(self._spec, c)

    def stop(self) -> list[ChunkResult]:
        return []  # Ctrl-C interrupted the engagement being flown: nothing else finished

    def close(self) -> None:
        pass


class _PoolRunner(_Runner):
    """A process pool on this machine."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.where = f"process pool ({workers} workers)"
        self._pool = ProcessPoolExecutor(workers, initializer=_quiet_worker)
        self._futures: list[Future[ChunkResult]] = []
        self._taken: set[int] = set()

    def submit(self, spec: BatchSpec, chunks: list[list[tuple[int, str]]]) -> None:
        self._futures = [self._pool.submit(run_chunk, spec, c) for c in chunks]

    def results(self) -> Iterator[ChunkResult]:
        for i, f in _indexed_completed(self._futures):
            self._taken.add(i)
            yield f.result()

    def stop(self) -> list[ChunkResult]:
        # Drop what has not started, let the running chunks finish and keep them.
        self._pool.shutdown(wait=True, cancel_futures=True)
        return [f.result() for i, f in enumerate(self._futures)
                if i not in self._taken and f.done() and not f.cancelled()
                and f.exception() is None]

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _indexed_completed(futures: list[Future[ChunkResult]]
                       ) -> Iterator[tuple[int, Future[ChunkResult]]]:
    index = {id(f): i for i, f in enumerate(futures)}
    for f in as_completed(futures):
        yield index[id(f)], f


class _DaskRunner(_Runner):
    """An existing Dask distributed cluster (its scheduler's address)."""

    def __init__(self, address: str) -> None:
        self._dask: Any = importlib.import_module("distributed")  # an untyped API
        self._client = self._dask.Client(address, timeout=30)
        self.workers = max(1, sum(self._client.nthreads().values()))
        self.where = f"dask {address} ({self.workers} worker threads)"
        self._futures: list[Any] = []
        self._taken: set[str] = set()

    def submit(self, spec: BatchSpec, chunks: list[list[tuple[int, str]]]) -> None:
        self._futures = [self._client.submit(run_chunk, spec, c, pure=False) for c in chunks]

    def results(self) -> Iterator[ChunkResult]:
        for f in self._dask.as_completed(self._futures):
            self._taken.add(f.key)
            result: ChunkResult = f.result()
            yield result

    def stop(self) -> list[ChunkResult]:
        late = [f for f in self._futures if f.key not in self._taken and f.status == "finished"]
        self._client.cancel([f for f in self._futures if f.status == "pending"])
        return [f.result() for f in late]

    def close(self) -> None:
        self._client.cancel(self._futures)
        self._client.close()


# -- summaries -------------------------------------------------------------------------------
def wilson(successes: int, trials: int, z: float = WILSON_Z) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ((0, 1) with no trials)."""
    if trials <= 0:
        return (0.0, 1.0)
    p = successes / trials
    z2n = z * z / trials
    centre = (p + z2n / 2.0) / (1.0 + z2n)
    half = z * math.sqrt(p * (1.0 - p) / trials + z2n / (4.0 * trials)) / (1.0 + z2n)
    # The bounds are 0 and 1 exactly at the ends (rounding would leave the rate outside).
    lo = 0.0 if successes <= 0 else max(0.0, min(p, centre - half))
    hi = 1.0 if successes >= trials else min(1.0, max(p, centre + half))
    return (lo, hi)


def _rate(k: int, n: int) -> dict[str, Any]:
    lo, hi = wilson(k, n)
    return {"count": k, "of": n, "rate": round(k / n, 6) if n else None,
            "ci95": [round(lo, 6), round(hi, 6)]}


def _stats(values: Sequence[float]) -> dict[str, Any]:
    if not values:
        return {"n": 0, "mean": None, "median": None, "max": None}
    a = np.array(values, dtype=float)
    return {"n": int(a.size), "mean": round(float(a.mean()), 3),
            "median": round(float(np.median(a)), 3), "max": round(float(a.max()), 3)}


def summarise(rows: Sequence[Row], methods: Sequence[str], safe_distance_m: float
              ) -> dict[str, dict[str, Any]]:
    """Per method and motion category (``all`` first): the figures of ``batch.json``."""
    out: dict[str, dict[str, Any]] = {}
    motions = [m for m in TARGET_MOTIONS if any(r["motion"] == m for r in rows)]
    for method in methods:
        mine = [r for r in rows if r["method"] == method]
        out[method] = {}
        for cat in ("all", *motions):
            rs = [r for r in mine if cat == "all" or r["motion"] == cat]
            n = len(rs)
            kills = sum(r["outcome"] == Outcome.TARGET_DESTROYED for r in rs)
            flown = sum(int(r["uavs"]) for r in rs)
            lost = sum(int(r["uavs_lost"]) for r in rs)
            seps = [float(r["min_separation_m"]) for r in rs if r["min_separation_m"] is not None]
            outcomes: dict[str, int] = {}
            for r in rs:
                outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
            kill = _rate(kills, n)
            loss = _rate(lost, flown)
            out[method][cat] = {
                "engagements": n,
                "kill_rate": kill["rate"], "kill_rate_ci95": kill["ci95"], "kills": kills,
                "loss_rate": loss["rate"], "loss_rate_ci95": loss["ci95"],
                "uavs_flown": flown, "uavs_lost": lost,
                "uavs_shot_down": sum(int(r["shot_down"]) for r in rs),
                "time_to_kill_s": _stats([float(r["kill_t_s"]) for r in rs
                                          if r["outcome"] == Outcome.TARGET_DESTROYED
                                          and r["kill_t_s"] is not None]),
                "sector_exposure_s": _stats([float(r["sector_exposure_s"]) for r in rs]),
                "max_continuous_sector_exposure_s": _stats(
                    [float(r["max_continuous_sector_exposure_s"]) for r in rs]),
                "lock_exposed": _rate(sum(bool(r["lock_exposed"]) for r in rs), n),
                "missiles_used": _stats([float(r["missiles_used"]) for r in rs]),
                "min_separation_m": None if not seps else round(min(seps), 1),
                "closer_than_safe_distance": _rate(
                    sum(s < safe_distance_m for s in seps), n),
                "outcomes": dict(sorted(outcomes.items())),
            }
    return out


def table(results: dict[str, dict[str, Any]]) -> str:
    """The printed table: rates with their intervals per method and motion."""
    head = (f"{'method':<8} {'motion':<9} {'n':>6}  {'kill rate [95% CI]':<22} "
            f"{'loss rate [95% CI]':<22} {'lock-exposed':<22} {'t_kill_s':>8} {'missiles':>8}")
    lines = [head, "-" * len(head)]

    def ci(rate: float | None, iv: Sequence[float]) -> str:
        return "-" if rate is None else f"{rate:.3f} [{iv[0]:.3f}, {iv[1]:.3f}]"

    for method, cats in results.items():
        for cat, f in cats.items():
            lock = f["lock_exposed"]
            t_kill = f["time_to_kill_s"]["mean"]
            lines.append(
                f"{method:<8} {cat:<9} {f['engagements']:>6}  "
                f"{ci(f['kill_rate'], f['kill_rate_ci95']):<22} "
                f"{ci(f['loss_rate'], f['loss_rate_ci95']):<22} "
                f"{ci(lock['rate'], lock['ci95']):<22} "
                f"{'-' if t_kill is None else f'{t_kill:.1f}':>8} "
                f"{f['missiles_used']['mean'] or 0:>8.2f}")
    return "\n".join(lines)


# -- files -----------------------------------------------------------------------------------
def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)  # round-trips exactly (inf and nan are TOML too)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def toml_text(doc: dict[str, Any], header: str = "") -> str:
    """A mission document as TOML: top-level tables and arrays of tables of values (the
    shape mission files have); ``tomllib`` reads back exactly ``doc``."""
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    if lines:
        lines.append("")
    for name, value in doc.items():
        items = value if isinstance(value, list) else [value]
        if not all(isinstance(t, dict) for t in items):
            raise TypeError(f"top-level {name!r} must be a table or an array of tables")
        for t in items:
            lines.append(f"[[{name}]]" if isinstance(value, list) else f"[{name}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in t.items()]
            lines.append("")
    return "\n".join(lines)


def write_scenario(spec: BatchSpec, k: int, folder: Path) -> Path:
    """Scenario ``k``'s mission file in ``folder`` (``scenario-K.toml``)."""
    s = draw_scenario(spec, k)
    scenario_mission(spec, s)  # it must be flyable before it is written
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"scenario-{k}.toml"
    header = (f"Scenario {k} of `occupy batch {spec.source} --seed {spec.seed}`: "
              f"{s.motion}, {s.target_speed_mps:g} m/s, heading {s.target_heading_deg:g} deg.\n"
              f"Re-fly: occupy run {path.name} --headless --speedup max   (the occupy planner)")
    path.write_text(toml_text(scenario_document(spec, s), header))
    return path


def _csv_value(v: Any) -> Any:
    return "" if v is None else v


def write_csv(rows: Sequence[Row], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(CSV_COLUMNS), lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: _csv_value(r[k]) for k in CSV_COLUMNS})


_INT_COLUMNS = {"scenario", "seed", "uavs", "missiles_used", "hits", "uavs_lost", "shot_down"}
_TEXT_COLUMNS = {"method", "motion", "outcome", "losses", "loss_t_s"}


def read_csv(path: Path) -> list[Row]:
    """``batch.csv`` back as rows of the types :func:`fly` returns."""
    rows = []
    with path.open(newline="") as fh:
        for raw in csv.DictReader(fh):
            row: Row = {}
            for k, v in raw.items():
                if k in _TEXT_COLUMNS:
                    row[k] = v
                elif k == "lock_exposed":
                    row[k] = v == "True"
                elif v == "":
                    row[k] = None
                else:
                    row[k] = int(v) if k in _INT_COLUMNS else float(v)
            rows.append(row)
    return rows


def write_plots(rows: Sequence[Row], results: dict[str, dict[str, Any]],
                spec: BatchSpec, folder: Path) -> list[Path]:
    """``rates.png`` and ``kill_vs_target.png`` (matplotlib, Agg: files only)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    methods = list(results)
    cats = list(next(iter(results.values()))) if results else []
    colours = matplotlib.colormaps["tab10"]
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    width = 0.8 / max(1, len(methods))
    x = np.arange(len(cats))
    for ax, key, label in ((axes[0], "kill_rate", "kill rate"),
                           (axes[1], "loss_rate", "loss rate (UAVs lost / flown)")):
        for j, method in enumerate(methods):
            rate = np.array([results[method][c][key] or 0.0 for c in cats])
            iv = np.array([results[method][c][f"{key}_ci95"] for c in cats]).reshape(-1, 2)
            err = np.maximum(np.stack([rate - iv[:, 0], iv[:, 1] - rate]), 0.0)
            ax.bar(x + (j - (len(methods) - 1) / 2) * width, rate, width, yerr=err, capsize=3,
                   label=method, color=colours(j))
        ax.set_ylabel(label)
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(ncol=len(methods), fontsize=8)
    axes[1].set_xticks(x, cats)
    n = len({r["scenario"] for r in rows})
    fig.suptitle(f"{Path(spec.source).name}: {n} scenarios, seed {spec.seed} "
                 f"(Wilson 95 % intervals)")
    fig.tight_layout()
    paths.append(folder / "rates.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), sharey=True)
    d = spec.distribution
    for ax, key, label, (lo, hi) in (
            (axes[0], "target_speed_mps", "target speed (m/s)",
             (d.target_speed_mps.lo, d.target_speed_mps.hi)),
            (axes[1], "heading_offset_deg", "target heading offset from the mission's (deg)",
             (-d.heading_spread_deg, d.heading_spread_deg))):
        edges = np.linspace(lo, hi if hi > lo else lo + 1.0, 7)  # six bins of the range
        centres = (edges[:-1] + edges[1:]) / 2
        for j, method in enumerate(methods):
            mine = [r for r in rows if r["method"] == method]
            v = np.array([float(r[key]) for r in mine])
            kill = np.array([r["outcome"] == Outcome.TARGET_DESTROYED for r in mine])
            b = np.clip(np.searchsorted(edges, v, side="right") - 1, 0, len(centres) - 1)
            binned, lo_e, hi_e = [], [], []
            for i in range(len(centres)):
                k, m = int(kill[b == i].sum()), int((b == i).sum())
                w = wilson(k, m)
                p = k / m if m else math.nan
                binned.append(p)
                lo_e.append(max(0.0, p - w[0]) if m else 0.0)
                hi_e.append(max(0.0, w[1] - p) if m else 0.0)
            ax.errorbar(centres + (j - (len(methods) - 1) / 2) * (edges[1] - edges[0]) * 0.05,
                        binned, yerr=[lo_e, hi_e], marker="o", capsize=3, label=method,
                        color=colours(j))
        ax.set_xlabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("kill rate")
    axes[0].set_ylim(-0.05, 1.05)
    axes[0].legend(fontsize=8)
    fig.suptitle("kill rate against the target's speed and heading (Wilson 95 % intervals)")
    fig.tight_layout()
    paths.append(folder / "kill_vs_target.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


# -- over MAVLink ----------------------------------------------------------------------------
def mavlink_indices(runs: int, m: int) -> list[int]:
    """``m`` scenario indices spread over ``0..runs-1``."""
    m = max(0, min(m, runs))
    return sorted({int(i * runs / m) for i in range(m)}) if m else []


def _stop_group(proc: subprocess.Popen[bytes]) -> None:
    for sig, wait_s in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(proc.pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(wait_s)


def fly_over_mavlink(mission_path: Path, out: Path, timeout_s: float) -> dict[str, Any] | None:
    """``occupy run MISSION --headless --speedup max`` (lockstepped against the bundled
    fleet) in its own session; its report.json, or None when it failed or timed out."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "gcs_occupy", "run", str(mission_path), "--headless",
           "--speedup", "max", "--out", str(out / "run")]
    with (out / "run.log").open("wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            pass
        finally:
            _stop_group(proc)
    report = out / "run" / "report.json"
    if not report.exists():
        return None
    data: dict[str, Any] = json.loads(report.read_text())
    return data


def compare(inproc: Row, report: dict[str, Any] | None) -> dict[str, Any]:
    """One scenario: in-process occupy row against the over-MAVLink report."""
    if report is None:
        return {"scenario": inproc["scenario"], "in_process": inproc["outcome"],
                "over_mavlink": None, "outcome_agrees": False, "losses_agree": False,
                "kill_t_diff_s": None, "agrees": False}
    mav = report.get("losses", [])
    mav_losses = " ".join(f"{x['sysid']}:{x['cause']}" for x in mav)
    k_in, k_mav = inproc["kill_t_s"], report.get("kill_t_s")
    diff = None if k_in is None or k_mav is None else round(abs(float(k_mav) - k_in), 2)
    same_outcome = report.get("outcome") == inproc["outcome"]
    in_t = [float(t) for t in inproc["loss_t_s"].split()]
    same_losses = mav_losses == inproc["losses"] and all(
        abs(float(x["t_s"]) - t) <= AGREE_S for x, t in zip(mav, in_t, strict=False))
    kill_ok = (k_in is None) == (k_mav is None) and (diff is None or diff <= AGREE_S)
    return {"scenario": inproc["scenario"], "in_process": inproc["outcome"],
            "over_mavlink": report.get("outcome"), "outcome_agrees": same_outcome,
            "losses_in_process": inproc["losses"], "losses_over_mavlink": mav_losses,
            "losses_agree": same_losses, "kill_t_in_process_s": k_in,
            "kill_t_over_mavlink_s": k_mav, "kill_t_diff_s": diff,
            "agrees": same_outcome and same_losses and kill_ok,
            "time_factor": report.get("time_factor"), "run_dir": report.get("run_dir")}


def over_mavlink(spec: BatchSpec, rows: Sequence[Row], runs: int, m: int, folder: Path,
                 say: Callable[[str], None]) -> dict[str, Any]:
    """Fly ``m`` scenarios over MAVLink and compare them with the in-process occupy rows."""
    by_k = {r["scenario"]: r for r in rows if r["method"] == "occupy"}
    done = sorted({r["scenario"] for r in rows})
    ks = [k for k in mavlink_indices(runs, m) if k in set(done)]
    pairs = []
    for k in ks:
        inproc = by_k.get(k)
        if inproc is None:  # occupy was not among the methods: fly it in-process here
            inproc = fly(spec, draw_scenario(spec, k), "occupy")
        path = write_scenario(spec, k, folder)
        say(f"over MAVLink: scenario {k} ({path})")
        report = fly_over_mavlink(path, folder / f"run-{k}",
                                  timeout_s=spec.distribution.duration_s / 2.0 + 120.0)
        pairs.append(compare(inproc, report))
    n = len(pairs)
    diffs = [p["kill_t_diff_s"] for p in pairs if p["kill_t_diff_s"] is not None]
    return {
        "flown": n, "scenarios": ks,
        "outcome_agrees": _rate(sum(p["outcome_agrees"] for p in pairs), n),
        "losses_agree": _rate(sum(p["losses_agree"] for p in pairs), n),
        "agrees": _rate(sum(p["agrees"] for p in pairs), n),
        "kill_t_diff_s": _stats(diffs), "agree_within_s": AGREE_S, "runs": pairs,
    }


# -- the batch -------------------------------------------------------------------------------
@dataclass
class BatchResult:
    spec: BatchSpec
    runs: int
    rows: list[Row]
    results: dict[str, dict[str, Any]]
    complete: bool
    timing: dict[str, Any]
    over_mavlink: dict[str, Any] | None = None
    files: list[Path] = field(default_factory=list)

    def document(self) -> dict[str, Any]:
        """``batch.json``."""
        spec = self.spec
        return {
            "mission": spec.source, "seed": spec.seed, "runs": self.runs,
            "methods": list(spec.methods), "pn_gain": spec.pn_gain,
            "distribution": spec.distribution.as_toml(),
            "complete": self.complete,
            "scenarios_done": len({r["scenario"] for r in self.rows}),
            "engagements_done": len(self.rows),
            "definitions": {
                "kill_rate": "engagements ending target_destroyed / engagements",
                "loss_rate": "UAVs lost (any cause) / UAVs flown",
                "ci95": "Wilson score interval, 95 %",
                "lock_exposed": "engagements in which some UAV was continuously inside the "
                                "enemy's radar sector and range for at least its lock time",
                "sector_exposure_s": "per engagement, summed over the UAVs (model-spec 6.1)",
                "max_continuous_sector_exposure_s": "per engagement, the longest stretch",
                "time_to_kill_s": "mission time of the kill, killed engagements only",
                "missiles_used": "missiles fired per engagement",
            },
            "results": self.results,
            "over_mavlink": self.over_mavlink,
            "timing": self.timing,
        }


def load_batch_spec(path: str | Path, **flags: Any) -> tuple[BatchSpec, int]:
    """The mission file (its optional ``[batch]`` table), with ``flags`` (the ``[batch]``
    keys, None for not given) over it; returns the spec and the number of runs. A bare name
    is a shipped mission (:func:`gcs_occupy.catalog.resolve_mission`)."""
    path = resolve_mission(path)
    source = str(path)
    try:
        doc = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise MissionError(f"{source}: cannot read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise MissionError(f"{source}: not valid TOML: {exc}") from None
    table = doc.pop("batch", {})
    if not isinstance(table, dict):
        raise MissionError(f"{source}: batch: must be a table")
    table = {**table, **{k: v for k, v in flags.items() if v is not None}}
    mission = parse_mission(copy.deepcopy(doc), source)
    t = _Table(table, "batch", source)
    runs = t.integer("runs", 100, ge=1, le=MAX_RUNS)
    seed = t.integer("seed", 1, ge=0)
    t.used.add("methods")
    methods = table.get("methods", list(METHODS))
    if isinstance(methods, str):
        methods = [m.strip() for m in methods.split(",") if m.strip()]
    if (not isinstance(methods, list) or not methods
            or not all(isinstance(m, str) and m in METHODS for m in methods)
            or len(set(methods)) != len(methods)):
        t.fail(f"must be distinct names among {', '.join(METHODS)}, got {methods!r}", "methods")
    pn_gain = t.number("pn_gain", PN_GAIN_DEFAULT, gt=0, le=10)
    if any(u.get("start", "airborne") != "airborne" for u in doc.get("uav", [])):
        raise MissionError(f"{source}: uav: a batch flies airborne starts only")
    dist = parse_distribution(table, mission, source)
    spec = BatchSpec(doc, source, dist, seed, tuple(methods), pn_gain)
    scenario_mission(spec, draw_scenario(spec, 0))  # a distribution that cannot fly fails now
    return spec, runs


def run_batch(spec: BatchSpec, runs: int, out: Path | None = None, *, workers: int = 1,
              dask: str | None = None, over_mavlink_m: int = 0, progress: bool = False,
              on_chunk: Callable[[int], None] | None = None) -> BatchResult:
    """Fly ``runs`` scenarios with every method of ``spec``; write the files to ``out``.

    ``on_chunk(done)`` is called after each finished chunk with the engagements done (the
    tests stop a batch from it). Ctrl-C (KeyboardInterrupt) stops the batch, keeping and
    writing what finished (``complete`` false).
    """
    if not 1 <= runs <= MAX_RUNS:
        raise ValueError(f"runs must be in 1..{MAX_RUNS}, got {runs}")
    items = [(k, m) for k in range(runs) for m in spec.methods]
    runner: _Runner = (_DaskRunner(dask) if dask else
                       _PoolRunner(workers) if workers > 1 else _Runner())
    size = chunk_size(len(items), runner.workers)
    chunks = [items[i:i + size] for i in range(0, len(items), size)]
    rows: list[Row] = []
    compute_s = cpu_s = 0.0
    foreign = 0  # chunks flown by other code than ours
    code = code_fingerprint()
    complete = False
    t0 = time.perf_counter()
    bar = _progress(progress)
    task = bar.add_task("engagements", total=len(items)) if bar else None

    def take(chunk: ChunkResult) -> None:
        nonlocal compute_s, cpu_s, foreign
        rows.extend(chunk.rows)
        compute_s += chunk.compute_s
        cpu_s += chunk.cpu_s
        foreign += chunk.code != code
        if bar is not None and task is not None:
            bar.update(task, completed=len(rows))

    try:
        runner.submit(spec, chunks)
        with bar if bar else contextlib.nullcontext():
            try:
                for chunk in runner.results():
                    take(chunk)
                    if on_chunk is not None:
                        on_chunk(len(rows))
                complete = True
            except KeyboardInterrupt:
                for chunk in runner.stop():  # those that finished while stopping
                    take(chunk)
    finally:
        runner.close()
    wall = time.perf_counter() - t0
    order = {m: i for i, m in enumerate(spec.methods)}
    rows.sort(key=lambda r: (r["scenario"], order[r["method"]]))
    mission = scenario_mission(spec, draw_scenario(spec, 0))
    timing = {
        "wall_s": round(wall, 3), "where": runner.where, "workers": runner.workers,
        "chunk_engagements": size, "chunks": len(chunks),
        "engagement_s_total": round(compute_s, 3),
        "engagement_s_mean": round(compute_s / len(rows), 4) if rows else None,
        "engagement_cpu_s_total": round(cpu_s, 3),
        # 1 - busy / available: scheduling, start-up, pickling and the tail's idle workers.
        "overhead_share": round(max(0.0, 1.0 - compute_s / (runner.workers * wall)), 4)
        if wall > 0 else None,
        "finished_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "code": code,
        "chunks_flown_by_other_code": foreign,
    }
    if foreign:
        _say(f"warning: {foreign} chunks were flown by workers running other code than this "
             f"process ({code}): the results are not comparable")
    result = BatchResult(spec, runs, rows,
                         summarise(rows, spec.methods, mission.planner.safe_distance_m),
                         complete, timing)
    if out is not None:
        if complete and over_mavlink_m > 0:
            t1 = time.perf_counter()
            try:
                result.over_mavlink = over_mavlink(spec, rows, runs, over_mavlink_m,
                                                   out / "mavlink", _say if progress else _mute)
            except KeyboardInterrupt:
                result.complete = False
            timing["over_mavlink_wall_s"] = round(time.perf_counter() - t1, 3)
        result.files = write_results(result, out)
    return result


def write_results(result: BatchResult, out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    spec = result.spec
    files = [out / "batch.json", out / "batch.csv", out / "batch_mission.toml"]
    files[0].write_text(json.dumps(result.document(), indent=1) + "\n")
    write_csv(result.rows, files[1])
    batch_table = {"runs": result.runs, "seed": spec.seed, "methods": list(spec.methods),
                   "pn_gain": spec.pn_gain, **spec.distribution.as_toml()}
    files[2].write_text(toml_text(
        {**spec.document, "batch": batch_table},
        f"The batch of {out / 'batch.json'}: scenario K re-flies with\n"
        f"occupy batch {files[2]} --emit K"))
    if result.rows:
        files += write_plots(result.rows, result.results, spec, out)
    return files


def _progress(enabled: bool) -> Any:
    if not enabled:
        return None
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn("[progress.description]{task.description}"), BarColumn(),
                    MofNCompleteColumn(), TimeElapsedColumn(), TextColumn("ETA"),
                    TimeRemainingColumn(), console=Console(stderr=True))


def _say(text: str) -> None:
    print(f"occupy batch: {text}", file=sys.stderr)


def _mute(text: str) -> None:
    del text


# -- the command -----------------------------------------------------------------------------
def _csv_list(text: str) -> list[float] | float:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number or LO,HI: {text!r}") from None
    if len(values) > 2:
        raise argparse.ArgumentTypeError(f"one number or LO,HI, got {text!r}")
    return values[0] if len(values) == 1 else values


def _mix(text: str) -> dict[str, float]:
    out = {}
    for part in text.split(","):
        name, _, weight = part.partition("=")
        try:
            out[name.strip()] = float(weight) if weight else 1.0
        except ValueError:
            raise argparse.ArgumentTypeError(f"motion=weight, got {part!r}") from None
    return out


DESCRIPTION = ("fly the occupy planner and the baselines over the same randomised "
               "engagements; write batch.json, batch.csv and PNGs")
EPILOG = ("The distribution flags override the mission's [batch] table (see gcs_occupy.batch). "
          "Re-fly scenario K: occupy batch DIR/batch_mission.toml --emit K")


FLAG_HELP = {
    "target_speed_mps": "the target's speed (default 350,600)",
    "heading_spread_deg": "the target's heading: the mission's +- this (default 45)",
    "start_offset_km": "the target's start: the mission's + U(+-DX, +-DY) (default 5,5)",
    "motion_mix": "weights, e.g. straight=1,turn=1,weave=1,pursue=1 (the default)",
    "turn_rate_deg_s": "turn: rate magnitude, either sense (default 1,3)",
    "weave_rate_deg_s": "weave: turn-rate amplitude (default 2,4)",
    "weave_period_s": "weave: period (default 30,60)",
    "pursue_bank_deg": "pursue: the target's bank limit (default the mission's)",
    "uavs": "number of UAVs (default the mission's)",
    "lock_time_s": "the enemy's lock time (default the mission's)",
    "ours_missile_range_km": "our missile range (default the mission's)",
    "enemy_missile_range_km": "the enemy's missile range (default the mission's)",
    "duration_s": "each engagement's time limit (default the mission's)",
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="occupy batch", description=DESCRIPTION, epilog=EPILOG)
    add_arguments(p)
    return p


def add_arguments(p: argparse.ArgumentParser) -> None:
    """``occupy batch``'s arguments on ``p`` (the ``occupy`` command's sub-parser)."""
    p.add_argument("mission", help="mission file (TOML), with an optional [batch] table")
    p.add_argument("--runs", type=int, help="number of scenarios, 1..100000 (default 100)")
    p.add_argument("--seed", type=int, help="batch seed (default 1)")
    p.add_argument("--methods", help=f"comma-separated, of {','.join(METHODS)} (default all)")
    p.add_argument("--pn-gain", type=float, help="PN's N' (default 4)")
    p.add_argument("--workers", type=int, default=1, help="local worker processes")
    p.add_argument("--dask", metavar="ADDRESS", help="a Dask distributed scheduler "
                   "(tcp://HOST:PORT) to run the chunks on instead")
    p.add_argument("--out", metavar="DIR", help="results folder (default "
                   "runs/batch-<mission>-<UTC>; --emit: the current folder)")
    p.add_argument("--over-mavlink", type=int, default=0, metavar="M",
                   help="also fly M scenarios with occupy run (lockstepped, --speedup max) "
                        "and report the agreement")
    p.add_argument("--emit", type=int, metavar="K", help="write scenario K's mission file, "
                   "fly it in-process with each method and print the outcomes; no batch")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    for key in FLAG_KEYS:
        kind = _mix if key == "motion_mix" else _csv_list
        p.add_argument("--" + key.replace("_", "-"), dest=key, type=kind,
                       metavar="W,..." if key == "motion_mix" else "LO,HI", help=FLAG_HELP[key])


def main(argv: Sequence[str]) -> int:
    return run(build_parser().parse_args(list(argv)))


def run(args: argparse.Namespace) -> int:
    """``occupy batch`` with parsed arguments (:func:`add_arguments`)."""
    flags = {k: getattr(args, k) for k in FLAG_KEYS}
    flags.update(runs=args.runs, seed=args.seed, methods=args.methods, pn_gain=args.pn_gain)
    if args.workers < 1:
        print("occupy batch: --workers must be >= 1", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        spec, runs = load_batch_spec(args.mission, **flags)
    except MissionError as exc:
        print(f"occupy: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.emit is not None:
        return emit(spec, args.emit, Path(args.out or "."))
    out = Path(args.out) if args.out else Path("runs") / (
        f"batch-{spec.document['mission']['name']}-"
        f"{datetime.now(UTC).strftime('%Y%m%dT%H%M%SZ')}")
    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        result = run_batch(spec, runs, out, workers=args.workers, dask=args.dask,
                           over_mavlink_m=args.over_mavlink, progress=not args.quiet)
    except (OSError, TimeoutError) as exc:  # a Dask scheduler that does not answer
        print(f"occupy batch: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        signal.signal(signal.SIGTERM, previous)
    print(table(result.results))
    if result.over_mavlink:
        om = result.over_mavlink
        print(f"\nover MAVLink: {om['agrees']['count']}/{om['flown']} scenarios agree "
              f"(outcome {om['outcome_agrees']['count']}, losses {om['losses_agree']['count']}"
              f", kill time within {AGREE_S:g} s; largest kill-time difference "
              f"{om['kill_t_diff_s']['max']} s)")
    t = result.timing
    state = "complete" if result.complete else "INTERRUPTED, partial results"
    print(f"\noccupy batch: {len(result.rows)} engagements ({state}) in {t['wall_s']:.1f} s "
          f"on {t['where']}, {t['engagement_s_mean'] or 0:.2f} s per engagement; "
          f"results in {out}", file=sys.stderr)
    return EXIT_OK if result.complete else EXIT_INTERRUPTED


def _sigterm(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # stop like Ctrl-C: keep and write what finished


def emit(spec: BatchSpec, k: int, folder: Path) -> int:
    """``--emit K``: scenario K's mission file, and its in-process outcome per method."""
    if k < 0:
        print("occupy batch: --emit needs a scenario index >= 0", file=sys.stderr)
        return EXIT_BAD_INPUT
    path = write_scenario(spec, k, folder)
    print(f"scenario {k}: {path}")
    s = draw_scenario(spec, k)
    mission = scenario_mission(spec, s)
    for method in spec.methods:
        row = fly(spec, s, method, mission)
        print(json.dumps({c: row[c] for c in ("scenario", "method", *RESULT_COLUMNS)}))
    return EXIT_OK


def rows_equal(a: Iterable[Row], b: Iterable[Row]) -> bool:
    """Rows compare equal column by column (the CSV's columns)."""
    return [tuple(r[c] for c in CSV_COLUMNS) for r in a] == [
        tuple(r[c] for c in CSV_COLUMNS) for r in b]
