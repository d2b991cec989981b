"""Every process a test starts is gone when the test ends, also when the test fails.

The helpers start each child in its own session and stop the whole process group in their
finaliser; these tests fail inside the helpers' blocks and then look in ``/proc`` for every
process of that group (a zombie, exited and waiting to be reaped by whoever inherited it,
counts as gone).
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from runs import occupy_process

from gcs_occupy.record import MISSION_FILE, RUN_INFO_FILE
from sim_link.testing import (
    PAPER_MISSION,
    busy_load,
    fleet_process,
    free_udp_ports,
    group_pids,
)


class BodyFailed(Exception):
    """What the test body raises: a failing assertion, as far as the helpers can tell."""


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] not in "ZX"


def _until(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.02)


def test_a_failing_test_leaves_no_fleet_process() -> None:
    ports = free_udp_ports(3)
    with pytest.raises(BodyFailed), fleet_process(
            PAPER_MISSION, "--ports", ",".join(map(str, ports)), "--speedup", "1") as fleet:
        pgid = fleet.proc.pid
        assert os.getpgid(pgid) == pgid != os.getpgrp()  # its own group, not ours
        assert group_pids(pgid) == [pgid]
        raise BodyFailed
    assert fleet.proc.returncode is not None
    assert group_pids(pgid) == []
    assert not _alive(pgid)


def test_a_failing_run_leaves_neither_occupy_nor_its_fleet(tmp_path: Path) -> None:
    """``occupy run`` starts the bundled fleet as its own child: both are in the group."""
    folder = tmp_path / "run"
    with pytest.raises(BodyFailed), occupy_process(
            PAPER_MISSION, folder, "--duration", "600", speedup=1) as proc:
        pgid = proc.pid
        _until(lambda: len(group_pids(pgid)) >= 2, 30.0, "occupy run to start its fleet")
        members = group_pids(pgid)
        # The folder keeps what is being flown from the start (before the fleet is up).
        assert (folder / MISSION_FILE).read_bytes() == PAPER_MISSION.read_bytes()
        assert json.loads((folder / RUN_INFO_FILE).read_text())["speedup"] == 1
        raise BodyFailed
    assert proc.returncode is not None
    assert group_pids(pgid) == []
    assert members and not any(_alive(pid) for pid in members), members


def test_busy_load_runs_one_process_per_core_and_stops_them() -> None:
    with pytest.raises(BodyFailed), busy_load() as children:
        assert len(children) == len(os.sched_getaffinity(0))
        groups = [c.pid for c in children]
        _until(lambda: all(group_pids(g) == [g] for g in groups), 5.0, "the load to start")
        raise BodyFailed
    assert all(c.returncode is not None for c in children)
    assert not any(group_pids(g) for g in groups)
