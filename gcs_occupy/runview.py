"""Where a run meets its operator surfaces: a published read-only view and a small control.

The service publishes one :class:`Snapshot` per run and updates it once per planning cycle
(the dashboard, the line log and the MQTT bridge read it between cycles, never during one).
The surfaces steer the run only through :class:`RunControl`: pause, resume, abort, new
objective weights, and the bus reporting its own connection state. Neither side hands the
other a whole object, so the surfaces never import the service (``make lint`` checks it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from .link.convert import Track
from .link.station import VehicleSnapshot
from .mission import Mission
from .planner import Decision

WEIGHT_KEYS = ("eta1", "eta2", "eta3", "b1", "b2")
"""The objective weights an operator may change (``F = eta1 W + eta2 Defense - eta3 X``,
``W = b1 T + b2 S``)."""


@dataclass
class Snapshot:
    """What the dashboard and the bus read: the latest cycle, vehicles and events.

    Read-only for everybody but the service. ``events`` keeps the last 200 records;
    ``event_count`` counts every record ever made, so a reader that remembers the count it
    last saw knows how many of ``events`` are new.
    """

    mission: Mission
    t_s: float = 0.0
    wall_s: float = 0.0
    speedup: float = 1.0  # lockstep: the cap (inf: as fast as it goes)
    lockstep: bool = False
    late_fraction: float = 0.0  # free running: the share of planning cycles that ran late
    decision: Decision | None = None
    vehicles: dict[int, VehicleSnapshot] = field(default_factory=dict)
    tracks: list[tuple[Track, float, bool]] = field(default_factory=list)  # track, age, coast
    events: list[dict[str, Any]] = field(default_factory=list)
    event_count: int = 0
    release_count: int = 0
    loss_count: int = 0
    bus_state: str = "off"
    outcome: str | None = None
    trust: dict[str, dict[str, Any]] = field(default_factory=dict)
    """What was refused or dropped, by whom (refreshed once a mission second): ``link`` (the
    links' trust counters), ``tracks`` (the track table's counters) and each surface's
    (``bus``), as the report gives them."""

    @property
    def speedup_json(self) -> float | str:
        """The speed-up as JSON has it: a number, or ``"max"``."""
        return "max" if math.isinf(self.speedup) else self.speedup

    @property
    def pace(self) -> str:
        """How mission time runs, for people: ``lockstep max``, ``lockstep <=x10``, or
        ``x5 late 12%`` when free running (a run that falls behind says so)."""
        if self.lockstep:
            return "lockstep max" if math.isinf(self.speedup) else f"lockstep <=x{self.speedup:g}"
        return f"x{self.speedup:g} late {self.late_fraction:.0%}"


class RunControl(Protocol):
    """The commands an operator surface may give a run; ``source`` names the surface.

    Each accepted command is recorded in the run's event log as ``operator_command``.
    """

    def pause(self, source: str) -> None:
        """Every vehicle loiters where it is until :meth:`resume`."""

    def resume(self, source: str) -> None:
        """Back to the plan after :meth:`pause`."""

    def abort(self, source: str) -> None:
        """Final: no more releases, every vehicle flies away; the outcome is ``aborted``."""

    def set_weights(self, weights: Mapping[str, float], source: str) -> str | None:
        """New objective weights (keys of :data:`WEIGHT_KEYS`); None, or why they are refused
        (nothing changes then)."""

    def bus_state(self, state: str, detail: str) -> None:
        """The bus's connection state changed: shown in the view, kept in the event log."""

    def external_track(self, track_id: str, body: dict[str, Any],
                       source: str | None = None) -> str | None:
        """A target track from outside the MAVLink links (the bus's ``tracks/<id>``, or
        ``sources/<source>/tracks/<id>`` from a named surveillance source; JSON fields as
        the README gives them); None, or why it is refused."""


class Surface(Protocol):
    """An operator surface (the MQTT bus): opened once the run's links are up, handed every
    published view, closed at the end with the outcome. The CLI builds them; the service
    only calls these three, so it never imports a surface."""

    name: str
    """Its figures go into the report under this key."""

    async def open(self, control: RunControl, view: Snapshot) -> Callable[[Snapshot], None]:
        """Start; returns the listener the run calls with each published view."""

    async def close(self, outcome: str) -> dict[str, Any]:
        """Say how the run ended and stop; figures for the report."""
