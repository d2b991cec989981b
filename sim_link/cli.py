"""``occupy sim MISSION`` / ``python -m sim_link MISSION``: run the bundled SITL fleet.

Prints one line per vehicle with its connection string, a line for the target, then
``ready``; runs until SIGINT/SIGTERM (or ``--duration`` mission seconds) and exits 0.
Bad input (missing mission file, bad port or flag) prints one line on stderr, exit 2.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import logging
import math
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcs_occupy.catalog import resolve_mission
from gcs_occupy.mission import (
    FLAVOURS,
    REALISM_KEYS,
    TARGET_REPORT_KEYS,
    TARGET_SOURCES,
    BusUrlError,
    Fault,
    MissionError,
    load_mission,
    parse_bus_url,
    with_realism,
    with_target_reports,
)
from gcs_occupy.protocol import DONE_NAME, GRANT_NAME, LOCKSTEP_IDLE_EXIT_S, REFEREE_COMPID

from .faults import FaultSpecError, parse_flag
from .fleet import LINK_KINDS, run_fleet
from .radar import Radar, track_name

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise _BadInput(message)


class _BadInput(Exception):
    pass


def _speedup(text: str) -> float:
    if text.lower() in ("max", "inf", "0"):
        return math.inf
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0 (or 'max'), got {text!r}")
    return value


def _port(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 1 <= value <= 65535:
        raise argparse.ArgumentTypeError(f"port must be 1..65535, got {value}")
    return value


def _ports(text: str) -> list[int]:
    return [_port(p) for p in text.split(",") if p.strip()]


LOCKSTEP_HELP = f"""\
lockstep (--lockstep): mission time advances only as far as the ground station grants.
  grant  (ground station, system 255 -> fleet): NAMED_VALUE_INT name="{GRANT_NAME}",
         time_boot_ms = mission time (ms) the fleet may run to, value = grant number
  mark   (fleet -> ground station, on every link, after everything the step produced):
         NAMED_VALUE_INT name="{DONE_NAME}" from component {REFEREE_COMPID},
         time_boot_ms = mission time reached, value = the last grant number
  While paused the fleet repeats its mark every 0.5 s; with no new grant for
  --idle-exit seconds (default {LOCKSTEP_IDLE_EXIT_S:g}) it exits by itself. Without --lockstep
  the fleet runs free at --speedup and ignores grants, so MAVSDK, MAVProxy and plain
  pymavlink clients work unchanged. Referee judgements are sent either way as
  NAMED_VALUE_INT from component {REFEREE_COMPID} of the vehicle concerned (J_KILL, J_MISS,
  J_DOWN, ...; see gcs_occupy/protocol.py) beside the STATUSTEXT for people.
"""


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="occupy sim", description="Run the bundled MAVLink SITL fleet of a mission.",
                epilog=LOCKSTEP_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mission", help="mission file (TOML), or a shipped one by name "
                                   "(occupy missions)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--link", choices=LINK_KINDS, default="udp",
                   help="udp: one UDP port per vehicle, 14540+i (default); tcp: TCP servers "
                        "5760+10*i; shared: every vehicle on one UDP port (14550)")
    g.add_argument("--tcp", dest="link", action="store_const", const="tcp",
                   help="same as --link tcp")
    g.add_argument("--shared", dest="link", action="store_const", const="shared",
                   help="same as --link shared")
    p.add_argument("--base-port", type=_port, help="first port (instead of 14540/5760/14550)")
    p.add_argument("--ports", type=_ports, help="comma-separated port per vehicle")
    p.add_argument("--host", default="127.0.0.1", help="address to send to / listen on")
    p.add_argument("--flavour", choices=FLAVOURS, help="autopilot flavour of every vehicle")
    p.add_argument("--speedup", type=_speedup, default=1.0,
                   help="mission time per wall time (K > 0, or 'max')")
    p.add_argument("--lockstep", action="store_true",
                   help="advance mission time only as the ground station grants (see below)")
    p.add_argument("--idle-exit", type=_positive, default=LOCKSTEP_IDLE_EXIT_S, metavar="S",
                   help="with --lockstep: exit after S wall seconds without a grant")
    p.add_argument("--seed", type=int, help="random seed (default: the mission's)")
    p.add_argument("--duration", type=float, help="stop after this many mission seconds")
    p.add_argument("--event-log", help="append the fleet's events (JSON lines) to this file")
    p.add_argument("--truth", metavar="FILE",
                   help="write the referee's scorecard (true geometry: exposure, separation, "
                        "releases, losses) as JSON to FILE when stopping")
    p.add_argument("--signing-key", help="MAVLink 2 signing passphrase (or 64 hex digits)")
    p.add_argument("--loss", action="append", default=[], metavar="PCT[@SYSID]",
                   help="packet loss on every (or one) link")
    p.add_argument("--latency", action="append", default=[], metavar="MS[+JITTER][@SYSID]",
                   help="added latency and jitter")
    p.add_argument("--cut", action="append", default=[], metavar="SYSID:START:END",
                   help="cut a vehicle's link between two mission times")
    p.add_argument("--fail", action="append", default=[], metavar="SYSID:TIME",
                   help="the vehicle fails (stops talking) at a mission time")
    p.add_argument("--gps-fault", action="append", default=[], metavar="SYSID:START[:END]",
                   help="GPS unhealthy between two mission times")
    realism = p.add_argument_group(
        "realism", "model error: the mission's [sim] keys of the same names (default: the "
                   "mission's; every one off unless it says otherwise)")
    for key, text in REALISM_KEYS.items():
        mode = key == "gps_fault_mode"
        realism.add_argument("--" + key.replace("_", "-"), dest="sim_" + key,
                             type=str if mode else float, metavar="MODE" if mode else "X",
                             help=text)
    radar = p.add_argument_group(
        "target reports", "how the target is reported: the mission's [sim] keys of the same "
                          "names (default: the mission's; ADS-B only)")
    for key, text in TARGET_REPORT_KEYS.items():
        radar.add_argument("--" + key.replace("_", "-"), dest="sim_" + key,
                           choices=TARGET_SOURCES if key == "target_source" else None,
                           metavar={"radar_mqtt": "URL", "radar_name": "NAME"}.get(key),
                           help=text)
    radar.add_argument("--radar-mqtt-ca", metavar="FILE", help="CA certificate for mqtts://")
    p.add_argument("-v", "--verbose", action="store_true", help="log to stderr")
    return p


async def _serve(args: argparse.Namespace, faults: list[Fault]) -> int:
    mission = load_mission(resolve_mission(args.mission))  # a file, or a shipped mission's name
    realism = {k: getattr(args, "sim_" + k) for k in REALISM_KEYS
               if getattr(args, "sim_" + k) is not None}
    if realism:  # validated as the file's keys are
        mission = with_realism(mission, realism, f"{args.mission} (flags)")
    reports = {k: getattr(args, "sim_" + k) for k in TARGET_REPORT_KEYS
               if getattr(args, "sim_" + k) is not None}
    if reports:
        mission = with_target_reports(mission, reports, f"{args.mission} (flags)")
    radar_url = None
    if mission.sim.radar:
        if mission.sim.radar_mqtt is None:
            raise _BadInput(f"target_source {mission.sim.target_source!r} needs a broker: "
                            f"--radar-mqtt URL or [sim] radar_mqtt")
        try:
            radar_url = parse_bus_url(mission.sim.radar_mqtt)
        except BusUrlError as exc:  # checked by the loader already; kept for the type
            raise _BadInput(f"--radar-mqtt {exc}") from None
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise _BadInput(f"--duration must be > 0, got {args.duration}")
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, stop.set)
    try:
        cm = run_fleet(
            mission, link=args.link, host=args.host, ports=args.ports, base_port=args.base_port,
            flavour=args.flavour, speedup=args.speedup, seed=args.seed, faults=faults,
            signing_key=args.signing_key, event_log=args.event_log,
            lockstep=args.lockstep, idle_exit_s=args.idle_exit,
        )
        async with cm as fleet, contextlib.AsyncExitStack() as stack:
            for ep in fleet.endpoints:
                print(ep.line())
            tg = fleet.world.target
            said = []
            if mission.sim.adsb:
                said.append(f"as ADSB_VEHICLE by every vehicle within "
                            f"{mission.sim.surveillance_range_m / 1000:g} km")
            radar: Radar | None = None
            if radar_url is not None:
                radar = Radar(fleet.world, radar_url, lockstep=args.lockstep,
                              ca_file=args.radar_mqtt_ca, speedup=args.speedup)
                if args.lockstep:
                    fleet.mark_sinks.append(radar.on_mark)
                radar_task = asyncio.create_task(radar.run(), name="radar")
                stack.push_async_callback(radar.close, radar_task)
                said.append(f"by the MQTT radar {radar.name!r} on {radar_url}, topic "
                            f"{radar.prefix}/tracks/{track_name(mission)}")
            print(f"TARGET {tg.name} icao=0x{tg.icao_address:06X} motion={tg.motion} "
                  f"reported {' and '.join(said)}")
            changed = mission.sim.realism.changed()
            if changed:
                print("realism: " + " ".join(f"{k}={v:g}" if isinstance(v, float) else
                                             f"{k}={v}" for k, v in changed.items()))
            speed = "max" if math.isinf(fleet.speedup) else f"{fleet.speedup:g}"
            pace = "lockstep" if args.lockstep else f"speedup {speed}"
            print(f"ready: {len(fleet.endpoints)} vehicles, {pace}", flush=True)
            waits: set[asyncio.Task[Any]] = {asyncio.create_task(stop.wait()),
                                             asyncio.create_task(fleet.wait())}
            if args.duration is not None:
                waits.add(asyncio.create_task(
                    fleet.run_until(lambda: fleet.world.t_s >= args.duration, math.inf, 0.05)))
            await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
            for task in waits:
                task.cancel()
            if fleet.idle_exit:
                print(f"no lockstep grant for {args.idle_exit:g} s: exiting", flush=True)
            if radar is not None:
                await radar.close(radar_task)  # what is queued goes out first (1 s at most)
            if args.truth:
                truth = {"t_s": round(fleet.world.t_s, 3), "seed": fleet.world.seed,
                         **fleet.world.scene.truth.as_dict(),
                         **({"radar": radar.stats()} if radar is not None else {})}
                Path(args.truth).write_text(json.dumps(truth, indent=1) + "\n")
            stats = fleet.stats()
            print(f"stopped at t={fleet.world.t_s:.1f} s; links {stats['links']}; "
                  f"faults {stats['faults']}", flush=True)
            if radar is not None:
                print(f"radar: {json.dumps(radar.stats())}", flush=True)
    except ValueError as exc:
        raise _BadInput(str(exc)) from None
    except OSError as exc:
        raise _BadInput(f"cannot open the links: {exc.strerror or exc}") from None
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
        faults = [parse_flag(kind, spec) for kind, specs in (
            ("loss", args.loss), ("latency", args.latency), ("cut", args.cut),
            ("fail", args.fail), ("gps-fault", args.gps_fault)) for spec in specs]
        if args.ports is not None and args.base_port is not None:
            raise _BadInput("give --ports or --base-port, not both")
        logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                            format="%(levelname)s %(name)s: %(message)s")
        return asyncio.run(_serve(args, faults))
    except (MissionError, FaultSpecError, _BadInput) as exc:
        print(f"occupy sim: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130
