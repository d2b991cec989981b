"""The wheel as a new user gets it: every package, the shipped missions, and (slow) a clean
install that flies the paper mission by name from a folder outside the checkout.

No network: the wheel is built with the dev venv's setuptools (``pip wheel
--no-build-isolation --no-index``, from a copy of the tree so the checkout gets no
``build/``), and the fresh venv (``python -m venv --without-pip``) gets the wheel alone
(``pip --python VENV install --no-deps --no-index``) plus one ``.pth`` line naming the dev
venv's site-packages for the dependencies. A path added by a ``.pth`` file is not itself a
site directory, so the editable install's finder in there never runs: ``gcs_occupy`` and
``sim_link`` come from the wheel, which the test checks. CI (``.ci/run``) does the same with
the dependencies from the package registry.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import sysconfig
import time
import zipfile
from pathlib import Path

import pytest
from runs import Run, kill_group, load_run

from gcs_occupy import catalog
from gcs_occupy.cli import main as occupy_main
from gcs_occupy.mission import MissionError
from gcs_occupy.protocol import Outcome

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("gcs_occupy", "sim_link")
SHIPPED = REPO / "gcs_occupy" / catalog.SHIPPED_FOLDER
# Not sources of the wheel: copying them would only slow the build down.
NOT_SOURCES = shutil.ignore_patterns(".git", ".venv", "build", "runs", "*.egg-info",
                                     "__pycache__", ".*_cache", ".hypothesis")


def _shipped_files() -> list[Path]:
    return sorted(SHIPPED.glob("*.toml"))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The project's wheel, built offline from a copy of the working tree."""
    base = tmp_path_factory.mktemp("wheel")
    source, dist = base / "src", base / "dist"
    shutil.copytree(REPO, source, symlinks=True, ignore=NOT_SOURCES)
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps",
                        "--no-build-isolation", "--no-index", "--quiet", "-w", str(dist)],
                       capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, f"pip wheel failed:\n{r.stdout}\n{r.stderr}"
    (built,) = dist.glob("gcs_occupy-*.whl")
    return built


def _names(wheel: Path) -> set[str]:
    with zipfile.ZipFile(wheel) as z:
        return set(z.namelist())


# -- what the wheel holds -------------------------------------------------------------------
def test_the_wheel_holds_every_package_and_module_of_the_tree(wheel: Path) -> None:
    names = _names(wheel)
    packages = sorted(init.parent.relative_to(REPO).as_posix()
                      for top in PACKAGES for init in (REPO / top).rglob("__init__.py"))
    assert "gcs_occupy/link" in packages  # the one a hand-made list once left out
    missing = [p for p in packages if f"{p}/__init__.py" not in names]
    assert not missing, f"packages not in {wheel.name}: {missing}"
    modules = sorted(py.relative_to(REPO).as_posix()
                     for top in PACKAGES for py in (REPO / top).rglob("*.py")
                     if "__pycache__" not in py.parts)
    assert not [m for m in modules if m not in names]


def test_the_wheel_ships_the_missions_type_markers_and_command(wheel: Path) -> None:
    names = _names(wheel)
    shipped = _shipped_files()
    assert shipped, f"no missions in {SHIPPED}"
    for path in shipped:
        assert f"gcs_occupy/missions/{path.name}" in names
    for top in PACKAGES:
        assert f"{top}/py.typed" in names
    # only the two packages and their metadata: no tests/, tools/ or missions/ at the top
    tops = {name.split("/")[0] for name in names}
    assert tops == {*PACKAGES, wheel.name.split("-py3")[0] + ".dist-info"}, tops
    with zipfile.ZipFile(wheel) as z:
        dist_info = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
        entry_points = z.read(dist_info).decode()
        in_wheel = z.read(f"gcs_occupy/missions/{shipped[0].name}")
    assert "occupy = gcs_occupy.cli:main" in entry_points
    assert in_wheel == shipped[0].read_bytes()


def test_missions_folder_is_the_package_folder_not_a_copy() -> None:
    link = REPO / "missions"
    assert link.is_symlink(), "missions/ should be a link to gcs_occupy/missions (one copy)"
    assert link.resolve() == SHIPPED.resolve()
    assert (link / "paper_6_3.toml").read_bytes() == (SHIPPED / "paper_6_3.toml").read_bytes()


# -- missions by name ---------------------------------------------------------------------
def test_a_bare_name_is_the_shipped_mission(tmp_path: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # no paper_6_3 file here
    for given in ("paper_6_3", "paper_6_3.toml"):
        assert catalog.resolve_mission(given).resolve() == (SHIPPED / "paper_6_3.toml").resolve()


def test_an_existing_file_wins_over_a_shipped_name(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    Path("paper_6_3").write_text("# mine\n")
    assert catalog.resolve_mission("paper_6_3") == Path("paper_6_3")
    # a path with a folder is the user's path, shipped name or not: reading it says why not
    assert catalog.resolve_mission("elsewhere/paper_6_3") == Path("elsewhere/paper_6_3")


def test_an_unknown_name_is_one_line_naming_the_shipped_ones(tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch,
                                                            capsys: pytest.CaptureFixture[str]
                                                            ) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(MissionError, match="paper_6_9: no such file, nor a shipped mission"):
        catalog.resolve_mission("paper_6_9")
    for argv in (["run", "paper_6_9", "--headless"], ["assess", "paper_6_9"],
                 ["sim", "paper_6_9"]):
        assert occupy_main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, (argv, err)
        assert "paper_6_9" in err[0] and "shipped: paper_6_3" in err[0], err


def test_occupy_missions_lists_each_with_its_file_and_description(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert occupy_main(["missions"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    shipped = _shipped_files()
    assert len(lines) == len(shipped)
    for line, path in zip(lines, shipped, strict=True):
        name, file, description = line.split(maxsplit=2)
        assert name == path.stem
        assert Path(file).resolve() == path.resolve()
        # the paper mission's own [mission] description, not something made up here
        if name == "paper_6_3":
            assert description == "Three UAVs occupy a favourable position against one " \
                                  "enemy aircraft (paper 6.3)"


def test_a_description_falls_back_to_the_first_comment() -> None:
    assert catalog._describe("# Two UAVs, one bandit\n\n[mission]\nname = 'x'\n") == \
        "Two UAVs, one bandit"
    assert catalog._describe("[mission]\nname = 'x'\n") == ""


def test_assess_and_sim_take_the_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(tmp_path)
    assert occupy_main(["assess", str(SHIPPED / "paper_6_3.toml"), "--json"]) == 0
    by_path = json.loads(capsys.readouterr().out)
    assert occupy_main(["assess", "paper_6_3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == by_path
    ports = []
    for _ in range(3):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            ports.append(str(s.getsockname()[1]))
    assert occupy_main(["sim", "paper_6_3", "--ports", ",".join(ports), "--speedup", "max",
                        "--duration", "1"]) == 0
    out = capsys.readouterr().out
    assert "ready: 3 vehicles" in out and "stopped at t=" in out, out


# -- a clean install flies it ---------------------------------------------------------------
def _venv_purelib(python: Path) -> Path:
    out = subprocess.run([str(python), "-c",
                          "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                         capture_output=True, text=True, timeout=60, check=True).stdout
    return Path(out.strip())


@pytest.mark.slow
def test_an_installed_wheel_flies_the_paper_mission_by_name_outside_the_checkout(
        wheel: Path, tmp_path: Path) -> None:
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)],
                   check=True, timeout=120)
    python = venv / "bin" / "python"
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                        "--no-deps", "--no-index", "--quiet", str(wheel)],
                       capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0, r.stderr
    site = _venv_purelib(python)
    ours = sorted({sysconfig.get_paths()[k] for k in ("purelib", "platlib")})
    (site / "zz_dev_venv_dependencies.pth").write_text("".join(f"{p}\n" for p in ours))

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    assert REPO not in elsewhere.resolve().parents
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(args, capture_output=True, text=True, timeout=120, cwd=elsewhere,
                              env=env, check=False)

    where = run(str(python), "-c", "import gcs_occupy, sim_link, gcs_occupy.link; "
                "print(gcs_occupy.__file__); print(sim_link.__file__)")
    assert where.returncode == 0, where.stderr
    for line in where.stdout.split():
        assert Path(line).is_relative_to(site), f"imported from {line}, not the wheel in {site}"

    listed = run(str(venv / "bin" / "occupy"), "missions")
    assert listed.returncode == 0, listed.stderr
    (line,) = [ln for ln in listed.stdout.splitlines() if ln.startswith("paper_6_3 ")]
    shipped = Path(line.split()[1])
    assert shipped.is_relative_to(site), line

    out = tmp_path / "run"
    args = [str(venv / "bin" / "occupy"), "run", "paper_6_3", "--headless", "--speedup", "max",
            "--out", str(out)]
    start = time.monotonic()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=elsewhere, env=env, start_new_session=True)
    try:
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        kill_group(proc)
    flown = load_run(Run(args, out, proc.returncode, stdout, stderr, time.monotonic() - start))
    assert flown.returncode == 0, flown.describe()
    assert flown.report is not None and flown.report["outcome"] == Outcome.TARGET_DESTROYED, \
        flown.describe()
    # the run kept the very file shipped in the venv
    assert (out / "mission.toml").read_bytes() == shipped.read_bytes()
