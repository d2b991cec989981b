"""Lockstepped closed loop over MAVLink against its anchor, the in-process runner, in one run.

    .venv/bin/python tools/bench_lockstep.py [--mission FILE] [--repeat N]

Flies the mission ``--repeat`` times each way, alternating: in process
(``gcs_occupy.engagement.run_engagement``: the same scene, planner and rules, no MAVLink) and
``occupy run --headless --speedup max`` (the ground station and the bundled fleet as two
processes, lockstepped over loopback UDP). Prints each one's time factor (mission seconds per
wall second; medians) and the ratio, the goal being >= 0.5, with the machine's load average,
the CPU each way per mission second (a loaded machine disturbs it least), and checks the two
agree on the outcome (a benchmark of a broken run means nothing).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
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


def in_process(mission_path: Path) -> tuple[float, str, float | None, float]:
    """Time factor, outcome, kill time and CPU seconds per mission second."""
    mission = load_mission(mission_path)
    start, cpu = time.perf_counter(), time.process_time()
    result = run_engagement(mission)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu
    return result.end_s / wall, result.outcome.value, result.kill_t_s, cpu / result.end_s


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def over_mavlink(mission_path: Path, folder: Path
                 ) -> tuple[float, str, float | None, float, float]:
    """Time factor (the run's own), outcome, kill time, time factor with start-up and exit,
    and CPU seconds per mission second of both processes (the ground station and its fleet,
    start-up included: the fleet is the ground station's child, waited for)."""
    args = [sys.executable, "-m", "gcs_occupy", "run", str(mission_path), "--headless",
            "--speedup", "max", "--out", str(folder)]
    start, cpu = time.perf_counter(), _children_cpu_s()
    subprocess.run(args, capture_output=True, text=True, timeout=600, cwd=str(REPO))
    wall, cpu = time.perf_counter() - start, _children_cpu_s() - cpu
    report = json.loads((folder / "report.json").read_text())
    # the run's own figure excludes start-up and shutdown; the process wall time includes them
    mission_s = report["mission_time_s"]
    return report["time_factor"], report["outcome"], report["kill_t_s"], mission_s / wall, \
        cpu / mission_s


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mission", type=Path, default=REPO / "missions" / "paper_6_3.toml")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    load0 = os.getloadavg()[0]
    inproc: list[float] = []
    mav: list[float] = []
    mav_whole: list[float] = []
    cpu_in: list[float] = []
    cpu_mav: list[float] = []
    verdicts = set()
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            tf, outcome, kill, cpu = in_process(args.mission)
            inproc.append(tf)
            cpu_in.append(cpu)
            verdicts.add(("in-process", outcome, None if kill is None else round(kill, 1)))
            tf, outcome, kill, whole, cpu = over_mavlink(args.mission, Path(tmp) / f"run{k}")
            mav.append(tf)
            mav_whole.append(whole)
            cpu_mav.append(cpu)
            verdicts.add(("over MAVLink", outcome, None if kill is None else round(kill, 1)))
    load1 = os.getloadavg()[0]
    a, b, c = (statistics.median(x) for x in (inproc, mav, mav_whole))
    ca, cb = statistics.median(cpu_in), statistics.median(cpu_mav)
    print(f"mission {args.mission.name}, {args.repeat} runs each, load average "
          f"{load0:.2f} -> {load1:.2f}, {os.cpu_count()} cores")
    print(f"  in-process runner (anchor):     time factor x{a:7.1f}  "
          f"(runs: {', '.join(f'{x:.1f}' for x in inproc)})")
    print(f"  occupy run, lockstep, max:      time factor x{b:7.1f}  "
          f"(runs: {', '.join(f'{x:.1f}' for x in mav)}); x{c:.1f} with start-up and exit")
    print(f"  ratio over MAVLink / in-process: {b / a:.2f} (goal >= 0.5); "
          f"{c / a:.2f} with start-up and exit")
    # CPU is what a loaded machine disturbs least: the work each way, per mission second
    print(f"  CPU per mission second: in-process {1e3 * ca:.1f} ms, over MAVLink "
          f"{1e3 * cb:.1f} ms (both processes, start-up included); ratio {ca / cb:.2f}")
    for v in sorted(verdicts, key=str):
        print(f"  {v[0]}: {v[1]}, kill at {v[2]} s")
    outcomes = {v[1] for v in verdicts}
    if len(outcomes) != 1:
        print("  the two runners disagree: the figures above are not comparable")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
