"""Situation (advantage) indices of an attacker over a defender (model-spec 2).

Every index lies in [0, 1]; higher is better for the attacker. The same functions with
the roles swapped give the defender's threat to the attacker.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from ._types import ArrayLike, FloatArray, as_float
from .frames import wrap_pi, wrap_pi_inplace

#: Distance-advantage constant 0.5 e^-1 (the paper's 0.1839): outer pieces meet at r_r.
DISTANCE_TAIL = 0.5 * np.exp(-1.0)
HEIGHT_SCALE_M = 6500.0


def aspect_angles(attacker: ArrayLike, defender: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(q, phi)`` in [0, pi]: attacker's and defender's headings off the LOS attacker -> defender.

    attacker, defender: kinematic states (..., >=3) ``(x_m, y_m, theta_rad, ...)``.
    ``phi = 0`` means the defender flies straight away from the attacker.
    """
    a = as_float(attacker)
    d = as_float(defender)
    xi = np.arctan2(d[..., 1] - a[..., 1], d[..., 0] - a[..., 0])
    return np.abs(wrap_pi(a[..., 2] - xi)), np.abs(wrap_pi(d[..., 2] - xi))


def angle_advantage(q_rad: ArrayLike, phi_rad: ArrayLike) -> FloatArray:
    """``Ta = 1 - (|q| + |phi|) / (2 pi)``: 1 when chasing a defender that flies away."""
    return 1.0 - (np.abs(as_float(q_rad)) + np.abs(as_float(phi_rad))) / (2.0 * np.pi)


def _select(out: Any, value: Any, where: Any) -> Any:
    """``np.where(where, value, out)`` written into ``out`` when it is a fresh array of the
    full shape (cheaper than np.where on the planner's small arrays); the same values."""
    if isinstance(out, np.ndarray) and out.ndim and out.flags.writeable:
        np.copyto(out, value, where=where)
        return out
    return np.where(where, value, out)


def _speed_advantage(v: FloatArray) -> FloatArray:
    out = np.exp(1.5 - v)
    out = out * 0.1 if np.ndim(out) == 0 else np.multiply(out, 0.1, out=out)
    mid = np.exp((0.6 - v) / 0.4)
    out = _select(out, 0.94 * mid, v < 1.5)
    return np.asarray(_select(out, 1.0 - 0.1 * v, v <= 0.6))


def speed_advantage(speed_ratio: ArrayLike) -> FloatArray:
    """``Tv`` of the ratio ``v = V_defender / V_attacker`` (the paper's piecewise curve)."""
    return _speed_advantage(as_float(speed_ratio))


def _range_advantage(d: FloatArray, rm: FloatArray, rr: FloatArray) -> FloatArray:
    # Pieces from the last to the first (np.where's nesting, outermost last); errors are
    # the caller's to silence (rr = rm divides by zero in the middle piece).
    out = 0.95 - 0.45 * (d - rm) / (rr - rm)  # the full shape: it has every input
    out = _select(out, 0.5 * np.exp(-(d - rr) / rr), d > rr)
    return np.asarray(_select(out, 1.0 - 0.05 * d / rm, d < rm))


def range_advantage(
    distance_m: ArrayLike, missile_range_m: ArrayLike, radar_range_m: ArrayLike
) -> FloatArray:
    """``Tr``: performance advantage from the attacker's missile and radar ranges; continuous."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return _range_advantage(as_float(distance_m), as_float(missile_range_m),
                                as_float(radar_range_m))


def height_coefficient(height_m: ArrayLike) -> FloatArray:
    """``(H + 6500) / 6500``: how altitude stretches the missile's effective range."""
    return (as_float(height_m) + HEIGHT_SCALE_M) / HEIGHT_SCALE_M


def effective_missile_range(
    missile_range_m: ArrayLike, radar_range_m: ArrayLike, height_m: ArrayLike
) -> FloatArray:
    """``r_mh = min(r_m * height_coefficient(H), r_r)``, never negative."""
    stretched = as_float(missile_range_m) * height_coefficient(height_m)
    # np.clip(stretched, 0, r_r), the same values at a third of the cost on small arrays.
    return np.minimum(np.maximum(stretched, 0.0), as_float(radar_range_m))


def _distance_advantage(d: FloatArray, rm: FloatArray, rr: FloatArray, h: FloatArray
                        ) -> FloatArray:
    rmh = effective_missile_range(rm, rr, h)
    out = 0.5 * np.exp(-(d - rmh) / (rr - rmh))  # the full shape: it has every input
    out = _select(out, DISTANCE_TAIL * np.exp(-(d - rr) / rr), ~(d < rr))
    return np.asarray(_select(out, 1.0, d < rmh))


def distance_advantage(
    distance_m: ArrayLike,
    missile_range_m: ArrayLike,
    radar_range_m: ArrayLike,
    height_m: ArrayLike,
) -> FloatArray:
    """``Tsd``: 1 inside the effective missile range, decaying past it; continuous at r_r."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return _distance_advantage(as_float(distance_m), as_float(missile_range_m),
                                   as_float(radar_range_m), as_float(height_m))


@dataclass(frozen=True)
class Situation:
    """The four indices and their weighted sum ``S``, each broadcast to one shape."""

    Ta: FloatArray
    Tr: FloatArray
    Tv: FloatArray
    Tsd: FloatArray
    S: FloatArray


def situation_from_geometry(
    distance_m: ArrayLike,
    q_rad: ArrayLike,
    phi_rad: ArrayLike,
    speed_ratio: ArrayLike,
    missile_range_m: ArrayLike,
    radar_range_m: ArrayLike,
    weights: ArrayLike,
    height_m: ArrayLike = 0.0,
) -> Situation:
    """The four indices and ``S`` from geometry already reduced to range, aspect and speed ratio.

    All inputs broadcast; ``speed_ratio = V_defender / V_attacker``; ranges and height are the
    attacker's; weights (4,) for (Ta, Tr, Tv, Tsd). Callers that score many placements with
    shared geometry (the candidate grid) pass small shapes that broadcast at the end.
    """
    d, rm, rr = as_float(distance_m), as_float(missile_range_m), as_float(radar_range_m)
    ta = angle_advantage(q_rad, phi_rad)
    with np.errstate(divide="ignore", invalid="ignore"):
        tr = _range_advantage(d, rm, rr)
        tv = _speed_advantage(as_float(speed_ratio))
        tsd = _distance_advantage(d, rm, rr, as_float(height_m))
    w = as_float(weights)
    s = w[0] * ta + w[1] * tr + w[2] * tv + w[3] * tsd
    shape = np.shape(s)
    if not (ta.shape == tr.shape == tv.shape == tsd.shape == shape):
        ta, tr, tv, tsd = np.broadcast_arrays(ta, tr, tv, tsd, s)[:4]
    return Situation(Ta=ta, Tr=tr, Tv=tv, Tsd=tsd, S=s)


def situation_index(
    attacker: ArrayLike,
    defender: ArrayLike,
    missile_range_m: ArrayLike,
    radar_range_m: ArrayLike,
    weights: ArrayLike,
    height_m: ArrayLike = 0.0,
) -> Situation:
    """All situation indices of the attacker over the defender, and ``S = w . (Ta, Tr, Tv, Tsd)``.

    attacker, defender: kinematic states (..., 4) ``(x_m, y_m, theta_rad, v_mps)``;
    ranges are the attacker's; ``height_m`` the attacker's altitude; weights (4,).
    """
    a = as_float(attacker)
    d = as_float(defender)
    distance = np.hypot(d[..., 0] - a[..., 0], d[..., 1] - a[..., 1])
    q, phi = aspect_angles(a, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        speed_ratio = d[..., 3] / a[..., 3]
    return situation_from_geometry(
        distance, q, phi, speed_ratio, missile_range_m, radar_range_m, weights, height_m
    )


def situation_pair(
    attacker: ArrayLike,
    defender: ArrayLike,
    ranges_m: tuple[float, float],
    defender_ranges_m: tuple[float, float],
    weights: ArrayLike,
    defender_weights: ArrayLike,
    height_m: ArrayLike = 0.0,
    defender_height_m: ArrayLike = 0.0,
) -> tuple[Situation, Situation]:
    """``situation_index`` both ways in one vectorised pass: the attacker's indices over the
    defender, and the defender's over the attacker (its threat), the same numbers as two calls.

    attacker, defender: kinematic states (..., 4) that broadcast; ``ranges_m`` (missile,
    radar), ``weights`` (4,) and ``height_m`` are the attacker's, the ``defender_*`` ones
    the defender's. Each result has the broadcast shape of the two states.
    """
    a = as_float(attacker)[..., :4]
    d = as_float(defender)[..., :4]
    shape = np.broadcast_shapes(a.shape, d.shape)
    pair = np.empty((2, *shape))
    pair[0] = a
    pair[1] = d
    height = np.empty((2, *shape[:-1]))
    height[0] = height_m
    height[1] = defender_height_m
    ndim = len(shape) - 1
    # Weights as tuples (the scoring parameters'): the constant arrays are cached.
    if isinstance(weights, tuple) and isinstance(defender_weights, tuple):
        rm, rr, w = _pair_arrays(tuple(ranges_m), tuple(defender_ranges_m), weights,
                                 defender_weights, ndim)
    else:
        rm, rr, w = _pair_arrays.__wrapped__(ranges_m, defender_ranges_m, weights,
                                             defender_weights, ndim)
    both = situation_index(pair, pair[::-1], rm, rr, w, height)
    ours, theirs = (Situation(*(getattr(both, f)[k] for f in ("Ta", "Tr", "Tv", "Tsd", "S")))
                    for k in (0, 1))
    return ours, theirs


@lru_cache(maxsize=32)
def _pair_arrays(ranges_m: Any, defender_ranges_m: Any, weights: Any, defender_weights: Any,
                 ndim: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """:func:`situation_pair`'s ranges (2, 1...) and weights (4, 2, 1...): one value per
    direction, broadcast over ``ndim`` axes."""
    lead = (2,) + (1,) * ndim
    rm = np.array([ranges_m[0], defender_ranges_m[0]], dtype=np.float64).reshape(lead)
    rr = np.array([ranges_m[1], defender_ranges_m[1]], dtype=np.float64).reshape(lead)
    w = np.stack([as_float(weights), as_float(defender_weights)], -1).reshape(4, *lead)
    for x in (rm, rr, w):
        x.flags.writeable = False
    return rm, rr, w


@lru_cache(maxsize=32)
def _at_target_constants(ranges_m: tuple[float, float], target_ranges_m: tuple[float, float],
                         weights: tuple[float, ...], target_weights: tuple[float, ...]
                         ) -> tuple[FloatArray, FloatArray, FloatArray, bool]:
    """:func:`situation_pair_at_target`'s constants: :func:`_pair_arrays`' ranges and
    weights and whether every missile range is positive and below its radar range (then
    no index divides by zero, and the effective missile range at height 0 is the missile
    range)."""
    rm, rr, w = _pair_arrays(ranges_m, target_ranges_m, weights, target_weights, 1)
    safe = bool((rm > 0.0).all() and (rr > rm).all())
    return rm, rr, w, safe


@lru_cache(maxsize=64)
def _speed_pair(v_mps: float, target_v_mps: float) -> FloatArray:
    """``Tv`` both ways (2, 1) of attackers at ``v_mps`` against a target at
    ``target_v_mps`` (and back), as :func:`situation_pair_at_target` computes it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.divide(np.array([[target_v_mps], [v_mps]]),
                          np.array([[v_mps], [target_v_mps]]))
        tv = _speed_advantage(ratio)
    tv.flags.writeable = False
    return tv


def situation_pair_at_target(
    x_m: FloatArray, y_m: FloatArray, theta_rad: FloatArray, v_mps: float,
    target_v_mps: float, ranges_m: tuple[float, float],
    target_ranges_m: tuple[float, float], weights: tuple[float, float, float, float],
    target_weights: tuple[float, float, float, float],
) -> tuple[FloatArray, FloatArray]:
    """``S`` both ways of attackers at ``(x_m, y_m)`` (1-d arrays) heading ``theta_rad`` at
    ``v_mps`` against a target at the origin heading 0 at ``target_v_mps`` (heights 0): what
    :func:`situation_pair` gives as ``ours.S`` and ``theirs.S`` for those states, bit for bit
    (the same operations on the same (2, m) rows, without its general-shape overhead; the
    constants of one mission and speed pair are computed once, and a piecewise index whose
    inner piece holds everywhere, the usual case at a hit point, is that piece alone)."""
    m = np.shape(x_m)[0]
    rm, rr, w, safe = _at_target_constants(
        (float(ranges_m[0]), float(ranges_m[1])),
        (float(target_ranges_m[0]), float(target_ranges_m[1])), tuple(weights),
        tuple(target_weights))
    d_xy = np.empty((2, 2, m))  # [x, y] of defender - attacker, rows (ours, theirs)
    d_xy[0, 1] = x_m  # x - 0 is x, bit for bit (signed zeros too)
    d_xy[1, 1] = y_m
    np.subtract(0.0, d_xy[:, 1], out=d_xy[:, 0])
    distance = np.hypot(d_xy[0], d_xy[1])
    xi = np.arctan2(d_xy[1], d_xy[0])
    # aspect_angles: q = |wrap_pi(attacker heading - xi)|, phi = |wrap_pi(defender's - xi)|;
    # ang[0] = theta - xi (ours' q, theirs' phi), ang[1] = 0 - xi (ours' phi, theirs' q), so
    # Ta = 1 - (|ang[0]| + |ang[1]|) / (2 pi) on both rows (the sum commutes exactly).
    ang = np.empty((2, 2, m))
    np.subtract(theta_rad, xi, out=ang[0])
    np.subtract(0.0, xi, out=ang[1])
    np.abs(wrap_pi_inplace(ang), out=ang)
    ta = 1.0 - (ang[0] + ang[1]) / (2.0 * np.pi)
    # The speed ratios are one per row: Tv once per row, broadcast in the sum.
    tv = _speed_pair(float(v_mps), float(target_v_mps))
    if safe and bool((distance < rm).all()):  # the inner pieces, nothing to divide by 0
        tr = 1.0 - 0.05 * distance / rm
        s = w[0] * ta + w[1] * tr + w[2] * tv + w[3]  # + w3 Tsd, Tsd = 1 (w3 * 1 is w3)
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            tr = _range_advantage(distance, rm, rr)
            tsd = _distance_advantage(distance, rm, rr, np.zeros(m))
        s = w[0] * ta + w[1] * tr + w[2] * tv + w[3] * tsd
    return s[0], s[1]

