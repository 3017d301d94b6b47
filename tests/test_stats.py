"""Running quantiles (the realtime progress line) and the process memory helper."""

import math
import os

import numpy as np
import pytest

from lpv_core.stats import RunningQuantiles, memory_mb


@pytest.mark.parametrize("seed", range(5))
def test_running_quantiles_match_numpy_within_half_a_bin(seed):
    rng = np.random.default_rng(seed)
    # latencies as a realtime run has them: a log-normal body and a heavy tail, NaN gaps
    x = np.concatenate([rng.lognormal(0.5, 0.6, 50_000), rng.pareto(1.5, 500) * 20 + 5])
    x[rng.integers(0, x.size, 300)] = np.nan
    rq = RunningQuantiles()
    for part in np.array_split(x, 37):  # added window by window, as the plant does
        rq.add(part)
    finite = x[np.isfinite(x)]
    assert rq.n == finite.size
    half_bin = 10 ** (0.5 / 200) - 1
    for q in (0.5, 0.9, 0.99, 0.999):
        exact = np.quantile(finite, q, method="inverted_cdf")
        assert abs(rq.quantile(q) / exact - 1) <= half_bin + 1e-12, q
    assert rq.quantile(1.0) == finite.max()


def test_running_quantiles_memory_does_not_grow_with_the_data():
    rq = RunningQuantiles()
    size = rq.counts.nbytes
    for _ in range(50):
        rq.add(np.random.default_rng(0).exponential(2.0, 10_000))
    assert rq.counts.nbytes == size and rq.n == 500_000


def test_running_quantiles_empty_and_out_of_range():
    rq = RunningQuantiles(lo=1e-2, hi=1e2)
    assert math.isnan(rq.quantile(0.99))
    rq.add(np.array([1e-9, 1e9, np.inf, -np.inf, np.nan]))
    assert rq.n == 2 and rq.quantile(1.0) == 1e9 and rq.quantile(0.5) < 1.1e-2
    with pytest.raises(ValueError):
        RunningQuantiles(lo=0.0)


def test_memory_mb_reads_this_process():
    rss, hwm = memory_mb()
    assert 1 < rss <= hwm
    rss_pid, _ = memory_mb(os.getpid())
    assert rss_pid == pytest.approx(rss, rel=0.5)
    assert all(math.isnan(v) for v in memory_mb(2**31 - 1))
