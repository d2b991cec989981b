"""The ground station's receive path fuzzed while it flies (issue 8): ``tools/fuzz_gcs.py``
with 10^5 seeded frames (random bytes, truncated, valid with random fields, mutated with
their CRC recomputed, signed with bad signatures) into lockstepped ``occupy run``s, half with
signing off and half with it on.

No crash, no hang, and more: in lockstep a run is a pure function of mission and seed, so
a fuzzed run must decide exactly what the unfuzzed paper run decides (the same kill time
and releases); the frames must have reached the parser (the messages it logged exceed the
unfuzzed run's by thousands). The worst loop stall is printed, not asserted (wall time).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from runs import Run

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))
from fuzz_gcs import KINDS, grant_walls

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parent.parent
FRAMES = 100_000


def _releases(report: dict[str, Any]) -> list[tuple[Any, ...]]:
    return [(r["sysid"], r["t_s"], r["hit"]) for r in report["releases"]]


def test_seeded_fuzz_changes_nothing_the_mission_decides(paper_lockstep_run: Run,
                                                          tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, str(REPO / "tools" / "fuzz_gcs.py"), "--frames", str(FRAMES),
         "--seed", "7", "--json", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300, cwd=str(REPO))
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    print(f"\nfuzz: {result['frames']} frames at {result['frames_per_s']} frames/s, worst "
          f"loop stall {result['worst_stall_s']} s (before fuzzing "
          f"{result['worst_stall_before_fuzzing_s']} s)")
    assert result["frames"] == FRAMES and result["crashed"] == []
    assert set(result["kinds"]) == set(KINDS)
    assert all(n > FRAMES // 10 for n in result["kinds"].values()), result["kinds"]

    ref = paper_lockstep_run.report
    assert ref is not None and ref["outcome"] == "target_destroyed"
    _, unfuzzed_parsed = grant_walls(paper_lockstep_run.folder / "flight.tlog")
    runs = result["runs"]
    assert {r["signing"] for r in runs} == {False, True}
    for r in runs:
        report = json.loads((Path(r["folder"]) / "report.json").read_text())
        assert r["finished_by_itself"] and r["exit_code"] == 0, r
        assert report["outcome"] == "target_destroyed"
        assert report["kill_t_s"] == ref["kill_t_s"]
        assert _releases(report) == _releases(ref)
        assert report["losses"] == ref["losses"] == []
        trust = report["trust"]
        assert trust["handler_errors"] == 0  # no handler raised on any frame
        if r["signing"]:  # refused before any handler: unsigned, and signed by no key
            assert trust["signing_unsigned_rejected"] > 0.3 * r["sent"], trust
            assert trust["signing_bad_signature_rejected"] > 0.05 * r["sent"], trust
        else:
            assert trust["bad_frames"] > 0 and trust["sysid_conflict_msgs"] > 0, trust
    unsigned = [r for r in runs if not r["signing"]]
    extra = sum(r["parsed_messages"] for r in unsigned) - len(unsigned) * unfuzzed_parsed
    assert extra > 0.3 * sum(r["sent"] for r in unsigned), (extra, unfuzzed_parsed)
