"""The MQTT bus against a real mosquitto (publish, commands, tracks, reconnect, auth), and the
bridge between a run's view and control and the bus."""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator
from typing import Any

import aiomqtt
import pytest
from broker import Broker
from test_dashboard import MISSION_PATH, make_snapshot

from gcs_occupy.bus import AUTH_FAILED, CONNECTED, MqttBus, parse_bus_url
from gcs_occupy.clock import MissionClock
from gcs_occupy.mission import load_mission
from gcs_occupy.operator import BusBridge
from gcs_occupy.record import RunRecorder
from gcs_occupy.runview import RunControl
from gcs_occupy.service import Engagement, RunOptions


class Harness:
    def __init__(self) -> None:
        self.commands: list[tuple[str, dict[str, Any]]] = []
        self.tracks: list[tuple[str, dict[str, Any]]] = []
        self.states: list[str] = []

    def on_command(self, name: str, body: dict[str, Any]) -> str | None:
        self.commands.append((name, body))
        return None if name in ("pause", "resume") else f"unknown command {name!r}"

    def on_track(self, track_id: str, body: dict[str, Any]) -> str | None:
        self.tracks.append((track_id, body))
        return None


@contextlib.asynccontextmanager
async def bus_running(url: str, harness: Harness) -> AsyncIterator[MqttBus]:
    bus = MqttBus(parse_bus_url(url), "t1", on_command=harness.on_command,
                  on_track=harness.on_track, on_state=lambda s, d: harness.states.append(s))
    task = asyncio.create_task(bus.run())
    try:
        yield bus
    finally:
        await bus.close(task)


async def _until(predicate: Any, timeout_s: float = 10.0) -> None:
    async with asyncio.timeout(timeout_s):
        while not predicate():
            await asyncio.sleep(0.02)


def test_url_parsing_hides_the_password() -> None:
    url = parse_bus_url("mqtt://pilot:s%40cret@127.0.0.1:1999")
    assert (url.host, url.port, url.username, url.password) == ("127.0.0.1", 1999, "pilot",
                                                                "s@cret")
    assert "s@cret" not in str(url)
    with pytest.raises(ValueError, match="mqtt://"):
        parse_bus_url("http://127.0.0.1")


@pytest.mark.broker
async def test_publishes_and_answers_commands(mosquitto: Broker) -> None:
    harness = Harness()
    async with bus_running(mosquitto.url(), harness) as bus, aiomqtt.Client(
            mosquitto.host, mosquitto.port) as sub:
        await sub.subscribe("occupy/t1/#", qos=1)
        await _until(lambda: bus.state == CONNECTED)
        bus.publish("threat", {"t_s": 1.0, "uavs": {"1": {"P": 0.4}}})
        await sub.publish("occupy/t1/cmd", json.dumps({"id": 7, "command": "pause"}), qos=1)
        await sub.publish("occupy/t1/cmd", b"{not json", qos=1)
        await sub.publish("occupy/t1/cmd", json.dumps({"id": 8, "command": "warp"}), qos=1)
        await sub.publish("occupy/t1/tracks/abc", json.dumps({"lat_deg": 47.0}), qos=1)
        seen: dict[str, list[Any]] = {}
        async with asyncio.timeout(10):
            async for msg in sub.messages:
                if str(msg.topic) in ("occupy/t1/cmd/result", "occupy/t1/threat"):
                    seen.setdefault(str(msg.topic), []).append(json.loads(msg.payload))
                if len(seen.get("occupy/t1/cmd/result", [])) == 3 and "occupy/t1/threat" in seen:
                    break
        results = seen["occupy/t1/cmd/result"]
        assert {"id": 7, "command": "pause", "ok": True, "error": None} in results
        assert any(r["ok"] is False and "malformed JSON" in r["error"] for r in results)
        assert any(r["id"] == 8 and r["error"] == "unknown command 'warp'" for r in results)
        assert seen["occupy/t1/threat"][0]["uavs"]["1"]["P"] == 0.4
        await _until(lambda: harness.tracks)
        assert harness.tracks[0] == ("abc", {"lat_deg": 47.0})


@pytest.mark.broker
async def test_reconnects_after_the_broker_restarts(mosquitto: Broker) -> None:
    harness = Harness()
    async with bus_running(mosquitto.url(), harness) as bus:
        await _until(lambda: bus.state == CONNECTED)
        bus.publish("state", {"phase": "TRACK"}, retain=True)
        mosquitto.stop()
        await _until(lambda: bus.state != CONNECTED)
        bus.publish("threat", {"lost": True})  # dropped and counted, never raises
        assert bus.dropped >= 1
        mosquitto.start()
        await _until(lambda: bus.state == CONNECTED, timeout_s=20)
        assert bus.reconnects >= 1
        # The retained state is re-published after the gap.
        async with aiomqtt.Client(mosquitto.host, mosquitto.port) as sub:
            await sub.subscribe("occupy/t1/state", qos=1)
            async with asyncio.timeout(10):
                async for msg in sub.messages:
                    assert json.loads(msg.payload) == {"phase": "TRACK"}
                    break


@pytest.mark.broker
async def test_wrong_credentials_are_reported(mosquitto_auth: Broker) -> None:
    harness = Harness()
    async with bus_running(mosquitto_auth.url("pilot", "wrong"), harness) as bus:
        await _until(lambda: bus.state == AUTH_FAILED)
        assert "credentials" in bus.detail
    good = Harness()
    async with bus_running(mosquitto_auth.url("pilot", "s3cret"), good) as bus:
        await _until(lambda: bus.state == CONNECTED)


class FakeControl:
    """A RunControl that records what it is told; refuses negative weights like the planner."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, Any, str]] = []

    def pause(self, source: str) -> None:
        self.calls.append(("pause", None, source))

    def resume(self, source: str) -> None:
        self.calls.append(("resume", None, source))

    def abort(self, source: str) -> None:
        self.calls.append(("abort", None, source))

    def set_weights(self, weights: Any, source: str) -> str | None:
        if any(v < 0 for v in weights.values()):
            return "set_weights: refused"
        self.calls.append(("set_weights", dict(weights), source))
        return None

    def bus_state(self, state: str, detail: str) -> None:
        self.calls.append(("bus_state", (state, detail), "bus"))


class FakeBus:
    def __init__(self) -> None:
        self.sent: list[tuple[str, dict[str, Any]]] = []

    def publish(self, topic: str, payload: dict[str, Any], retain: bool = False,
                qos: int = 0) -> None:
        self.sent.append((topic, payload))

    def topics(self) -> list[str]:
        return [t for t, _ in self.sent]


def test_bridge_checks_the_wire_form_and_passes_commands_on() -> None:
    control = FakeControl()
    bridge = BusBridge(control)
    assert bridge.on_command("warp", {}) == (
        "unknown command 'warp'; known: pause, resume, abort, set_weights")
    assert bridge.on_command("set_weights", {"eta9": 1.0}) == (
        "set_weights: unknown field 'eta9'; known: eta1, eta2, eta3, b1, b2")
    assert bridge.on_command("set_weights", {"id": 3}) == (
        "set_weights needs at least one of eta1, eta2, eta3, b1, b2")
    assert bridge.on_command("set_weights", {"eta1": True}) == (
        "set_weights: eta1 must be a number, got True")
    assert control.calls == []  # nothing malformed reached the run
    assert bridge.on_command("set_weights", {"eta1": -1}) == "set_weights: refused"
    assert bridge.on_command("set_weights", {"eta1": 1, "b2": 0.25, "id": 4}) is None
    for name in ("pause", "resume", "abort"):
        assert bridge.on_command(name, {"command": name}) is None
    bridge.on_state("connected", "")
    assert control.calls == [("set_weights", {"eta1": 1.0, "b2": 0.25}, "mqtt"),
                             ("pause", None, "mqtt"), ("resume", None, "mqtt"),
                             ("abort", None, "mqtt"), ("bus_state", ("connected", ""), "bus")]


def test_bridge_publishes_the_view_new_events_once_and_state_on_change() -> None:
    bridge = BusBridge(FakeControl())
    bus = FakeBus()
    bridge.bus = bus  # type: ignore[assignment]  # duck-typed: only publish() is used
    view = load_view()
    view.event_count, view.release_count, view.loss_count = len(view.events), 1, 2
    bridge.publish(view)
    events = [p for t, p in bus.sent if t == "events"]
    assert events == view.events
    state = next(p for t, p in bus.sent if t == "state")
    assert (state["releases"], state["losses"], state["t_s"]) == (1, 2, view.t_s)
    assert sorted(t for t in bus.topics() if t.startswith("vehicles/")) == [
        "vehicles/1", "vehicles/2", "vehicles/3"]

    bus.sent.clear()
    view.t_s += 0.1  # the next cycle: no new event, same phase, within 1 s of the last state
    bridge.publish(view)
    assert bus.topics() == ["threat"]

    bus.sent.clear()
    view.events.append({"t_s": view.t_s, "event": "release", "sysid": 2})
    view.event_count += 1
    del view.events[:-2]  # the view keeps only the newest records; the count says what is new
    view.t_s += 1.0
    bridge.publish(view)
    assert [p for t, p in bus.sent if t == "events"] == [view.events[-1]]
    assert "state" in bus.topics()


def load_view() -> Any:
    return make_snapshot(load_mission(MISSION_PATH))


def test_the_engagement_is_the_run_control(tmp_path: Any) -> None:
    """The service's side of the seam: refusals change nothing, accepted commands are logged."""
    mission = load_mission(MISSION_PATH)
    recorder = RunRecorder(tmp_path)
    run = Engagement(mission, RunOptions(str(MISSION_PATH)), recorder, MissionClock(1.0))
    control: RunControl = run  # what BusBridge is given
    before = run.planner.params
    assert control.set_weights({"eta1": -0.5}, "mqtt") == (
        "set_weights: eta1 must be a finite number >= 0, got -0.5")
    assert control.set_weights({"gamma": 1.0}, "mqtt") is not None
    # weights that would switch off the release gate (P = 1 everywhere) or the objective
    assert control.set_weights({"b1": 0.0, "b2": 0.0}, "mqtt") == (
        "set_weights: b1 and b2 cannot both be 0 (P would be 1 everywhere and every release "
        "allowed)")
    assert control.set_weights({"b1": 0.0}, "mqtt") is None  # b2 still weighs S
    assert control.set_weights({"b2": 0.0}, "mqtt") is not None  # now both would be 0
    assert control.set_weights({"b1": before.b1}, "mqtt") is None
    assert control.set_weights({"eta1": 0.0, "eta2": 0.0, "eta3": 0.0}, "mqtt") is not None
    assert control.set_weights({"b2": before.b2}, "mqtt") is None
    assert run.planner.params == before
    assert control.set_weights({"eta1": 0.7}, "mqtt") is None
    assert run.planner.params.eta1 == 0.7
    control.pause("mqtt")
    control.bus_state("reconnecting", "broker gone")
    assert run.snapshot.bus_state == "reconnecting"
    assert run.snapshot.event_count == 6
    assert [{k: e[k] for k in e if k != "t_s"} for e in run.snapshot.events] == [
        *[{"event": "operator_command", "command": "set_weights", "source": "mqtt"}] * 4,
        {"event": "operator_command", "command": "pause", "source": "mqtt"},
        {"event": "bus", "state": "reconnecting", "detail": "broker gone"}]
    recorder.finish({}, "")
    logged = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert logged == run.snapshot.events
