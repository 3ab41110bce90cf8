"""One pair's feature work spread over threads. OpenCV releases Python's lock while it computes,
so KLT over parts of the points, or FAST beside the Python solver, runs on several cores. The
results are the serial ones: KLT tracks each point on its own (a point's track does not depend
on which others are in the call), and FAST over the whole image gives the corners its runs of
buckets give. With helpers, a new key frame is built on a thread of its own once the pair's
motion is known, so the caller reads the next images meanwhile (the next pair waits for it).
``threads`` 1 runs everything in the caller's thread (the live estimator)."""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from appliance.estimators.egomotion import features
from appliance.estimators.egomotion.features import FeatureParams

MIN_CHUNK = 48  # points below which a KLT call is not split (each part rebuilds both pyramids)
MAX_THREADS = 2  # an offline run's default at most: the measured configuration (three threads
# on two loaded cores cost 5 ms CPU a pair more, split KLT calls rebuilding their pyramids, and
# were not faster); more can be asked for (``threads``), with the same poses

Tracker = Callable[[np.ndarray, np.ndarray | None], tuple[np.ndarray, np.ndarray]]


def offline_threads() -> int:
    """Threads an offline run uses: the cores this process may run on, at most ``MAX_THREADS``."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return max(1, min(MAX_THREADS, cores))


def _done(value: object) -> Future:
    future: Future = Future()
    future.set_result(value)
    return future


class Workers:
    """``threads`` - 1 helper threads beside the caller's (none for 1), and with helpers one
    more for ``background``; ``close`` ends them."""

    def __init__(self, threads: int) -> None:
        self.threads = max(1, threads)
        self._pool: ThreadPoolExecutor | None = None
        self._background: ThreadPoolExecutor | None = None
        if self.threads > 1:
            self._pool = ThreadPoolExecutor(self.threads - 1, thread_name_prefix="egomotion")
            self._background = ThreadPoolExecutor(1, thread_name_prefix="egomotion-key-frame")

    def close(self) -> None:
        """Wait for the work handed out and end the threads (the workers run serially after)."""
        for pool in (self._background, self._pool):
            if pool is not None:
                pool.shutdown(wait=True)
        self._pool = self._background = None

    @property
    def parallel(self) -> bool:
        return self._pool is not None

    @property
    def spare(self) -> bool:
        """Helpers beyond the one the fixed tasks keep busy (a backward check, FAST beside
        RANSAC, a key frame): only then are KLT calls split (each part of a split call builds
        both pyramids again)."""
        return self._pool is not None and self.threads > 2

    def submit(self, function: Callable, *args: object) -> Future:
        """``function(*args)`` on a helper thread (at once in this one without helpers)."""
        if self._pool is None:
            return _done(function(*args))
        return self._pool.submit(function, *args)

    def background(self, function: Callable, *args: object) -> Future:
        """``function(*args)`` on a thread of its own, which may itself split work over the
        helpers (a helper waiting for its own pool's queue could wait for ever)."""
        if self._background is None:
            return _done(function(*args))
        return self._background.submit(function, *args)

    def track(self, image0: np.ndarray, image1: np.ndarray, points: np.ndarray, params: FeatureParams,
              guess: np.ndarray | None = None, backward: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """``features.track`` with the points split over the threads."""
        return self._split(lambda p, g: features.track(image0, image1, p, params, g, backward),
                           points, guess)

    def stereo_match(self, left: np.ndarray, right: np.ndarray, points: np.ndarray,
                     params: FeatureParams, guess: np.ndarray | None = None, backward: bool = True
                     ) -> tuple[np.ndarray, np.ndarray]:
        """``features.stereo_match`` with the points split over the threads."""
        return self._split(lambda p, g: features.stereo_match(left, right, p, params, g, backward),
                           points, guess)

    def _split(self, tracker: Tracker, points: np.ndarray, guess: np.ndarray | None
               ) -> tuple[np.ndarray, np.ndarray]:
        parts = min(self.threads, len(points) // MIN_CHUNK)
        if self._pool is None or not self.spare or parts <= 1:
            return tracker(points, guess)
        bounds = np.linspace(0, len(points), parts + 1).round().astype(int)
        chunks = [(points[a:b], None if guess is None else guess[a:b])
                  for a, b in itertools.pairwise(bounds)]
        pool = self._pool
        futures = [pool.submit(tracker, *chunk) for chunk in chunks[1:]]
        results = [tracker(*chunks[0])] + [future.result() for future in futures]
        return (np.vstack([r[0] for r in results]).astype(np.float32),
                np.concatenate([r[1] for r in results]))
