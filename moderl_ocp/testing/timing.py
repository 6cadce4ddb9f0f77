"""Timing for the benchmarks: the median wall time of repeated calls."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np


def median_seconds(fn: Callable[[], Any], repeats: int) -> float:
    """The median wall time in seconds of ``repeats`` calls of ``fn()``, after one call
    outside the timing (first-call costs such as JIT or caches stay out)."""
    if repeats < 1:
        raise ValueError(f"repeats must be an integer >= 1; got {repeats!r}")
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))
