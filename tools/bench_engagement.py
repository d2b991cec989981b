"""Benchmark: the paper engagement in-process (:func:`gcs_occupy.engagement.run_engagement`).

Prints, measured in this one process (one core):

* the wall time of the whole engagement (best of ``--repeat``; goal: at most 1 s);
* the anchor: the planner alone replaying the same cycles (the inputs recorded from the run,
  fed to a fresh :class:`~gcs_occupy.planner.Planner`), and the ratio of the two, which says
  how much the runner and the scene add on top of planning whatever the machine's speed;
* the scene alone (the same number of physics steps, no planner);
* the planner's parts on that replay (CPU per cycle): scoring (``score_cycle``), the run-in
  prediction, guidance, deconfliction and the rest of the cycle;
* a cProfile of one run: the planner's share and the largest costs.

    .venv/bin/python tools/bench_engagement.py [MISSION] [--repeat 3] [--top 12]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import math
import pstats
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from gcs_occupy import engagement
from gcs_occupy import planner as planner_module
from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.planner import Decision, Planner, TrackState, VehicleState
from sim_link.scene import Scene

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper_6_3.toml"

Cycle = tuple[list[VehicleState], list[TrackState], float]


def record(mission: Mission) -> tuple[list[Cycle], engagement.EngagementResult]:
    """One run, keeping every cycle's planner inputs."""
    cycles: list[Cycle] = []

    class Recording(Planner):
        def plan(self, vehicles: Iterable[VehicleState], tracks: Iterable[TrackState],
                 t_s: float) -> Decision:
            vs, ts = list(vehicles), list(tracks)
            cycles.append((vs, ts, t_s))
            return super().plan(vs, ts, t_s)

    return cycles, engagement.run_engagement(mission, planner=Recording(mission))


def best(repeat: int, fn: Callable[[], object]) -> tuple[float, float]:
    """The best wall time and the best CPU time of this process over ``repeat`` runs (on a
    busy machine the CPU time is the steadier of the two)."""
    walls, cpus = [], []
    for _ in range(repeat):
        wall0, cpu0 = time.perf_counter(), time.process_time()
        fn()
        walls.append(time.perf_counter() - wall0)
        cpus.append(time.process_time() - cpu0)
    return min(walls), min(cpus)


PARTS = ("score_cycle", "_run_in", "_guidance", "_deconflict")


def parts(mission: Mission, cycles: list[Cycle], repeat: int) -> dict[str, float]:
    """CPU seconds per cycle of the planner's parts on the replay (best of ``repeat``), the
    rest of the cycle as ``rest``: where a planning cycle goes."""
    best: dict[str, float] = {}
    names = vars(planner_module)  # the planner's own binding of score_cycle is timed
    score_cycle = names["score_cycle"]
    for _ in range(repeat):
        spent = dict.fromkeys((*PARTS, "plan"), 0.0)

        def timed(name: str, fn: Callable[..., object],
                  spent: dict[str, float] = spent) -> Callable[..., object]:
            def run(*a: object, **k: object) -> object:
                t0 = time.process_time()
                try:
                    return fn(*a, **k)
                finally:
                    spent[name] += time.process_time() - t0
            return run

        class Timed(Planner):
            pass

        for name in (*PARTS[1:], "plan"):
            setattr(Timed, name, timed(name, getattr(Planner, name)))
        names["score_cycle"] = timed("score_cycle", score_cycle)
        try:
            planner = Timed(mission)
            for vehicles, tracks, t_s in cycles:
                planner.plan(vehicles, tracks, t_s)
        finally:
            names["score_cycle"] = score_cycle
        spent["rest"] = spent.pop("plan") - sum(spent.values())
        for name, value in spent.items():
            best[name] = min(best.get(name, math.inf), value / len(cycles))
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mission", nargs="?", default=str(MISSION))
    parser.add_argument("--repeat", type=int, default=3, help="runs per figure (best is kept)")
    parser.add_argument("--top", type=int, default=12, help="profile rows to print")
    args = parser.parse_args()
    mission = load_mission(args.mission)

    cycles, result = record(mission)  # also warms caches up
    wall = best(args.repeat, lambda: engagement.run_engagement(mission))

    def replay() -> None:
        planner = Planner(mission)
        for vehicles, tracks, t_s in cycles:
            planner.plan(vehicles, tracks, t_s)

    planner_only = best(args.repeat, replay)
    steps = round(result.end_s * mission.sim.physics_rate_hz)

    def scene_only() -> None:
        scene = Scene(mission)
        for _ in range(steps):
            scene.step()

    scene_s = best(args.repeat, scene_only)
    part_s = parts(mission, cycles, args.repeat)

    prof = cProfile.Profile()
    prof.enable()
    engagement.run_engagement(mission)
    prof.disable()
    stats = pstats.Stats(prof)
    raw: dict[tuple[str, int, str], tuple[float, ...]] = getattr(stats, "stats", {})
    total = max(float(getattr(stats, "total_tt", 0.0)), 1e-12)
    plan_cum = sum(v[3] for k, v in raw.items()
                   if k[2] == "plan" and k[0].endswith("planner.py"))

    print(f"mission {mission.name}: {result.outcome.value} at {result.end_s:.1f} s, "
          f"{len(cycles)} planning cycles, {steps} physics steps")
    print(f"{'':36}{'wall':>8}{'cpu':>8}")
    print(f"{'in-process engagement (goal <= 1 s)':36}{wall[0]:8.3f}{wall[1]:8.3f}")
    print(f"{'anchor: the planner alone':36}{planner_only[0]:8.3f}{planner_only[1]:8.3f}"
          f"   ({planner_only[1] / len(cycles) * 1e3:.3f} ms cpu per cycle)")
    print(f"{'ratio engagement / planner alone':36}{wall[0] / planner_only[0]:8.2f}"
          f"{wall[1] / planner_only[1]:8.2f}")
    print(f"{'the scene alone':36}{scene_s[0]:8.3f}{scene_s[1]:8.3f}"
          f"   ({scene_s[1] / max(steps, 1) * 1e6:.1f} us cpu per step)")
    print("planner's parts, us cpu per cycle: " + ", ".join(
        f"{name.strip('_')} {value * 1e6:.0f}" for name, value in part_s.items()))
    print(f"planner's share of the profiled run: {plan_cum / total:.0%}")
    out = io.StringIO()
    pstats.Stats(prof, stream=out).sort_stats("tottime").print_stats(args.top)
    lines = out.getvalue().splitlines()
    start = next((k for k, line in enumerate(lines) if "ncalls" in line), 0)
    print("\n".join(lines[start:start + args.top + 1]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
