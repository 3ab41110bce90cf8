"""The light planes of the outdoor scene's fast renderer, one set per shadow step, cast ahead.

Shadows and bounces are cast for the sun at whole shadow steps of the epoch
(``SHADOW_STEP_S``): a frame uses the step nearest its time, so the sun it is shaded for is
within ``SHADOW_REUSE_RAD`` of the sun of the frame (the sun turns at most ``SUN_RATE_RAD_S``).
The frame depends only on its time, never on which frames came before. Casting a step's
planes takes 70-130 ms CPU at 640x480; the sun's path is known, so on a live device, while
frames come in sequence, :class:`PlaneCaster` casts the next step's planes in a thread of its
own (the ray casts and array work release the GIL in short pieces) and swaps them in at the
first frame of that step, instead of stalling the camera's render thread there.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

SHADOW_REUSE_RAD = 2e-4  # a frame's shadows are cast for a sun at most this far from its own (0.011 deg)
SUN_RATE_RAD_S = 2 * math.pi / 86400.0  # the fastest the sun's direction turns (at the equinoxes)
SHADOW_STEP_S = 5.0  # shadows are cast every this many s of the epoch: half a step is < SHADOW_REUSE_RAD
BALL_RADIUS = 0.8  # m, the moving ball that casts a shadow of its own

Key = tuple[int | None, bool]  # (shadow step, sun up); the night's planes have no step


def shadow_step(epoch: float) -> int:
    """The shadow step whose sun a frame at ``epoch`` (s) is shaded for: the nearest."""
    return round(epoch / SHADOW_STEP_S)


class Planes:
    """The light of the fast renderer for one sun position. ``shares`` (H*W, 6) float32 holds
    per pixel A (B, G, R) then D (B, G, R): the frame is ``A ambient + D direct`` (A: the sky's
    share, 1 where the sky is seen directly; D: the sun's, shadows and bounces included).
    ``sunlit_k`` (hits, 3) is each hit pixel's direct share before the bounce (k S max(0, N . L)),
    which the ball's shadow takes away. For that shadow the shading points are held in a frame
    along the sun (u, v across it, sorted by u; s along it)."""

    def __init__(self, sun: np.ndarray, up: bool, shares: np.ndarray, sunlit_k: np.ndarray,
                 points: np.ndarray) -> None:
        self.sun, self.up = sun, up
        self.shares, self.sunlit_k = shares, sunlit_k
        if not up:
            return
        across = np.cross(sun, (1.0, 0.0, 0.0) if abs(sun[0]) < 0.9 else (0.0, 1.0, 0.0))
        across /= np.linalg.norm(across)
        self._frame = np.column_stack([across, np.cross(sun, across), sun]).astype(np.float32)
        local = points @ self._frame
        self._order = np.argsort(local[:, 0], kind="stable")
        self._u = np.ascontiguousarray(local[self._order, 0])
        self._vs = np.ascontiguousarray(local[self._order, 1:])

    def ball_shadow(self, centre: np.ndarray) -> np.ndarray:
        """Indices of the shading points whose ray towards the sun passes through the ball."""
        uc, vc, sc = centre.astype(np.float32) @ self._frame
        lo, hi = np.searchsorted(self._u, (uc - BALL_RADIUS, uc + BALL_RADIUS))
        du = self._u[lo:hi] - uc
        dv = self._vs[lo:hi, 0] - vc
        hit = (du * du + dv * dv < BALL_RADIUS**2) & (self._vs[lo:hi, 1] < sc)  # the ball lies sunward
        return self._order[lo:hi][hit]


class PlaneCaster:
    """The planes for each frame: ``planes(epoch, up)``. ``cast(sun, up)`` builds them (sun a
    unit vector, ``up`` whether the frame's sun is above the horizon) and ``sun_at(epoch)`` is
    the ephemeris. Between ``start()`` and ``close()`` (a live device), after a frame of step
    k that came in sequence (the first frame, or one step after the previous), step k + 1 is
    cast in the caster's one thread; its first frame takes that result (waiting if the cast
    is not done). One cast runs at a time, so every frame's planes are the ones a cast on the
    calling thread would give. (One long-lived thread rather than one a cast: its allocations
    come back to the same malloc arena, so the process's memory stays flat.)

    ``cast_inline`` and ``cast_ahead`` count the casts made each way (``ahead_taken`` those
    used), ``inline_s`` the wall time the caller spent casting or waiting for a cast."""

    def __init__(self, cast: Callable[[np.ndarray, bool], Planes],
                 sun_at: Callable[[float], np.ndarray]) -> None:
        self._cast, self._sun_at = cast, sun_at
        self._thread: ThreadPoolExecutor | None = None  # casting ahead between start() and close()
        self._current: tuple[Key, Planes] | None = None
        self._pending: tuple[Key, Future[Planes]] | None = None
        self.cast_inline = self.cast_ahead = self.ahead_taken = 0
        self.inline_s = 0.0

    def planes(self, epoch: float, up: bool) -> Planes:
        """The planes a frame at ``epoch`` (s) is rendered with."""
        key: Key = (shadow_step(epoch), True) if up else (None, False)
        current = self._current
        if current is not None and current[0] == key:
            return current[1]
        planes = self._take(key)
        self._current = (key, planes)
        step = key[0]
        if self._thread is not None and step is not None and (current is None or current[0][0] == step - 1):
            self._ahead((step + 1, True))
        return planes

    def start(self) -> None:
        """Cast ahead from now on (in a thread of the caster's own, until ``close``)."""
        if self._thread is None:
            self._thread = ThreadPoolExecutor(1, thread_name_prefix="outdoor-cast-ahead")

    def close(self) -> None:
        """Stop casting ahead: wait for a cast under way (its result is dropped), end the thread."""
        thread, self._thread = self._thread, None
        pending, self._pending = self._pending, None
        if pending is not None:
            pending[1].exception()
        if thread is not None:
            thread.shutdown(wait=True)

    def _take(self, key: Key) -> Planes:
        """The cast ahead for ``key``, or a cast now (after any other cast under way)."""
        began = time.perf_counter()
        try:
            pending, self._pending = self._pending, None
            if pending is not None:
                if pending[0] == key:
                    self.ahead_taken += 1
                    return pending[1].result()
                pending[1].exception()  # a cast for another step: let it finish, drop it
            self.cast_inline += 1
            return self._cast(self._sun_of(key), key[1])
        finally:
            self.inline_s += time.perf_counter() - began

    def _ahead(self, key: Key) -> None:
        assert self._thread is not None
        sun = self._sun_of(key)  # the ephemeris on the caller's thread (its tables are not shared)
        self._pending = (key, self._thread.submit(self._cast, sun, key[1]))  # errors: to _take
        self.cast_ahead += 1

    def _sun_of(self, key: Key) -> np.ndarray:
        step = key[0]
        return np.array([0.0, 0.0, -1.0]) if step is None else self._sun_at(step * SHADOW_STEP_S)
