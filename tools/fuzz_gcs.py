"""Fuzz the ground station's receive path while it flies a mission.

    .venv/bin/python tools/fuzz_gcs.py [--frames N] [--seed S] [--speedup K|max] [--json]
    .venv/bin/python tools/fuzz_gcs.py --port P  # a ground station already listening on P

Starts the bundled fleet lockstepped on one UDP port and ``occupy run --connect
udpin:127.0.0.1:PORT --lockstep`` against it (so the port the ground station listens on is
known), waits until every vehicle is discovered, then sends ``--frames`` frames (default
10^6) from its own address to that port: random bytes, truncated valid MAVLink 2 frames,
valid frames with random field values, mutated valid frames (payload bytes and lengths
changed, CRC recomputed so they parse), and signed frames with bad signatures. Sources are
random systems, our own vehicles' sysids (identity clashes) and the referee's component
(fake marks and judgements); never the ground station's own system 255. Half the frames go
to a run with MAVLink 2 signing off (every handler is reached), half to one with signing on
(the signature check is); a run that ends (the mission done) before its share is sent is
followed by a fresh one.

Prints, per run and in total: frames sent and their rate; the messages the ground station
parsed (its ``flight.tlog``); how each run ended (no crash: it exits by itself with its
report; no hang: it completes its mission, or, still flying when the fuzzing is done, its
next cycles); and the worst loop stall: the longest wall-clock gap between two consecutive
lockstep grants the ground station sent while the fuzzing went on (its ``flight.tlog``
timestamps; in lockstep it grants every planning period), beside the same figure before.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import math
import os
import random
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from gcs_occupy.ports import free_udp_ports  # noqa: E402
from gcs_occupy.protocol import DONE_NAME, GRANT_NAME, JUDGEMENT_WIRE, REFEREE_COMPID  # noqa: E402
from sim_link.testing import PAPER_MISSION, fleet_process, kill_group  # noqa: E402

DEFAULT_FRAMES = 1_000_000
GCS_SYSID = 255
# What the ground station handles (and so what a fuzzer should reach), and the rest.
HANDLED = ["HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "COMMAND_ACK",
           "ADSB_VEHICLE", "SYS_STATUS", "EXTENDED_SYS_STATE", "STATUSTEXT", "NAMED_VALUE_INT",
           "GPS_RAW_INT", "ATTITUDE", "VFR_HUD", "PARAM_VALUE", "TIMESYNC", "AUTOPILOT_VERSION"]
NAMES = [GRANT_NAME, DONE_NAME, *JUDGEMENT_WIRE.values(), "J_", "", "\xff\xfe"]
INT_RANGES = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-32768, 32767),
              "uint16_t": (0, 65535), "int32_t": (-(2**31), 2**31 - 1),
              "uint32_t": (0, 2**32 - 1), "int64_t": (-(2**63), 2**63 - 1),
              "uint64_t": (0, 2**64 - 1)}
FLOATS = [math.nan, math.inf, -math.inf, 0.0, -0.0, 1.0, -1.0, 1e38, -3.4e38, 1e-45, 530.0,
          47.4, 8.5, 1e5]
CLASSES = list(mavlink.mavlink_map.values())
HANDLED_CLASSES = [getattr(mavlink, f"MAVLink_{n.lower()}_message") for n in HANDLED]
SIGNED = 0x01  # MAVLINK_IFLAG_SIGNED
KINDS = ("random", "truncated", "valid", "mutated", "signed_bad")


class FrameMaker:
    """Seeded frames of every kind; :meth:`frame` returns one and its kind."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.made = dict.fromkeys(KINDS, 0)

    def _value(self, ftype: str, name: str) -> Any:
        rng = self.rng
        if ftype in ("float", "double"):
            return rng.choice(FLOATS) if rng.random() < 0.5 else rng.uniform(-1e7, 1e7)
        if ftype == "char":
            if name == "name":
                return rng.choice(NAMES).encode("latin-1")[:10]
            return rng.randbytes(rng.randint(0, 50))
        lo, hi = INT_RANGES[ftype]
        if name in ("target_system",):
            return rng.choice([0, 1, 2, 3, GCS_SYSID, rng.randint(lo, hi)])
        if name in ("target_component",):
            return rng.choice([0, 1, 190, rng.randint(lo, hi)])
        if name == "ICAO_address":
            return rng.choice([0xE0C001, rng.randint(lo, hi)])
        return rng.choice([lo, hi, 0, 1]) if rng.random() < 0.3 else rng.randint(lo, hi)

    def valid(self) -> bytes:
        """A valid MAVLink 2 frame (correct CRC) with random fields from a random source."""
        rng = self.rng
        cls = rng.choice(HANDLED_CLASSES) if rng.random() < 0.7 else rng.choice(CLASSES)
        args: list[Any] = []
        for k, fname in enumerate(cls.fieldnames):
            ftype = cls.fieldtypes[k]
            length = cls.array_lengths[cls.ordered_fieldnames.index(fname)]
            if ftype == "char" or length == 0:
                args.append(self._value(ftype, fname))
            else:
                args.append([self._value(ftype, fname) for _ in range(length)])
        mav = self.mav
        # Our vehicles' sysids (clashes), strangers; never the ground station's own 255.
        mav.srcSystem = rng.choice([1, 2, 3, rng.randint(4, 254), rng.randint(1, 254)])
        mav.srcComponent = rng.choice([1, REFEREE_COMPID, 156, 190, rng.randint(0, 255)])
        try:
            frame = bytes(cls(*args).pack(mav))
        except Exception:  # a value pymavlink cannot pack: take a plain heartbeat
            frame = bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(mav))
        mav.seq = (mav.seq + 1) & 0xFF
        return frame

    @staticmethod
    def _crc(frame: bytearray) -> bytes:
        """Recompute a MAVLink 2 frame's CRC over its header and payload (+ CRC extra)."""
        n = frame[1]
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        cls = mavlink.mavlink_map.get(msgid)
        crc = mavlink.x25crc(bytes(frame[1:10 + n]))
        crc.accumulate(bytes([cls.crc_extra if cls is not None else 0]))
        return struct.pack("<H", crc.crc)

    def mutated(self) -> bytes:
        """A valid frame with payload bytes, its length or its id changed; CRC recomputed
        (so the parser takes it as genuine)."""
        rng = self.rng
        f = bytearray(self.valid())
        n = f[1]
        payload = f[10:10 + n]
        choice = rng.randrange(4)
        if choice == 0 and payload:
            for _ in range(rng.randint(1, 6)):
                payload[rng.randrange(len(payload))] = rng.randrange(256)
        elif choice == 1:  # shorter (MAVLink 2 zero-fills) or longer than the message
            payload = payload[:rng.randrange(len(payload) + 1)] if rng.random() < 0.7 else (
                payload + rng.randbytes(rng.randint(1, 60)))[:255]
        elif choice == 2:  # another message's id over this payload
            msgid = rng.choice(HANDLED_CLASSES).id if rng.random() < 0.8 else rng.randrange(
                1 << 24)
            f[7:10] = struct.pack("<I", msgid)[:3]
        else:  # flags and sequence
            f[3], f[4] = rng.randrange(256), rng.randrange(256)
        out = bytearray(f[:10]) + payload
        out[1] = len(payload)
        out[2] &= ~SIGNED & 0xFF
        return bytes(out + self._crc(out))

    def signed_bad(self) -> bytes:
        """A valid frame marked signed, with a signature block no key made."""
        f = bytearray(self.valid())
        f[2] |= SIGNED
        body = f[:10 + f[1]]
        link_id = self.rng.randrange(256)
        stamp = int(time.time() - 1_420_070_400) * 100_000 + self.rng.randrange(10**6)
        sig = bytes([link_id]) + struct.pack("<Q", stamp)[:6] + self.rng.randbytes(6)
        return bytes(body + self._crc(body) + sig)

    def frame(self) -> tuple[str, bytes]:
        r = self.rng.random()
        if r < 0.2:
            kind, data = "random", self.rng.randbytes(self.rng.randint(1, 280))
            if self.rng.random() < 0.5:  # a plausible start byte, a parser's worst case
                data = bytes([self.rng.choice([0xFD, 0xFE])]) + data
        elif r < 0.35:
            whole = self.valid()
            kind, data = "truncated", whole[:self.rng.randrange(1, len(whole))]
        elif r < 0.55:
            kind, data = "valid", self.valid()
        elif r < 0.85:
            kind, data = "mutated", self.mutated()
        else:
            kind, data = "signed_bad", self.signed_bad()
        self.made[kind] += 1
        return kind, data


# -- a ground station on a known port --------------------------------------------------
@dataclass
class ConnectedRun:
    """``occupy run --connect udpin:127.0.0.1:PORT --lockstep`` and its lockstepped fleet."""

    port: int
    folder: Path
    proc: subprocess.Popen[str]
    fleet: Any
    started_wall: float = field(default_factory=time.time)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def discovered(self) -> int:
        path = self.folder / "events.jsonl"
        if not path.exists():
            return 0
        return sum(1 for line in path.read_text().splitlines()
                   if '"vehicle_discovered"' in line)

    def wait_discovered(self, count: int, timeout_s: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.alive():
            if self.discovered() >= count:
                return True
            time.sleep(0.05)
        return False

    def wait(self, timeout_s: float) -> int | None:
        try:
            return self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def report(self) -> dict[str, Any] | None:
        path = self.folder / "report.json"
        return json.loads(path.read_text()) if path.exists() else None


@contextlib.contextmanager
def connected_run(folder: Path, *extra: str, speedup: str = "max",
                  mission: Path = PAPER_MISSION, fleet_args: tuple[str, ...] = (),
                  lockstep: bool = True) -> Iterator[ConnectedRun]:
    """The bundled fleet on one UDP port (``--shared``) and ``occupy run --connect`` to it.

    Lockstepped by default (``--lockstep`` on both sides); ``lockstep=False`` runs both free
    at ``speedup``. Both process groups are stopped when the block ends.
    """
    (port,) = free_udp_ports(1)
    pace = ["--lockstep", "--idle-exit", "20"] if lockstep else ["--speedup", speedup]
    with fleet_process(mission, "--shared", "--ports", str(port), *pace, *fleet_args) as fleet:
        args = [sys.executable, "-m", "gcs_occupy", "run", str(mission), "--headless",
                "--connect", f"udpin:127.0.0.1:{port}", "--speedup", speedup, "--out",
                str(folder), *(["--lockstep"] if lockstep else []), *extra]
        proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True, cwd=str(REPO), start_new_session=True)
        try:
            yield ConnectedRun(port, folder, proc, fleet)
        finally:
            kill_group(proc)
            if proc.stderr is not None:
                proc.stderr.close()


# -- reading the ground station's tlog ---------------------------------------------------
def tlog_frames(path: Path) -> Iterator[tuple[float, int, int, int, bytes]]:
    """``(wall_s, sysid, compid, msgid, payload)`` of every frame in a ``.tlog`` (8-byte
    big-endian microseconds before each raw frame), framed by hand: fast for 10^6."""
    data = path.read_bytes() if path.exists() else b""
    i, end = 0, len(data)
    while i + 9 < end:
        (stamp,) = struct.unpack_from(">Q", data, i)
        i += 8
        magic, n = data[i], data[i + 1]
        if magic == 0xFD:
            size = 12 + n + (13 if data[i + 2] & SIGNED else 0)
            sysid, compid = data[i + 5], data[i + 6]
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
            payload = data[i + 10:i + 10 + n]
        elif magic == 0xFE:
            size = 8 + n
            sysid, compid, msgid = data[i + 3], data[i + 4], data[i + 5]
            payload = data[i + 6:i + 6 + n]
        else:
            return  # not a frame start: the file was cut (a killed run)
        yield stamp / 1e6, sysid, compid, msgid, payload
        i += size


def grant_walls(path: Path) -> tuple[list[float], int]:
    """Wall times of the lockstep grants the ground station sent, and how many frames from
    other systems it logged (the messages it parsed)."""
    grants, parsed = [], 0
    want = GRANT_NAME.encode()
    for wall, sysid, compid, msgid, payload in tlog_frames(path):
        if sysid == GCS_SYSID and compid == 190:
            if msgid == mavlink.MAVLINK_MSG_ID_NAMED_VALUE_INT and payload[8:18].startswith(want):
                grants.append(wall)
        else:
            parsed += 1
    return grants, parsed


def worst_gap(walls: list[float], start: float, end: float) -> float | None:
    """The longest gap between consecutive times that overlaps ``[start, end]``."""
    inside = [w for w in walls if start <= w <= end]
    before = [w for w in walls if w < start][-1:]
    after = [w for w in walls if w > end][:1]
    points = before + inside + after
    if len(points) < 2:
        return None
    return max(b - a for a, b in itertools.pairwise(points))


# -- the ground station's socket, seen from the kernel ----------------------------------
def udp_socket_state(port: int) -> tuple[int, int] | None:
    """``(rx_queue_bytes, drops)`` of the UDP socket bound to 127.0.0.1:``port`` (Linux
    ``/proc/net/udp``): what waits to be read, and what the kernel dropped for want of room."""
    want = f"0100007F:{port:04X}"
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        cols = line.split()
        if len(cols) >= 13 and cols[1] == want:
            return int(cols[4].split(":")[1], 16), int(cols[12])
    return None


RX_QUEUE_HIGH = 64 * 1024
"""Bytes waiting in the ground station's socket above which the fuzzer waits: frames are
sent as fast as it reads them, none lost in the kernel (which would test nothing)."""


# -- the fuzzing -------------------------------------------------------------------------
@dataclass
class RunFigures:
    signing: bool
    folder: str = ""
    sent: int = 0
    datagrams: int = 0
    fuzz_wall_s: float = 0.0
    exit_code: int | None = None
    outcome: str | None = None
    kill_t_s: float | None = None
    cycles: int = 0
    mission_time_s: float | None = None
    parsed_messages: int = 0
    stall_fuzzing_s: float | None = None
    stall_before_s: float | None = None
    counters: dict[str, Any] = field(default_factory=dict)
    finished_by_itself: bool = False
    kernel_drops: int | None = None  # datagrams the kernel dropped at the ground station


def send_frames(sock: socket.socket, port: int, maker: FrameMaker, count: int,
                run: ConnectedRun, figures: RunFigures, rate_fps: float) -> None:
    """Up to ``count`` frames, several to a datagram (up to 1200 bytes, as links batch),
    paced at ``rate_fps`` (0: as fast as the ground station reads them), while the run
    lives."""
    batch: list[bytes] = []
    size = 0
    start = time.monotonic()
    addr = ("127.0.0.1", port)
    first = udp_socket_state(port)
    for k in range(count):
        _, frame = maker.frame()
        batch.append(frame)
        size += len(frame)
        figures.sent += 1
        if size >= 1000 or k == count - 1:
            with contextlib.suppress(OSError):  # ECONNREFUSED once the run is gone
                sock.sendto(b"".join(batch), addr)
            figures.datagrams += 1
            batch.clear()
            size = 0
            if figures.datagrams % 20 == 0:
                if not run.alive():
                    break
                if rate_fps > 0:
                    ahead = figures.sent / rate_fps - (time.monotonic() - start)
                    if ahead > 0:
                        time.sleep(ahead)
                _wait_for_room(port, run)
    figures.fuzz_wall_s = time.monotonic() - start
    last = udp_socket_state(port)
    if first is not None and last is not None:
        figures.kernel_drops = last[1] - first[1]


def _wait_for_room(port: int, run: ConnectedRun) -> None:
    while run.alive():
        state = udp_socket_state(port)
        if state is None or state[0] < RX_QUEUE_HIGH:
            return
        time.sleep(0.0005)


def fuzz_run(folder: Path, maker: FrameMaker, count: int, *, signing: bool, speedup: str,
             rate_fps: float, timeout_s: float) -> RunFigures:
    key = ["--signing-key", "fuzz gcs"] if signing else []
    figures = RunFigures(signing=signing, folder=str(folder))
    with connected_run(folder, *key, speedup=speedup, fleet_args=tuple(key)) as run:
        if not run.wait_discovered(3):
            raise RuntimeError(f"the run did not discover its vehicles: {folder}")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.bind(("127.0.0.1", 0))
            t0 = time.time()
            send_frames(sock, run.port, maker, count, run, figures, rate_fps)
            t1 = time.time()
        figures.exit_code = run.wait(timeout_s)
        figures.finished_by_itself = figures.exit_code is not None
    report = run.report() or {}
    figures.outcome = report.get("outcome")
    figures.kill_t_s = report.get("kill_t_s")
    figures.cycles = int(report.get("cycles", 0))
    figures.mission_time_s = report.get("mission_time_s")
    for key_name in ("trust", "link", "station", "tracks"):
        if isinstance(report.get(key_name), dict):
            figures.counters[key_name] = report[key_name]
    grants, figures.parsed_messages = grant_walls(folder / "flight.tlog")
    figures.stall_fuzzing_s = worst_gap(grants, t0, t1)
    figures.stall_before_s = worst_gap(grants, grants[0], t0) if grants and grants[0] < t0 \
        else None
    return figures


def fuzz(frames: int, seed: int, *, speedup: str = "max", rate_fps: float = 0.0,
         folder: Path | None = None, timeout_s: float = 300.0) -> dict[str, Any]:
    """``frames`` frames: the first half into unsigned runs, the second into signed ones."""
    maker = FrameMaker(seed)
    base = folder or Path(tempfile.mkdtemp(prefix="fuzz_gcs-"))
    runs: list[RunFigures] = []
    for signing, share in ((False, frames // 2), (True, frames - frames // 2)):
        left = share
        while left > 0:
            fig = fuzz_run(base / f"run{len(runs) + 1}", maker, left, signing=signing,
                           speedup=speedup, rate_fps=rate_fps, timeout_s=timeout_s)
            runs.append(fig)
            left -= fig.sent
            if fig.sent == 0:
                raise RuntimeError("a run ended before taking a single frame")
    sent = sum(r.sent for r in runs)
    wall = sum(r.fuzz_wall_s for r in runs)
    stalls = [r.stall_fuzzing_s for r in runs if r.stall_fuzzing_s is not None]
    before = [r.stall_before_s for r in runs if r.stall_before_s is not None]
    return {
        "frames": sent, "seed": seed, "kinds": maker.made,
        "frames_per_s": round(sent / wall) if wall > 0 else None,
        "parsed_messages": sum(r.parsed_messages for r in runs),
        "runs": [r.__dict__ for r in runs],
        "crashed": [i + 1 for i, r in enumerate(runs)
                    if r.exit_code not in (0, 1) or r.outcome is None],
        "worst_stall_s": round(max(stalls), 3) if stalls else None,
        "worst_stall_before_fuzzing_s": round(max(before), 3) if before else None,
        "folder": str(base),
    }


def fuzz_port(port: int, frames: int, seed: int, rate_fps: float) -> dict[str, Any]:
    """Frames at a ground station someone else started (no probe: nothing is known of it)."""
    maker = FrameMaker(seed)
    sent = 0
    start = time.monotonic()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        batch: list[bytes] = []
        for k in range(frames):
            batch.append(maker.frame()[1])
            sent += 1
            if sum(map(len, batch)) >= 1000 or k == frames - 1:
                with contextlib.suppress(OSError):
                    sock.sendto(b"".join(batch), ("127.0.0.1", port))
                batch.clear()
                if rate_fps > 0:
                    time.sleep(max(0.0, sent / rate_fps - (time.monotonic() - start)))
    wall = time.monotonic() - start
    return {"frames": sent, "seed": seed, "kinds": maker.made,
            "frames_per_s": round(sent / wall) if wall > 0 else None}


def _print(result: dict[str, Any]) -> None:
    print(f"frames sent: {result['frames']} ({result['frames_per_s']} frames/s); kinds: "
          + ", ".join(f"{k} {v}" for k, v in result["kinds"].items()))
    if "runs" not in result:
        return
    print(f"messages the ground station parsed (its tlog): {result['parsed_messages']}")
    for i, r in enumerate(result["runs"], 1):
        stall = "-" if r["stall_fuzzing_s"] is None else f"{r['stall_fuzzing_s']:.3f} s"
        base = "-" if r["stall_before_s"] is None else f"{r['stall_before_s']:.3f} s"
        print(f"run {i} (signing {'on' if r['signing'] else 'off'}): {r['sent']} frames in "
              f"{r['fuzz_wall_s']:.1f} s; exit {r['exit_code']}, {r['outcome']} "
              f"(kill at {r['kill_t_s']} s, {r['cycles']} cycles); worst grant gap while "
              f"fuzzed {stall} (before {base}); datagrams the kernel dropped "
              f"{r['kernel_drops']}")
        trust = {k: v for k, v in r["counters"].get("trust", {}).items() if v}
        if trust:
            print(f"  refused or dropped by the ground station: {trust}")
    crashed = result["crashed"]
    print("no crash, no hang" if not crashed else f"CRASHED OR HUNG: runs {crashed}")
    print(f"worst loop stall: {result['worst_stall_s']} s "
          f"(before fuzzing: {result['worst_stall_before_fuzzing_s']} s)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=DEFAULT_FRAMES)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--speedup", default="max", help="the run's --speedup (lockstep cap)")
    parser.add_argument("--rate", type=float, default=0.0, metavar="FPS",
                        help="frames per second at most (0: as fast as they are made)")
    parser.add_argument("--port", type=int, help="fuzz a ground station already listening "
                        "on 127.0.0.1:PORT instead of starting one (no probe)")
    parser.add_argument("--out", type=Path, help="where the runs' folders go (default: a "
                        "temporary folder)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    if args.port is not None:
        result = fuzz_port(args.port, args.frames, args.seed, args.rate)
    else:
        result = fuzz(args.frames, args.seed, speedup=args.speedup, rate_fps=args.rate,
                      folder=args.out)
    if args.json:
        print(json.dumps(result, default=str))
    else:
        _print(result)
    return 1 if result.get("crashed") else 0


if __name__ == "__main__":
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    sys.exit(main())
