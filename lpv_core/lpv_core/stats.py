# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Running quantiles of a long series in constant memory, and a process's memory.

A realtime plant prints, every second, the 99th percentile of every latency so far.  An
exact percentile over the whole record costs time and temporaries that grow with the run,
inside the control loop.  :class:`RunningQuantiles` keeps a histogram on logarithmic bins
instead: each new window of values is added once (O(window)), a quantile is read off the
cumulative counts (O(bins)), and its relative error is at most half a bin (0.6 % with the
default 200 bins per decade).  The final figures of a run are computed exactly, once,
from the full record.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["RunningQuantiles", "memory_mb"]


def memory_mb(pid: int | str = "self") -> tuple[float, float]:
    """Return (resident set now, its peak) of a process in MB, from ``/proc/PID/status``.

    NaN for what cannot be read (no such process, not Linux).
    """
    rss = hwm = math.nan
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    rss = int(line.split()[1]) / 1024
                elif line.startswith("VmHWM:"):
                    hwm = int(line.split()[1]) / 1024
    except (OSError, ValueError, IndexError):
        pass
    return rss, hwm


class RunningQuantiles:
    """Histogram on log-spaced bins of positive values, for approximate quantiles.

    Parameters
    ----------
    lo, hi : float
        Range of the bins (values below ``lo`` count in the first bin, above ``hi`` in
        the last).
    bins_per_decade : int
        Resolution: the relative width of a bin is ``10**(1/bins_per_decade) - 1``.
    """

    def __init__(self, lo: float = 1e-3, hi: float = 1e5, bins_per_decade: int = 200) -> None:
        if not 0 < lo < hi:
            raise ValueError(f"need 0 < lo < hi, got {lo}, {hi}")
        self._log_lo = math.log10(lo)
        self._per_decade = int(bins_per_decade)
        n = int(math.ceil((math.log10(hi) - self._log_lo) * self._per_decade))
        self.counts = np.zeros(n, dtype=np.int64)
        self.n = 0
        self.max = -math.inf

    def add(self, values: np.ndarray) -> None:
        """Count every finite value of ``values`` (NaN and inf are skipped)."""
        v = np.asarray(values, dtype=float).ravel()
        v = v[np.isfinite(v)]
        if not v.size:
            return
        with np.errstate(divide="ignore"):
            idx = np.floor((np.log10(np.maximum(v, 1e-300)) - self._log_lo)
                           * self._per_decade)
        idx = np.clip(idx, 0, self.counts.size - 1).astype(np.int64)
        self.counts += np.bincount(idx, minlength=self.counts.size)
        self.n += int(v.size)
        self.max = max(self.max, float(v.max()))

    def quantile(self, q: float) -> float:
        """Return the ``q`` quantile (0..1) of what was added (NaN if nothing was).

        The value is the geometric centre of the bin holding it (within half a bin of
        the exact order statistic), capped by the maximum seen; ``quantile(1)`` is the
        maximum itself.
        """
        if self.n == 0:
            return math.nan
        rank = min(self.n, max(1, int(math.ceil(q * self.n))))
        if rank == self.n:
            return self.max
        b = int(np.searchsorted(np.cumsum(self.counts), rank))
        centre = 10 ** (self._log_lo + (b + 0.5) / self._per_decade)
        return min(centre, self.max)
