"""``occupy run`` watched from the terminal: the live dashboard, or (headless) one log line
per phase change, release, kill and loss."""

from __future__ import annotations

import asyncio
import contextlib
import sys
from typing import Any

from rich.console import Console

from .bus import BusUrlError
from .dashboard import Dashboard
from .operator import MqttSurface
from .runview import Snapshot, Surface
from .service import Engagement, RunError, RunOptions, run_mission

_LOGGED = {"planner", "release", "release_judged", "release_failed", "link_lost",
           "link_regained", "vehicle_discovered", "engage_failed", "takeoff", "bus",
           "operator_command", "vehicles_missing", "unknown_vehicles_ignored", "judgement",
           "speedup_lowered", "guidance_lost", "sysid_conflict", "link_degraded",
           "link_recovered", "gps_health"}


def surfaces_for(options: RunOptions) -> list[Surface]:
    """The operator surfaces the options ask for (the MQTT bus with ``--mqtt``)."""
    if not options.mqtt:
        return []
    try:
        return [MqttSurface(options.mqtt, options.mqtt_ca)]
    except BusUrlError as exc:
        raise RunError(f"--mqtt {exc}") from None


class LineLog:
    def __init__(self, stream: Any = None) -> None:
        self.stream = stream or sys.stderr
        self._seen = 0

    def __call__(self, snapshot: Snapshot, run: Engagement) -> None:
        fresh = run.event_count - self._seen
        self._seen = run.event_count
        for event in snapshot.events[-fresh:] if fresh > 0 else []:
            if event.get("event") not in _LOGGED:
                continue
            detail = event.get("text") or " ".join(
                f"{k}={v}" for k, v in event.items() if k not in ("t_s", "event"))
            print(f"[{event.get('t_s', snapshot.t_s):8.2f} s] {event['event']}: {detail}",
                  file=self.stream, flush=True)


async def run_with_log(options: RunOptions) -> dict[str, Any]:
    log = LineLog()

    def attach(run: Engagement) -> None:
        run.listeners.append(lambda snap: log(snap, run))

    return await run_mission(options, on_ready=attach, surfaces=surfaces_for(options))


async def run_with_dashboard(options: RunOptions, console: Console | None = None
                             ) -> dict[str, Any]:
    dashboard = Dashboard(console)
    task: asyncio.Task[None] | None = None

    def attach(run: Engagement) -> None:
        nonlocal task
        run.listeners.append(dashboard.publish)
        dashboard.publish(run.snapshot)
        task = asyncio.create_task(dashboard.run(), name="dashboard")

    surfaces = surfaces_for(options)
    try:
        return await run_mission(options, on_ready=attach, surfaces=surfaces)
    finally:
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
