"""The run folder keeps what was flown: the mission file byte for byte, and run.json."""

from __future__ import annotations

import json
import math
import platform
import sys
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path

from gcs_occupy.mission import load_mission
from gcs_occupy.record import MISSION_FILE, RUN_INFO_FILE, VERSIONED, RunRecorder

REPO = Path(__file__).resolve().parents[1]
MISSION_PATH = REPO / "missions" / "paper_6_3.toml"


def test_keep_inputs_copies_the_mission_bytes_and_describes_the_run(tmp_path: Path) -> None:
    # Comments, trailing spaces, CRLF and non-ASCII must survive: a copy, not a re-dump.
    source = tmp_path / "elsewhere" / "odd.toml"
    source.parent.mkdir()
    source.write_bytes(MISSION_PATH.read_bytes() + b"# r\xc3\xa9sum\xc3\xa9  \r\n")
    assert load_mission(source).name == "paper_6_3"  # still a mission
    recorder = RunRecorder(tmp_path / "run")
    before = datetime.now(UTC)
    recorder.keep_inputs(source, seed=7, lockstep=True, speedup=math.inf,
                         command=["occupy", "run", str(source), "--speedup", "max"])
    after = datetime.now(UTC)
    recorder.finish({"outcome": "interrupted"}, "interrupted")

    assert (tmp_path / "run" / MISSION_FILE).read_bytes() == source.read_bytes()
    info = json.loads((tmp_path / "run" / RUN_INFO_FILE).read_text())
    assert info["command"] == ["occupy", "run", str(source), "--speedup", "max"]
    assert info["mission_file"] == str(source)
    assert (info["seed"], info["lockstep"], info["speedup"]) == (7, True, "max")
    assert set(info["versions"]) == {*VERSIONED, "python"}
    assert info["versions"]["gcs-occupy"] == metadata.version("gcs-occupy")
    assert info["versions"]["pymavlink"] == metadata.version("pymavlink")
    assert info["versions"]["python"] == platform.python_version()
    started = datetime.fromisoformat(info["started_utc"])
    assert started.utcoffset() is not None and started.utcoffset().total_seconds() == 0
    assert before.replace(microsecond=before.microsecond // 1000 * 1000) <= started <= after


def test_keep_inputs_defaults_to_this_process_and_a_finite_speedup(tmp_path: Path) -> None:
    recorder = RunRecorder(tmp_path)
    recorder.keep_inputs(MISSION_PATH, seed=None, lockstep=False, speedup=2.5)
    recorder.finish({}, "")
    info = json.loads((tmp_path / RUN_INFO_FILE).read_text())
    assert info["command"] == sys.argv
    assert (info["seed"], info["lockstep"], info["speedup"]) == (None, False, 2.5)
    assert Path(info["cwd"]) == Path.cwd()
