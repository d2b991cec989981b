"""Helpers for end-to-end tests that run ``occupy run`` as a subprocess and read its folder.

- :func:`occupy_process`: ``python -m gcs_occupy run ...`` in its own session; leaving the
  block (normally, by a failed assertion, by a timeout) stops its whole process group, so a
  run cannot leave its fleet (or mavsdk_server) behind.
- :func:`occupy_run`: the same, run to its end with a timeout; returns a :class:`Run` with
  the exit code, output and the parsed run folder.
- :func:`mission_variant`: the paper's mission file with text swapped and ``[[fault]]`` tables
  appended (:func:`mission_with_faults`: faults only).
- :func:`tlog_messages`: the messages of a ``.tlog`` read back with pymavlink.
"""

from __future__ import annotations

import contextlib
import json
import math
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from sim_link.testing import kill_group

__all__ = ["PAPER_MISSION", "Run", "kill_group", "load_run", "mission_variant",
           "mission_with_faults", "occupy_process", "occupy_run", "read_jsonl", "tlog_messages"]

REPO = Path(__file__).resolve().parent.parent
PAPER_MISSION = REPO / "missions" / "paper_6_3.toml"


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        if line.strip():
            out.append(json.loads(line))
    return out


@dataclass
class Run:
    """One finished (or killed) ``occupy run`` and what it left in its folder."""

    args: list[str]
    folder: Path
    returncode: int | None  # None: killed at the timeout
    stdout: str
    stderr: str
    wall_s: float
    report: dict[str, Any] | None = None
    cycles: list[dict[str, Any]] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)

    @property
    def timed_out(self) -> bool:
        return self.returncode is None

    def describe(self) -> str:
        """What to print when an assertion about this run fails."""
        report = json.dumps(self.report, indent=1) if self.report is not None else "(none)"
        shown = [e for e in self.events if e.get("event") not in ("vehicle_discovered",)]
        events = "\n".join(json.dumps(e) for e in shown[-25:])
        return (f"\ncommand: {' '.join(self.args)}\nexit code: {self.returncode} "
                f"(wall {self.wall_s:.1f} s)\nstderr (tail):\n{self.stderr[-2500:]}\n"
                f"report.json: {report}\nlast events:\n{events}\n")


def occupy_args(mission: str | Path, out: Path, *extra: str, speedup: float | str = 10.0,
                headless: bool = True) -> list[str]:
    """The command line; ``speedup`` inf (or ``"max"``) is ``--speedup max``."""
    speed = speedup if isinstance(speedup, str) else (
        "max" if math.isinf(speedup) else f"{speedup:g}")
    return [sys.executable, "-m", "gcs_occupy", "run", str(mission), "--speedup", speed,
            "--out", str(out), *(["--headless"] if headless else []), *extra]


@contextlib.contextmanager
def occupy_process(mission: str | Path, out: Path, *extra: str, speedup: float | str = 10.0,
                   headless: bool = True) -> Iterator[subprocess.Popen[str]]:
    """``occupy run`` started in its own session (stdout and stderr piped); its whole
    process group is stopped when the block ends, however it ends."""
    proc = subprocess.Popen(occupy_args(mission, out, *extra, speedup=speedup,
                                        headless=headless),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=str(REPO), start_new_session=True)
    try:
        yield proc
    finally:
        kill_group(proc)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def occupy_run(mission: str | Path, out: Path, *extra: str, speedup: float | str = 10.0,
               timeout_s: float = 90.0, headless: bool = True) -> Run:
    """Run ``occupy run MISSION --speedup K [--headless] --out OUT EXTRA...`` to its end.

    No waiting for a quiet machine: a lockstepped run does not depend on the load, and a
    free one at a low speed-up keeps up on a loaded machine.
    On ``timeout_s`` the run's process group is stopped and ``returncode`` is None.
    """
    start = time.monotonic()
    with occupy_process(mission, out, *extra, speedup=speedup, headless=headless) as proc:
        args = list(map(str, proc.args))  # type: ignore[arg-type]  # the list given above
        try:
            stdout, stderr = proc.communicate(timeout=timeout_s)
            rc: int | None = proc.returncode
        except subprocess.TimeoutExpired:
            kill_group(proc)
            stdout, stderr = proc.communicate()
            rc = None
    return load_run(Run(args, out, rc, stdout, stderr, time.monotonic() - start))


def load_run(run: Run) -> Run:
    report_path = run.folder / "report.json"
    if report_path.exists():
        run.report = json.loads(report_path.read_text())
    run.cycles = read_jsonl(run.folder / "cycles.jsonl")
    run.events = read_jsonl(run.folder / "events.jsonl")
    return run


def mission_variant(path: Path, replace: Sequence[tuple[str, str]] = (),
                    faults: Sequence[dict[str, Any]] = (), base: Path = PAPER_MISSION) -> Path:
    """Write ``base`` to ``path`` with each ``(old, new)`` of ``replace`` swapped (``old``
    must occur exactly once, so an edit of the base mission cannot pass unnoticed) and
    ``[[fault]]`` tables appended; returns ``path``."""
    text = base.read_text()
    for old, new in replace:
        assert text.count(old) == 1, f"{base.name}: {old!r} occurs {text.count(old)} times"
        text = text.replace(old, new)
    lines = [text.rstrip(), ""]
    for fault in faults:
        lines.append("[[fault]]")
        for key, value in fault.items():
            lines.append(f"{key} = {json.dumps(value)}")
        lines.append("")
    path.write_text("\n".join(lines))
    return path


def mission_with_faults(path: Path, faults: Sequence[dict[str, Any]],
                        base: Path = PAPER_MISSION) -> Path:
    """Write ``base`` with ``[[fault]]`` tables appended to ``path``; returns ``path``."""
    return mission_variant(path, faults=faults, base=base)


def tlog_messages(path: Path, types: Sequence[str] | None = None) -> list[Any]:
    conn = mavutil.mavlink_connection(str(path))
    out: list[Any] = []
    try:
        while True:
            msg = conn.recv_match(type=list(types) if types else None)
            if msg is None:
                return out
            out.append(msg)
    finally:
        conn.close()


# -- the free-running runs ---------------------------------------------------------------------
FREE_SPEEDUP = 2.0
FREE_TIMEOUT_S = 150.0  # about 100 mission s at 2x, start-up and shutdown
FREE_RUNS = {
    "mavsdk": ["--backend", "mavsdk"],  # PX4 flavour; MAVSDK always flies free
    "ardupilot": ["--no-lockstep", "--flavour", "ardupilot"],
}


def near_mission(folder: Path) -> Path:
    """The paper's mission with the target starting at (30, 30) km: a shorter engagement."""
    return mission_variant(folder / "paper_near.toml",
                           [("position_km = [50, 50]", "position_km = [30, 30]")])


def start_free_runs(folder: Path, pool: Any) -> dict[str, Any]:
    """The free-running runs (``FREE_RUNS``, 2x, the near geometry), started on ``pool``
    (a ThreadPoolExecutor): futures of their :class:`Run`. At 2x each mostly waits, so they
    fly beside whatever else runs (the session starts them first: conftest)."""
    near = near_mission(folder)
    return {name: pool.submit(occupy_run, near, folder / name, *args, "--duration", "300",
                              speedup=FREE_SPEEDUP, timeout_s=FREE_TIMEOUT_S)
            for name, args in FREE_RUNS.items()}

