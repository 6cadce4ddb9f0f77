"""The benchmarks' timer."""

import time

import pytest

from moderl_ocp.testing.timing import median_seconds


def test_median_seconds_times_each_call_after_one_untimed_call():
    calls = []

    def fn():
        calls.append(None)
        time.sleep(0.05 if len(calls) == 1 else 0.002)  # a slow first call stays out

    t = median_seconds(fn, 5)
    assert len(calls) == 6 and 0.002 <= t < 0.04
    with pytest.raises(ValueError, match="repeats must be an integer >= 1; got 0"):
        median_seconds(fn, 0)
