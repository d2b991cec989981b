"""The live dashboard: rich ``Live``, refreshed at a steady rate from the planner's snapshot.

The run publishes a :class:`~gcs_occupy.runview.Snapshot` every cycle (a reference swap,
no work); a separate task renders it at ``refresh_hz`` (4 Hz by default). Rendering never
runs inside the planning cycle, so a slow terminal cannot slow the loop. Below 100 columns
the layout is compact: fewer columns, no points, a shorter events pane.

Trust is on the screen, not only in the report: each vehicle's link says ``deg`` (sequence
gaps show loss) or ``lost`` (silent) beside the age of its last frame, with its loss and
latency (wide layout); the ``trust`` pane gives what was refused or dropped, by whom: tracks
rejected by reason, evicted and expired; sysid conflicts, stray ACKs, marks and judgements
refused, unsigned and badly signed frames, peers and TCP writes dropped; the bus's drops.
Nonzero counts stand out; the compact layout shows only those.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from typing import Any

from rich import box
from rich.console import Console, Group, RenderableType
from rich.live import Live
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from .link.station import VehicleSnapshot
from .operator import compass_deg, relative_capability_T
from .runview import Snapshot

WIDE_COLUMNS = 100
_PHASE_STYLE = {"ATTACK": "bold red", "OCCUPY": "bold yellow", "TRACK": "bold cyan",
                "EGRESS": "bold green", "HOLD": "bold magenta", "ABORT": "bold white on red"}
_EVENT_KINDS = {"planner", "release", "release_judged", "release_failed", "link_lost",
                "link_regained", "vehicle_discovered", "statustext", "bus", "engage_failed",
                "operator_command", "takeoff", "vehicles_missing", "judgement", "speedup_lowered",
                "guidance_lost", "sysid_conflict", "link_degraded", "link_recovered",
                "gps_health", "track_rejected", "track_table_full",
                "track_rejections_suppressed", "command_failed", "command_timeout",
                "unsupported_vehicle", "unknown_vehicles_ignored"}


def p_style(p: float, release: float) -> str:
    """Green at or above the release threshold, amber from 0.5, red below."""
    if not math.isfinite(p):
        return "dim"
    return "green" if p >= release else ("yellow" if p >= 0.5 else "red")


def _num(value: float | None, fmt: str = ".2f") -> str:
    return "—" if value is None or not math.isfinite(value) else format(value, fmt)


def _km(p: tuple[float, float] | None) -> str:
    if p is None or not all(math.isfinite(v) for v in p):
        return "—"
    return f"{p[0] / 1000:.1f},{p[1] / 1000:.1f}"


def _table(title: str, wide: bool) -> Table:
    """A titled table; compact ones: no edge spaces, one space between columns."""
    return Table(box=box.SIMPLE_HEAD, padding=(0, 1) if wide else 0,
                 collapse_padding=True, pad_edge=False, show_edge=wide, expand=False,
                 title=title, title_justify="left")


_LINK_STYLE = {"ok": "green", "degraded": "yellow", "lost": "bold red"}
_LINK_WORD = {"degraded": " deg", "lost": " lost"}

# The trust pane: per group (the snapshot's ``trust`` keys), the counters shown and their
# labels, in order; counters a group has beyond these are shown under their own names.
_TRUST_LABELS: dict[str, dict[str, str]] = {
    "tracks": {"evicted": "evicted", "expired": "expired", "foreign_admitted": "foreign"},
    "link": {
        "sysid_conflicts": "sysid conflicts", "sysid_conflict_msgs": "conflicting msgs",
        "acks_not_for_us": "ACKs not for us", "marks_rejected": "marks refused",
        "referee_rejected": "judgements refused", "bad_frames": "bad frames",
        "handler_errors": "handler errors", "signing_unsigned_rejected": "unsigned",
        "signing_bad_signature_rejected": "bad signature", "signing_replay_rejected": "replay",
        "signing_stale_rejected": "stale signed", "peers_evicted": "peers evicted",
        "peers_expired": "peers expired", "tx_dropped_full": "TCP writes dropped",
        "setpoints_failed": "setpoints failed"},
    "bus": {"inbox_dropped": "inbox dropped", "commands_dropped": "commands dropped",
            "tracks_rejected": "tracks refused", "dropped": "outbox dropped"},
}
_TRUST_INFO = {"signed_ok", "parsers", "cap", "held", "target_id", "target_updates",
               "foreign_updates", "superseded", "published", "reconnects", "received",
               "tracks_received", "state", "sources"}
"""Figures that are not refusals nor drops (the report keeps them)."""


def trust_items(trust: dict[str, dict[str, Any]]) -> list[tuple[str, list[tuple[str, int]]]]:
    """The trust pane's content: per group, ``(label, count)`` of every refusal and drop
    counter (the track table's rejections one per reason, ``rejected`` when none)."""
    out = []
    for group in sorted(trust, key=lambda g: (list(_TRUST_LABELS).index(g)
                                              if g in _TRUST_LABELS else 99, g)):
        counters, labels = trust[group], _TRUST_LABELS.get(group, {})
        items: list[tuple[str, int]] = []
        if group == "tracks":
            rejected = counters.get("rejected") or {}
            items += [(f"rejected {reason}", int(n)) for reason, n in sorted(rejected.items())]
            if not rejected:
                items.append(("rejected", 0))
        names = [k for k in labels if k in counters] + sorted(
            k for k in counters if k not in labels and k not in _TRUST_INFO and k != "rejected")
        items += [(labels.get(k, k.replace("_", " ")), int(counters[k])) for k in names
                  if isinstance(counters[k], int | float) and not isinstance(counters[k], bool)]
        if items:
            out.append((group, items))
    return out


def _trust_text(trust: dict[str, dict[str, Any]], wide: bool) -> Text:
    """One line per group; nonzero counts in amber; compact: only those."""
    text = Text()
    for group, items in trust_items(trust):
        shown = items if wide else [(k, n) for k, n in items if n]
        if not shown:
            continue
        if text:
            text.append("\n")
        text.append(f"{group}: ", style="bold")
        for k, (label, n) in enumerate(shown):
            text.append((", " if k else "") + f"{label} ")
            text.append(str(n), style="yellow" if n else "dim")
    if not text:
        text.append("nothing refused or dropped", style="dim")
    return text


def _loss(v: VehicleSnapshot) -> Text:
    if v.loss_pct is None:
        return Text("—", style="dim")
    return Text(f"{v.loss_pct:.0f}%", style=_LINK_STYLE.get(v.link_quality, "red"))


def _latency(v: VehicleSnapshot) -> str:
    return "—" if v.latency_s is None else f"{1000.0 * v.latency_s:.0f}ms"

def render(snapshot: Snapshot, width: int) -> RenderableType:
    """The whole dashboard for one snapshot, laid out for ``width`` columns."""
    wide = width >= WIDE_COLUMNS
    mission = snapshot.mission
    release = mission.planner.p_release
    d = snapshot.decision
    phase = d.phase.value if d is not None else "CONNECT"
    banner = Text.assemble(
        (f" {phase} ", _PHASE_STYLE.get(phase, "bold")),
        f"  {mission.name}  t={snapshot.t_s:7.1f} s  {snapshot.pace}",
        f"  bus: {snapshot.bus_state}" if snapshot.bus_state != "off" else "",
        f"  outcome: {snapshot.outcome}" if snapshot.outcome else "",
    )
    if d is not None:
        fleet_threat = sum(u.threat for u in d.uavs)
        banner.append(f"  fleet threat {fleet_threat:.2f}")

    vehicles = _table("vehicles", wide)
    cols = ["id", "flavour", "mode", "arm", "link", "loss", "lat", "pos km", "alt", "v", "hdg",
            "role", "sp"]
    if not wide:
        cols = ["id", "mode", "link", "pos km", "v", "role"]
    for col in cols:
        vehicles.add_column(col, no_wrap=True, justify="right" if col in (
            "alt", "v", "hdg", "link", "loss", "lat", "sp") else "left")
    roles = {u.sysid: u.role for u in d.uavs} if d else {}
    for sysid, v in sorted(snapshot.vehicles.items()):
        p = v.position
        # Before the first scored cycle (no target yet) d.uavs is empty: the role is still
        # known from the decision's leader.
        role = roles.get(sysid) or ("lost" if not v.link_ok else "leader" if (
            d is not None and d.leader_sysid == sysid) else "wingman")
        cells = {
            "id": str(sysid), "flavour": v.flavour, "mode": v.mode[:9 if wide else 8],
            "arm": "A" if v.armed else "-",
            # age of the last frame, and deg / lost: amber when the link loses frames, red
            # when it is silent (a degraded link is not a lost one)
            "link": Text(f"{v.link_age_s:.1f}s{_LINK_WORD.get(v.link_quality, '')}",
                         style=_LINK_STYLE.get(v.link_quality, "red"))
            if math.isfinite(v.link_age_s) else Text("—", style="red"),
            "loss": _loss(v), "lat": _latency(v),
            "pos km": "—" if p is None else f"{p.x_m / 1000:.1f},{p.y_m / 1000:.1f}",
            "alt": "—" if p is None else f"{p.alt_m:.0f}",
            "v": "—" if p is None else f"{p.v_mps:.0f}",
            "hdg": "—" if p is None else f"{compass_deg(p.theta_rad):.0f}",
            "role": role if wide else {"leader": "lead", "wingman": "wing"}.get(role, role),
            "sp": f"{v.setpoint_age_s:.1f}" if math.isfinite(v.setpoint_age_s) else "—",
        }
        vehicles.add_row(*(cells[c] for c in cols))

    tracks = _table("target", wide)
    tcols = ["id", "pos km", "hdg", "v", "age", "src"] if wide else ["id", "pos km", "age",
                                                                      "src"]
    for col in tcols:
        tracks.add_column(col, no_wrap=True)
    for track, age, coasting in snapshot.tracks:
        cells = {"id": f"{track.track_id:06X}", "pos km": f"{track.x_m / 1000:.1f},"
                 f"{track.y_m / 1000:.1f}", "hdg": f"{compass_deg(track.theta_rad):.0f}",
                 "v": f"{track.v_mps:.0f}", "age": f"{age:.1f}s" + (" coast" if coasting else ""),
                 "src": track.source}
        tracks.add_row(*(cells[c] for c in tcols))
    if not snapshot.tracks:
        tracks.add_row(*(["none"] + [""] * (len(tcols) - 1)))

    threat = _table(f"situation and threat (P >= {release:.2f} green, >= 0.5 amber)" if wide
                    else f"threat (P>={release:.2f} green)", wide)
    icols = ["UAV", "m", "D km", "Ta", "Tr", "Tv", "Tsd", "S", "threat", "T", "W", "P",
             "P best", "task"]
    if not wide:
        icols = ["UAV", "m", "D km", "S", "threat", "P", "P best"]
    for col in icols:
        threat.add_column(col, no_wrap=True, justify="left" if col in ("UAV", "task")
                          else "right")
    if d is not None:
        relative_T = relative_capability_T(snapshot)
        for u in d.uavs:
            cells = {
                "UAV": f"{u.sysid}{'*' if u.role == 'leader' else ''}", "m": f"{int(u.m):+d}",
                "D km": f"{u.distance_m / 1000:.2f}",
                **{k: _num(getattr(u, k)) for k in ("Ta", "Tr", "Tv", "Tsd", "S", "threat", "W")},
                "T": _num(relative_T),
                "P": Text(_num(u.P, ".3f"), style=p_style(u.P, release)),
                "P best": Text(_num(u.placeholder_P if math.isfinite(u.placeholder_P)
                                    else u.best_P, ".3f"),
                               style=p_style(u.placeholder_P if math.isfinite(u.placeholder_P)
                                             else u.best_P, release)),
                "task": u.task,
            }
            threat.add_row(*(cells[c] for c in icols))

    n_events = 8 if wide else 4
    lines = [e for e in snapshot.events if e.get("event") in _EVENT_KINDS][-n_events:]
    events = Text()
    for i, e in enumerate(lines):
        detail = e.get("text") or " ".join(f"{k}={v}" for k, v in e.items()
                                           if k not in ("t_s", "event"))
        events.append(("\n" if i else "")
                      + f"{e.get('t_s', 0):7.1f} {e['event']}: {detail}"[: width - 4])
    top: RenderableType
    if wide:
        grid = Table.grid(padding=(0, 2))
        grid.add_row(vehicles, tracks)
        top = grid
    else:
        top = Group(vehicles, tracks)
    return Group(banner, top, threat,
                 Panel(_trust_text(snapshot.trust, wide), title="trust", box=box.ROUNDED,
                       width=min(width, 160)),
                 Panel(events, title="events", box=box.ROUNDED, width=min(width, 160)))


class Dashboard:
    """Renders the latest snapshot at a fixed rate until stopped.

    The rate is for people, so in wall time: ``now`` (seconds) and ``sleep`` default to the
    event loop's; a test injects its own to check the schedule without waiting for it.
    """

    def __init__(self, console: Console | None = None, refresh_hz: float = 4.0, *,
                 now: Callable[[], float] | None = None,
                 sleep: Callable[[float], Awaitable[None]] = asyncio.sleep) -> None:
        self.console = console or Console()
        self.refresh_hz = refresh_hz
        self.snapshot: Snapshot | None = None
        self.frames = 0
        self._now = now
        self._sleep = sleep

    def publish(self, snapshot: Snapshot) -> None:
        """Called by the run each cycle: keep a reference, render nothing."""
        self.snapshot = snapshot

    def frame(self) -> RenderableType:
        if self.snapshot is None:
            return Text("waiting for vehicles...")
        self.frames += 1
        return render(self.snapshot, self.console.width)

    async def run(self) -> None:
        """Render at ``refresh_hz`` until cancelled.

        The frame is built here, from the snapshot as it is between two cycles; laying it out
        and writing it to the terminal happen in a worker thread, so a slow terminal delays
        the next frame, never the planning loop. A late frame is not made up for: the next
        one is a whole period after it.
        """
        now = self._now or asyncio.get_running_loop().time
        period = 1.0 / self.refresh_hz
        with Live(self.frame(), console=self.console, auto_refresh=False,
                  screen=False, transient=False) as live:
            try:
                next_t = now()
                while True:
                    live.update(self.frame())
                    await asyncio.to_thread(live.refresh)
                    next_t = max(next_t + period, now())
                    await self._sleep(next_t - now())
            finally:
                live.update(self.frame(), refresh=True)
