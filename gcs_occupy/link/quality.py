"""How good a vehicle's link is, from what arrives: loss from MAVLink sequence gaps.

Every MAVLink frame carries a one-byte sequence number per sender (system, component).
Frames lost on the way leave gaps; :class:`LinkQuality` counts, over a sliding window of
mission time, how many frames the gaps say were sent and how many arrived. A late frame
(seen after a higher number: reordering by jitter) counts as arrived, so reordering is not
loss. The link is ``degraded`` while the loss is above :data:`DEGRADED_LOSS` (back to ``ok``
below :data:`RECOVERED_LOSS`, so a link near the bound does not flap), and ``lost`` when
nothing at all has arrived for the station's ``LINK_LOST_S``: a lossy link whose telemetry
keeps coming is degraded, never lost.
"""

from __future__ import annotations

import math
from collections import deque

LINK_OK, LINK_DEGRADED, LINK_LOST = "ok", "degraded", "lost"
LOSS_WINDOW_S = 5.0
"""Mission seconds of traffic the loss figure covers."""
DEGRADED_LOSS = 0.05
RECOVERED_LOSS = 0.025
MIN_EXPECTED = 40
"""Frames the window must cover before its loss is judged (a few seconds of telemetry)."""
_BUCKET_S = 1.0
_LATE = 128  # a step of more than this many numbers backwards-or-forwards is a late frame


class LinkQuality:
    """Loss of one sender's frames over the last :data:`LOSS_WINDOW_S` mission seconds."""

    __slots__ = ("_buckets", "_last_seq", "degraded")

    def __init__(self) -> None:
        self._last_seq: int | None = None
        # [start t_s, frames arrived, frames sent according to the sequence numbers]
        self._buckets: deque[list[float]] = deque()
        self.degraded = False

    def note(self, seq: int, now_s: float) -> None:
        """A frame with sequence number ``seq`` arrived at mission time ``now_s``."""
        last = self._last_seq
        if last is None:
            sent = 1
        else:
            step = (seq - last) & 0xFF
            # A duplicate or a late frame arrived but was not newly sent.
            sent = 0 if step == 0 or step > _LATE else step
        if sent:
            self._last_seq = seq
        buckets = self._buckets
        if not buckets or now_s - buckets[-1][0] >= _BUCKET_S:
            buckets.append([now_s, 0.0, 0.0])
            while buckets and buckets[0][0] < now_s - LOSS_WINDOW_S:
                buckets.popleft()
        bucket = buckets[-1]
        bucket[1] += 1
        bucket[2] += sent

    def reset(self) -> None:
        """Forget the history (after a silence the numbers say nothing about loss)."""
        self._last_seq = None
        self._buckets.clear()
        self.degraded = False

    def loss(self, now_s: float) -> float | None:
        """The fraction lost over the window, or None when too few frames to say."""
        arrived = sent = 0.0
        for start, got, expected in self._buckets:
            if start >= now_s - LOSS_WINDOW_S:
                arrived += got
                sent += expected
        if sent < MIN_EXPECTED:
            return None
        return min(1.0, max(0.0, 1.0 - arrived / sent))

    def update(self, now_s: float) -> bool | None:
        """Re-judge ``degraded``; returns the new value when it changed, else None."""
        loss = self.loss(now_s)
        if loss is None:
            return None
        if not self.degraded and loss > DEGRADED_LOSS:
            self.degraded = True
            return True
        if self.degraded and loss < RECOVERED_LOSS:
            self.degraded = False
            return False
        return None


def loss_pct(loss: float | None) -> float | None:
    return None if loss is None or not math.isfinite(loss) else round(100.0 * loss, 1)
