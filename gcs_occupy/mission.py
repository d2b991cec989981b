"""Mission files (TOML): load, validate every field, and build typed objects.

A wrong file raises :class:`MissionError` whose message names the file and the field
(``missions/x.toml: uav[2].speed_mps: must be > 0, got -3``). Distances in the file
carry their unit in the key (``_km``, ``_m``); inside the code everything is SI.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

import numpy as np

from .model import AHPError, ScoringParams, ahp_weights, max_turn_rate

FLAVOURS = ("px4", "ardupilot")
ROLES = ("leader", "wingman")
STARTS = ("airborne", "ground")
TARGET_MOTIONS = ("straight", "turn", "weave", "pursue")
FAULT_KINDS = ("packet_loss", "latency", "link_cut", "vehicle_failure", "gps_fault")
GPS_FAULT_MODES = ("drift", "noise", "frozen", "status")
"""What a GPS fault does to the reported position (``[sim] gps_fault_mode``)."""
TRACK_FILTERS = ("imm", "none")
"""The ground station's target tracking filter (``[planner] track_filter``)."""
DEFAULT_NAV_TAU_S = 1.0
"""The bundled fleet's heading-loop time constant unless ``[sim] nav_tau_s`` says otherwise:
the planner's ``course_lead_s`` assumption (``sim_link.physics.HEADING_TIME_CONSTANT_S``)."""
DEFAULT_TARGET_RATE_HZ = 2.0
"""How often the target is reported (ADS-B) unless ``[sim] target_rate_hz`` says otherwise."""


TARGET_SOURCES = ("adsb", "radar", "both")
"""How the bundled fleet reports the target (``[sim] target_source``): ADSB_VEHICLE from every
vehicle within surveillance range, the MQTT surveillance radar (``sim_link.radar``), or both."""
DEFAULT_RADAR_NAME = "radar"
"""The radar's source name (``[sim] radar_name``): its topics' ``sources/<name>/`` level."""


class MissionError(ValueError):
    """A mission file that cannot be flown; the message names the file and the field."""


class BusUrlError(ValueError):
    """An MQTT broker URL we cannot use (``occupy run --mqtt``, ``[sim] radar_mqtt``)."""


@dataclass(frozen=True)
class BusUrl:
    """An MQTT broker: ``mqtt://[user:pass@]host:port`` or ``mqtts://...``. Parsed here, the
    lowest layer, so the ground station's bus and the bundled fleet's radar read it alike."""

    host: str
    port: int
    username: str | None
    password: str | None
    tls: bool

    def __str__(self) -> str:  # never print the password
        user = f"{self.username}@" if self.username else ""
        return f"{'mqtts' if self.tls else 'mqtt'}://{user}{self.host}:{self.port}"


def parse_bus_url(url: str) -> BusUrl:
    parts = urlsplit(url)
    if parts.scheme not in ("mqtt", "mqtts"):
        raise BusUrlError(f"{url!r}: must start with mqtt:// or mqtts://")
    if not parts.hostname:
        raise BusUrlError(f"{url!r}: no host")
    try:
        port = parts.port or (8883 if parts.scheme == "mqtts" else 1883)
    except ValueError:
        raise BusUrlError(f"{url!r}: bad port") from None
    return BusUrl(parts.hostname, port, unquote(parts.username) if parts.username else None,
                  unquote(parts.password) if parts.password else None,
                  parts.scheme == "mqtts")


class _Table:
    """A TOML table being read: typed getters that name the field, then a check for leftovers."""

    def __init__(self, data: Any, where: str, source: str) -> None:
        self.source = source
        self.where = where
        if not isinstance(data, dict):
            self.fail(f"must be a table, got {type(data).__name__}")
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def path(self, key: str | None = None) -> str:
        if key is None:
            return self.where or "(top level)"
        return f"{self.where}.{key}" if self.where else key

    def fail(self, message: str, key: str | None = None) -> None:
        raise MissionError(f"{self.source}: {self.path(key)}: {message}")

    def _raw(self, key: str, default: Any) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is _REQUIRED:
                self.fail("missing (required)", key)
            return default
        return self.data[key]

    def number(
        self, key: str, default: Any = None, *, gt: float | None = None, ge: float | None = None,
        le: float | None = None, lt: float | None = None,
    ) -> float:
        value = self._raw(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(f"must be a number, got {value!r}", key)
        value = float(value)
        if not math.isfinite(value):
            self.fail(f"must be finite, got {value}", key)
        checks = (
            (gt, ">", gt is not None and value > gt), (ge, ">=", ge is not None and value >= ge),
            (lt, "<", lt is not None and value < lt), (le, "<=", le is not None and value <= le),
        )
        for bound, word, ok in checks:
            if bound is not None and not ok:
                self.fail(f"must be {word} {bound:g}, got {value:g}", key)
        return value

    def integer(
        self, key: str, default: int | None = None, *, ge: int = 0, le: int | None = None
    ) -> int:
        value = self._raw(key, _REQUIRED if default is None else default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(f"must be a whole number, got {value!r}", key)
        if value < ge or (le is not None and value > le):
            upper = f" and <= {le}" if le is not None else ""
            self.fail(f"must be >= {ge}{upper}, got {value}", key)
        return int(value)

    def text(
        self, key: str, default: str | None = None, choices: tuple[str, ...] | None = None
    ) -> str:
        value = self._raw(key, _REQUIRED if default is None else default)
        if not isinstance(value, str):
            self.fail(f"must be a string, got {value!r}", key)
        if choices is not None and value not in choices:
            self.fail(f"must be one of {', '.join(choices)}; got {value!r}", key)
        return str(value)

    def optional_text(self, key: str) -> str | None:
        if key not in self.data:
            self.used.add(key)
            return None
        return self.text(key)

    def vector(
        self, key: str, length: int, default: list[float] | None = None
    ) -> tuple[float, ...]:
        value = self._raw(key, _REQUIRED if default is None else default)
        if (
            not isinstance(value, list) or len(value) != length
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            or not all(math.isfinite(float(v)) for v in value)
        ):
            self.fail(f"must be a list of {length} finite numbers, got {value!r}", key)
        return tuple(float(v) for v in value)

    def matrix(self, key: str, default: list[list[float]] | None = None) -> list[list[float]]:
        value = self._raw(key, _REQUIRED if default is None else default)
        if not isinstance(value, list) or not value or not all(
            isinstance(row, list) and len(row) == len(value)
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
            for row in value
        ):
            self.fail(f"must be a square list of lists of numbers, got {value!r}", key)
        return [[float(v) for v in row] for row in value]

    def table(self, key: str, required: bool = True) -> _Table:
        value = self._raw(key, _REQUIRED if required else {})
        return _Table(value, self.path(key), self.source)

    def tables(self, key: str, required: bool = True) -> Iterator[_Table]:
        value = self._raw(key, _REQUIRED if required else [])
        if not isinstance(value, list):
            self.fail("must be an array of tables ([[...]])", key)
        for i, item in enumerate(value):
            yield _Table(item, f"{self.path(key)}[{i}]", self.source)

    def done(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            more = f" (and {len(unknown) - 1} more)" if len(unknown) > 1 else ""
            self.fail(f"unknown key {unknown[0]!r}{more}")


_REQUIRED = object()


@dataclass(frozen=True)
class Origin:
    lat_deg: float
    lon_deg: float
    alt_m: float


@dataclass(frozen=True)
class Airframe:
    v_min_mps: float
    v_max_mps: float
    accel_max_mps2: float
    bank_max_rad: float
    climb_rate_max_mps: float

    def u_max_radps(self, v_mps: float) -> float:
        return float(max_turn_rate(v_mps, self.bank_max_rad))


@dataclass(frozen=True)
class Side:
    """One side's weapons and sensors."""

    aerial_index: float
    radar_range_m: float
    missile_range_m: float
    missile_off_boresight_rad: float
    kill_probability: float
    missiles: int


@dataclass(frozen=True)
class Uav:
    name: str
    sysid: int
    x_m: float
    y_m: float
    alt_m: float
    theta_rad: float
    speed_mps: float
    role: str
    formation_offset_m: tuple[float, float]
    importance: float
    flavour: str
    start: str


@dataclass(frozen=True)
class Enemy:
    name: str
    icao_address: int
    side: Side
    radar_width_rad: float
    lock_time_s: float
    x_m: float
    y_m: float
    alt_m: float
    theta_rad: float
    speed_mps: float
    bank_max_rad: float
    motion: str
    turn_rate_radps: float
    weave_period_s: float
    track_id: str | None = None  # an MQTT track id naming the target (gcs_occupy.tracks)


@dataclass(frozen=True)
class Weights:
    situation: tuple[float, float, float, float]
    situation_cr: float
    enemy_situation: tuple[float, float, float, float]
    eta1: float
    eta2: float
    eta3: float
    b1: float
    b2: float
    count_exponent_x: float


@dataclass(frozen=True)
class Planner:
    sector_margin_beta: float
    pseudo_range_factor_K: float
    optimal_spacing_m: float
    defense_spread_K: float
    safe_distance_m: float
    p_release: float
    candidate_ranges: int
    candidate_bearings: int
    horizon_s: float
    nav_gain: float
    boundary_layer_rad: float
    rate_hz: float
    setpoint_rate_hz: float
    capture_distance_m: float
    regression_a: float
    # Planner loop (gcs_occupy.planner); defaults keep older callers working.
    carrot_time_s: float = 10.0
    course_lead_s: float = 1.0
    form_up_timeout_s: float = 30.0
    release_interval_s: float = 1.0
    track_timeout_s: float = 5.0
    # The target tracking filter (gcs_occupy.track_filter) and the report noise it assumes.
    track_filter: str = "imm"
    track_sigma_m: float = 30.0
    track_sigma_mps: float = 5.0
    track_latency_s: float = 0.0


@dataclass(frozen=True)
class Realism:
    """Model error the bundled fleet adds to the paper's kinematics (``[sim]`` keys and the
    ``occupy sim`` flags of the same names). Every default leaves the paper's example as
    model-spec 5.1 states it: no roll dynamics, the planner's heading lag, no wind, the
    target reported exactly at 2 Hz. A GPS fault degrades the reported position by default
    (``drift``); ``status`` keeps only its health bits.
    """

    bank_tau_s: float = 0.0
    """Bank-angle first-order time constant (0: the turn rate follows its command at once)."""
    nav_tau_s: float = DEFAULT_NAV_TAU_S
    """Heading loop: commanded turn rate = heading error / this."""
    wind_speed_mps: float = 0.0
    wind_from_deg: float = 0.0
    """Compass direction the steady wind blows from (meteorological, 0 = from the north)."""
    gust_sigma_mps: float = 0.0
    """Gusts per axis: a first-order Gauss-Markov process of this standard deviation."""
    gust_tau_s: float = 10.0
    """The gusts' correlation time."""
    target_sigma_m: float = 0.0
    """Reported target position noise per axis (east, north), metres."""
    target_sigma_mps: float = 0.0
    """Reported target velocity noise per axis, m/s."""
    target_rate_hz: float = DEFAULT_TARGET_RATE_HZ
    """How often the target's position is measured (reports beyond ADS-B's 2 Hz are thinned)."""
    target_latency_s: float = 0.0
    """From measurement to report."""
    target_dropout: float = 0.0
    """Probability that a measurement is never reported."""
    gps_fault_mode: str = "drift"
    gps_fault_sigma_m: float = 50.0
    """``noise``: the reported position's error per axis while the fault lasts."""
    gps_fault_drift_mps: float = 5.0
    """``drift``: the reported position walks off at this speed, in a seeded direction."""

    @property
    def wind_xy_mps(self) -> tuple[float, float]:
        """The steady wind's velocity (east, north), m/s: it blows toward ``from + 180``."""
        fr = math.radians(self.wind_from_deg)
        return (-self.wind_speed_mps * math.sin(fr), -self.wind_speed_mps * math.cos(fr))

    @property
    def windy(self) -> bool:
        return self.wind_speed_mps > 0.0 or self.gust_sigma_mps > 0.0

    def changed(self) -> dict[str, Any]:
        """The keys whose values differ from the defaults, in :data:`REALISM_KEYS` order."""
        default = Realism()
        return {k: getattr(self, k) for k in REALISM_KEYS
                if getattr(self, k) != getattr(default, k)}

    @property
    def target_sensor(self) -> bool:
        """Whether the target's reports differ from the truth sampled at ADS-B's rate."""
        return (self.target_sigma_m > 0.0 or self.target_sigma_mps > 0.0
                or self.target_latency_s > 0.0 or self.target_dropout > 0.0
                or self.target_rate_hz != DEFAULT_TARGET_RATE_HZ)


REALISM_KEYS: dict[str, str] = {
    "bank_tau_s": "bank-angle time constant, s (0: none)",
    "nav_tau_s": f"heading-loop time constant, s (default {DEFAULT_NAV_TAU_S:g}, the planner's)",
    "wind_speed_mps": "steady wind speed, m/s",
    "wind_from_deg": "compass direction the wind blows from, deg",
    "gust_sigma_mps": "gust standard deviation per axis, m/s (Gauss-Markov)",
    "gust_tau_s": "gust correlation time, s",
    "target_sigma_m": "target report position noise per axis, m",
    "target_sigma_mps": "target report velocity noise per axis, m/s",
    "target_rate_hz": f"target measurement rate, Hz (default {DEFAULT_TARGET_RATE_HZ:g})",
    "target_latency_s": "target report latency, s",
    "target_dropout": "probability a target report is lost, 0..1",
    "gps_fault_mode": f"what a GPS fault does to the position: {', '.join(GPS_FAULT_MODES)}",
    "gps_fault_sigma_m": "gps_fault_mode noise: position error per axis, m",
    "gps_fault_drift_mps": "gps_fault_mode drift: speed the position walks off at, m/s",
}
"""The realism keys of ``[sim]``, each with a one-line description (the CLI's help)."""


@dataclass(frozen=True)
class SimSettings:
    physics_rate_hz: float
    telemetry_rate_hz: float
    surveillance_range_m: float
    seed: int
    weapon_channel: int
    realism: Realism = field(default_factory=Realism)
    target_source: str = "adsb"
    """One of :data:`TARGET_SOURCES`: how the bundled fleet reports the target."""
    radar_mqtt: str | None = None
    """The broker the radar publishes to (``occupy sim --radar-mqtt``); ``occupy run`` points
    the bundled fleet's radar at its own ``--mqtt`` broker instead."""
    radar_name: str = DEFAULT_RADAR_NAME

    @property
    def adsb(self) -> bool:
        """Whether the vehicles forward the target as ADSB_VEHICLE."""
        return self.target_source in ("adsb", "both")

    @property
    def radar(self) -> bool:
        """Whether the MQTT surveillance radar reports the target."""
        return self.target_source in ("radar", "both")


@dataclass(frozen=True)
class Fault:
    kind: str
    sysid: int
    start_s: float
    end_s: float
    percent: float
    latency_ms: float
    jitter_ms: float


@dataclass(frozen=True)
class Mission:
    name: str
    description: str
    source: str
    duration_s: float
    origin: Origin
    ours: Side
    airframe: Airframe
    uavs: tuple[Uav, ...]
    enemy: Enemy
    weights: Weights
    planner: Planner
    sim: SimSettings
    faults: tuple[Fault, ...]
    signing_key: str | None

    @property
    def leader(self) -> Uav:
        return next(u for u in self.uavs if u.role == "leader")

    def uav_by_sysid(self, sysid: int) -> Uav:
        for uav in self.uavs:
            if uav.sysid == sysid:
                return uav
        raise KeyError(f"mission {self.name} has no UAV with sysid {sysid}")

    def scoring_params(self) -> ScoringParams:
        """The model's parameters for one scoring cycle."""
        p, w, e = self.planner, self.weights, self.enemy
        return ScoringParams(
            ours_missile_range_m=self.ours.missile_range_m,
            ours_radar_range_m=self.ours.radar_range_m,
            enemy_missile_range_m=e.side.missile_range_m,
            enemy_radar_range_m=e.side.radar_range_m,
            enemy_radar_width_rad=e.radar_width_rad,
            ours_capability_E=self.ours.aerial_index,
            enemy_capability_E=e.side.aerial_index,
            situation_weights=w.situation,
            enemy_situation_weights=w.enemy_situation,
            b1=w.b1, b2=w.b2, eta1=w.eta1, eta2=w.eta2, eta3=w.eta3,
            count_exponent_x=w.count_exponent_x,
            optimal_spacing_m=p.optimal_spacing_m,
            defense_spread_K=p.defense_spread_K,
            safe_distance_m=p.safe_distance_m,
            sector_margin_beta=p.sector_margin_beta,
            pseudo_range_factor_K=p.pseudo_range_factor_K,
            candidate_ranges=p.candidate_ranges,
            candidate_bearings=p.candidate_bearings,
            horizon_s=p.horizon_s,
            p_release=p.p_release,
        )

    def fleet_array(self) -> np.ndarray:
        """Initial fleet state (n, 5): ``(x_m, y_m, theta_rad, v_mps, alt_m)``."""
        return np.array([[u.x_m, u.y_m, u.theta_rad, u.speed_mps, u.alt_m] for u in self.uavs])

    def target_array(self) -> np.ndarray:
        """Initial target state (5,)."""
        e = self.enemy
        return np.array([e.x_m, e.y_m, e.theta_rad, e.speed_mps, e.alt_m])


def _side(t: _Table, missiles_key: str) -> Side:
    radar = t.number("radar_range_km", gt=0) * 1000.0
    missile = t.number("missile_range_km", gt=0) * 1000.0
    if missile >= radar:
        t.fail(f"must be below radar_range_km ({radar / 1000:g}), got {missile / 1000:g}",
               "missile_range_km")
    return Side(
        aerial_index=t.number("aerial_index", gt=0),
        radar_range_m=radar,
        missile_range_m=missile,
        missile_off_boresight_rad=math.radians(
            t.number("missile_off_boresight_deg", 90.0, gt=0, le=180)),
        kill_probability=t.number("kill_probability", 0.8, ge=0, le=1),
        missiles=t.integer(missiles_key, 2, ge=0, le=100),
    )


def _weights_from_matrix(t: _Table, key: str, size: int, default: list[list[float]] | None = None
                         ) -> tuple[tuple[float, ...], float]:
    matrix = t.matrix(key, default)
    if len(matrix) != size:
        t.fail(f"must be {size}x{size}, got {len(matrix)}x{len(matrix)}", key)
    try:
        w, cr = ahp_weights(matrix, name="matrix")
    except AHPError as exc:
        t.fail(str(exc).removeprefix("matrix: "), key)
        raise  # unreachable: fail raises
    return tuple(float(v) for v in w), cr


def _realism(t: _Table, airframe: Airframe, base: Realism) -> Realism:
    """The realism keys of a ``[sim]`` table; absent keys keep ``base``'s values."""
    b = base
    realism = Realism(
        bank_tau_s=t.number("bank_tau_s", b.bank_tau_s, ge=0, le=10),
        nav_tau_s=t.number("nav_tau_s", b.nav_tau_s, gt=0, le=30),
        wind_speed_mps=t.number("wind_speed_mps", b.wind_speed_mps, ge=0),
        wind_from_deg=t.number("wind_from_deg", b.wind_from_deg, ge=-360, le=360),
        gust_sigma_mps=t.number("gust_sigma_mps", b.gust_sigma_mps, ge=0),
        gust_tau_s=t.number("gust_tau_s", b.gust_tau_s, gt=0, le=3600),
        target_sigma_m=t.number("target_sigma_m", b.target_sigma_m, ge=0, le=10_000),
        target_sigma_mps=t.number("target_sigma_mps", b.target_sigma_mps, ge=0, le=500),
        target_rate_hz=t.number("target_rate_hz", b.target_rate_hz, gt=0, le=50),
        target_latency_s=t.number("target_latency_s", b.target_latency_s, ge=0, le=10),
        target_dropout=t.number("target_dropout", b.target_dropout, ge=0, lt=1),
        gps_fault_mode=t.text("gps_fault_mode", b.gps_fault_mode, GPS_FAULT_MODES),
        gps_fault_sigma_m=t.number("gps_fault_sigma_m", b.gps_fault_sigma_m, ge=0, le=100_000),
        gps_fault_drift_mps=t.number("gps_fault_drift_mps", b.gps_fault_drift_mps, ge=0,
                                     le=1000),
    )
    # A wind (with three sigma of gusts) the airframe cannot make headway against.
    worst = realism.wind_speed_mps + 3.0 * realism.gust_sigma_mps
    if worst >= airframe.v_min_mps:
        key = "wind_speed_mps" if realism.wind_speed_mps >= airframe.v_min_mps else \
            "gust_sigma_mps"
        t.fail(f"wind + 3 x gusts ({worst:g} m/s) must be below the airframe's v_min_mps "
               f"({airframe.v_min_mps:g})", key)
    return realism


TARGET_REPORT_KEYS: dict[str, str] = {
    "target_source": f"how the target is reported: {', '.join(TARGET_SOURCES)} (default adsb)",
    "radar_mqtt": "the surveillance radar's MQTT broker, mqtt://[user:pass@]host:port",
    "radar_name": f"the radar's source name, its topics' sources/<name>/ (default "
                  f"{DEFAULT_RADAR_NAME})",
}
"""The ``[sim]`` keys of how the target is reported, each with a one-line description."""


def _target_reports(t: _Table, base: SimSettings | None) -> dict[str, Any]:
    """``target_source``, ``radar_mqtt``, ``radar_name`` of a ``[sim]`` table (absent keys
    keep ``base``'s values)."""
    source = t.text("target_source", base.target_source if base else "adsb", TARGET_SOURCES)
    url = t.optional_text("radar_mqtt") if "radar_mqtt" in t.data else (
        base.radar_mqtt if base else None)
    if url is not None:
        try:
            parse_bus_url(url)
        except BusUrlError as exc:
            t.fail(str(exc), "radar_mqtt")
    name = t.text("radar_name", base.radar_name if base else DEFAULT_RADAR_NAME)
    # One MQTT topic level: no wildcard, no separator, nothing empty.
    if not name or any(ch in name for ch in "/+#") or not name.isprintable():
        t.fail(f"must be one MQTT topic level (no '/', '+', '#'), got {name!r}", "radar_name")
    return {"target_source": source, "radar_mqtt": url, "radar_name": name}


def with_target_reports(mission: Mission, values: Mapping[str, Any], source: str) -> Mission:
    """``mission`` with some of :data:`TARGET_REPORT_KEYS` set (``occupy sim`` flags),
    validated as the loader validates the file."""
    t = _Table(dict(values), "sim", source)
    sim = replace(mission.sim, **_target_reports(t, mission.sim))
    t.done()
    return replace(mission, sim=sim)


def with_realism(mission: Mission, values: Mapping[str, Any], source: str) -> Mission:
    """``mission`` with some of its ``[sim]`` realism keys set (``occupy sim`` flags),
    validated as the loader validates the file: :class:`MissionError` names ``source`` and
    the field. ``values`` maps keys of :data:`REALISM_KEYS` to their values."""
    t = _Table(dict(values), "sim", source)
    realism = _realism(t, mission.airframe, mission.sim.realism)
    t.done()
    return replace(mission, sim=replace(mission.sim, realism=realism))


def parse_mission(data: dict[str, Any], source: str = "<mission>") -> Mission:
    """Validate a parsed TOML document into a :class:`Mission`."""
    top = _Table(data, "", source)

    m = top.table("mission")
    name = m.text("name")
    if not name or not all(ch.isalnum() or ch in "-_." for ch in name):
        m.fail(f"must be letters, digits, '-', '_' or '.', got {name!r}", "name")
    description = m.text("description", "")
    duration = m.number("duration_s", gt=0)
    m.done()

    o = top.table("origin")
    origin = Origin(o.number("lat_deg", ge=-90, le=90), o.number("lon_deg", ge=-180, le=180),
                    o.number("alt_m", 0.0, ge=-500, le=10000))
    o.done()

    s = top.table("ours")
    ours = _side(s, "missiles_per_uav")
    s.done()

    a = top.table("airframe")
    airframe = Airframe(
        v_min_mps=a.number("v_min_mps", gt=0),
        v_max_mps=a.number("v_max_mps", gt=0),
        accel_max_mps2=a.number("accel_max_mps2", gt=0),
        bank_max_rad=math.radians(a.number("bank_max_deg", gt=0, lt=90)),
        climb_rate_max_mps=a.number("climb_rate_max_mps", gt=0),
    )
    if airframe.v_min_mps >= airframe.v_max_mps:
        a.fail(f"must be above v_min_mps ({airframe.v_min_mps:g}), got {airframe.v_max_mps:g}",
               "v_max_mps")
    a.done()

    uavs: list[Uav] = []
    for i, u in enumerate(top.tables("uav")):
        pos = u.vector("position_km", 2)
        speed = u.number("speed_mps", gt=0)
        if not airframe.v_min_mps <= speed <= airframe.v_max_mps:
            u.fail(f"must be within the airframe's {airframe.v_min_mps:g}..{airframe.v_max_mps:g}, "
                   f"got {speed:g}", "speed_mps")
        uavs.append(Uav(
            name=u.text("name", f"UAV{i + 1}"),
            sysid=u.integer("sysid", i + 1, ge=1, le=254),
            x_m=pos[0] * 1000.0, y_m=pos[1] * 1000.0,
            alt_m=u.number("alt_m", ge=0, le=20000),
            theta_rad=math.radians(u.number("heading_deg")),
            speed_mps=speed,
            role=u.text("role", "wingman", ROLES),
            formation_offset_m=tuple(u.vector("formation_offset_m", 2, [0.0, 0.0])),  # type: ignore[arg-type]
            importance=u.number("importance", 1.0, ge=0),
            flavour=u.text("flavour", "px4", FLAVOURS),
            start=u.text("start", "airborne", STARTS),
        ))
        u.done()
    if not uavs:
        top.fail("at least one [[uav]] is required", "uav")
    sysids = [u.sysid for u in uavs]
    dup = next((sid for sid in sysids if sysids.count(sid) > 1), None)
    if dup is not None:
        top.fail(f"sysid {dup} is used twice", "uav")
    leaders = [u.name for u in uavs if u.role == "leader"]
    if len(leaders) != 1:
        top.fail(f"exactly one UAV must have role = \"leader\", got {len(leaders)}", "uav")
    total_importance = sum(u.importance for u in uavs)
    if total_importance <= 0:
        top.fail("importance values must not all be 0", "uav")
    uavs = [
        Uav(**{**u.__dict__, "importance": u.importance / total_importance}) for u in uavs
    ]

    e = top.table("enemy")
    epos = e.vector("position_km", 2)
    enemy = Enemy(
        name=e.text("name", "BANDIT"),
        icao_address=e.integer("icao_address", 0xE0C001, ge=0, le=0xFFFFFF),
        side=_side(e, "missiles"),
        radar_width_rad=math.radians(e.number("radar_width_deg", gt=0, le=360)),
        lock_time_s=e.number("lock_time_s", 4.0, ge=0),
        x_m=epos[0] * 1000.0, y_m=epos[1] * 1000.0,
        alt_m=e.number("alt_m", ge=0, le=20000),
        theta_rad=math.radians(e.number("heading_deg")),
        speed_mps=e.number("speed_mps", gt=0),
        bank_max_rad=math.radians(e.number("bank_max_deg", 75.0, gt=0, lt=90)),
        motion=e.text("motion", "straight", TARGET_MOTIONS),
        turn_rate_radps=math.radians(e.number("turn_rate_deg_s", 0.0)),
        weave_period_s=e.number("weave_period_s", 60.0, gt=0),
        track_id=e.optional_text("track_id"),
    )
    e.done()

    w = top.table("weights")
    situation, situation_cr = _weights_from_matrix(w, "situation_pairwise", 4)
    enemy_situation = situation
    if "enemy_situation_pairwise" in w.data:
        enemy_situation, _ = _weights_from_matrix(w, "enemy_situation_pairwise", 4)
    else:
        w.used.add("enemy_situation_pairwise")
    eta, _ = _weights_from_matrix(w, "objective_pairwise", 2)
    b, _ = _weights_from_matrix(w, "total_pairwise", 2, [[1.0, 1.0], [1.0, 1.0]])
    weights = Weights(
        situation=situation, situation_cr=situation_cr,  # type: ignore[arg-type]
        enemy_situation=enemy_situation,  # type: ignore[arg-type]
        eta1=eta[0], eta2=eta[1], eta3=w.number("eta3", 0.0, ge=0),
        b1=b[0], b2=b[1], count_exponent_x=w.number("count_exponent_x", 1.0, gt=0),
    )
    w.done()

    p = top.table("planner")
    planner = Planner(
        sector_margin_beta=p.number("sector_margin_beta", 1.2, ge=1),
        pseudo_range_factor_K=p.number("pseudo_range_factor_K", 1.0, gt=0),
        optimal_spacing_m=p.number("optimal_spacing_km", gt=0) * 1000.0,
        defense_spread_K=p.number("defense_spread_K", 0.5, gt=0),
        safe_distance_m=p.number("safe_distance_km", gt=0) * 1000.0,
        p_release=p.number("p_release", 0.55, gt=0, le=1),
        candidate_ranges=p.integer("candidate_ranges", 64, ge=2, le=4096),
        candidate_bearings=p.integer("candidate_bearings", 64, ge=4, le=4096),
        horizon_s=p.number("horizon_s", 600.0, gt=0),
        nav_gain=p.number("nav_gain", 3.0, ge=0),
        boundary_layer_rad=p.number("boundary_layer_rad", 0.2, gt=0),
        rate_hz=p.number("rate_hz", 10.0, gt=0, le=100),
        setpoint_rate_hz=p.number("setpoint_rate_hz", 10.0, gt=0, le=100),
        capture_distance_m=p.number("capture_distance_km", 2.0, gt=0) * 1000.0,
        regression_a=p.number("regression_a", 0.1, gt=0),
        carrot_time_s=p.number("carrot_time_s", 10.0, gt=0),
        course_lead_s=p.number("course_lead_s", 1.0, gt=0),
        form_up_timeout_s=p.number("form_up_timeout_s", 30.0, ge=0),
        release_interval_s=p.number("release_interval_s", 1.0, ge=0),
        track_timeout_s=p.number("track_timeout_s", 5.0, gt=0),
        track_filter=p.text("track_filter", "imm", TRACK_FILTERS),
        track_sigma_m=p.number("track_sigma_m", 30.0, gt=0, le=10_000),
        track_sigma_mps=p.number("track_sigma_mps", 5.0, gt=0, le=500),
        track_latency_s=p.number("track_latency_s", 0.0, ge=0, le=5),
    )
    if planner.safe_distance_m >= planner.optimal_spacing_m:
        p.fail("must be below optimal_spacing_km", "safe_distance_km")
    p.done()

    si = top.table("sim", required=False)
    sim = SimSettings(
        physics_rate_hz=si.number("physics_rate_hz", 50.0, gt=0, le=1000),
        telemetry_rate_hz=si.number("telemetry_rate_hz", 10.0, gt=0, le=200),
        surveillance_range_m=si.number("surveillance_range_km", 200.0, gt=0) * 1000.0,
        seed=si.integer("seed", 1),
        weapon_channel=si.integer("weapon_channel", 1, ge=1, le=16),
        realism=_realism(si, airframe, Realism()),
        **_target_reports(si, None),
    )
    si.done()

    faults: list[Fault] = []
    for f in top.tables("fault", required=False):
        kind = f.text("kind", choices=FAULT_KINDS)
        sysid = f.integer("sysid", ge=1, le=254)
        if sysid not in sysids:
            f.fail(f"no UAV has sysid {sysid} (known: {', '.join(map(str, sysids))})", "sysid")
        start = f.number("start_s", 0.0, ge=0)
        if kind == "vehicle_failure" and "end_s" in f.data:
            f.fail("a vehicle failure is permanent: remove end_s", "end_s")
        end = math.inf if kind == "vehicle_failure" else f.number("end_s", duration, ge=0)
        if end < start:
            f.fail(f"must not be before start_s ({start:g})", "end_s")
        faults.append(Fault(
            kind=kind, sysid=sysid, start_s=start, end_s=end,
            percent=f.number("percent", 0.0, ge=0, le=100),
            latency_ms=f.number("latency_ms", 0.0, ge=0),
            jitter_ms=f.number("jitter_ms", 0.0, ge=0),
        ))
        f.done()

    link = top.table("link", required=False)
    signing_key = link.optional_text("signing_key")
    link.done()
    top.done()

    return Mission(
        name=name, description=description, source=source, duration_s=duration, origin=origin,
        ours=ours, airframe=airframe, uavs=tuple(uavs), enemy=enemy, weights=weights,
        planner=planner, sim=sim, faults=tuple(faults), signing_key=signing_key,
    )


def load_mission(path: str | Path) -> Mission:
    """Read and validate a mission file; raises :class:`MissionError` on any problem."""
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise MissionError(f"{source}: cannot read: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise MissionError(f"{source}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise MissionError(f"{source}: not valid TOML: {exc}") from None
    return parse_mission(data, source)
