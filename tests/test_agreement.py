"""One world: the in-process runner and ``occupy run`` (lockstepped over MAVLink against the
bundled fleet) fly the same scene with the same rules, so they agree.

Four geometries: the paper's, the target starting elsewhere on another heading, a weaving
target and a pursuing one. Same outcome, the same losses, and kill (or loss) times within
2 s; the in-process runner sees the world exactly, ``occupy run`` through telemetry and
ADS-B, which is all that separates them.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from runs import Run, mission_variant, occupy_run

from gcs_occupy.engagement import run_engagement
from gcs_occupy.mission import load_mission

pytestmark = pytest.mark.slow

AGREE_S = 2.0
STRAIGHT = 'motion = "straight"'
GEOMETRIES = {
    "paper": [],
    "offset": [("position_km = [50, 50]", "position_km = [55, 40]"),
               ("heading_deg = 225", "heading_deg = 215")],
    "weave": [(STRAIGHT, 'motion = "weave"\nturn_rate_deg_s = 3\nweave_period_s = 40')],
    "pursue": [(STRAIGHT, 'motion = "pursue"')],
}


def geometry(folder: Path, name: str) -> Path:
    return mission_variant(folder / f"agree_{name}.toml", GEOMETRIES[name])


@pytest.fixture(scope="module")
def mavlink_runs(tmp_path_factory: pytest.TempPathFactory,
                 paper_lockstep_run: Run) -> dict[str, Run]:
    """``occupy run`` lockstepped on every geometry; the paper's is the session's shared run.
    The others fly side by side: each is a pure function of its mission and seed, and two at
    a time use the machine better than one (the ground station and the fleet take turns)."""
    base = tmp_path_factory.mktemp("agree")
    names = [n for n in GEOMETRIES if n != "paper"]
    with ThreadPoolExecutor(len(names)) as pool:
        futures = {n: pool.submit(occupy_run, geometry(base, n), base / n, "--duration",
                                  "300", speedup="max", timeout_s=300.0) for n in names}
        runs = {n: f.result() for n, f in futures.items()}
    return {"paper": paper_lockstep_run, **runs}


@pytest.mark.parametrize("name", list(GEOMETRIES))
def test_in_process_and_over_mavlink_agree(tmp_path: Path, name: str,
                                           mavlink_runs: dict[str, Run]) -> None:
    path = geometry(tmp_path, name)
    mission = load_mission(path)
    inproc = run_engagement(mission)
    run = mavlink_runs[name]
    report = run.report
    assert report is not None and not run.timed_out, run.describe()
    assert report["lockstep"] is True
    assert report["outcome"] == inproc.outcome, (inproc.summary(), run.describe())
    mav_losses = [(x["sysid"], x["cause"]) for x in report["losses"]]
    assert mav_losses == [(x.sysid, x.cause.value) for x in inproc.losses], run.describe()
    for x, y in zip(report["losses"], inproc.losses, strict=True):
        assert abs(x["t_s"] - y.t_s) <= AGREE_S, (x, y)
    if inproc.outcome == "target_destroyed":
        assert inproc.kill_t_s is not None and report["kill_t_s"] is not None
        assert abs(report["kill_t_s"] - inproc.kill_t_s) <= AGREE_S, (
            report["kill_t_s"], inproc.kill_t_s)
    else:
        assert report["kill_t_s"] is None
