"""One ground station flying a full MAVLink system-id space (254 UAVs) lockstepped (figures).

Issue #9 item 4: ``occupy run MISSION --headless --speedup max`` (the ground station and the
bundled fleet as two processes, lockstepped over loopback UDP, on this machine's cores) on a
mission with 254 UAVs this benchmark writes (the paper's mission, the UAVs in a formation
1.5 km apart: ``bench_loop.fleet_mission_doc``), for ``--duration`` mission seconds. Printed:
the achieved time factor (mission seconds per wall second of the run itself, the run's own
``time_factor``; goal >= 1x on 2 cores), the load average before and after, each process's
CPU over the run (``/proc``, sampled: % of one core), so the side that bounds the pair is
named. ``--profile``: the ground station under cProfile (``python -m cProfile``), its top
entries printed.

    .venv/bin/python tools/bench_full_fleet.py [--vehicles 254] [--duration 60] [--profile]
"""

from __future__ import annotations

import argparse
import io
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tools"))

from bench_loop import _proc_cpu_s, fleet_mission_doc  # noqa: E402

from gcs_occupy.batch import toml_text  # noqa: E402


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def fly(mission: Path, duration_s: float, folder: Path, profile: Path | None,
        timeout_s: float) -> tuple[dict[str, object], dict[str, float], float]:
    """The run's report, each process's CPU seconds (last sample) and the process wall s."""
    prefix = [sys.executable] + (["-m", "cProfile", "-o", str(profile)] if profile else [])
    args = [*prefix, "-m", "gcs_occupy", "run", str(mission), "--headless", "--speedup", "max",
            "--duration", repr(duration_s), "--out", str(folder)]
    cpu: dict[str, float] = {}
    start = time.perf_counter()
    with open(folder.parent / "run.log", "wb") as log:
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO),
                                start_new_session=True)
        fleet_pid: int | None = None
        while proc.poll() is None:
            if time.perf_counter() - start > timeout_s:
                proc.kill()
                raise RuntimeError(f"the run took more than {timeout_s:g} s")
            if fleet_pid is None:
                fleet_pid = next((c for c in _children(proc.pid)
                                  if "sim_link" in _cmdline(c)), None)
            for name, pid in (("ground station", proc.pid), ("fleet", fleet_pid)):
                got = None if pid is None else _proc_cpu_s(pid)
                if got is not None:
                    cpu[name] = got
            time.sleep(0.25)
    wall = time.perf_counter() - start
    report_path = folder / "report.json"
    if not report_path.exists():
        tail = (folder.parent / "run.log").read_text(errors="replace")[-2000:]
        raise RuntimeError(f"no report (exit {proc.returncode}):\n{tail}")
    return json.loads(report_path.read_text()), cpu, wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--vehicles", type=int, default=254)
    ap.add_argument("--duration", type=float, default=60.0, help="mission seconds (60)")
    ap.add_argument("--profile", action="store_true", help="the ground station under cProfile")
    ap.add_argument("--timeout", type=float, default=900.0, help="wall seconds at most")
    args = ap.parse_args()
    if not 1 <= args.vehicles <= 254:
        ap.error("--vehicles must be 1..254")
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="bench_full_fleet_") as tmp:
        mission = Path(tmp) / f"bench_{args.vehicles}.toml"
        mission.write_text(toml_text(fleet_mission_doc(args.vehicles)))
        profile = Path(tmp) / "gcs.prof" if args.profile else None
        report, cpu, wall = fly(mission, args.duration, Path(tmp) / "run", profile,
                                args.timeout)
        stats = ""
        if profile is not None and profile.exists():
            out = io.StringIO()
            pstats.Stats(str(profile), stream=out).sort_stats("tottime").print_stats(30)
            stats = out.getvalue()
    load1 = os.getloadavg()
    run_wall = float(report["wall_time_s"])  # type: ignore[arg-type]
    print(f"bench_full_fleet: {os.cpu_count()} cores; {args.vehicles} UAVs lockstepped, "
          f"occupy run --speedup max{' (GCS under cProfile)' if profile else ''}")
    print(f"  load average before {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}, after "
          f"{load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    print(f"  outcome {report['outcome']}; mission {report['mission_time_s']} s in "
          f"{run_wall:.1f} s wall (the run's own; the process {wall:.1f} s with start-up)")
    print(f"  time factor x{report['time_factor']} (goal >= 1x on 2 cores); the process's "
          f"mission s per wall s x{float(report['mission_time_s']) / wall:.2f}")  # type: ignore[arg-type]
    for name, seconds in cpu.items():
        print(f"  {name}: {seconds:.1f} CPU s = {100.0 * seconds / wall:.0f} % of a core over "
              f"the process's {wall:.1f} s")
    if stats:
        print("\ncProfile of the ground station (whole process):")
        print(stats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
