"""A CPU load generator: one busy-loop process per core (or ``--procs N``), for a bounded time.

    .venv/bin/python tools/load.py [--procs N] [--seconds S]

For checking that a result does not depend on how loaded the machine is (the lockstep
determinism test runs the same load in-process: ``sim_link.testing.busy_load``). The load
stops after ``--seconds`` (default 600), on Ctrl-C or SIGTERM, and when this process exits;
each child also stops by itself if this process is killed outright (SIGKILL).
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Sequence
from types import FrameType

from sim_link.testing import busy_load, cores

MAX_SECONDS = 3600.0


def _stop(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(128 + signum)  # unwinds through busy_load, which kills the children


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--procs", type=int, default=cores(),
                        help="busy-loop processes (default: one per core, here %(default)s)")
    parser.add_argument("--seconds", type=float, default=600.0,
                        help=f"how long, at most {MAX_SECONDS:g} (default %(default)g)")
    args = parser.parse_args(argv)
    if args.procs < 1:
        parser.error(f"--procs must be >= 1, got {args.procs}")
    if not 0 < args.seconds <= MAX_SECONDS:
        parser.error(f"--seconds must be in (0, {MAX_SECONDS:g}], got {args.seconds:g}")
    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    deadline = time.monotonic() + args.seconds
    with busy_load(args.procs, args.seconds) as children:
        pids = " ".join(str(c.pid) for c in children)
        print(f"load: {len(children)} busy-loop process(es) for at most {args.seconds:g} s: "
              f"{pids}", file=sys.stderr, flush=True)
        while time.monotonic() < deadline and any(c.poll() is None for c in children):
            time.sleep(0.2)
    print("load: stopped", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
