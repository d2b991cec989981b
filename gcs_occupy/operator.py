"""The operator surface of a run over the bus: commands in, mission state out.

Commands on ``occupy/<mission>/cmd`` (JSON): ``{"command": "pause"}``, ``resume``, ``abort``,
``{"command": "set_weights", "eta1": .., "eta2": .., "eta3": .., "b1": .., "b2": ..}``, each
with an optional ``id`` echoed in the result. A malformed or unknown command changes
nothing and gets a precise error.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable, Sequence
from typing import Any

from .bus import MqttBus, parse_bus_url
from .model import theta_to_yaw
from .model.capability import cooperative_indices, relative_capability
from .runview import WEIGHT_KEYS, RunControl, Snapshot

COMMANDS = ("pause", "resume", "abort", "set_weights")
SOURCE = "mqtt"  # the ``source`` of the commands this bridge passes on


def _finite(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), 4)


def compass_deg(theta_rad: float) -> float:
    """Math heading (CCW from east, rad) -> compass heading in degrees, as tracks come in."""
    return math.degrees(float(theta_to_yaw(theta_rad)))


def relative_capability_T(snapshot: Snapshot) -> float:
    """``T`` of ``W = b1 T + b2 S`` for the live fleet against one target (model-spec 3)."""
    d = snapshot.decision
    n = 0 if d is None else len(d.uavs)
    if n == 0:
        return math.nan
    pr = snapshot.mission.scoring_params()
    f_r, f_b = cooperative_indices(pr.ours_capability_E, n, pr.enemy_capability_E, 1,
                                   pr.count_exponent_x)
    return float(relative_capability(f_r, f_b))


def threat_payload(snapshot: Snapshot) -> dict[str, Any]:
    d = snapshot.decision
    assert d is not None
    T = _finite(relative_capability_T(snapshot))
    return {
        "t_s": round(d.t_s, 3), "phase": d.phase.value, "track_id": d.track_id,
        "fleet_threat": _finite(sum(u.threat for u in d.uavs)),
        "uavs": {str(u.sysid): {
            "role": u.role, "m": int(u.m), "distance_m": _finite(u.distance_m), "T": T,
            **{k: _finite(getattr(u, k)) for k in ("Ta", "Tr", "Tv", "Tsd", "S", "threat", "W",
                                                    "P", "F", "best_P")},
        } for u in d.uavs},
    }


def vehicle_payload(snapshot: Snapshot, sysid: int) -> dict[str, Any]:
    v = snapshot.vehicles[sysid]
    p = v.position
    return {
        "t_s": round(snapshot.t_s, 3), "sysid": sysid, "flavour": v.flavour, "mode": v.mode,
        "armed": v.armed, "link_ok": v.link_ok, "link_age_s": _finite(v.link_age_s),
        "link_quality": v.link_quality, "loss_pct": _finite(v.loss_pct),
        "lat_deg": None if p is None else p.lat_deg, "lon_deg": None if p is None else p.lon_deg,
        "alt_m": None if p is None else round(p.alt_m, 1),  # above the mission origin
        "alt_amsl_m": None if p is None else round(p.alt_amsl_m, 1),
        "x_m": None if p is None else round(p.x_m, 1),
        "y_m": None if p is None else round(p.y_m, 1),
        "speed_mps": None if p is None else round(p.v_mps, 1),
        "heading_deg": None if p is None else round(compass_deg(p.theta_rad), 1),
        "setpoint_age_s": _finite(v.setpoint_age_s),
    }


class BusBridge:
    """Feeds the bus from the run's published view (each :meth:`publish`), and the run's
    control from the bus's commands.

    It checks each command's wire form (known name, known fields, numbers); what the
    values mean is the run's to judge (:meth:`RunControl.set_weights` may still refuse).
    """

    def __init__(self, control: RunControl) -> None:
        self.control = control
        self.bus: MqttBus | None = None
        self._last_state_t = -math.inf
        self._last_phase: str | None = None
        self._last_vehicle_t = -math.inf
        self._events_sent = 0

    def on_state(self, state: str, detail: str) -> None:
        self.control.bus_state(state, detail)

    def on_command(self, name: str, body: dict[str, Any]) -> str | None:
        if name not in COMMANDS:
            return f"unknown command {name!r}; known: {', '.join(COMMANDS)}"
        if name == "set_weights":
            weights = {k: body[k] for k in WEIGHT_KEYS if k in body}
            unknown = sorted(set(body) - set(WEIGHT_KEYS) - {"command", "id"})
            if unknown:
                known = ", ".join(WEIGHT_KEYS)
                return f"set_weights: unknown field {unknown[0]!r}; known: {known}"
            if not weights:
                return f"set_weights needs at least one of {', '.join(WEIGHT_KEYS)}"
            for key, value in weights.items():
                if isinstance(value, bool) or not isinstance(value, int | float):
                    return f"set_weights: {key} must be a number, got {value!r}"
            return self.control.set_weights({k: float(v) for k, v in weights.items()}, SOURCE)
        if name == "pause":
            self.control.pause(SOURCE)
        elif name == "resume":
            self.control.resume(SOURCE)
        else:
            self.control.abort(SOURCE)
        return None

    def publish(self, snapshot: Snapshot) -> None:
        bus = self.bus
        if bus is None or snapshot.decision is None:
            return
        d = snapshot.decision
        bus.publish("threat", threat_payload(snapshot))
        if d.phase.value != self._last_phase or snapshot.t_s - self._last_state_t >= 1.0:
            self._last_phase, self._last_state_t = d.phase.value, snapshot.t_s
            bus.publish("state", {
                "t_s": round(snapshot.t_s, 3), "phase": d.phase.value,
                "leader": d.leader_sysid, "track_id": d.track_id,
                "live_uavs": sorted(u.sysid for u in d.uavs), "speedup": snapshot.speedup_json,
                "releases": snapshot.release_count, "losses": snapshot.loss_count,
            }, retain=True, qos=1)
        if snapshot.t_s - self._last_vehicle_t >= 0.5:
            self._last_vehicle_t = snapshot.t_s
            for sysid in snapshot.vehicles:
                bus.publish(f"vehicles/{sysid}", vehicle_payload(snapshot, sysid))
        fresh = snapshot.event_count - self._events_sent
        if fresh > 0:
            for event in snapshot.events[-min(fresh, 50):]:
                bus.publish("events", event, qos=1)
        self._events_sent = snapshot.event_count


class MqttSurface:
    """The bus as a run's surface (:class:`gcs_occupy.runview.Surface`): the bridge and the
    client, opened when the run flies and closed with its outcome.

    A malformed URL raises :class:`gcs_occupy.bus.BusUrlError` here, before anything flies.
    """

    name = "bus"

    def __init__(self, url: str, ca_file: str | None = None) -> None:
        self.url = parse_bus_url(url)
        self.ca_file = ca_file
        self.bus: MqttBus | None = None
        self._task: asyncio.Task[None] | None = None

    async def open(self, control: RunControl, view: Snapshot) -> Callable[[Snapshot], None]:
        bridge = BusBridge(control)
        def source_track(source: str, track_id: str, body: dict[str, Any]) -> str | None:
            return control.external_track(track_id, body, source)

        self.bus = bridge.bus = MqttBus(
            self.url, view.mission.name, on_command=bridge.on_command,
            on_track=control.external_track, on_state=bridge.on_state, ca_file=self.ca_file,
            on_source_track=source_track)
        self._task = asyncio.create_task(self.bus.run(), name="mqtt bus")
        return bridge.publish

    async def lockstep_gate(self, until_s: float, sources: Sequence[str]) -> None:
        """Lockstep: return once every surveillance source of ``sources`` has marked
        ``until_s`` (its reports up to then taken in), or has been declared lost."""
        if self.bus is not None and sources:
            await self.bus.wait_for_sources(until_s, sources)

    def counters(self) -> dict[str, Any]:
        """The bus's figures (the report's ``bus``; the dashboard shows what was dropped)."""
        bus = self.bus
        if bus is None:
            return {}
        return {"published": bus.published, "dropped": bus.dropped,
                "reconnects": bus.reconnects, "state": bus.state, **bus.inbound_counters(),
                "sources": bus.source_counters()}

    async def close(self, outcome: str) -> dict[str, Any]:
        bus = self.bus
        if bus is None:
            return {}
        figures = self.counters()
        bus.publish("state", {"phase": "ENDED", "outcome": outcome}, retain=True)
        await asyncio.sleep(0.05)  # let the sender take it
        await bus.close(self._task)
        return figures

