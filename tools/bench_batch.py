"""Benchmark: ``occupy batch`` (gcs_occupy.batch) in-process, on 2 local workers, on Dask.

Prints, for the same scenarios (the results must be identical, and are checked):

* the time per engagement (in-process, one core), per method;
* parallel efficiency on 2 workers against 1: ``wall_1 / (2 * wall_2)``, for the process
  pool (``--workers 2``) and a 2-process Dask ``LocalCluster`` (``--dask``; the cluster's
  start-up is not counted, as an existing cluster's would not be);
* the overhead share of each: ``1 - engagement time / (workers * wall)`` (scheduling,
  pickling, start-up and the idle tail), and the scheduler's own cost per chunk (a round trip
  of an empty chunk) as a share of a chunk's work.

On a shared machine the wall-time efficiency is only as good as the cores are free: the
load average and each run's CPU share (CPU time over wall time of its engagements) are
printed beside it, and an estimate of the efficiency on free cores (the CPU the engagements
cost in-process over their CPU on the workers, times the workers' busy share). Run it on a
tree nobody edits: workers started later (Dask's) import the files as they are then.

    .venv/bin/python tools/bench_batch.py [MISSION] [--runs 8] [--methods occupy,pursuit,pn,naive]
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from gcs_occupy import batch

MISSION = Path(__file__).resolve().parent.parent / "missions" / "paper_6_3.toml"


def cpu_share(result: batch.BatchResult) -> str:
    """CPU time over wall time of the engagements on their workers: 1 when the cores were
    ours, lower when other processes shared them (then the efficiency says little)."""
    t = result.timing
    return f"CPU share {t['engagement_cpu_s_total'] / t['engagement_s_total']:.2f}"


def free_estimate(result: batch.BatchResult, reference: batch.BatchResult) -> str:
    """The efficiency the cores would have given had they been ours alone: the CPU the
    engagements cost in-process over what they cost on the workers, times the workers' busy
    share (on a loaded machine the wall-time ratio only says how loaded it was)."""
    t, r = result.timing, reference.timing
    cpu_ratio = r["engagement_cpu_s_total"] / t["engagement_cpu_s_total"]
    return f"if the cores were free about {cpu_ratio * (1.0 - t['overhead_share']):.2f}"


def same(result: batch.BatchResult, reference: batch.BatchResult, where: str) -> None:
    if result.timing["chunks_flown_by_other_code"]:
        raise SystemExit(f"{where}: workers ran other code (the tree changed during the run)")
    if not batch.rows_equal(result.rows, reference.rows):
        raise SystemExit(f"{where}: the results differ from the in-process ones")


def round_trip_s(submit: Any, n: int = 40) -> float:
    """Mean wall time of ``n`` empty chunks submitted and collected one at a time."""
    t0 = time.perf_counter()
    for _ in range(n):
        submit()
    return (time.perf_counter() - t0) / n


def main(argv: list[str] | None = None) -> int:
    doc = __doc__ or ""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("mission", nargs="?", default=str(MISSION))
    parser.add_argument("--runs", type=int, default=8)
    parser.add_argument("--methods", default=",".join(batch.METHODS))
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-dask", action="store_true", help="skip the Dask LocalCluster")
    args = parser.parse_args(argv)
    spec, _ = batch.load_batch_spec(args.mission, seed=args.seed, methods=args.methods)
    print(f"{args.mission}: {args.runs} scenarios x {len(spec.methods)} methods, seed "
          f"{spec.seed}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")

    one = batch.run_batch(spec, args.runs)
    w1 = one.timing["wall_s"]
    print(f"\nin-process: {w1:.1f} s wall, {one.timing['engagement_s_mean']:.3f} s per "
          f"engagement (overhead {one.timing['overhead_share']:.2%}, {cpu_share(one)})")
    per: dict[str, list[float]] = {}
    for r in one.rows:
        per.setdefault(r["method"], []).append(float(r["end_s"]))
    print("  mission seconds flown per engagement: " + ", ".join(
        f"{m} {sum(v) / len(v):.0f}" for m, v in per.items()))
    chunk_work_s = one.timing["engagement_s_mean"] * batch.chunk_size(
        args.runs * len(spec.methods), 2)

    pool = batch.run_batch(spec, args.runs, workers=2)
    same(pool, one, "process pool")
    w2 = pool.timing["wall_s"]
    with ProcessPoolExecutor(2) as ex:
        ex.submit(batch.run_chunk, spec, []).result()  # started
        rt = round_trip_s(lambda: ex.submit(batch.run_chunk, spec, []).result())
    print(f"\nprocess pool, 2 workers: {w2:.1f} s wall; parallel efficiency "
          f"{w1 / (2 * w2):.2f}; overhead {pool.timing['overhead_share']:.2%} "
          f"(chunks of {pool.timing['chunk_engagements']}); scheduler round trip "
          f"{rt * 1e3:.1f} ms per chunk = {rt / chunk_work_s:.3%} of a chunk's work; "
          f"{cpu_share(pool)}, {free_estimate(pool, one)}")

    if not args.no_dask:
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            on_dask = batch.run_batch(spec, args.runs, dask=cluster.scheduler_address)
            with Client(cluster.scheduler_address) as client:
                client.submit(batch.run_chunk, spec, [], pure=False).result()
                rt = round_trip_s(lambda: client.submit(batch.run_chunk, spec, [],
                                                        pure=False).result())
        same(on_dask, one, "dask")
        wd = on_dask.timing["wall_s"]
        print(f"\ndask LocalCluster, 2 worker processes: {wd:.1f} s wall; parallel efficiency "
              f"{w1 / (2 * wd):.2f}; overhead {on_dask.timing['overhead_share']:.2%}; "
              f"scheduler round trip {rt * 1e3:.1f} ms per chunk = {rt / chunk_work_s:.3%} "
              f"of a chunk's work; {cpu_share(on_dask)}, {free_estimate(on_dask, one)}")
    print(f"\nresults identical in-process, on the pool{'' if args.no_dask else ' and on Dask'}"
          f"; load average now {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
