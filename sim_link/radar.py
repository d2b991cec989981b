"""The bundled fleet's MQTT surveillance radar: the target as the fleet's sensor sees it.

``occupy sim --target-source radar|both --radar-mqtt URL`` (or the mission's ``[sim]
target_source`` and ``radar_mqtt``) publishes the target to a broker instead of (or beside)
the vehicles' ADSB_VEHICLE. What it reports is the scene's target report
(:meth:`sim_link.scene.Scene.target_report`), the very one ADS-B forwards: the same
position and velocity noise, latency, dropouts and update rate (``[sim] target_sigma_m``
...), drawn from the same seeded generator. Without a sensor (the truth, new every physics
step) it reports at ``target_rate_hz``; with one, each measurement once.

Topics (``<name>`` is ``[sim] radar_name``, default ``radar``), JSON, QoS 1, not retained:

- ``occupy/<mission>/sources/<name>/tracks/<id>``: ``lat_deg, lon_deg, alt_m`` (AMSL),
  ``heading_deg`` (compass), ``speed_mps``, ``callsign``, and in lockstep ``t_s``;
- ``occupy/<mission>/sources/<name>/mark``: lockstep only, ``{"t_s"}`` after each step's
  reports, repeated while the fleet is paused.

``<id>`` is the mission's ``[enemy] track_id``, else its ICAO address as ``0x`` hex: the
track id the ground station designates by default. The payload is the one the ground
station's ``tracks/<id>`` takes (:meth:`gcs_occupy.service.Engagement.external_track`).

**Time.** In lockstep ``t_s`` is the mission time the radar sent the report: the end of
the granted step (what the ground station dates ADS-B by), its latency inside as ADS-B's
is. The radar publishes only at the fleet's step marks (:meth:`Radar.on_mark`): a step's
reports, then its mark, in order on one connection; the ground station, before it plans
for ``t``, waits for the mark of ``t`` (``gcs_occupy.bus.MqttBus.wait_for_sources``), so a
lockstepped run with the radar is as deterministic as one with ADS-B. Nothing is reported
before the first granted step (a ground station that subscribed late misses nothing).
Free running the fleet's clock is not the ground station's: no ``t_s``, the report is
dated by its arrival, as ADS-B is.

The broker going away never stops the fleet: the client reconnects with jittered back-off
and counts what it could not send (``dropped``); a report lost so makes a lockstepped run
diverge from its repeat, and the ground station declares a radar lost whose mark it has
not had for ``gcs_occupy.bus.SOURCE_STALL_S``.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import random
import ssl
from typing import Any

import aiomqtt
import numpy as np

from gcs_occupy.mission import BusUrl, Mission
from gcs_occupy.model import theta_to_yaw

from .world import World

log = logging.getLogger(__name__)

QOS = 1
MAX_IN_FLIGHT = 20
"""Publications awaiting the broker's PUBACK at once (paho sends them in order regardless)."""
OUTBOX_LIMIT = 1000
CONNECTED, DISCONNECTED, STOPPED = "connected", "disconnected", "stopped"


def track_name(mission: Mission) -> str:
    """The target's ``<id>`` in the topic: ``[enemy] track_id``, else ``0x`` + ICAO hex."""
    e = mission.enemy
    return e.track_id if e.track_id is not None else f"0x{e.icao_address & 0xFFFFFF:06X}"


class Radar:
    """One aiomqtt client publishing the world's target; :meth:`run` is its task.

    Lockstep: hand :meth:`on_mark` to the fleet's step marks. Free running: :meth:`run`
    looks at the world itself every ``poll_s`` wall seconds.
    """

    def __init__(self, world: World, url: BusUrl, *, lockstep: bool, name: str | None = None,
                 ca_file: str | None = None, speedup: float = 1.0) -> None:
        mission = world.mission
        self.world = world
        self.url = url
        self.lockstep = lockstep
        self.name = name or mission.sim.radar_name
        self.ca_file = ca_file
        self.prefix = f"occupy/{mission.name}/sources/{self.name}"
        self.track_topic = f"{self.prefix}/tracks/{track_name(mission)}"
        self.interval_s = 1.0 / mission.sim.realism.target_rate_hz
        # Free running: look several times per report (mission s), in wall seconds.
        pace = max(speedup, 1e-9) if math.isfinite(speedup) and speedup > 0 else 100.0
        self.poll_s = min(0.05, max(0.002, self.interval_s / 4.0 / pace))
        self.state = DISCONNECTED
        self.reports = 0  # reports queued
        self.marks = 0
        self.published = 0
        self.dropped = 0
        self._last_seq = -1
        self._next_due_s = 0.0
        self._marked_t_s = 0.0  # reports only after progress beyond this (lockstep)
        self._outbox: asyncio.Queue[tuple[str, bytes]] = asyncio.Queue(OUTBOX_LIMIT)
        self._in_flight: set[asyncio.Task[None]] = set()
        self._failed = False

    # -- what the radar sees (synchronous, called between physics steps) -----------------
    def sample(self, t_s: float) -> None:
        """Queue the target's report if the radar has a new one at ``t_s``."""
        w = self.world
        if not w.target.alive:
            return
        rep = w.scene.target_report()
        if rep is None or rep.seq == self._last_seq:
            return
        if w.scene.sensor is None:  # the truth, new every step: sampled at the update rate
            if t_s + 1e-9 < self._next_due_s:
                return
            nxt = self._next_due_s + self.interval_s
            self._next_due_s = nxt if nxt > t_s else t_s + self.interval_s
        self._last_seq = rep.seq
        lat, lon, amsl = w.to_geodetic(rep.x_m, rep.y_m, rep.alt_m)
        body: dict[str, Any] = {
            "lat_deg": round(lat, 7), "lon_deg": round(lon, 7), "alt_m": round(amsl, 2),
            "heading_deg": round(float(np.degrees(theta_to_yaw(rep.theta_rad))) % 360.0, 3),
            "speed_mps": round(rep.v_mps, 2), "callsign": w.target.name,
        }
        if self.lockstep:
            body["t_s"] = round(t_s, 3)
        self.reports += 1
        self._queue(self.track_topic, body)

    def on_mark(self, t_s: float) -> None:
        """Lockstep: the fleet marked the end of a step at ``t_s`` (or repeats its mark
        while paused): the step's report, then the radar's own mark."""
        if t_s > self._marked_t_s + 1e-9:
            self._marked_t_s = t_s
            self.sample(t_s)  # a report the radar cannot send is counted as dropped
        if self.state == CONNECTED:  # a mark missed is no loss: the fleet repeats it paused
            self.marks += 1
            self._queue(f"{self.prefix}/mark", {"t_s": round(t_s, 3)})

    def _queue(self, topic: str, body: dict[str, Any]) -> None:
        if self.state != CONNECTED:
            self.dropped += 1
            return
        try:
            self._outbox.put_nowait((topic, json.dumps(body, separators=(",", ":")).encode()))
        except asyncio.QueueFull:
            self.dropped += 1

    # -- the task -----------------------------------------------------------------------
    def _client(self) -> aiomqtt.Client:
        tls = ssl.create_default_context(cafile=self.ca_file) if self.url.tls else None
        return aiomqtt.Client(self.url.host, self.url.port, username=self.url.username,
                              password=self.url.password, tls_context=tls, timeout=5.0,
                              keepalive=10,
                              max_inflight_messages=MAX_IN_FLIGHT)

    async def run(self) -> None:
        poll = None if self.lockstep else asyncio.create_task(self._poll(), name="radar poll")
        delay = 0.5
        try:
            while True:
                try:
                    async with self._client() as client:
                        self.state = CONNECTED
                        self._failed = False
                        log.info("radar %s connected to %s", self.name, self.url)
                        delay = 0.5
                        await self._send(client)
                except Exception as exc:  # the fleet outlives the broker; CancelledError passes
                    if self.state == CONNECTED:
                        log.warning("radar %s: broker connection lost: %s", self.name, exc)
                self.state = DISCONNECTED
                self._drain()
                await asyncio.sleep(delay * random.uniform(0.5, 1.5))
                delay = min(delay * 2.0, 10.0)
        finally:
            if poll is not None:
                poll.cancel()

    async def _poll(self) -> None:
        while True:
            if self.state == CONNECTED:  # off the air meanwhile: nothing to count as lost
                self.sample(self.world.t_s)
            await asyncio.sleep(self.poll_s)

    async def _send(self, client: aiomqtt.Client) -> None:
        """Publish in queue order: each publication is handed to paho as its task starts
        (tasks start in creation order); at most ``MAX_IN_FLIGHT`` await their PUBACK."""
        while True:
            topic, data = await self._outbox.get()
            task = asyncio.create_task(client.publish(topic, data, qos=QOS))
            self._in_flight.add(task)
            task.add_done_callback(self._sent)
            if len(self._in_flight) >= MAX_IN_FLIGHT:
                await asyncio.wait(set(self._in_flight), return_when=asyncio.FIRST_COMPLETED)
            if self._failed:  # the connection is gone: reconnect
                raise ConnectionError("a publication failed")

    def _sent(self, task: asyncio.Task[None]) -> None:
        self._in_flight.discard(task)
        if task.cancelled():
            self.dropped += 1
        elif task.exception() is not None:
            self.dropped += 1
            self._failed = True
        else:
            self.published += 1

    def _drain(self) -> None:
        for task in list(self._in_flight):
            task.cancel()
        while not self._outbox.empty():
            self._outbox.get_nowait()
            self.dropped += 1

    async def close(self, task: asyncio.Task[None], flush_s: float = 1.0) -> None:
        """Give what is queued up to ``flush_s`` to go out, then stop the task."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + flush_s
        while (self.state == CONNECTED and not task.done() and loop.time() < deadline
               and (not self._outbox.empty() or self._in_flight)):
            await asyncio.sleep(0.01)
        task.cancel()
        try:
            await task
        except asyncio.CancelledError:
            pass
        except Exception:
            log.exception("radar task failed")
        self._drain()
        self.state = STOPPED

    def stats(self) -> dict[str, Any]:
        return {"reports": self.reports, "marks": self.marks, "published": self.published,
                "dropped": self.dropped}
