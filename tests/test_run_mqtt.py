"""``occupy run --mqtt`` end to end: a real mosquitto, the bundled fleet, a subscriber.

Four runs, lockstepped with the bundled fleet (the fleet and the run in subprocesses, one at
a time), as fast as both can except where the test's own wall-time actions (commands, MQTT
tracks, a broker outage) must stay short in mission time (a cap of 5x or 10x):

- the full surface: every topic, threat fields, operator commands (good and bad), and the
  target flown from MQTT tracks alone (``--no-adsb``), which this test computes from the
  mission file at the run's mission time, read from what it publishes (in lockstep the
  fleet's clock is the run's: one clock);
- the broker stopped mid-run and restarted: the mission completes, the bus reconnects;
- abort: outcome ``aborted``, exit code 1;
- wrong credentials: a clear error, and the mission still flies.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import aiomqtt
import pytest
from broker import Broker

from gcs_occupy.mission import Mission, load_mission
from gcs_occupy.model import planning_to_geodetic, theta_to_yaw
from sim_link.testing import kill_group

pytestmark = [pytest.mark.broker, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
MISSION_PATH = ROOT / "missions" / "paper_6_3.toml"
PREFIX = "occupy/paper_6_3"
SPEEDUP = "max"
TRACK_ID = "4242"  # not the target's ICAO address: a track from here, not from ADS-B
RUN_TIMEOUT_S = 90.0


@pytest.fixture(scope="module")
def mission() -> Mission:
    return load_mission(MISSION_PATH)


@dataclass
class Msg:
    wall: float
    topic: str
    body: Any
    retain: bool


class Subscriber:
    """A reconnecting aiomqtt client on ``occupy/paper_6_3/#`` that also publishes."""

    def __init__(self, broker: Broker, user: str | None = None, pw: str | None = None) -> None:
        self.broker = broker
        self.auth = {"username": user, "password": pw} if user else {}
        self.messages: list[Msg] = []
        self.client: aiomqtt.Client | None = None
        self.sessions = 0

    async def run(self) -> None:
        while True:
            try:
                async with aiomqtt.Client(self.broker.host, self.broker.port,
                                          **self.auth) as client:  # type: ignore[arg-type]
                    await client.subscribe(f"{PREFIX}/#", qos=1)
                    self.client = client
                    self.sessions += 1
                    async for m in client.messages:
                        try:
                            body = json.loads(bytes(m.payload))  # type: ignore[arg-type]
                        except ValueError:
                            body = bytes(m.payload)  # type: ignore[arg-type]
                        self.messages.append(Msg(time.monotonic(), str(m.topic), body,
                                                 bool(m.retain)))
            except aiomqtt.MqttError:
                self.client = None
                task = asyncio.current_task()
                if task is not None and task.cancelling():
                    raise asyncio.CancelledError from None  # a disconnect error while stopping
                await asyncio.sleep(0.1)

    async def publish(self, subtopic: str, payload: Any) -> bool:
        client = self.client
        if client is None:
            return False
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        try:
            await client.publish(f"{PREFIX}/{subtopic}", data, qos=1)
        except aiomqtt.MqttError:
            return False
        return True

    def on(self, subtopic: str) -> list[Msg]:
        topic = f"{PREFIX}/{subtopic}"
        return [m for m in self.messages if m.topic == topic]

    async def wait_for(self, subtopic: str, predicate: Callable[[Any], bool],
                       timeout_s: float = 30.0, since: int = 0) -> Msg:
        topic = f"{PREFIX}/{subtopic}"
        async with asyncio.timeout(timeout_s):
            i = since
            while True:
                while i < len(self.messages):
                    m = self.messages[i]
                    i += 1
                    if m.topic == topic and isinstance(m.body, dict) and predicate(m.body):
                        return m
                await asyncio.sleep(0.01)


@contextlib.asynccontextmanager
async def subscribed(broker: Broker, user: str | None = None, pw: str | None = None
                     ) -> AsyncIterator[Subscriber]:
    sub = Subscriber(broker, user, pw)
    task = asyncio.create_task(sub.run())
    try:
        async with asyncio.timeout(10):
            while sub.client is None:
                await asyncio.sleep(0.01)
        yield sub
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


@dataclass
class Run:
    """``occupy run`` as a plain subprocess, polled from the event loop.

    Not asyncio's subprocess: its child watcher has been seen to miss the exit of a child
    in a long pytest session (the wait then never returns), while ``Popen.poll`` asks the
    kernel directly. stderr goes to a file, so nothing has to drain a pipe.
    """

    proc: subprocess.Popen[bytes]
    out: Path
    stderr_path: Path

    async def wait(self, timeout_s: float = RUN_TIMEOUT_S) -> int:
        deadline = time.monotonic() + timeout_s
        while (code := self.proc.poll()) is None:
            if time.monotonic() > deadline:
                kill_group(self.proc)
                raise TimeoutError(f"occupy run did not end within {timeout_s:g} s")
            await asyncio.sleep(0.05)
        return code

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    @property
    def report(self) -> dict[str, Any]:
        return json.loads((self.out / "report.json").read_text())

    def events(self) -> list[dict[str, Any]]:
        return [json.loads(line) for line in (self.out / "events.jsonl").read_text().splitlines()]

    def log(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def stop(self) -> None:
        """The run and everything it started (its fleet): the whole process group."""
        kill_group(self.proc)


async def start_run(out: Path, url: str, *extra: str, speedup: str = SPEEDUP) -> Run:
    out.parent.mkdir(parents=True, exist_ok=True)
    stderr_path = out.parent / f"{out.name}.stderr"
    with open(stderr_path, "wb") as stderr:
        proc = subprocess.Popen(
            [sys.executable, "-m", "gcs_occupy", "run", str(MISSION_PATH), "--headless",
             "--speedup", speedup, "--out", str(out), "--mqtt", url, *extra],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=stderr, start_new_session=True,
            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    run = Run(proc, out, stderr_path)
    _STARTED.append(run)
    return run


_STARTED: list[Run] = []


@pytest.fixture(autouse=True)
def _stop_runs() -> Any:
    """Every run a test starts is stopped by that test, even when an assertion fails."""
    yield
    while _STARTED:
        _STARTED.pop().stop()


class RunClock:
    """The run's mission time: the newest ``t_s`` it published (``threat`` every cycle,
    ``vehicles`` at 2 Hz, ``state`` at 1 Hz).

    Lockstepped, the fleet's clock is the run's, so the target's true position at that
    time is the mission's straight line evaluated there, however fast the run goes.
    """

    def __init__(self) -> None:
        self.t_s: float | None = None
        self._seen = 0

    def learn(self, sub: Subscriber) -> None:
        fresh = sub.messages[self._seen:]
        self._seen += len(fresh)
        for m in fresh:
            if m.topic.split("/")[2] in ("threat", "vehicles", "state") and isinstance(
                    m.body, dict) and isinstance(m.body.get("t_s"), float | int):
                self.t_s = max(self.t_s or 0.0, float(m.body["t_s"]))


def target_truth(mission: Mission, fleet_t: float) -> tuple[float, float]:
    """The target's planning-frame position ``fleet_t`` mission seconds after the fleet start."""
    e = mission.enemy
    return (e.x_m + e.speed_mps * math.cos(e.theta_rad) * fleet_t,
            e.y_m + e.speed_mps * math.sin(e.theta_rad) * fleet_t)


def track_payload(mission: Mission, run_t: float) -> dict[str, Any]:
    e, o = mission.enemy, mission.origin
    x, y = target_truth(mission, run_t)
    lat, lon, amsl = planning_to_geodetic(x, y, e.alt_m, o.lat_deg, o.lon_deg, o.alt_m)
    return {"lat_deg": float(lat), "lon_deg": float(lon), "alt_m": float(amsl),
            "heading_deg": math.degrees(float(theta_to_yaw(e.theta_rad))),
            "speed_mps": e.speed_mps, "t_s": round(run_t, 3)}


async def feed_tracks(sub: Subscriber, clock: RunClock, mission: Mission,
                      sent: list[float]) -> None:
    """Publish the true target every 0.5 s of the run's mission time, forever (each report
    stamped with its time, so the run extrapolates it however late it arrives)."""
    last = -math.inf
    while True:
        clock.learn(sub)
        if clock.t_s is not None and clock.t_s >= last + 0.5:
            last = clock.t_s
            if await sub.publish(f"tracks/{TRACK_ID}", track_payload(mission, last)):
                sent.append(last)
        await asyncio.sleep(0.005)


async def command(sub: Subscriber, body: Any, timeout_s: float = 10.0) -> dict[str, Any]:
    """Publish one command on ``cmd`` and return its ``cmd/result``."""
    since = len(sub.messages)
    assert await sub.publish("cmd", body)
    want = body.get("id") if isinstance(body, dict) else None
    m = await sub.wait_for("cmd/result", lambda r: r.get("id") == want, timeout_s, since)
    assert set(m.body) == {"id", "command", "ok", "error"}
    return m.body  # type: ignore[no-any-return]


THREAT_UAV_FIELDS = {"role", "m", "distance_m", "Ta", "Tr", "Tv", "Tsd", "S", "threat", "T",
                     "W", "P", "F", "best_P"}
VEHICLE_FIELDS = {"t_s", "sysid", "flavour", "mode", "armed", "link_ok", "link_age_s",
                  "lat_deg", "lon_deg", "alt_m", "x_m", "y_m", "speed_mps", "heading_deg",
                  "setpoint_age_s"}


async def test_every_topic_commands_and_mqtt_tracks_fly_the_mission(
        mosquitto: Broker, mission: Mission, tmp_path: Path) -> None:
    async with subscribed(mosquitto) as sub:
        # At most 5x: operator commands and MQTT tracks come and go in wall time, and at 5x
        # a round trip is a fraction of a mission second however fast the machine is.
        run = await start_run(tmp_path / "run", mosquitto.url(), "--no-adsb",
                              "--track-id", TRACK_ID, speedup="5")
        clock, sent = RunClock(), []
        feeder = asyncio.create_task(feed_tracks(sub, clock, mission, sent))
        try:
            await sub.wait_for("state", lambda s: s.get("phase") == "FORM_UP", 40)
            # Bad tracks change nothing and do not upset the bus (the commands below are
            # still answered): a missing field, and a field of the wrong type.
            assert await sub.publish("tracks/bad", {"lat_deg": 47.4})
            assert await sub.publish("tracks/bad", {"lat_deg": 47.4, "lon_deg": 8.5,
                                                    "alt_m": "high", "heading_deg": 10,
                                                    "speed_mps": 100})
            assert await sub.publish("tracks/bad", b"\xff not json")
            await sub.wait_for("state", lambda s: s.get("phase") == "TRACK"
                               and s.get("track_id") == int(TRACK_ID), 30)

            since = len(sub.messages)
            assert await command(sub, {"id": 1, "command": "pause"}) == {
                "id": 1, "command": "pause", "ok": True, "error": None}
            held = await sub.wait_for("state", lambda s: s.get("phase") == "HOLD", 10, since)
            # 3 s of mission time on hold (however fast the run goes): a longer hold lets
            # the faster target pass the loitering formation and escape.
            await sub.wait_for("vehicles/1", lambda v: v["t_s"] >= held.body["t_s"] + 3.0, 10,
                               since)
            since = len(sub.messages)
            assert (await command(sub, {"id": 2, "command": "resume"}))["ok"] is True
            await sub.wait_for("state", lambda s: s.get("phase") not in ("HOLD", None), 10,
                               since)
            assert await command(sub, {"id": 3, "command": "set_weights", "eta3": 0.6}) == {
                "id": 3, "command": "set_weights", "ok": True, "error": None}
            bad = await command(sub, {"id": 4, "command": "set_weights", "eta3": "x"})
            assert bad["ok"] is False and "eta3 must be a number" in bad["error"]
            bad = await command(sub, {"id": 5, "command": "set_weights", "warp": 1})
            assert bad["ok"] is False and "unknown field 'warp'" in bad["error"]
            bad = await command(sub, {"id": 6, "command": "set_weights"})
            assert bad["ok"] is False and "at least one of" in bad["error"]
            bad = await command(sub, {"id": 7, "command": "self_destruct"})
            assert bad == {"id": 7, "command": "self_destruct", "ok": False,
                           "error": "unknown command 'self_destruct'; known: pause, resume, "
                                    "abort, set_weights"}
            bad = await command(sub, b"pause please")
            assert bad["ok"] is False and bad["id"] is None
            assert bad["error"].startswith("malformed JSON")
            code = await run.wait()
        finally:
            feeder.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await feeder
        await asyncio.sleep(0.3)  # the last messages

    report = run.report
    assert code == 0, run.log()
    assert report["outcome"] == "target_destroyed", run.log()
    assert report["bus"]["state"] == "connected" and report["bus"]["reconnects"] == 0
    assert report["bus"]["published"] > 0
    assert len(sent) > 20

    # Every topic. state: phase and summary, at ~1 Hz of mission time and on change.
    states = [m.body for m in sub.on("state")]
    assert {"t_s", "phase", "leader", "track_id", "live_uavs", "speedup"} <= set(states[0])
    phases = [s["phase"] for s in states]
    for phase in ("FORM_UP", "TRACK", "HOLD", "OCCUPY", "ATTACK", "EGRESS", "ENDED"):
        assert phase in phases, phases
    assert states[-1] == {"phase": "ENDED", "outcome": "target_destroyed"}
    timed = [s["t_s"] for s in states if "t_s" in s]
    assert max(b - a for a, b in itertools.pairwise(timed)) <= 1.3
    # vehicles/<sysid>: a telemetry snapshot per vehicle.
    for u in mission.uavs:
        snaps = [m.body for m in sub.on(f"vehicles/{u.sysid}")]
        assert len(snaps) > 10, u.sysid
        assert set(snaps[-1]) >= VEHICLE_FIELDS and snaps[-1]["sysid"] == u.sysid
        assert snaps[-1]["flavour"] == "px4" and snaps[-1]["armed"] is True
    # threat: every cycle, per-UAV indices and P.
    threats = [m.body for m in sub.on("threat")]
    assert len(threats) > 500
    scored = [t for t in threats if t["uavs"]]
    assert scored and all(t["track_id"] == int(TRACK_ID) for t in scored)
    for t in scored[:: max(1, len(scored) // 20)]:
        assert {"t_s", "phase", "track_id", "fleet_threat", "uavs"} <= set(t)
        assert set(t["uavs"]) == {str(u.sysid) for u in mission.uavs}
        for u in t["uavs"].values():
            assert set(u) >= THREAT_UAV_FIELDS, set(u)
            assert 0.0 <= u["P"] <= 1.0 and u["distance_m"] > 0
        assert t["fleet_threat"] == pytest.approx(
            sum(u["threat"] for u in t["uavs"].values()), abs=1e-3)
    assert any(u["P"] >= mission.planner.p_release for t in scored for u in t["uavs"].values())
    # events: bus, planner, operator commands.
    events = [m.body for m in sub.on("events")]
    assert any(e.get("event") == "bus" and e.get("state") == "connected" for e in events)
    assert any(e.get("event") == "planner" and "OCCUPY" in e.get("text", "") for e in events)
    assert any(e.get("event") == "release" for e in events)

    # Only the good commands changed anything: pause, resume and one set_weights.
    ops = [e for e in run.events() if e["event"] == "operator_command"]
    assert [e["command"] for e in ops] == ["pause", "resume", "set_weights"]
    planner_texts = [e["text"] for e in run.events() if e["event"] == "planner"]
    assert [t for t in planner_texts if t.startswith("weights")] == ["weights eta3=0.6"]
    assert "operator pause" in planner_texts and "operator resume" in planner_texts

    # The mission flew on our track: the planner's target (cycles.jsonl) is where we said.
    errors = []
    for line in (run.out / "cycles.jsonl").read_text().splitlines():
        cyc = json.loads(line)
        if cyc["track"] == int(TRACK_ID) and cyc["target"] is not None and (
                report["kill_t_s"] is None or cyc["t_s"] < report["kill_t_s"]):
            x, y = target_truth(mission, cyc["t_s"])
            errors.append(math.hypot(cyc["target"][0] - x, cyc["target"][1] - y))
    assert len(errors) > 500
    errors.sort()
    assert errors[len(errors) // 2] < 600.0 and errors[int(len(errors) * 0.95)] < 1500.0, (
        errors[len(errors) // 2], errors[-1])

    # state is retained: a late subscriber gets the final one at once.
    async with aiomqtt.Client(mosquitto.host, mosquitto.port) as late:
        await late.subscribe(f"{PREFIX}/state", qos=1)
        async with asyncio.timeout(5):
            async for m in late.messages:
                assert m.retain
                assert json.loads(bytes(m.payload)) == {  # type: ignore[arg-type]
                    "phase": "ENDED", "outcome": "target_destroyed"}
                break


async def test_broker_restart_mid_run_reconnects_and_the_mission_completes(
        mosquitto: Broker, tmp_path: Path) -> None:
    async with subscribed(mosquitto) as sub:
        # At most 10x: the mission must outlast the broker's outage and the reconnect.
        run = await start_run(tmp_path / "run", mosquitto.url(), speedup="10")
        await sub.wait_for("state", lambda s: s.get("phase") == "TRACK", 40)
        mosquitto.stop()
        await asyncio.sleep(1.5)  # up to 15 s of mission time without a broker
        assert run.returncode is None  # still flying
        mosquitto.start()
        since = len(sub.messages)
        await sub.wait_for("events", lambda e: e.get("event") == "bus"
                           and e.get("state") == "connected", 30, since)
        await sub.wait_for("state", lambda s: "t_s" in s, 10, since)
        code = await run.wait()
    report = run.report
    assert code == 0, run.log()
    assert report["outcome"] == "target_destroyed"
    bus = report["bus"]
    assert bus["state"] == "connected" and bus["reconnects"] >= 1 and bus["dropped"] > 0, bus
    states = [e.get("state") for e in run.events() if e["event"] == "bus"]
    assert states[:2] == ["connecting", "connected"], states
    assert "disconnected" in states and "auth_failed" not in states, states
    assert states[-2:] == ["connected", "stopped"] and states.count("connected") >= 2, states
    assert "bus: state=disconnected" in run.log()


async def test_abort_over_the_bus(mosquitto: Broker, tmp_path: Path) -> None:
    async with subscribed(mosquitto) as sub:
        run = await start_run(tmp_path / "run", mosquitto.url())
        await sub.wait_for("state", lambda s: s.get("phase") == "FORM_UP", 40)
        assert await command(sub, {"id": "a1", "command": "abort"}) == {
            "id": "a1", "command": "abort", "ok": True, "error": None}
        await sub.wait_for("state", lambda s: s.get("outcome") == "aborted", 20)
        code = await run.wait()
    assert code == 1, run.log()
    assert run.report["outcome"] == "aborted"
    assert run.report["releases"] == []
    assert any(e["event"] == "planner" and "ABORT (operator)" in e["text"]
               for e in run.events())


async def test_wrong_credentials_are_reported_and_the_mission_still_flies(
        mosquitto_auth: Broker, tmp_path: Path) -> None:
    run = await start_run(tmp_path / "run", mosquitto_auth.url("pilot", "wrong"))
    code = await run.wait()
    assert code == 0, run.log()
    report = run.report
    assert report["outcome"] == "target_destroyed"
    assert report["bus"]["state"] == "auth_failed" and report["bus"]["published"] == 0
    failed = [e for e in run.events() if e["event"] == "bus" and e["state"] == "auth_failed"]
    assert failed and "credentials" in failed[0]["detail"], failed
    line = next(x for x in run.log().splitlines() if "auth_failed" in x)
    assert "bus" in line and "credentials" in line
    assert "pilot:wrong" not in run.log()  # the password is never printed
