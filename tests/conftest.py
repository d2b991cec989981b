"""Shared fixtures, and the session's guard against processes a test leaves behind.

Every process the tests start inherits ``GCS_OCCUPY_TEST_SESSION`` (unique to this pytest
run); when the session ends, any process still carrying it is listed, stopped, and the run
fails: the finalisers of the helpers (``sim_link.testing``, ``runs``, ``broker``) should have
stopped it. Keep this small: helpers live in modules beside it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from broker import Broker, running_broker
from runs import FREE_RUNS, PAPER_MISSION, Run, occupy_run, start_free_runs

SESSION_TAG = "GCS_OCCUPY_TEST_SESSION"


def pytest_configure(config: pytest.Config) -> None:
    os.environ[SESSION_TAG] = f"{os.getpid()}-{uuid.uuid4().hex[:12]}"
    # Signing timestamps persist (gcs_occupy.signing): the tests' go to a private folder,
    # never the user's state directory.
    os.environ.setdefault("OCCUPY_STATE_DIR", tempfile.mkdtemp(prefix="occupy-test-state-"))


def tagged_processes(tag: str) -> dict[int, str]:
    """Live processes (not this one) whose environment holds ``SESSION_TAG=tag``: pid ->
    command line."""
    needle = f"{SESSION_TAG}={tag}".encode()
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if needle not in (entry / "environ").read_bytes().split(b"\0"):
                continue
            stat = (entry / "stat").read_text()
            if stat[stat.rindex(")") + 2] in "ZX":
                continue
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(
                errors="replace").strip()
        except OSError:  # gone, or not ours to read
            continue
        found[int(entry.name)] = cmdline[:200]
    return found


_free: dict[str, Any] = {}  # the free-running runs' pool, folder and futures


def pytest_collection_finish(session: pytest.Session) -> None:
    """Start the free-running runs (2x, a minute of mostly waiting) as the session starts,
    if any selected test reads them: they fly beside the rest of the suite."""
    if session.config.option.collectonly:  # --collect-only lists tests, it flies nothing
        return
    if any("free_runs" in getattr(item, "fixturenames", ()) for item in session.items):
        _start_free_runs()


def _start_free_runs() -> None:
    if not _free:
        _free["folder"] = Path(tempfile.mkdtemp(prefix="occupy-free-runs-"))
        _free["pool"] = ThreadPoolExecutor(len(FREE_RUNS), thread_name_prefix="free-run")
        _free["runs"] = start_free_runs(_free["folder"], _free["pool"])


@pytest.fixture(scope="session")
def free_runs() -> dict[str, Run]:
    """The free-running runs (tests/runs.py FREE_RUNS), as they ended."""
    _start_free_runs()
    return {name: future.result() for name, future in _free["runs"].items()}


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if _free:
        _free["pool"].shutdown(wait=True)  # each run is bounded by its own timeout
        shutil.rmtree(_free["folder"], ignore_errors=True)
    tag = os.environ.get(SESSION_TAG)
    left = tagged_processes(tag) if tag else {}
    if not left:
        return
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in left:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, sig)
        time.sleep(1.0)
        if not tagged_processes(tag or ""):
            break
    lines = "\n".join(f"  {pid}: {cmd}" for pid, cmd in sorted(left.items()))
    print(f"\nconftest: {len(left)} process(es) started by the tests outlived them "
          f"(stopped now):\n{lines}", file=sys.stderr)
    session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture
def mosquitto(tmp_path: Path) -> Iterator[Broker]:
    """A private mosquitto on a free loopback port, stopped after the test."""
    with running_broker(tmp_path) as broker:
        yield broker


@pytest.fixture
def mosquitto_auth(tmp_path: Path) -> Iterator[Broker]:
    """A mosquitto that admits only user ``pilot`` with password ``s3cret``."""
    with running_broker(tmp_path, users={"pilot": "s3cret"}) as broker:
        yield broker


@pytest.fixture(scope="session")
def paper_lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    """The paper's mission, ``occupy run`` lockstepped at ``--speedup max`` against the
    bundled fleet: flown once per session and read by the end-to-end, agreement and
    determinism tests (a run is a pure function of mission and seed)."""
    out = tmp_path_factory.mktemp("paper_lockstep") / "run"
    return occupy_run(PAPER_MISSION, out, "--duration", "300", speedup="max", timeout_s=240.0)
