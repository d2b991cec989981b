"""Mission time, injected wherever time matters.

Two clocks with one interface:

* :class:`MissionClock` - free running: wall time scaled by a speed-up (``--connect`` to
  external SITL or vehicles, ``--no-lockstep``). :meth:`MissionClock.set_speedup` rescales it
  without a jump (the late-cycle throttle).
* :class:`LockstepClock` - the bundled fleet's time: it moves only when the fleet marks the
  end of a granted step (:meth:`LockstepClock.advance_to`), and every sleeper whose deadline
  has come is woken then, in deadline order. Nothing here depends on how fast the machine is.

``wait_reply(future, timeout_s)`` waits for an answer from a vehicle: wall seconds when free
running (the network's time), mission seconds in lockstep (a paused fleet answers within the
same step, so only a missing answer times out, never a slow machine).
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import math
import time
from collections.abc import Callable
from typing import Any, TypeVar

T = TypeVar("T")


class MissionClock:
    """``now()`` is mission seconds since start; ``sleep(dt)`` sleeps ``dt`` mission seconds."""

    lockstep = False

    def __init__(self, speedup: float = 1.0) -> None:
        if not speedup > 0 or math.isinf(speedup):
            raise ValueError(f"speed-up must be finite and > 0, got {speedup}")
        self.speedup = float(speedup)
        self._wall = time.monotonic
        self._start = self._wall()
        self._t0 = self._start  # wall time at mission time _m0
        self._m0 = 0.0

    def now(self) -> float:
        return self._m0 + (self._wall() - self._t0) * self.speedup

    def wall_elapsed(self) -> float:
        return self._wall() - self._start

    def restart(self) -> None:
        """Mission time 0 is now."""
        self._t0, self._m0 = self._wall(), 0.0

    def set_speedup(self, speedup: float) -> None:
        """Run at ``speedup`` from now on, continuing from the present mission time."""
        if not speedup > 0 or math.isinf(speedup):
            raise ValueError(f"speed-up must be finite and > 0, got {speedup}")
        self._m0, self._t0 = self.now(), self._wall()
        self.speedup = float(speedup)

    def arrival_s(self) -> float:
        """The mission time of what arrives now."""
        return self.now()

    async def sleep(self, mission_s: float) -> None:
        await asyncio.sleep(max(mission_s, 0.0) / self.speedup)

    async def sleep_until(self, mission_t: float) -> None:
        await self.sleep(mission_t - self.now())

    async def wait_reply(self, future: asyncio.Future[T], timeout_s: float) -> T:
        return await asyncio.wait_for(asyncio.shield(future), timeout_s)


class LockstepClock:
    """Mission time as the fleet reports it; see the module doc.

    ``speedup`` is the cap on mission time per wall time (``inf``: as fast as both sides
    can); the service paces its grants with it.
    """

    lockstep = True

    def __init__(self, speedup: float = math.inf) -> None:
        if not speedup > 0:
            raise ValueError(f"speed-up cap must be > 0, got {speedup}")
        self.speedup = float(speedup)
        self._wall = time.monotonic
        self._start = self._wall()
        self._t = 0.0
        self.granted_s = 0.0
        self._seq = itertools.count()
        # (due mission s, tie-break, a sleeper's future or a call_at callback)
        self._sleepers: list[tuple[float, int, asyncio.Future[None] | Callable[[], None]]] = []

    def now(self) -> float:
        return self._t

    def wall_elapsed(self) -> float:
        return self._wall() - self._start

    def arrival_s(self) -> float:
        """The mission time of what arrives now: the granted step's end. The fleet sends a
        step's output when it reaches the grant, so stamping it with the last mark (``now``)
        would date it up to a period early."""
        return max(self.granted_s, self._t)

    def advance_to(self, mission_t: float) -> None:
        """The fleet reached ``mission_t``: wake every sleeper due by then and run every
        :meth:`call_at` callback due, in deadline order."""
        if mission_t > self._t:
            self._t = mission_t
        sleepers = self._sleepers
        while sleepers and sleepers[0][0] <= self._t + 1e-9:
            _, _, due = heapq.heappop(sleepers)
            if isinstance(due, asyncio.Future):
                if not due.done():
                    due.set_result(None)
            else:
                due()

    def call_at(self, mission_t: float, callback: Callable[[], None]) -> None:
        """Call ``callback`` (synchronously, from :meth:`advance_to`) once mission time
        reaches ``mission_t``: a periodic check as a plain call, where a sleeping task
        would cost a task step and a pass of the event loop on every grant."""
        heapq.heappush(self._sleepers, (mission_t, next(self._seq), callback))

    async def sleep(self, mission_s: float) -> None:
        if mission_s <= 0.0:
            await asyncio.sleep(0)
            return
        await self.sleep_until(self._t + mission_s)

    async def sleep_until(self, mission_t: float) -> None:
        if mission_t <= self._t + 1e-9:
            await asyncio.sleep(0)
            return
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        heapq.heappush(self._sleepers, (mission_t, next(self._seq), future))
        await future

    async def wait_reply(self, future: asyncio.Future[T], timeout_s: float) -> T:
        """``future``'s result, or TimeoutError after ``timeout_s`` mission seconds."""
        timer: asyncio.Future[None] = asyncio.ensure_future(self.sleep(timeout_s))
        waits: set[asyncio.Future[Any]] = {future, timer}
        try:
            await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
        finally:
            timer.cancel()
        if future.done():
            return future.result()
        raise TimeoutError


AnyClock = MissionClock | LockstepClock


async def settle(rounds: int = 64) -> None:
    """Yield until no callback is ready (tasks woken by a reply or a clock step have run and
    sent what they send), at most ``rounds`` times. Lockstep grants wait for this, so what a
    cycle sends always precedes the grant that lets the fleet act on it."""
    loop: Any = asyncio.get_running_loop()
    ready = getattr(loop, "_ready", None)
    if ready is not None and not ready:
        return  # nothing to run: a pass of the loop would only poll the sockets
    for _ in range(rounds):
        await asyncio.sleep(0)
        if ready is not None and not ready:
            return
