"""gcs_occupy.model.motion: the heading fit's shortcut for histories close to their line."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_occupy.model import motion


@settings(max_examples=300, deadline=None)
@given(span_s=st.floats(15.0, 150.0), turn_deg_s=st.floats(-3.0, 3.0),
       noise_deg=st.floats(0.0, 0.6), wiggle_deg=st.floats(0.0, 0.5),
       period_s=st.floats(15.0, 150.0), seed=st.integers(0, 2**32 - 1))
def test_the_no_weave_shortcut_gives_the_full_fits_answer(
        span_s: float, turn_deg_s: float, noise_deg: float, wiggle_deg: float,
        period_s: float, seed: int) -> None:
    """Near-straight or steadily turning histories (noise and a small wiggle, some under the
    shortcut's RMS bound, some over it): the fit with the shortcut equals the fit without."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, span_s + 1e-9, 1.0)
    theta = (1.0 + math.radians(turn_deg_s) * t
             + math.radians(wiggle_deg) * np.sin(2.0 * math.pi * t / period_s)
             + math.radians(noise_deg) * rng.standard_normal(t.size))
    quick = motion.fit_heading(t, theta)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(motion, "_NO_WEAVE_RMS_RAD", -1.0)  # never skip
        assert motion.fit_heading(t, theta) == quick


def test_the_shortcut_is_taken_for_a_straight_target_and_not_for_a_weave(
        monkeypatch: pytest.MonkeyPatch) -> None:
    calls = []
    fits = motion._weave_fits

    def counted(*args: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        calls.append(1)
        return fits(*args)

    monkeypatch.setattr(motion, "_weave_fits", counted)
    t = np.arange(0.0, 120.0, 1.0)
    assert motion.fit_heading(t, np.full_like(t, 0.3)).straight and not calls
    weave = motion.fit_heading(t, 0.3 + math.radians(20.0) * np.sin(2.0 * math.pi * t / 60.0))
    assert weave.weaving and len(calls) == 2  # the trial periods, then the refinement
