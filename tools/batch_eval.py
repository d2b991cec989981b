"""Batch evaluation of the planner with the in-process engagement runner.

Runs the mission for several seeds and a few variations (vehicle failures, target heading,
offset, speed and motion) on the bundled fleet's scene and prints one row per run: outcome,
time to occupy, releases/hits, losses, minimum separation and sector exposure (max
continuous / total), every figure as ``gcs_occupy.scorecard`` defines it.

    .venv/bin/python tools/batch_eval.py [missions/paper_6_3.toml] [--seeds 5] [--quick]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from collections.abc import Iterator
from pathlib import Path

from gcs_occupy.engagement import run_engagement
from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.protocol import LossCause, Outcome

DEFAULT_MISSION = Path(__file__).resolve().parents[1] / "missions" / "paper_6_3.toml"


def variations(mission: Mission, quick: bool) -> Iterator[tuple[str, Mission, dict[int, float]]]:
    yield "nominal", mission, {}
    yield "leader fails at 40 s", mission, {mission.leader.sysid: 40.0}
    wingman = next(u.sysid for u in mission.uavs if u.sysid != mission.leader.sysid)
    yield f"wingman {wingman} fails at 40 s", mission, {wingman: 40.0}
    if quick:
        return
    e = mission.enemy
    for d_deg in (-25.0, -10.0, 10.0, 25.0):
        yield (f"target heading {math.degrees(e.theta_rad) + d_deg:.0f} deg",
               dataclasses.replace(mission, enemy=dataclasses.replace(
                   e, theta_rad=e.theta_rad + math.radians(d_deg))), {})
    for dx_km in (-5.0, 5.0):
        yield (f"target start x {e.x_m / 1000 + dx_km:.0f} km",
               dataclasses.replace(mission, enemy=dataclasses.replace(
                   e, x_m=e.x_m + 1000.0 * dx_km)), {})
    for v_mps in (480.0, 600.0):
        yield (f"target speed {v_mps:.0f} m/s",
               dataclasses.replace(mission, enemy=dataclasses.replace(e, speed_mps=v_mps)), {})
    for motion in ("weave", "pursue"):
        yield (f"target {motion}s", dataclasses.replace(mission, enemy=dataclasses.replace(
            e, motion=motion, turn_rate_radps=math.radians(3.0))), {})


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mission", nargs="?", default=str(DEFAULT_MISSION))
    parser.add_argument("--seeds", type=int, default=3, help="seeds per variation (1..N)")
    parser.add_argument("--quick", action="store_true", help="nominal and failures only")
    args = parser.parse_args(argv)
    mission = load_mission(args.mission)

    header = (f"{'case':<26} {'seed':>4} {'outcome':<17} {'end_s':>6} {'occupy_s':>8} "
              f"{'rel/hit':>7} {'losses':<12} {'min_sep_m':>9} {'exp_max_s':>9} "
              f"{'exp_tot_s':>9} {'wall_s':>6}")
    print(header)
    print("-" * len(header))
    destroyed = total = 0
    for name, variant, failures in variations(mission, args.quick):
        for seed in range(1, args.seeds + 1):
            t0 = time.perf_counter()
            r = run_engagement(variant, seed=seed, failures=failures)
            wall = time.perf_counter() - t0
            s = r.summary()
            occupy = "-" if r.time_to_occupy_s is None else f"{r.time_to_occupy_s:.1f}"
            losses = ",".join(f"{x.sysid}:{'fail' if x.cause is LossCause.FAILURE else 'shot'}"
                              for x in r.losses) or "-"
            sep = "-" if math.isinf(r.min_separation_m) else f"{r.min_separation_m:.0f}"
            print(f"{name:<26} {seed:>4} {r.outcome:<17} {r.end_s:>6.1f} {occupy:>8} "
                  f"{s['releases']}/{s['hits']:<5} {losses:<12} {sep:>9} "
                  f"{r.max_exposure_s:>9.1f} {sum(r.exposure_total_s.values()):>9.1f} "
                  f"{wall:>6.2f}")
            total += 1
            destroyed += r.outcome is Outcome.TARGET_DESTROYED
    print(f"\n{destroyed}/{total} runs ended target_destroyed")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
