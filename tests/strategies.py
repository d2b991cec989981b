"""Shared Hypothesis strategies and helpers for the model tests (not a test module)."""

from __future__ import annotations

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st

#: Every model property: modest example counts, no deadline (numpy warm-up is slow).
PROPERTY = settings(max_examples=100, deadline=None)

#: Coordinates in the planning frame, metres: a 200 km box about the origin.
coords = st.floats(min_value=-100_000.0, max_value=100_000.0, allow_nan=False)
#: Any angle, radians, including several turns either way.
angles = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)
#: Airspeeds, m/s.
speeds = st.floats(min_value=50.0, max_value=600.0, allow_nan=False)
#: Altitudes, metres.
heights = st.floats(min_value=0.0, max_value=15_000.0, allow_nan=False)


@st.composite
def states(draw: st.DrawFn) -> np.ndarray:
    """A kinematic state (x_m, y_m, theta_rad, v_mps)."""
    return np.array([draw(coords), draw(coords), draw(angles), draw(speeds)])


@st.composite
def rigid_motions(draw: st.DrawFn) -> tuple[float, float, float]:
    """A rotation angle and a translation (rad, m, m) applied to a whole scene."""
    return (
        draw(st.floats(min_value=-np.pi, max_value=np.pi, allow_nan=False)),
        draw(st.floats(min_value=-50_000.0, max_value=50_000.0, allow_nan=False)),
        draw(st.floats(min_value=-50_000.0, max_value=50_000.0, allow_nan=False)),
    )


def move_xy(xy: np.ndarray, motion: tuple[float, float, float]) -> np.ndarray:
    """Rotate points (..., 2) about the origin by motion[0], then translate."""
    rot, dx, dy = motion
    p = np.asarray(xy, dtype=float)
    c, s = np.cos(rot), np.sin(rot)
    return np.stack([c * p[..., 0] - s * p[..., 1] + dx, s * p[..., 0] + c * p[..., 1] + dy], -1)


def move_state(state: np.ndarray, motion: tuple[float, float, float]) -> np.ndarray:
    """Apply a rigid motion to states (..., >=3): positions move, headings turn."""
    out = np.array(state, dtype=float, copy=True)
    out[..., :2] = move_xy(out[..., :2], motion)
    out[..., 2] = out[..., 2] + motion[0]
    return out


def angle_diff(a: float | np.ndarray, b: float | np.ndarray) -> np.ndarray:
    """Smallest signed difference a - b of two angles, radians (for comparisons)."""
    return np.asarray(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))
