"""Fleet kinematics: the fixed-wing model of model-spec.md 5.1 as a pure ``step(dt)``.

State is plain numpy arrays, one entry per vehicle (shape ``(n,)``), in the planning
frame (ENU metres about the mission origin, math heading ``theta`` CCW from east).
``alt_m`` is metres above the mission origin. Nothing here knows about MAVLink, sockets
or clocks; the autopilot emulation writes guidance commands into the ``cmd_*`` arrays
and :meth:`FleetState.step` advances the whole fleet at once.

Guidance modes (``mode`` array):

- ``IDLE``: on the ground, stationary (or rolling out to a stop); in the air the same
  as ``COURSE`` with the current heading.
- ``COURSE``: hold ``cmd_course_rad`` at ``cmd_speed_mps`` (a velocity target).
- ``POINT``: head straight at ``(cmd_x_m, cmd_y_m)`` until it is reached (within
  ``ARRIVE_S`` of flight), then loiter around it on a circle of ``cmd_radius_m`` (at least
  the turn radius), direction ``cmd_dir`` (+1 CCW, -1 CW). A point moved by more than that
  distance is a new point, not yet reached: a carrot kept ahead is never reached.
- ``CARROT``: head straight at the point, and once within ``cmd_radius_m`` of it fly
  ``cmd_course_rad`` (position + velocity target: a lead point plus a course).
- ``TAKEOFF``: ground roll at the acceleration limit up to ``v_min``, then climb out on
  the runway heading at the climb limit to ``cmd_alt_m``.
- ``LAND``: descend on the current course at the sink limit, touch down, roll out.

Altitude tracks ``cmd_alt_m`` with a first-order lag (``ALT_TAU_S``) and the climb-rate
limit. Destroyed vehicles (``alive`` False) are frozen and no longer integrated.

Realism (``mission.sim.realism``, all off by default; :class:`sim_link.scene.Scene` sets the
wind every step):

- the heading loop's time constant ``nav_tau_s`` (the planner assumes
  :data:`HEADING_TIME_CONSTANT_S`);
- roll dynamics: with ``bank_tau_s > 0`` the bank angle follows the bank of the commanded
  turn rate through a first-order lag, and the vehicle turns at ``g tan(bank) / V``;
- wind: ``wind_xy_mps`` (per vehicle, steady plus gusts) adds to the ground velocity of an
  airborne vehicle, whose ``v_mps`` is then its airspeed and ``theta_rad`` its heading; the
  autopilot flies its desired course over the ground with a wind-triangle correction for
  ``wind_est_xy_mps`` (its estimate of the steady wind), so gusts still push it about.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcs_occupy.mission import DEFAULT_NAV_TAU_S, Mission
from gcs_occupy.model import GRAVITY_MPS2, max_turn_rate
from gcs_occupy.model.frames import TWO_PI

IDLE, COURSE, POINT, CARROT, TAKEOFF, LAND = range(6)
MODE_NAMES = ("IDLE", "COURSE", "POINT", "CARROT", "TAKEOFF", "LAND")

ALT_TAU_S = 3.0
"""First-order lag of altitude on its setpoint, seconds."""
HEADING_TIME_CONSTANT_S = DEFAULT_NAV_TAU_S
"""Heading loop: turn rate = heading error / this, up to the turn-rate limit, unless the
mission's ``[sim] nav_tau_s`` says otherwise. The planner's ``course_lead_s`` assumes the same
law (a course ``theta + u tau`` ahead makes the autopilot turn at ``u``)."""
LOITER_GAIN = 2.0
"""How sharply the loiter law converges on its circle."""
TURN_RADIUS_MARGIN = 1.1
"""A loiter circle is at least this times the turn radius at the current speed."""
ARRIVE_S = 2.0
"""A position target is reached within this many seconds of flight; until then the vehicle
heads straight at it (as ArduPlane and PX4 navigate to a point), after it loiters."""
PX4_LOITER_RADIUS_M = 80.0
"""PX4's NAV_LOITER_RAD default: the loiter radius and carrot capture distance of a PX4
position target."""
MIN_TARGET_SPEED_MPS = 0.1
"""A velocity target slower than this carries no course (and no speed)."""

FloatArray = np.ndarray

_SMALL_FLEET = 8
"""Up to this many vehicles a step can run on Python floats (:meth:`FleetState._step_floats`):
numpy's per-call cost is most of a small fleet's step."""
_FLOAT_MODES = frozenset((CARROT, COURSE))


@dataclass
class UnicycleRow:
    """One extra unicycle integrated with the fleet (see :meth:`FleetState.step`)."""

    state: tuple[float, float, float, float]  # x, y, theta, v
    speed_cmd: float
    turn_rate_cmd: float
    v_min: float
    v_max: float
    a_max: float
    u_max: float
    wind_xy_mps: tuple[float, float] = (0.0, 0.0)
    """Added to its ground velocity when the fleet has a wind (``FleetState.wind_xy_mps``)."""


@dataclass
class FleetState:
    """The whole fleet's kinematic state and guidance commands, one entry per vehicle."""

    x_m: FloatArray
    y_m: FloatArray
    theta_rad: FloatArray
    v_mps: FloatArray
    alt_m: FloatArray
    climb_mps: FloatArray
    turn_rate_radps: FloatArray
    on_ground: np.ndarray
    alive: np.ndarray
    ground_alt_m: FloatArray
    # Limits (per vehicle so parameters can change them).
    v_min_mps: FloatArray
    v_max_mps: FloatArray
    accel_max_mps2: FloatArray
    bank_max_rad: FloatArray
    climb_max_mps: FloatArray
    # Guidance commands.
    mode: np.ndarray
    cmd_speed_mps: FloatArray
    cmd_course_rad: FloatArray
    cmd_x_m: FloatArray
    cmd_y_m: FloatArray
    cmd_radius_m: FloatArray
    cmd_dir: FloatArray
    cmd_alt_m: FloatArray
    arrived: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    """Whether the current position target has been reached (POINT mode loiters then)."""
    distance_m: FloatArray = field(default_factory=lambda: np.zeros(0))
    """Distance flown so far, per vehicle (for the battery model)."""
    nav_tau_s: float = HEADING_TIME_CONSTANT_S
    """Heading loop time constant: commanded turn rate = heading error / this."""
    bank_tau_s: float = 0.0
    """Bank-angle time constant; 0: the turn rate follows its command at once."""
    bank_angle_rad: FloatArray = field(default_factory=lambda: np.zeros(0))
    """The bank angle (positive: turning counter-clockwise), integrated when
    ``bank_tau_s > 0``."""
    wind_xy_mps: FloatArray | None = None
    """(n, 2) wind at each vehicle, east and north, m/s; None: calm."""
    wind_est_xy_mps: tuple[float, float] | None = None
    """The autopilots' estimate of the steady wind (east, north), which their course
    keeping corrects for; None: no correction."""
    _tan_bank: tuple[list[float], list[float]] | None = field(default=None, repr=False,
                                                              compare=False)
    """tan(bank_max_rad) as the float step last took it, with the banks it was taken of."""

    @property
    def n(self) -> int:
        return int(self.x_m.shape[0])

    @classmethod
    def empty(cls, n: int) -> FleetState:
        z = np.zeros(n)
        return cls(
            x_m=z.copy(), y_m=z.copy(), theta_rad=z.copy(), v_mps=z.copy(), alt_m=z.copy(),
            climb_mps=z.copy(), turn_rate_radps=z.copy(), on_ground=np.zeros(n, bool),
            alive=np.ones(n, bool), ground_alt_m=z.copy(),
            v_min_mps=np.full(n, 10.0), v_max_mps=np.full(n, 30.0),
            accel_max_mps2=np.full(n, 3.0), bank_max_rad=np.full(n, math.radians(45)),
            climb_max_mps=np.full(n, 5.0), mode=np.full(n, COURSE, dtype=np.int64),
            cmd_speed_mps=z.copy(), cmd_course_rad=z.copy(), cmd_x_m=z.copy(),
            cmd_y_m=z.copy(), cmd_radius_m=z.copy(), cmd_dir=np.ones(n), cmd_alt_m=z.copy(),
            arrived=np.zeros(n, bool), distance_m=z.copy(), bank_angle_rad=z.copy(),
        )

    @classmethod
    def from_mission(cls, mission: Mission) -> FleetState:
        """Each UAV as its mission says: airborne at speed and heading, or on the ground."""
        n = len(mission.uavs)
        s = cls.empty(n)
        af = mission.airframe
        s.v_min_mps[:] = af.v_min_mps
        s.v_max_mps[:] = af.v_max_mps
        s.accel_max_mps2[:] = af.accel_max_mps2
        s.bank_max_rad[:] = af.bank_max_rad
        s.climb_max_mps[:] = af.climb_rate_max_mps
        s.nav_tau_s = mission.sim.realism.nav_tau_s
        s.bank_tau_s = mission.sim.realism.bank_tau_s
        for i, u in enumerate(mission.uavs):
            s.x_m[i], s.y_m[i], s.theta_rad[i] = u.x_m, u.y_m, u.theta_rad
            s.cmd_course_rad[i] = u.theta_rad
            if u.start == "airborne":
                s.v_mps[i] = s.cmd_speed_mps[i] = u.speed_mps
                s.alt_m[i] = s.cmd_alt_m[i] = u.alt_m
                s.on_ground[i] = False
                s.mode[i] = POINT
                s.cmd_x_m[i], s.cmd_y_m[i] = u.x_m, u.y_m
                s.cmd_radius_m[i] = 0.0
            else:
                s.v_mps[i] = 0.0
                s.cmd_speed_mps[i] = u.speed_mps
                s.alt_m[i] = s.cmd_alt_m[i] = 0.0
                s.on_ground[i] = True
                s.mode[i] = IDLE
        return s

    # -- helpers for the autopilot ------------------------------------------------------

    def turn_radius_m(self, i: int, v_mps: float | None = None) -> float:
        v = float(self.v_mps[i] if v_mps is None else v_mps)
        v = max(v, float(self.v_min_mps[i]))
        return v / float(max_turn_rate(v, float(self.bank_max_rad[i])))

    def command_point(self, i: int, x_m: float, y_m: float, radius_m: float = 0.0,
                      direction: float = 1.0) -> None:
        moved = math.hypot(x_m - float(self.cmd_x_m[i]), y_m - float(self.cmd_y_m[i]))
        if self.mode[i] != POINT or moved > ARRIVE_S * max(float(self.v_mps[i]), 1.0):
            self.arrived[i] = False
        self.mode[i] = POINT
        self.cmd_x_m[i], self.cmd_y_m[i] = x_m, y_m
        self.cmd_radius_m[i] = radius_m
        self.cmd_dir[i] = 1.0 if direction >= 0 else -1.0

    def command_course(self, i: int, course_rad: float) -> None:
        self.mode[i] = COURSE
        self.cmd_course_rad[i] = course_rad

    def command_carrot(self, i: int, x_m: float, y_m: float, course_rad: float,
                       capture_m: float) -> None:
        self.mode[i] = CARROT
        self.cmd_x_m[i], self.cmd_y_m[i] = x_m, y_m
        self.cmd_course_rad[i] = course_rad
        self.cmd_radius_m[i] = capture_m

    def command_speed(self, i: int, v_mps: float) -> None:
        self.cmd_speed_mps[i] = min(max(v_mps, float(self.v_min_mps[i])), float(self.v_max_mps[i]))

    def command_alt(self, i: int, alt_m: float) -> None:
        self.cmd_alt_m[i] = max(alt_m, float(self.ground_alt_m[i]))

    def command_target(self, i: int, *, xy_m: tuple[float, float] | None = None,
                       v_ne_mps: tuple[float, float] | None = None, alt_m: float | None = None,
                       loiter: bool = False, radius_m: float = 0.0,
                       direction: float = 1.0) -> None:
        """Fly a position and/or velocity target as a PX4 fixed-wing does.

        The one reading of a SET_POSITION_TARGET: the PX4 autopilot emulation calls it for
        each setpoint message, the in-process runner for each planner setpoint.
        ``xy_m`` a position, ``v_ne_mps`` a velocity ``(north, east)``, ``alt_m`` an altitude
        (each None when not given). Position + velocity: head for the point and, once within
        ``radius_m`` (at least 1 m) of it, fly the velocity's course at its speed (a lead point
        and a course: CARROT). Position alone, or ``loiter``: go there and loiter at
        ``radius_m`` in ``direction`` (at the velocity's speed when one is given). Velocity
        alone: hold its course at its speed.
        """
        if alt_m is not None:
            self.command_alt(i, alt_m)
        vn, ve = v_ne_mps if v_ne_mps is not None else (0.0, 0.0)
        speed = math.hypot(vn, ve)
        moving = v_ne_mps is not None and speed > MIN_TARGET_SPEED_MPS
        if xy_m is not None and moving and not loiter:
            self.command_carrot(i, xy_m[0], xy_m[1], math.atan2(vn, ve), max(radius_m, 1.0))
            self.command_speed(i, speed)
        elif xy_m is not None:
            self.command_point(i, xy_m[0], xy_m[1], radius_m, direction)
            if moving:
                self.command_speed(i, speed)
        elif moving:
            self.command_course(i, math.atan2(vn, ve))
            self.command_speed(i, speed)

    def hold_here(self, i: int, radius_m: float = 0.0, direction: float = 1.0) -> None:
        """Loiter around the current position at the current altitude."""
        self.command_point(i, float(self.x_m[i]), float(self.y_m[i]), radius_m, direction)
        if not self.on_ground[i]:
            self.cmd_alt_m[i] = self.alt_m[i]

    # -- the step -----------------------------------------------------------------------

    def step(self, dt_s: float, extra: UnicycleRow | None = None
             ) -> tuple[float, float, float, float] | None:
        """Advance every live vehicle by ``dt_s`` seconds (vectorised over the fleet).

        ``extra``: one more unicycle (the target) integrated by the same law (on floats:
        :func:`_unicycle_row_step`); its new ``(x, y, theta, v)`` row is returned.
        """
        n = self.x_m.shape[0]
        if dt_s <= 0.0 or n == 0:
            return None
        alive = self.alive
        mode = self.mode
        modes = mode.tolist()
        present = set(modes)
        if (n <= _SMALL_FLEET and present <= _FLOAT_MODES and self.wind_xy_mps is None
                and self.wind_est_xy_mps is None and self.bank_tau_s <= 0.0
                and not np.count_nonzero(self.on_ground) and np.count_nonzero(alive) == n):
            done, extra_row = self._step_floats(dt_s, extra, modes)
            if done:
                return extra_row
        x, y, theta, v = self.x_m, self.y_m, self.theta_rad, self.v_mps
        v_min = self.v_min_mps
        v_eff = np.maximum(v, v_min)
        # max_turn_rate(v_eff, bank_max), inlined (the same operations).
        u_max = GRAVITY_MPS2 * np.tan(self.bank_max_rad) / np.maximum(v_eff, 1e-6)

        # Desired heading per guidance mode (only the modes in use are computed).
        desired = theta
        u_ff: FloatArray | float = 0.0
        if POINT in present or CARROT in present:
            dx = self.cmd_x_m - x
            dy = self.cmd_y_m - y
            dist = np.hypot(dx, dy)
            bearing_to_point = np.arctan2(dy, dx)
            if POINT in present:
                radius = np.maximum(self.cmd_radius_m, TURN_RADIUS_MARGIN * v_eff / u_max)
                # Loiter law: far away it points at the centre, on the circle the tangent.
                along = np.arctan(LOITER_GAIN * (dist - radius) / radius)
                loiter = bearing_to_point + np.pi + self.cmd_dir * (np.pi / 2.0 + along)
                near = np.maximum(1.0 - np.abs(dist - radius) / radius, 0.0)
                if len(present) == 1:  # all POINT: no masks needed
                    self.arrived |= dist <= ARRIVE_S * v_eff
                    loitering = self.arrived
                    desired = np.where(loitering, loiter, bearing_to_point)
                else:
                    is_point = mode == POINT
                    self.arrived |= is_point & (dist <= ARRIVE_S * v_eff)
                    loitering = is_point & self.arrived
                    desired = np.where(loitering, loiter, np.where(is_point, bearing_to_point,
                                                                   desired))
                u_ff = np.where(loitering, self.cmd_dir * v_eff / radius * near, 0.0)
            if CARROT in present:
                carrot = np.where(dist > self.cmd_radius_m, bearing_to_point, self.cmd_course_rad)
                desired = carrot if len(present) == 1 else np.where(mode == CARROT, carrot,
                                                                    desired)
        if COURSE in present:
            desired = (self.cmd_course_rad if len(present) == 1 else
                       np.where(mode == COURSE, self.cmd_course_rad, desired))
        west = self.wind_est_xy_mps
        if west is not None:
            # The desired course over the ground -> the heading that flies it (wind triangle:
            # the crosswind component cancelled by a crab of asin(w_cross / V)).
            w_cross = west[1] * np.cos(desired) - west[0] * np.sin(desired)
            desired = desired - np.arcsin(np.clip(w_cross / v_eff, -1.0, 1.0))
        # wrap_pi(desired - theta), inlined.
        # (np.mod's result is a fresh array: its wrap fixed and pi taken off in place)
        error = np.mod(desired - theta + np.pi, TWO_PI)
        np.copyto(error, 0.0, where=error >= TWO_PI)
        error -= np.pi
        u = u_ff + np.minimum(np.maximum(error / self.nav_tau_s, -u_max), u_max)
        straight = present & {TAKEOFF, LAND, IDLE}
        if straight:
            u = np.where((mode == TAKEOFF) | (mode == LAND) | (mode == IDLE), 0.0, u)
        if self.bank_tau_s > 0.0:
            u = self._bank_lag(u, v_eff, dt_s)
        speed_cmd = self.cmd_speed_mps
        if LAND in present:
            speed_cmd = np.where(mode == LAND, v_min, speed_cmd)

        # unicycle_step, inlined on the fleet's columns: np.clip(a, lo, hi) is
        # np.minimum(np.maximum(a, lo), hi).
        v_max, a_max = self.v_max_mps, self.accel_max_mps2
        ux, uy, uth, uv, usc, uu, uvmin, uvmax, uamax, uumax = (
            x, y, theta, v_eff, speed_cmd, u, v_min, v_max, a_max, u_max)
        uu = np.minimum(np.maximum(uu, -uumax), uumax)
        # The fleet's clipped turn rate (what it reports), unless a vehicle is on the ground.
        turn_rate = uu
        dv_max = uamax * dt_s
        new_v = np.minimum(np.maximum(
            uv + np.minimum(np.maximum(usc - uv, -dv_max), dv_max), uvmin), uvmax)
        step_m = dt_s * uv
        new_x = ux + step_m * np.cos(uth)
        new_y = uy + step_m * np.sin(uth)
        new_theta = np.mod(uth + dt_s * uu, TWO_PI)
        np.copyto(new_theta, 0.0, where=new_theta >= TWO_PI)
        wind = self.wind_xy_mps
        if wind is not None:
            new_x = new_x + dt_s * wind[:, 0]
            new_y = new_y + dt_s * wind[:, 1]
        extra_row = None if extra is None else _unicycle_row_step(extra, dt_s, wind is not None)

        # Altitude: first-order lag on the setpoint with the climb limit.
        alt_target = self.cmd_alt_m
        if LAND in present:
            alt_target = np.where(mode == LAND, self.ground_alt_m - 10.0, alt_target)
        climb = np.minimum(np.maximum((alt_target - self.alt_m) / ALT_TAU_S, -self.climb_max_mps),
                           self.climb_max_mps)
        ground = self.on_ground
        any_ground = bool(np.count_nonzero(ground))
        if any_ground or straight:
            # Take-off climbs out at the limit, landing sinks at the limit; on the ground
            # the vehicle rolls along its heading, accelerating for take-off, else braking.
            climb = np.where((mode == TAKEOFF) & (alt_target > self.alt_m + 1.0),
                             self.climb_max_mps, climb)
            climb = np.where(mode == LAND, -self.climb_max_mps, climb)
            accel = np.where(mode == TAKEOFF, self.accel_max_mps2, -self.accel_max_mps2)
            v_ground = np.minimum(np.maximum(v + accel * dt_s, 0.0), self.v_max_mps)
            new_x = np.where(ground, x + dt_s * v * np.cos(theta), new_x)
            new_y = np.where(ground, y + dt_s * v * np.sin(theta), new_y)
            new_theta = np.where(ground, theta, new_theta)
            new_v = np.where(ground, v_ground, new_v)
            lift_off = ground & (mode == TAKEOFF) & (v_ground >= self.v_min_mps)
            climb = np.where(~ground | lift_off, climb, 0.0)
        else:
            lift_off = ground
        new_alt = self.alt_m + climb * dt_s
        touchdown = (new_alt <= self.ground_alt_m) & (climb < 0.0)
        any_touchdown = bool(np.count_nonzero(touchdown))
        if any_touchdown:
            new_alt = np.maximum(new_alt, self.ground_alt_m)
            climb = np.where(touchdown, 0.0, climb)
        new_ground = (ground & ~lift_off) | touchdown if any_ground or any_touchdown else ground
        if np.count_nonzero(new_ground):
            u = np.where(new_ground, 0.0, u)
            turn_rate = np.minimum(np.maximum(u, -u_max), u_max)
            if self.bank_tau_s > 0.0:
                self.bank_angle_rad = np.where(new_ground, 0.0, self.bank_angle_rad)

        if np.count_nonzero(alive) == n:
            self.distance_m += np.hypot(new_x - x, new_y - y)
            self.x_m, self.y_m, self.theta_rad, self.v_mps = new_x, new_y, new_theta, new_v
            self.alt_m, self.climb_mps = new_alt, climb
            self.turn_rate_radps = turn_rate
            self.on_ground = new_ground
        else:
            keep = ~alive
            self.distance_m += np.where(keep, 0.0, np.hypot(new_x - x, new_y - y))
            self.x_m = np.where(keep, x, new_x)
            self.y_m = np.where(keep, y, new_y)
            self.theta_rad = np.where(keep, theta, new_theta)
            self.v_mps = np.where(keep, v, new_v)
            self.alt_m = np.where(keep, self.alt_m, new_alt)
            self.climb_mps = np.where(keep, 0.0, climb)
            self.turn_rate_radps = np.where(keep, 0.0, turn_rate)
            self.on_ground = np.where(keep, ground, new_ground)
        if LAND in present:
            # A vehicle that landed and rolled out to a stop is idle.
            stopped = self.on_ground & (mode == LAND) & (self.v_mps <= 0.0)
            self.mode = np.where(stopped, IDLE, mode)
        return extra_row

    def _step_floats(self, dt_s: float, extra: UnicycleRow | None, modes: list[int]
                     ) -> tuple[bool, tuple[float, float, float, float] | None]:
        """:meth:`step` for a small, live, airborne fleet in CARROT and COURSE modes, calm,
        without roll dynamics: the same operations in the same order, on Python floats per
        vehicle (IEEE arithmetic, Python's % is np.mod for floats), with numpy's own
        transcendental functions over the fleet's columns (math's differ from numpy's in the
        last bit for some inputs). False (nothing changed) when a vehicle would touch down:
        the general step handles that."""
        x, y, theta = self.x_m, self.y_m, self.theta_rad
        xs, ys, ths, vs = x.tolist(), y.tolist(), theta.tolist(), self.v_mps.tolist()
        v_min, v_max = self.v_min_mps.tolist(), self.v_max_mps.tolist()
        a_max, climb_max = self.accel_max_mps2.tolist(), self.climb_max_mps.tolist()
        bank = self.bank_max_rad.tolist()
        if self._tan_bank is None or self._tan_bank[0] != bank:  # the limits rarely change
            self._tan_bank = (bank, np.tan(self.bank_max_rad).tolist())
        tan_bank = self._tan_bank[1]
        course, speed_cmd = self.cmd_course_rad.tolist(), self.cmd_speed_mps.tolist()
        alts, alt_cmd = self.alt_m.tolist(), self.cmd_alt_m.tolist()
        ground_alt = self.ground_alt_m.tolist()
        if CARROT in modes:
            dx = self.cmd_x_m - x
            dy = self.cmd_y_m - y
            dist, bearing = np.hypot(dx, dy).tolist(), np.arctan2(dy, dx).tolist()
            radius = self.cmd_radius_m.tolist()
        cos_t, sin_t = np.cos(theta).tolist(), np.sin(theta).tolist()
        nav_tau = self.nav_tau_s
        two_pi, pi = TWO_PI, math.pi
        out_x, out_y, out_th, out_v, out_alt, out_climb, out_u = [], [], [], [], [], [], []
        # min(max(a, lo), hi) written out as the builtins decide it (b if b > a else a...)
        for i, md in enumerate(modes):
            v = vs[i]
            vmin = v_min[i]
            v_eff = vmin if vmin > v else v
            u_max = GRAVITY_MPS2 * tan_bank[i] / (1e-6 if v_eff < 1e-6 else v_eff)
            th = ths[i]
            if md == CARROT:
                desired = bearing[i] if dist[i] > radius[i] else course[i]
            else:  # COURSE
                desired = course[i]
            error = (desired - th + pi) % two_pi
            if error >= two_pi:
                error = 0.0
            error -= pi
            a = error / nav_tau
            a = -u_max if -u_max > a else a
            # the turn rate, clipped once more by the unicycle law (a no-op: it is within)
            uu = 0.0 + (u_max if u_max < a else a)
            dv_max = a_max[i] * dt_s
            a = speed_cmd[i] - v_eff
            a = -dv_max if -dv_max > a else a
            a = v_eff + (dv_max if dv_max < a else a)
            a = vmin if vmin > a else a
            new_v = v_max[i] if v_max[i] < a else a
            step_m = dt_s * v_eff
            new_theta = (th + dt_s * uu) % two_pi
            if new_theta >= two_pi:
                new_theta = 0.0
            cmax = climb_max[i]
            a = (alt_cmd[i] - alts[i]) / ALT_TAU_S
            a = -cmax if -cmax > a else a
            climb = cmax if cmax < a else a
            new_alt = alts[i] + climb * dt_s
            if new_alt <= ground_alt[i] and climb < 0.0:
                return False, None  # a touchdown: the general step
            out_x.append(xs[i] + step_m * cos_t[i])
            out_y.append(ys[i] + step_m * sin_t[i])
            out_th.append(new_theta)
            out_v.append(new_v)
            out_alt.append(new_alt)
            out_climb.append(climb)
            out_u.append(uu)
        extra_row = None if extra is None else _unicycle_row_step(extra, dt_s, False)
        new_x, new_y = np.array(out_x), np.array(out_y)
        self.distance_m += np.hypot(new_x - x, new_y - y)
        self.x_m, self.y_m, self.theta_rad = new_x, new_y, np.array(out_th)
        self.v_mps = np.array(out_v)
        self.alt_m, self.climb_mps = np.array(out_alt), np.array(out_climb)
        self.turn_rate_radps = np.array(out_u)
        return True, extra_row

    def _bank_lag(self, u_cmd: FloatArray, v_eff: FloatArray, dt_s: float) -> FloatArray:
        """Roll dynamics: the bank angle moves toward the bank of the commanded turn rate
        (clipped to the bank limit) as a first-order lag of ``bank_tau_s`` (exact for a
        command held over the step); returns the turn rate that bank flies."""
        bank_max = self.bank_max_rad
        bank_cmd = np.clip(np.arctan(v_eff * u_cmd / GRAVITY_MPS2), -bank_max, bank_max)
        keep = math.exp(-dt_s / self.bank_tau_s)
        bank = bank_cmd + (self.bank_angle_rad - bank_cmd) * keep
        # A destroyed vehicle's bank is frozen with it.
        self.bank_angle_rad = np.where(self.alive, bank, self.bank_angle_rad)
        turn_rate: FloatArray = GRAVITY_MPS2 * np.tan(bank) / v_eff
        return turn_rate

    def bank_rad(self) -> FloatArray:
        """Bank angle of a coordinated turn at the current turn rate and speed."""
        bank: FloatArray = np.arctan(self.v_mps * self.turn_rate_radps / 9.80665)
        return bank


def _unicycle_row_step(row: UnicycleRow, dt_s: float, windy: bool
                       ) -> tuple[float, float, float, float]:
    """:meth:`FleetState.step`'s unicycle law for the one extra row, on Python floats: the
    same operations in the same order as the fleet's numpy columns (IEEE arithmetic, and
    ``math.cos``/``sin`` and ``%`` give what ``np.cos``/``sin`` and ``np.mod`` give), at a
    fraction of the cost of merging a row into the fleet's arrays. ``windy``: the fleet has
    a wind, and the row's ``wind_xy_mps`` is added to its ground velocity."""
    x, y, theta, v = row.state
    u = min(max(row.turn_rate_cmd, -row.u_max), row.u_max)
    dv_max = row.a_max * dt_s
    new_v = min(max(v + min(max(row.speed_cmd - v, -dv_max), dv_max), row.v_min), row.v_max)
    new_x = x + dt_s * v * math.cos(theta)
    new_y = y + dt_s * v * math.sin(theta)
    new_theta = (theta + dt_s * u) % TWO_PI
    if new_theta >= TWO_PI:
        new_theta = 0.0
    if windy:
        new_x = new_x + dt_s * row.wind_xy_mps[0]
        new_y = new_y + dt_s * row.wind_xy_mps[1]
    return new_x, new_y, new_theta, new_v


class WindField:
    """The wind at each vehicle and at the target: the mission's steady wind plus gusts.

    Gusts are a first-order Gauss-Markov process per axis and per aircraft (rows ``0..n-1``
    the fleet, row ``n`` the target; aircraft kilometres apart feel independent gusts):
    ``g += -g dt / tau + sigma sqrt(2 dt / tau) w``, here in its exact discrete form
    ``g_k+1 = a g_k + sigma sqrt(1 - a^2) w_k``, ``a = exp(-dt / tau)``, started from its
    stationary distribution, so ``g`` has standard deviation ``sigma`` at every time.
    """

    def __init__(self, steady_xy_mps: tuple[float, float], gust_sigma_mps: float,
                 gust_tau_s: float, n: int, rng: np.random.Generator) -> None:
        self.steady_xy_mps = np.array(steady_xy_mps, dtype=float)
        self.sigma_mps = gust_sigma_mps
        self.tau_s = gust_tau_s
        self.rng = rng
        self.gust_xy_mps = (gust_sigma_mps * rng.standard_normal((n + 1, 2))
                            if gust_sigma_mps > 0.0 else np.zeros((n + 1, 2)))
        self._a: tuple[float, float, float] | None = None  # (dt, a, sqrt(1 - a^2))

    def step(self, dt_s: float) -> FloatArray:
        """Advance the gusts by ``dt_s``; the wind ``(n + 1, 2)`` (east, north) for the step."""
        if self.sigma_mps > 0.0:
            if self._a is None or self._a[0] != dt_s:
                a = math.exp(-dt_s / self.tau_s)
                self._a = (dt_s, a, math.sqrt(1.0 - a * a))
            _, a, b = self._a
            self.gust_xy_mps = (a * self.gust_xy_mps
                                + self.sigma_mps * b * self.rng.standard_normal(
                                    self.gust_xy_mps.shape))
        wind: FloatArray = self.steady_xy_mps + self.gust_xy_mps
        return wind
