"""Lockstepped closed loop over MAVLink against its anchor, the in-process runner, in one run.

    .venv/bin/python tools/bench_lockstep.py [--mission FILE] [--repeat N]

Flies the mission ``--repeat`` times each way, alternating: in process
(``gcs_occupy.engagement.run_engagement``: the same scene, planner and rules, no MAVLink) and
``occupy run --headless --speedup max`` (the ground station and the bundled fleet as two
processes, lockstepped over loopback UDP). Prints each one's time factor (mission seconds per
wall second; medians) and the ratio, the goal being >= 0.5, with the machine's load average,
and checks the two agree on the outcome (a benchmark of a broken run means nothing).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from gcs_occupy.engagement import run_engagement  # noqa: E402
from gcs_occupy.mission import load_mission  # noqa: E402


def in_process(mission_path: Path) -> tuple[float, str, float | None]:
    mission = load_mission(mission_path)
    start = time.perf_counter()
    result = run_engagement(mission)
    wall = time.perf_counter() - start
    return result.end_s / wall, result.outcome.value, result.kill_t_s


def over_mavlink(mission_path: Path, folder: Path) -> tuple[float, str, float | None, float]:
    args = [sys.executable, "-m", "gcs_occupy", "run", str(mission_path), "--headless",
            "--speedup", "max", "--out", str(folder)]
    start = time.perf_counter()
    subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=str(REPO))
    wall = time.perf_counter() - start
    report = json.loads((folder / "report.json").read_text())
    # the run's own figure excludes start-up and shutdown; the process wall time includes them
    return report["time_factor"], report["outcome"], report["kill_t_s"], \
        report["mission_time_s"] / wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mission", type=Path, default=REPO / "missions" / "paper_6_3.toml")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    load0 = os.getloadavg()[0]
    inproc: list[float] = []
    mav: list[float] = []
    mav_whole: list[float] = []
    verdicts = set()
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            tf, outcome, kill = in_process(args.mission)
            inproc.append(tf)
            verdicts.add(("in-process", outcome, None if kill is None else round(kill, 1)))
            tf, outcome, kill, whole = over_mavlink(args.mission, Path(tmp) / f"run{k}")
            mav.append(tf)
            mav_whole.append(whole)
            verdicts.add(("over MAVLink", outcome, None if kill is None else round(kill, 1)))
    load1 = os.getloadavg()[0]
    a, b, c = (statistics.median(x) for x in (inproc, mav, mav_whole))
    print(f"mission {args.mission.name}, {args.repeat} runs each, load average "
          f"{load0:.2f} -> {load1:.2f}, {os.cpu_count()} cores")
    print(f"  in-process runner (anchor):     time factor x{a:7.1f}  "
          f"(runs: {', '.join(f'{x:.1f}' for x in inproc)})")
    print(f"  occupy run, lockstep, max:      time factor x{b:7.1f}  "
          f"(runs: {', '.join(f'{x:.1f}' for x in mav)}); x{c:.1f} with start-up and exit")
    print(f"  ratio over MAVLink / in-process: {b / a:.2f} (goal >= 0.5); "
          f"{c / a:.2f} with start-up and exit")
    for v in sorted(verdicts, key=str):
        print(f"  {v[0]}: {v[1]}, kill at {v[2]} s")
    outcomes = {v[1] for v in verdicts}
    if len(outcomes) != 1:
        print("  the two runners disagree: the figures above are not comparable")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
