"""``occupy plot RUN_DIR``: PNGs of a run folder, in the spirit of the paper's Figures 4-6.

Three figures, each a pure function of the loaded run (:class:`RunData`) to a matplotlib
``Figure`` (no pyplot, no display):

* :func:`map_figure` - the engagement map: our trajectories and the target's, the enemy radar
  sector and range at a few chosen moments, pseudo points, the leader's placeholder and best
  points at those moments, release, kill and loss markers; km, equal aspect.
* :func:`p_figure` - P (attack probability) over time per UAV with the 0.5 and ``p_release``
  lines, phase changes and releases.
* :func:`threat_figure` - the target's situation index over each UAV (``threat``), the fleet
  total, and our situation index ``S`` per UAV.

:func:`load_run` reads what a run folder holds, the mission from the folder's own
``mission.toml``, and tolerates a partial run (no report, no events, a truncated last line of
cycles.jsonl) and an older folder without ``mission.toml`` (the mission is then looked up by
name, with a note); anything unusable raises :class:`PlotError` with a one-line message.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only: never open a window, work without $DISPLAY

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Wedge

from .mission import Mission, MissionError, load_mission
from .model._types import FloatArray
from .record import MISSION_FILE

MAP_PNG, P_PNG, THREAT_PNG = "map.png", "p_over_time.png", "threat_over_time.png"
_KILL_TEXT = re.compile(r"^Target .* destroyed", re.IGNORECASE)
_PHASE_TEXT = re.compile(r"^phase (\w+)->(\w+)")
_RUN_DIR_NAME = re.compile(r"^(?P<mission>.+)-\d{8}T\d{6}Z$")  # record.default_run_dir
_PSEUDO_POINTS_PER_UAV = 40  # thinning: enough to show the drift, few enough to read the map
_DPI = 120


class PlotError(Exception):
    """The run folder cannot be plotted; the message says why, on one line."""


@dataclass(frozen=True)
class Geometry:
    """The mission numbers the plots draw; ``source`` says where they came from."""

    enemy_radar_range_m: float
    enemy_radar_width_rad: float
    enemy_missile_range_m: float
    our_missile_range_m: float
    p_release: float
    source: str

    @classmethod
    def from_mission(cls, mission: Mission) -> Geometry:
        e = mission.enemy
        return cls(e.side.radar_range_m, e.radar_width_rad, e.side.missile_range_m,
                   mission.ours.missile_range_m, mission.planner.p_release,
                   f"mission {mission.name}")

    @classmethod
    def defaults(cls, why: str) -> Geometry:
        # The paper's section 6.3 numbers (missions/paper_6_3.toml).
        return cls(8000.0, math.radians(120.0), 4000.0, 3000.0, 0.55,
                   f"defaults: {why}")


@dataclass(frozen=True)
class Release:
    sysid: int
    t_s: float
    hit: bool | None
    range_m: float | None = None
    P: float | None = None


@dataclass
class RunData:
    """What a run folder holds, as plain arrays over the planning cycles."""

    folder: Path
    mission_name: str
    outcome: str
    geometry: Geometry
    t_s: FloatArray
    phase: list[str]
    leader: list[int | None]
    sysids: list[int]
    names: dict[int, str]
    xy_m: dict[int, FloatArray]  # (n, 2), NaN where the UAV was not reported
    target: FloatArray  # (n, 4) x, y, theta, v; NaN where unknown
    series: dict[str, dict[int, FloatArray]]  # "P", "threat", "S" -> sysid -> (n,)
    pseudo_xy_m: dict[int, FloatArray]  # (n, 2)
    placeholder_xy_m: dict[int, FloatArray]
    best_xy_m: dict[int, FloatArray]
    releases: list[Release]
    kill_t_s: float | None
    losses: list[tuple[int, float, str]]  # sysid, t_s, cause
    skipped_lines: int = 0
    notes: list[str] = field(default_factory=list)
    mission_note: str | None = None  # where the mission came from, when that is news

    @property
    def phase_changes(self) -> list[tuple[float, str]]:
        """(time, new phase) for every cycle whose phase differs from the one before."""
        return [(float(self.t_s[i]), self.phase[i]) for i in range(1, len(self.phase))
                if self.phase[i] != self.phase[i - 1]]

    def index_at(self, t_s: float) -> int:
        """The last cycle at or before ``t_s`` (the first cycle for earlier times)."""
        return max(int(np.searchsorted(self.t_s, t_s, side="right")) - 1, 0)


# -- loading --------------------------------------------------------------------------------
def _read_jsonl(path: Path) -> tuple[list[dict[str, Any]], int]:
    """Objects of a JSON-lines file and how many lines were skipped (a run killed mid-write
    leaves a partial last line)."""
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise PlotError(f"cannot read {path}: {exc.strerror or exc}") from None
    rows: list[dict[str, Any]] = []
    skipped = 0
    for line in text.splitlines():
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError:
            skipped += 1
            continue
        if isinstance(obj, dict):
            rows.append(obj)
        else:
            skipped += 1
    return rows, skipped


def _num(value: Any) -> float:
    """A recorded number, NaN for null (NaN/inf were written as null) or anything else."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return math.nan
    return float(value)


def _hit(value: Any) -> bool | None:
    return value if isinstance(value, bool) else None


def _point(value: Any) -> tuple[float, float]:
    if isinstance(value, list) and len(value) >= 2:
        return _num(value[0]), _num(value[1])
    return math.nan, math.nan


def _load(path: Path) -> tuple[Mission | None, Geometry]:
    """A mission file's plots geometry; defaults (saying why) when it cannot be read."""
    try:
        mission = load_mission(path)
    except MissionError:
        return None, Geometry.defaults(f"{path} is not a valid mission")
    return mission, Geometry.from_mission(mission)


def _find_mission(name: str, folder: Path, mission_file: Path | None
                  ) -> tuple[Mission | None, Geometry, str | None]:
    """The run's mission, its geometry and a note for the reader (None: nothing to say).

    ``--mission`` if given (a bad file is then an error), else the run folder's own copy
    (``mission.toml``, written by every run since runs keep what they flew). An older folder
    without one: ``missions/<name>.toml`` beside the working directory, the run folder or the
    package, else stated defaults, and a note that says so.
    """
    if mission_file is not None:
        try:
            given = load_mission(mission_file)
        except MissionError as exc:
            raise PlotError(str(exc)) from None
        return given, Geometry.from_mission(given), None
    own = folder / MISSION_FILE
    if own.is_file():
        mission, geometry = _load(own)
        return mission, geometry, None if mission is not None else geometry.source
    older = f"no {MISSION_FILE} in the run folder (recorded before runs kept their mission)"
    for base in (Path.cwd(), folder.resolve().parent, Path(__file__).resolve().parent):
        path = base / "missions" / f"{name}.toml"  # the last: the package's shipped missions
        if path.is_file():
            mission, geometry = _load(path)
            return mission, geometry, f"{older}: geometry from {path}"
    return None, Geometry.defaults(f"no missions/{name}.toml found"), (
        f"{older}: the paper's default geometry (no missions/{name}.toml found)")


def load_run(folder: Path, mission_file: Path | None = None) -> RunData:
    """Read a run folder; raises :class:`PlotError` when there is nothing to plot."""
    if not folder.is_dir():
        raise PlotError(f"{folder}: not a directory")
    cycles_path = folder / "cycles.jsonl"
    if not cycles_path.is_file():
        raise PlotError(f"{folder}: not a run folder (no cycles.jsonl)")
    rows, skipped = _read_jsonl(cycles_path)
    cycles = [r for r in rows if isinstance(r.get("t_s"), int | float)
              and isinstance(r.get("uavs") or {}, dict)
              and isinstance(r.get("vehicles") or {}, dict)]
    skipped += len(rows) - len(cycles)
    if not cycles:
        raise PlotError(f"{cycles_path}: no complete planning cycle to plot")
    cycles.sort(key=lambda r: float(r["t_s"]))
    events: list[dict[str, Any]] = []
    notes: list[str] = []
    if (folder / "events.jsonl").is_file():
        events, ev_skipped = _read_jsonl(folder / "events.jsonl")
        skipped += ev_skipped
    else:
        notes.append("no events.jsonl")
    report: dict[str, Any] = {}
    if (folder / "report.json").is_file():
        try:
            loaded = json.loads((folder / "report.json").read_text(encoding="utf-8"))
            report = loaded if isinstance(loaded, dict) else {}
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            notes.append("report.json unreadable")
    else:
        notes.append("no report.json (unfinished run?)")

    match = _RUN_DIR_NAME.match(folder.resolve().name)
    name = str(report.get("mission") or (match.group("mission") if match else "unknown"))
    mission, geometry, mission_note = _find_mission(name, folder, mission_file)
    if mission_note is not None and not (folder / MISSION_FILE).is_file():
        notes.append(f"no {MISSION_FILE}")

    n = len(cycles)
    t = np.array([float(r["t_s"]) for r in cycles])
    sysids = sorted({int(s) for r in cycles
                     for s in (*(r.get("uavs") or {}), *(r.get("vehicles") or {}))
                     if str(s).isdigit()})
    names = {s: f"UAV {s}" for s in sysids}
    if mission is not None:
        for u in mission.uavs:
            if u.sysid in names:
                names[u.sysid] = f"{u.name} ({u.sysid})"

    def blank(width: int = 0) -> FloatArray:
        return np.full((n, width) if width else n, math.nan)

    xy = {s: blank(2) for s in sysids}
    pseudo = {s: blank(2) for s in sysids}
    placeholder = {s: blank(2) for s in sysids}
    best = {s: blank(2) for s in sysids}
    series = {k: {s: blank() for s in sysids} for k in ("P", "threat", "S")}
    target = blank(4)
    for i, r in enumerate(cycles):
        for key, vehicle in (r.get("vehicles") or {}).items():
            if str(key).isdigit() and isinstance(vehicle, list) and len(vehicle) >= 2:
                xy[int(key)][i] = _point(vehicle)
        for key, u in (r.get("uavs") or {}).items():
            if not (str(key).isdigit() and isinstance(u, dict)):
                continue
            s = int(key)
            for k, per_uav in series.items():
                per_uav[s][i] = _num(u.get(k))
            pseudo[s][i] = _point(u.get("pseudo_point"))
            placeholder[s][i] = _point(u.get("placeholder"))
            best[s][i] = _point(u.get("best_point"))
        tgt = r.get("target")
        if isinstance(tgt, list) and len(tgt) >= 4:
            target[i] = [_num(v) for v in tgt[:4]]
    if np.isnan(target[:, 0]).all():
        notes.append("no target positions recorded")

    releases, kill_t, losses = _outcome_events(events, report, cycles)
    return RunData(
        folder=folder, mission_name=name, outcome=str(report.get("outcome") or "unfinished"),
        geometry=geometry, t_s=t, phase=[str(r.get("phase", "?")) for r in cycles],
        leader=[r["leader"] if isinstance(r.get("leader"), int) else None for r in cycles],
        sysids=sysids, names=names, xy_m=xy, target=target, series=series, pseudo_xy_m=pseudo,
        placeholder_xy_m=placeholder, best_xy_m=best, releases=releases, kill_t_s=kill_t,
        losses=losses, skipped_lines=skipped, notes=notes, mission_note=mission_note)


def _outcome_events(events: list[dict[str, Any]], report: dict[str, Any],
                    cycles: list[dict[str, Any]],
                    ) -> tuple[list[Release], float | None, list[tuple[int, float, str]]]:
    """Releases (with their final verdict), kill time and losses.

    The report has the final word when there is one; a killed run has only events, where a
    ``release`` is judged later by ``release_judged``; without either, the planner's release
    requests in cycles.jsonl are used (verdict unknown).
    """
    releases: list[Release] = []
    if isinstance(report.get("releases"), list):
        releases = [Release(r["sysid"], _num(r.get("t_s")), _hit(r.get("hit")),
                            _num(r.get("range_m")), _num(r.get("P")))
                    for r in report["releases"]
                    if isinstance(r, dict) and isinstance(r.get("sysid"), int)]
    if not releases:
        pending: list[Release] = []
        for ev in events:
            kind, sysid = ev.get("event"), ev.get("sysid")
            if not isinstance(sysid, int):
                continue
            if kind == "release":
                pending.append(Release(sysid, _num(ev.get("t_s")), _hit(ev.get("hit")),
                                       _num(ev.get("range_m")), _num(ev.get("P"))))
            elif kind == "release_judged":
                for j in range(len(pending) - 1, -1, -1):
                    if pending[j].sysid == sysid and pending[j].hit is None:
                        r = pending[j]
                        pending[j] = Release(r.sysid, r.t_s, bool(ev.get("hit")), r.range_m, r.P)
                        break
        releases = pending
    if not releases:
        releases = [Release(r["sysid"], float(c["t_s"]), None, _num(r.get("range_m")),
                            _num(r.get("P")))
                    for c in cycles for r in (c.get("releases") or [])
                    if isinstance(r, dict) and isinstance(r.get("sysid"), int)]
    releases = [r for r in releases if math.isfinite(r.t_s)]

    kill_t = _num(report.get("kill_t_s"))
    if not math.isfinite(kill_t):
        kill_t = next((_num(ev.get("t_s")) for ev in events if ev.get("event") == "statustext"
                       and _KILL_TEXT.search(str(ev.get("text", "")))), math.nan)

    losses: list[tuple[int, float, str]] = []
    if isinstance(report.get("losses"), list):
        losses = [(x["sysid"], _num(x.get("t_s")), str(x.get("cause", "lost")))
                  for x in report["losses"]
                  if isinstance(x, dict) and isinstance(x.get("sysid"), int)]
    else:
        seen: set[int] = set()
        for ev in events:
            if ev.get("event") == "link_lost" and isinstance(ev.get("sysid"), int) \
                    and ev["sysid"] not in seen:
                seen.add(ev["sysid"])
                losses.append((ev["sysid"], _num(ev.get("t_s")), "link_lost"))
    return releases, (kill_t if math.isfinite(kill_t) else None), losses


# -- drawing helpers ------------------------------------------------------------------------
def _colours(run: RunData) -> dict[int, Any]:
    cmap = matplotlib.colormaps["tab10"]
    return {s: cmap(i % 10) for i, s in enumerate(run.sysids)}


def _main_leader(run: RunData) -> int | None:
    leaders = [x for x in run.leader if x is not None]
    return max(set(leaders), key=leaders.count) if leaders else None


def _moments(run: RunData) -> list[tuple[str, int]]:
    """Up to four labelled cycle indices with a known target: start, OCCUPY, first release,
    end. A moment is dropped when the target was within half a radar range of where it
    was at an earlier one (the wedges would sit on top of each other)."""
    known = np.flatnonzero(np.isfinite(run.target[:, 0]))
    if known.size == 0:
        return []
    wanted: list[tuple[str, float]] = [("start", float(run.t_s[known[0]]))]
    occupy = next((t for t, p in run.phase_changes if p == "OCCUPY"), None)
    if occupy is not None:
        wanted.append(("OCCUPY", occupy))
    if run.releases:
        wanted.append(("1st release", min(r.t_s for r in run.releases)))
    wanted.append(("end", float(run.t_s[known[-1]])))
    min_apart_m = 0.5 * run.geometry.enemy_radar_range_m
    out: list[tuple[str, int]] = []
    for label, t in wanted:
        i = run.index_at(t)
        if not math.isfinite(run.target[i, 0]):  # nearest cycle with a target
            i = int(known[np.argmin(np.abs(known - i))])
        if all(math.dist(run.target[i, :2], run.target[j, :2]) > min_apart_m for _, j in out):
            out.append((label, i))
    return out


def _last_xy_before(xy: FloatArray, run: RunData, t_s: float) -> tuple[float, float] | None:
    idx = run.index_at(t_s)
    finite = np.flatnonzero(np.isfinite(xy[: idx + 1, 0]))
    if finite.size == 0:
        finite = np.flatnonzero(np.isfinite(xy[:, 0]))
        if finite.size == 0:
            return None
    j = int(finite[-1])
    return float(xy[j, 0]), float(xy[j, 1])


def _thin(points: FloatArray, count: int) -> FloatArray:
    finite = points[np.isfinite(points).all(axis=1)]
    step = max(len(finite) // count, 1)
    return finite[::step]


def _km(a: FloatArray) -> FloatArray:
    return a / 1000.0


def _title(run: RunData, what: str) -> str:
    extra = f", kill at {run.kill_t_s:.1f} s" if run.kill_t_s is not None else ""
    return f"{run.mission_name}: {what} - outcome {run.outcome}{extra}"


# -- the figures ----------------------------------------------------------------------------
def map_figure(run: RunData) -> Figure:
    """The engagement map (paper Figures 4-6): trajectories, sectors, points, markers."""
    fig = Figure(figsize=(11, 9.5), dpi=_DPI, layout="constrained")
    ax: Axes = fig.add_subplot()
    colours = _colours(run)
    leader = _main_leader(run)
    g = run.geometry
    moments = _moments(run)
    shades = matplotlib.colormaps["Greys"](np.linspace(0.35, 0.85, max(len(moments), 1)))

    for (label, i), shade in zip(moments, shades, strict=False):
        x, y, theta = (float(v) for v in run.target[i, :3])
        half_deg = math.degrees(g.enemy_radar_width_rad) / 2.0
        heading_deg = math.degrees(theta) if math.isfinite(theta) else 0.0
        ax.add_patch(Wedge((x / 1000, y / 1000), g.enemy_radar_range_m / 1000,
                           heading_deg - half_deg, heading_deg + half_deg, facecolor="red",
                           alpha=0.10, edgecolor="red", linewidth=0.8))
        ax.add_patch(Circle((x / 1000, y / 1000), g.enemy_radar_range_m / 1000, fill=False,
                            linestyle="--", linewidth=0.7, edgecolor=shade))
        ax.annotate(f"{label}\nt={run.t_s[i]:.0f} s", (x / 1000, y / 1000),
                    xytext=(8, -18), textcoords="offset points", fontsize=7, color="0.2",
                    bbox=dict(boxstyle="round,pad=0.2", facecolor="white", alpha=0.7,
                              edgecolor="none"))
        lead_id = run.leader[i]
        if lead_id in run.placeholder_xy_m:
            px, py = run.placeholder_xy_m[lead_id][i]
            bx, by = run.best_xy_m[lead_id][i]
            if math.isfinite(px):
                ax.plot(px / 1000, py / 1000, marker="D", markersize=7, color=colours[lead_id],
                        markeredgecolor="black", linestyle="none", zorder=5)
            if math.isfinite(bx):
                ax.plot(bx / 1000, by / 1000, marker="P", markersize=8, color=colours[lead_id],
                        markeredgecolor="black", linestyle="none", zorder=5)

    for s in run.sysids:
        c = colours[s]
        pts = _thin(run.pseudo_xy_m[s], _PSEUDO_POINTS_PER_UAV)
        ax.plot(_km(pts[:, 0]), _km(pts[:, 1]), ".", markersize=3, color=c, alpha=0.5)
        xy = run.xy_m[s]
        is_leader = s == leader
        ax.plot(_km(xy[:, 0]), _km(xy[:, 1]), color=c, linewidth=2.4 if is_leader else 1.4,
                label=run.names[s] + (" - leader" if is_leader else ""))
        finite = np.flatnonzero(np.isfinite(xy[:, 0]))
        if finite.size:
            ax.plot(*_km(xy[finite[0]]), marker="o", color=c, markersize=5)
            ax.plot(*_km(xy[finite[-1]]), marker="^" if is_leader else "s", color=c,
                    markersize=9 if is_leader else 6, markeredgecolor="black")

    tgt = run.target
    ax.plot(_km(tgt[:, 0]), _km(tgt[:, 1]), color="black", linewidth=1.8, label="target")
    tf = np.flatnonzero(np.isfinite(tgt[:, 0]))
    if tf.size:
        ax.plot(*_km(tgt[tf[-1], :2]), marker=">", color="black", markersize=7)

    for r in run.releases:
        p = _last_xy_before(run.xy_m.get(r.sysid, np.full((1, 2), math.nan)), run, r.t_s)
        if p is None:
            continue
        style: dict[str, Any] = (
            dict(marker="o", markersize=9, fillstyle="none", markeredgewidth=2)  # unjudged
            if r.hit is None else dict(marker="*", markersize=16, markeredgecolor="black")
            if r.hit else dict(marker="x", markersize=11, markeredgewidth=2.5))
        ax.plot(p[0] / 1000, p[1] / 1000, linestyle="none", color=colours.get(r.sysid, "k"),
                zorder=6, **style)
    if run.kill_t_s is not None and tf.size:
        kp = _last_xy_before(tgt[:, :2], run, run.kill_t_s)
        if kp is not None:
            ax.plot(kp[0] / 1000, kp[1] / 1000, marker="X", markersize=16, color="red",
                    markeredgecolor="black", linestyle="none", zorder=7)
    for sysid, t_lost, _cause in run.losses:
        lp = _last_xy_before(run.xy_m.get(sysid, np.full((1, 2), math.nan)), run, t_lost)
        if lp is not None:
            ax.plot(lp[0] / 1000, lp[1] / 1000, marker="$\u2620$", markersize=16,
                    color=colours.get(sysid, "k"), linestyle="none", zorder=7)

    # Legend entries for the markers, one each, only for what this run has.
    hits = {r.hit for r in run.releases}
    sector = (f"enemy radar sector {math.degrees(g.enemy_radar_width_rad):.0f}°, "
              f"{g.enemy_radar_range_m / 1000:g} km")
    if not g.source.startswith("mission "):
        sector += "\n(" + g.source + ")"
    wanted: list[tuple[bool, Any]] = [
        (True, Line2D([], [], color="black", marker=".", linestyle="none",
                      label="pseudo points")),
        (True, Line2D([], [], color="0.5", marker="D", markeredgecolor="black",
                      linestyle="none", label="leader's placeholder point")),
        (True, Line2D([], [], color="0.5", marker="P", markeredgecolor="black",
                      linestyle="none", label="leader's best point")),
        (bool(moments), Wedge((0, 0), 1, 0, 1, facecolor="red", alpha=0.15, edgecolor="red",
                              label=sector)),
        (True in hits, Line2D([], [], color="0.4", marker="*", markersize=12,
                              linestyle="none", label="release: hit")),
        (False in hits, Line2D([], [], color="0.4", marker="x", markersize=9,
                               markeredgewidth=2, linestyle="none", label="release: miss")),
        (None in hits, Line2D([], [], color="0.4", marker="o", fillstyle="none",
                              markersize=9, linestyle="none", label="release: not judged")),
        (run.kill_t_s is not None, Line2D([], [], color="red", marker="X", markersize=12,
                                          markeredgecolor="black", linestyle="none",
                                          label="target destroyed")),
        (bool(run.losses), Line2D([], [], color="0.3", marker="$\u2620$", markersize=12,
                                  linestyle="none", label="UAV lost")),
    ]
    extra = [handle for keep, handle in wanted if keep]
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + extra, loc="best", fontsize=8, framealpha=0.85)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x east (km)")
    ax.set_ylabel("y north (km)")
    ax.grid(True, linewidth=0.4, alpha=0.6)
    ax.set_title(_title(run, "engagement map"))
    _footnote(fig, run)
    return fig


def _footnote(fig: Figure, run: RunData) -> None:
    text = f"{run.folder.name} - geometry: {run.geometry.source}"
    notes = [*run.notes]
    if run.skipped_lines:
        notes.append(f"{run.skipped_lines} unreadable line(s) skipped")
    if notes:
        text += " - " + "; ".join(notes)
    fig.text(0.01, 0.002, text, fontsize=7, color="0.35", ha="left", va="bottom")


def _phase_lines(ax: Axes, run: RunData) -> None:
    for t, phase in run.phase_changes:
        ax.axvline(t, color="0.45", linestyle=":", linewidth=1)
        ax.text(t, 1.0, f" {phase}", transform=ax.get_xaxis_transform(), rotation=90,
                va="top", ha="left", fontsize=7, color="0.3")


def p_figure(run: RunData) -> Figure:
    """P per UAV over time with the 0.5 and P_release lines, phase changes and releases."""
    fig = Figure(figsize=(11, 5.5), dpi=_DPI, layout="constrained")
    ax: Axes = fig.add_subplot()
    colours = _colours(run)
    for s in run.sysids:
        ax.plot(run.t_s, run.series["P"][s], color=colours[s], linewidth=1.4,
                label=run.names[s])
    ax.axhline(0.5, color="0.4", linestyle="--", linewidth=1, label="P = 0.5")
    ax.axhline(run.geometry.p_release, color="red", linestyle="--", linewidth=1,
               label=f"P_release = {run.geometry.p_release:g}")
    for r in run.releases:
        if r.sysid not in run.series["P"]:
            continue
        p = r.P if r.P is not None and math.isfinite(r.P) else \
            float(run.series["P"][r.sysid][run.index_at(r.t_s)])
        marker = "o" if r.hit is None else "*" if r.hit else "x"
        ax.plot(r.t_s, p, marker=marker, markersize=13 if marker == "*" else 9,
                color=colours[r.sysid], markeredgecolor="black" if marker == "*" else None,
                linestyle="none", zorder=5)
    _phase_lines(ax, run)
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("P (attack probability)")
    ax.set_ylim(-0.02, 1.05)
    ax.grid(True, linewidth=0.4, alpha=0.6)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)  # keep data clear
    ax.set_title(_title(run, "P over time (* hit, x miss, o unjudged release)"))
    _footnote(fig, run)
    return fig


def threat_figure(run: RunData) -> Figure:
    """Threat (the target's situation index over each UAV) and the fleet total; S dashed."""
    fig = Figure(figsize=(11, 5.5), dpi=_DPI, layout="constrained")
    ax: Axes = fig.add_subplot()
    colours = _colours(run)
    threats = np.array([run.series["threat"][s] for s in run.sysids]).reshape(
        len(run.sysids), len(run.t_s))
    for s in run.sysids:
        ax.plot(run.t_s, run.series["threat"][s], color=colours[s], linewidth=1.4,
                label=f"threat over {run.names[s]}")
        ax.plot(run.t_s, run.series["S"][s], color=colours[s], linewidth=1, linestyle="--",
                label=f"S of {run.names[s]}")
    any_threat = np.isfinite(threats).any(axis=0)
    total = np.where(any_threat, np.nansum(np.where(np.isfinite(threats), threats, 0.0),
                                           axis=0), math.nan)
    ax.plot(run.t_s, total, color="black", linewidth=2, label="fleet total threat")
    _phase_lines(ax, run)
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("situation index")
    ax.grid(True, linewidth=0.4, alpha=0.6)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8)
    ax.set_title(_title(run, "threat over time"))
    _footnote(fig, run)
    return fig


def _figures(run: RunData) -> Iterator[tuple[str, Figure]]:
    yield MAP_PNG, map_figure(run)
    yield P_PNG, p_figure(run)
    yield THREAT_PNG, threat_figure(run)


def write_plots(run: RunData, out_dir: Path) -> list[Path]:
    """Write the three PNGs into ``out_dir`` (created); returns their paths."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PlotError(f"cannot create {out_dir}: {exc.strerror or exc}") from None
    written = []
    for name, fig in _figures(run):
        path = out_dir / name
        try:
            fig.savefig(path)
        except OSError as exc:
            raise PlotError(f"cannot write {path}: {exc.strerror or exc}") from None
        written.append(path)
    return written
