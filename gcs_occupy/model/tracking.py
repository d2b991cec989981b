"""Pseudo-point motion tracking, guidance and the vehicle model (model-spec 1, 4, 5.1).

A kinematic state is an array whose last axis is ``(x_m, y_m, theta_rad, v_mps)`` in
the planning frame (ENU metres, math heading); extra trailing columns (altitude) are
ignored. Leading axes broadcast: a row per vehicle or per candidate.
"""

from __future__ import annotations

import numpy as np

from ._types import ArrayLike, BoolArray, FloatArray, as_float
from .frames import wrap_2pi, wrap_pi

GRAVITY_MPS2 = 9.80665


def _columns(state: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    s = as_float(state)
    return s[..., 0], s[..., 1], s[..., 2], s[..., 3]


def radar_sector(
    uav_xy: ArrayLike, target_xy: ArrayLike, target_theta_rad: ArrayLike, alpha_rad: ArrayLike
) -> FloatArray:
    """Which side of the enemy radar's angular sector a UAV is on (spec 1.1).

    uav_xy, target_xy: (..., 2) metres; target_theta_rad: (...) radar axis = target heading;
    alpha_rad: total sector width. Returns m in {+1 (left of axis), -1 (right), 0 (outside)}
    as floats, shape (...). Range is not considered here.
    """
    u = as_float(uav_xy)
    t = as_float(target_xy)
    bearing_target_to_uav = np.arctan2(u[..., 1] - t[..., 1], u[..., 0] - t[..., 0])
    return _sector_side(wrap_pi(bearing_target_to_uav - as_float(target_theta_rad)), alpha_rad)


def _sector_side(off_rad: FloatArray, alpha_rad: ArrayLike) -> FloatArray:
    """``m`` of a UAV whose bearing from the target is ``off_rad`` (wrapped) off its axis."""
    inside = np.abs(off_rad) < as_float(alpha_rad) / 2.0
    return np.where(inside, np.where(off_rad > 0.0, 1.0, -1.0), 0.0)


def relative_motion(
    uav: ArrayLike, target: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Relative motion UAV -> target (spec 1.2).

    uav, target: kinematic states (..., 4). Returns ``(D_m, xi_rad, D_dot_mps, omega_radps)``:
    range, line-of-sight angle UAV -> target, range rate, line-of-sight rate.
    """
    x, y, theta, v = _columns(uav)
    xt, yt, theta_t, vt = _columns(target)
    distance = np.hypot(xt - x, yt - y)
    xi = np.arctan2(yt - y, xt - x)
    distance_rate = vt * np.cos(xi - theta_t) - v * np.cos(xi - theta)
    with np.errstate(divide="ignore", invalid="ignore"):
        omega = (v * np.sin(xi - theta) - vt * np.sin(xi - theta_t)) / distance
    omega = np.where(distance > 0.0, omega, 0.0)
    return distance, xi, distance_rate, omega


def pseudo_point(
    uav: ArrayLike,
    target: ArrayLike,
    alpha_rad: ArrayLike,
    beta: ArrayLike,
    range_factor: ArrayLike,
    enemy_radar_range_m: ArrayLike,
    missile_range_m: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Pseudo-tracking point (spec 1.3); returns ``(x_m, y_m, m)``, each shape (...).

    In the sector the point sits ``beta * alpha / 2`` from the radar axis on the UAV's side,
    at the radar range (UAV beyond it) or ``K * D``; out of the sector it is the target
    itself (headings opposed) or the stand-off point at missile range on the line of sight.
    """
    x, y, theta, _ = _columns(uav)
    xt, yt, theta_t, _ = _columns(target)
    # What relative_motion gives as range and line of sight, and radar_sector as m.
    distance = np.hypot(xt - x, yt - y)
    xi = np.arctan2(yt - y, xt - x)
    m = _sector_side(wrap_pi(np.arctan2(y - yt, x - xt) - theta_t), alpha_rad)
    return (*_pseudo_from_los(x, y, xt, yt, theta_t, m, distance, xi,
                              np.abs(wrap_pi(theta - theta_t)), alpha_rad, beta, range_factor,
                              enemy_radar_range_m, missile_range_m), m)


def _pseudo_from_los(
    x: FloatArray, y: FloatArray, xt: FloatArray, yt: FloatArray, theta_t: FloatArray,
    m: FloatArray, distance: FloatArray, xi: FloatArray, heading_off_rad: FloatArray,
    alpha_rad: ArrayLike, beta: ArrayLike, range_factor: ArrayLike,
    enemy_radar_range_m: ArrayLike, missile_range_m: ArrayLike,
) -> tuple[FloatArray, FloatArray]:
    """:func:`pseudo_point`'s ``(x_m, y_m)`` from the geometry it is built on: the sector
    side ``m``, range and line of sight UAV -> target, and ``|wrap_pi(theta - theta_t)|``
    (score_fleet has them already)."""
    bearing = wrap_2pi(theta_t + m * as_float(beta) * as_float(alpha_rad) / 2.0)
    radar_range = as_float(enemy_radar_range_m)
    radius = np.where(distance > radar_range, radar_range, as_float(range_factor) * distance)
    in_x = xt + radius * np.cos(bearing)
    in_y = yt + radius * np.sin(bearing)

    opposed = heading_off_rad >= np.pi / 2.0
    standoff = distance - as_float(missile_range_m)
    out_x = np.where(opposed, xt, x + standoff * np.cos(xi))
    out_y = np.where(opposed, yt, y + standoff * np.sin(xi))

    in_sector = m != 0.0
    return np.where(in_sector, in_x, out_x), np.where(in_sector, in_y, out_y)


def max_turn_rate(v_mps: ArrayLike, bank_max_rad: ArrayLike) -> FloatArray:
    """Coordinated-turn limit ``u_max = g tan(bank_max) / V`` in rad/s."""
    return GRAVITY_MPS2 * np.tan(as_float(bank_max_rad)) / np.maximum(as_float(v_mps), 1e-6)


def vsg_turn_rate(
    uav: ArrayLike,
    point_xy: ArrayLike,
    point_velocity_xy: ArrayLike,
    u_max_radps: ArrayLike,
    nav_gain: float = 3.0,
    switch_gain_radps: ArrayLike | None = None,
    boundary_layer_rad: float = 0.2,
) -> FloatArray:
    """Variable-structure guidance with a boundary layer (spec 1.4), rad/s, shape (...).

    ``u = clip(N omega* + k sat(e / phi), -u_max, u_max)`` with ``e`` the heading error to
    the point and ``omega*`` the line-of-sight rate to it; ``k`` defaults to ``u_max``.
    """
    x, y, theta, v = _columns(uav)
    p = as_float(point_xy)
    pv = as_float(point_velocity_xy)
    dx, dy = p[..., 0] - x, p[..., 1] - y
    distance = np.hypot(dx, dy)
    xi = np.arctan2(dy, dx)
    # V_T sin(xi - theta_T) written with the point's velocity components.
    point_cross = np.sin(xi) * pv[..., 0] - np.cos(xi) * pv[..., 1]
    # A point almost on the UAV overflows omega to +-inf: the clip below makes it +-u_max.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        omega = (v * np.sin(xi - theta) - point_cross) / distance
    omega = np.where(distance > 0.0, omega, 0.0)
    u_max = as_float(u_max_radps)
    k = u_max if switch_gain_radps is None else as_float(switch_gain_radps)
    error = wrap_pi(xi - theta)
    # np.clip as minimum(maximum()): the same values, a third of the cost on small arrays.
    u = nav_gain * omega + k * np.minimum(np.maximum(error / boundary_layer_rad, -1.0), 1.0)
    return np.minimum(np.maximum(u, -u_max), u_max)


def _reach_quadratic(
    delta_xy: ArrayLike, v_mps: ArrayLike, target_v_mps: ArrayLike, target_theta_rad: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(a, b, c)`` of ``a t^2 + b t + c = 0``: ``|delta + V_T h t| = V t`` squared."""
    d = as_float(delta_xy)
    v = as_float(v_mps)
    vt = as_float(target_v_mps)
    th = as_float(target_theta_rad)
    dx, dy = d[..., 0], d[..., 1]
    a = vt * vt - v * v
    b = (2.0 * vt) * (dx * np.cos(th) + dy * np.sin(th))
    c = dx * dx + dy * dy
    return a, b, c


def time_to_reach(
    delta_xy: ArrayLike, v_mps: ArrayLike, target_v_mps: ArrayLike, target_theta_rad: ArrayLike
) -> FloatArray:
    """Time for a UAV of speed V to reach a point moving with the target (spec 4), seconds.

    delta_xy (..., 2): the point's current position minus the UAV's. Smallest t >= 0 with
    ``|delta + V_T h t| = V t``, i.e. a root of ``a t^2 + b t + c = 0`` with
    ``a = V_T^2 - V^2``, ``b = 2 V_T (delta . h)``, ``c = |delta|^2``; ``inf`` where there is
    none. Shape (...).
    """
    a, b, c = _reach_quadratic(delta_xy, v_mps, target_v_mps, target_theta_rad)
    a, b, c = np.broadcast_arrays(a, b, c)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        disc = b * b - 4.0 * a * c
        # Stable roots: q = -(b + sign(b) sqrt(disc)) / 2 gives q / a and c / q; with
        # a = 0 the equation is linear and c / q = -c / b is its root. At least 1-d so the
        # in-place steps below also work for scalar inputs (reshaped back on return).
        q = np.sqrt(np.atleast_1d(disc))
        np.copysign(q, b, out=q)
        q += b
        q *= -0.5
        r1 = q / a
        r2 = c / q
    r1[~(r1 >= 0.0)] = np.inf  # also catches NaN from disc < 0
    r2[~(r2 >= 0.0)] = np.inf
    t = np.minimum(r1, r2)
    t[np.atleast_1d(c == 0.0)] = 0.0
    return t.reshape(c.shape)


def reachable_within(
    delta_xy: ArrayLike,
    v_mps: ArrayLike,
    target_v_mps: ArrayLike,
    target_theta_rad: ArrayLike,
    horizon_s: ArrayLike,
) -> BoolArray:
    """``time_to_reach(...) <= horizon_s``, computed without the roots; shape (...).

    With ``f(t) = a t^2 + b t + c`` and ``f(0) = c >= 0``, the first root lies in
    ``[0, H]`` exactly when ``f`` reaches 0 somewhere on ``[0, H]``: at its vertex when
    ``a > 0`` and the vertex is inside, else at ``H`` (f is monotone or concave there).
    """
    horizon = as_float(horizon_s)
    a, b, c = _reach_quadratic(delta_xy, v_mps, target_v_mps, target_theta_rad)
    # Vertex -b / 2a, only where a > 0 (elsewhere f is checked at H).
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_2a = np.where(a > 0.0, -0.5 / a, 0.0)
    vertex = np.asarray(b * inv_2a)  # an array even for scalar inputs, for the out= below
    np.maximum(vertex, 0.0, out=vertex)
    np.minimum(vertex, horizon, out=vertex)
    vertex = np.where(a > 0.0, vertex, horizon)
    f = a * vertex
    f += b
    f *= vertex
    f += c
    result: BoolArray = f <= 0.0
    return result


def unicycle_step(
    state: ArrayLike,
    speed_cmd_mps: ArrayLike,
    turn_rate_cmd_radps: ArrayLike,
    dt_s: float,
    v_min_mps: ArrayLike,
    v_max_mps: ArrayLike,
    accel_max_mps2: ArrayLike,
    u_max_radps: ArrayLike,
) -> FloatArray:
    """One step of the discrete unicycle (spec 5.1); returns the new state (..., 4).

    Position advances on the current speed and heading; speed moves toward the command by
    at most ``a_max dt`` and stays in [V_min, V_max]; turn rate is clipped to ``u_max``.
    """
    x, y, theta, v = _columns(state)
    u = np.clip(as_float(turn_rate_cmd_radps), -as_float(u_max_radps), as_float(u_max_radps))
    dv_max = as_float(accel_max_mps2) * dt_s
    v_new = np.clip(
        v + np.clip(as_float(speed_cmd_mps) - v, -dv_max, dv_max), v_min_mps, v_max_mps
    )
    x_new = x + dt_s * v * np.cos(theta)
    y_new = y + dt_s * v * np.sin(theta)
    theta_new = wrap_2pi(theta + dt_s * u)
    x_new, y_new, theta_new, v_new = np.broadcast_arrays(x_new, y_new, theta_new, v_new)
    return np.stack([x_new, y_new, theta_new, v_new], axis=-1)
