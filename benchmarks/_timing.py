"""Timing helpers shared by the benchmark modules: CPU time per call, one OpenCV thread."""

from __future__ import annotations

import time
from contextlib import contextmanager

import cv2
import numpy as np


def time_ms(fn, repeats: int) -> tuple[float, float, object]:
    """Median and minimum CPU time (ms) of ``fn()`` over ``repeats`` calls after one warm-up call.

    ``time.process_time`` is used so other processes' time does not count; on a shared machine the
    minimum is the better estimate of the cost. Returns ``(median_ms, min_ms, last_result)``.
    """
    out = fn()  # warm-up (lazy initialisation inside OpenCV, caches)
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        out = fn()
        times.append(1e3 * (time.process_time() - t0))
    return float(np.median(times)), float(np.min(times)), out


def interleaved_ms(fns: dict, repeats: int, clock=time.process_time) -> dict:
    """``{name: (median_ms, min_ms)}`` of every ``fns[name]()``, timed round-robin: each of the ``repeats``
    rounds calls every function once (after one warm-up round), so a noisy spell of a shared machine
    slows all of them alike instead of one configuration. ``clock``: ``time.process_time`` (CPU time)
    or ``time.perf_counter`` (wall clock)."""
    for fn in fns.values():
        fn()
    times = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = clock()
            fn()
            times[name].append(1e3 * (clock() - t0))
    return {name: (float(np.median(t)), float(np.min(t))) for name, t in times.items()}


@contextmanager
def opencv_single_thread():
    """Run the block with OpenCV limited to one thread (speed targets are per core)."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(threads)
