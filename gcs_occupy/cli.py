"""The ``occupy`` command: one entry point, a sub-command per job."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

from .catalog import mission_lines, resolve_mission
from .mission import MissionError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _assess(args: argparse.Namespace) -> int:
    from .assess import run_assess

    return run_assess(args.mission, as_json=args.json)


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def _speedup(text: str) -> float:
    if text.lower() in ("max", "inf"):
        return math.inf
    value = _positive(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite (or 'max'), got {text}")
    return value


def _run(args: argparse.Namespace) -> int:
    import asyncio
    from pathlib import Path

    from .service import RunError, RunOptions

    options = RunOptions(
        mission_path=args.mission, connect=args.connect or [], backend=args.backend,
        speedup=args.speedup, lockstep=args.lockstep, seed=args.seed,
        fleet_idle_exit_s=args.fleet_idle_exit,
        headless=args.headless,
        out_dir=Path(args.out) if args.out else None, signing_key=args.signing_key,
        flavour=args.flavour, mqtt=args.mqtt, mqtt_ca=args.mqtt_ca, no_adsb=args.no_adsb,
        track_id=args.track_id, adsb_sources=args.adsb_source or [],
        surveillance_sources=args.surveillance_source or [],
        max_duration_s=args.duration,
    )
    if args.headless:
        from .live import run_with_log as runner
    else:
        from .live import run_with_dashboard as runner
    loop = asyncio.new_event_loop()
    stuck = False
    try:
        report = loop.run_until_complete(runner(options))
    except RunError as exc:
        print(f"occupy: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        loop.run_until_complete(loop.shutdown_asyncgens())
        try:
            # A library call blocked in a worker thread (MAVSDK waiting on a vehicle that
            # is gone) must not hang the exit: the run folder is written by now.
            loop.run_until_complete(asyncio.wait_for(loop.shutdown_default_executor(), 10.0))
        except TimeoutError:
            stuck = True
        loop.close()
    print(f"occupy: {report['outcome']}; run folder {report['run_dir']}", file=sys.stderr)
    code = EXIT_OK if report["outcome"] == "target_destroyed" else (
        130 if report["outcome"] == "interrupted" else EXIT_FAILED)
    if stuck:
        print("occupy: a worker thread did not finish; exiting without it", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _plot(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .plots import PlotError, load_run, write_plots

    try:
        run = load_run(Path(args.run_dir), Path(args.mission) if args.mission else None)
        if run.mission_note:
            print(f"occupy: note: {run.mission_note}", file=sys.stderr)
        paths = write_plots(run, Path(args.out) if args.out else Path(args.run_dir))
    except PlotError as exc:
        print(f"occupy: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print("occupy: wrote " + ", ".join(map(str, paths)), file=sys.stderr)
    return EXIT_OK


def _missions(args: argparse.Namespace) -> int:
    lines = mission_lines()
    if not lines:
        print("occupy: no shipped missions found (a broken install?)", file=sys.stderr)
        return EXIT_FAILED
    print("\n".join(lines))
    return EXIT_OK


def _sim(args: argparse.Namespace) -> int:
    from sim_link.cli import main as sim_main

    return int(sim_main(args.rest))


def _batch(args: argparse.Namespace) -> int:
    from .batch import run as run_batch

    return run_batch(args)


class _Parser(argparse.ArgumentParser):
    """Bad arguments: one line on stderr and exit 2, not a usage block."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="occupy", description="UAV formation attack-occupying ground station"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)

    p = sub.add_parser("assess", help="threat assessment at a mission's initial geometry")
    p.add_argument("mission", help="mission file (TOML), or a shipped one by name "
                                   "(occupy missions)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=_assess)

    p = sub.add_parser("run", help="fly a mission over MAVLink (the bundled SITL fleet by "
                       "default)")
    p.add_argument("mission", help="mission file (TOML), a shipped one by name (occupy "
                                   "missions), or a run folder to fly again as it was flown "
                                   "(its mission.toml, seed and options; later options win)")
    p.add_argument("--connect", action="append", metavar="URL",
                   help="fly what answers here instead of the bundled fleet (repeatable): "
                        "udpin:HOST:PORT, udpout:HOST:PORT or tcp:HOST:PORT")
    p.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink",
                   help="MAVLink library that flies the vehicles (mavsdk: PX4 only)")
    p.add_argument("--speedup", type=_speedup, default=1.0, metavar="K|max",
                   help="at most K mission seconds per wall second ('max': as fast as the "
                        "ground station and the bundled fleet can, lockstep only); free "
                        "running (--connect, --no-lockstep): exactly K, lowered when cycles "
                        "fall behind")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--no-lockstep", dest="lockstep", action="store_false", default=None,
                      help="let the bundled fleet run free at --speedup instead of advancing "
                           "only as the ground station grants (the default with pymavlink)")
    pace.add_argument("--lockstep", dest="lockstep", action="store_true",
                      help="with --connect: grant mission time to a fleet started with "
                           "'occupy sim --lockstep'")
    p.add_argument("--fleet-idle-exit", type=_positive, default=30.0, metavar="S",
                   help="a lockstepped bundled fleet left without grants (the ground station "
                        "killed) exits after S wall seconds")
    p.add_argument("--seed", type=int, help="the bundled fleet's random seed (default: the "
                                            "mission's [sim] seed)")
    p.add_argument("--headless", action="store_true",
                   help="no dashboard: log lines, exit when the mission ends")
    p.add_argument("--out", metavar="DIR", help="run folder (default runs/<mission>-<UTC>)")
    p.add_argument("--signing-key", metavar="PASSPHRASE", help="MAVLink 2 signing passphrase")
    p.add_argument("--flavour", choices=("px4", "ardupilot"),
                   help="autopilot flavour of every bundled vehicle (default: the mission's)")
    p.add_argument("--mqtt", metavar="URL", help="MQTT bus: mqtt://[user:pass@]host:port or "
                                                 "mqtts://...")
    p.add_argument("--mqtt-ca", metavar="FILE", help="CA certificate for mqtts://")
    p.add_argument("--no-adsb", action="store_true",
                   help="ignore ADS-B tracks (use tracks from the bus only)")
    p.add_argument("--track-id", metavar="ID",
                   help="the target's track id (an MQTT tracks/<ID>, decimal or 0x hex; "
                        "default: the mission's [enemy] track_id, else its ICAO address); "
                        "other tracks are shown, never engaged")
    p.add_argument("--adsb-source", type=int, action="append", metavar="SYSID",
                   help="also take ADS-B from this MAVLink system (a surveillance source; "
                        "repeatable); by default only from the mission's vehicles")
    p.add_argument("--surveillance-source", action="append", metavar="NAME",
                   help="take the MQTT tracks of this surveillance source (sources/NAME/"
                        "tracks/<id>; repeatable; in lockstep each cycle waits for its "
                        "mark); the bundled fleet's radar is named by the mission")
    p.add_argument("--duration", type=_positive, metavar="S",
                   help="stop after this many mission seconds (default: the mission's)")
    p.set_defaults(func=_run)

    p = sub.add_parser("plot", help="PNGs of a run folder: map, P and threat over time")
    p.add_argument("run_dir", metavar="RUN_DIR", help="run folder written by occupy run")
    p.add_argument("--mission", metavar="FILE",
                   help="mission file (default: the run folder's mission.toml)")
    p.add_argument("--out", metavar="DIR", help="where to write the PNGs (default RUN_DIR)")
    p.set_defaults(func=_plot)

    p = sub.add_parser("missions", help="the missions shipped with the package: name, file, "
                       "description (any command flies one by name: occupy run paper_6_3)")
    p.set_defaults(func=_missions)

    p = sub.add_parser("sim", help="run the bundled SITL fleet for a mission", add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=_sim)

    from . import batch

    p = sub.add_parser("batch", help="the occupy planner against baselines over randomised "
                       "engagements", description=batch.DESCRIPTION, epilog=batch.EPILOG)
    batch.add_arguments(p)
    p.set_defaults(func=_batch)
    return parser


def rerun_argv(argv: list[str], run_dir: Path) -> list[str]:
    """``occupy run RUN_DIR [OPTIONS]``: the command that flew ``RUN_DIR`` (from its
    ``run.json``), on the folder's own ``mission.toml`` and seed, then ``OPTIONS`` (later
    options win; ``--out`` is never taken from the old command)."""
    info_path, mission = run_dir / "run.json", run_dir / "mission.toml"
    try:
        info = json.loads(info_path.read_text())
        old = [str(x) for x in info["command"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise MissionError(f"{run_dir}: not a run folder to fly again ({exc})") from None
    if not mission.is_file():
        raise MissionError(f"{run_dir}: no mission.toml (a folder from before runs kept it)")
    old_opts: list[str] = []
    rest = old[old.index("run") + 1:] if "run" in old else []
    old_args = build_parser().parse_args(["run", *rest]) if rest else None
    skip = False
    for tok in rest:
        if skip:
            skip = False
        elif old_args is not None and tok == old_args.mission:
            old_args = None  # the positional, once
        elif tok == "--out":
            skip = True
        elif not tok.startswith("--out="):
            old_opts.append(tok)
    seed = info.get("seed")
    i = argv.index("run")
    new = list(argv)
    new[new.index(str(run_dir), i)] = str(mission)
    return [*new[:i + 1], *old_opts, *(["--seed", str(seed)] if isinstance(seed, int) else []),
            *new[i + 1:]]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    argv_list = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv_list)
    func: Callable[[argparse.Namespace], int] = args.func
    try:
        if func is _run and Path(args.mission).is_dir():  # fly a run folder again
            args = parser.parse_args(rerun_argv(argv_list, Path(args.mission)))
        if getattr(args, "mission", None):  # a shipped mission's name reads as its file
            args.mission = str(resolve_mission(args.mission))
        return func(args)
    except MissionError as exc:
        print(f"occupy: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130
