"""A run folder: the .tlog, cycles.jsonl, events.jsonl, report.json and a summary, and what
was flown (mission.toml, run.json), so the folder explains itself without the checkout.

The ``.tlog`` is the format MAVProxy, pymavlink's ``mavlogdump.py`` and QGroundControl read:
each packet preceded by its receive time, microseconds since the Unix epoch, as a
big-endian uint64. Lines are flushed as they are written, so a run stopped by a signal
still leaves a readable folder.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import struct
import sys
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import IO, Any

MISSION_FILE = "mission.toml"
"""The run folder's byte copy of the mission file flown."""
RUN_INFO_FILE = "run.json"
"""How the run was started: command line, seed, lockstep, speed-up, versions, start time."""
VERSIONED = ("gcs-occupy", "pymavlink", "mavsdk", "numpy", "aiomqtt")
"""Distributions whose versions run.json records (and Python's)."""


def default_run_dir(mission_name: str, base: Path | None = None) -> Path:
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    return (base or Path.cwd() / "runs") / f"{mission_name}-{stamp}"


def _clean(value: Any) -> Any:
    """JSON cannot carry NaN or inf: they become null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


# The encoders json.dumps would build on every call with these options, built once.
_STRICT = json.JSONEncoder(separators=(",", ":"), allow_nan=False, default=str)
_LENIENT = json.JSONEncoder(separators=(",", ":"), default=str)


def _dumps(record: dict[str, Any]) -> str:
    """One JSON line; walks the record to replace NaN/inf only when it holds any."""
    try:
        return _STRICT.encode(record)
    except ValueError:
        return _LENIENT.encode(_clean(record))


def package_versions() -> dict[str, str | None]:
    """The installed version of each of :data:`VERSIONED` (None: not installed), and Python's."""
    versions: dict[str, str | None] = {}
    for name in VERSIONED:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    versions["python"] = platform.python_version()
    return versions


class RunRecorder:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        folder.mkdir(parents=True, exist_ok=True)
        self._tlog: IO[bytes] = open(folder / "flight.tlog", "wb")  # noqa: SIM115
        self._cycles: IO[str] = open(folder / "cycles.jsonl", "w")  # noqa: SIM115
        self._events: IO[str] = open(folder / "events.jsonl", "w")  # noqa: SIM115
        self._tlog_packets = 0
        self.closed = False

    def keep_inputs(self, mission_file: Path, *, seed: int | None, lockstep: bool | None,
                    speedup: float, command: Sequence[str] | None = None) -> None:
        """Write ``mission.toml`` (the flown file, byte for byte) and ``run.json``.

        ``seed``: the bundled fleet's (None when flying something else); ``speedup``: inf is
        recorded as ``"max"``; ``command``: the command line (default this process's).
        """
        shutil.copyfile(mission_file, self.folder / MISSION_FILE)
        info = {
            "command": list(sys.argv if command is None else command),
            "cwd": os.getcwd(),  # relative paths in the command are relative to this
            "mission_file": str(mission_file),
            "seed": seed,
            "lockstep": lockstep,
            "speedup": "max" if math.isinf(speedup) else speedup,
            "versions": package_versions(),
            "started_utc": datetime.now(UTC).isoformat(timespec="milliseconds"),
        }
        (self.folder / RUN_INFO_FILE).write_text(json.dumps(info, indent=2) + "\n")

    def tlog(self, packet: bytes) -> None:
        if self.closed:
            return
        self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + packet)
        self._tlog_packets += 1
        if self._tlog_packets % 200 == 0:
            self._tlog.flush()

    def cycle(self, record: dict[str, Any]) -> None:
        if not self.closed:
            self._cycles.write(_dumps(record) + "\n")

    def event(self, record: dict[str, Any]) -> None:
        if not self.closed:
            self._events.write(_dumps(record) + "\n")
            self._events.flush()

    def flush(self) -> None:
        for stream in (self._tlog, self._cycles, self._events):
            stream.flush()

    def finish(self, report: dict[str, Any], summary: str) -> None:
        """Write report.json and summary.txt, then close everything; safe to call twice."""
        if self.closed:
            return
        (self.folder / "report.json").write_text(json.dumps(_clean(report), indent=2) + "\n")
        (self.folder / "summary.txt").write_text(summary.rstrip() + "\n")
        for stream in (self._tlog, self._cycles, self._events):
            stream.close()
        self.closed = True
