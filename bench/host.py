# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""What the benchmarks say about the host beside every figure they print."""

from __future__ import annotations

import platform


def cpu_model() -> str:
    """The host's CPU model name as /proc/cpuinfo gives it (else platform's guess)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def cpu_jiffies() -> tuple[int, int]:
    """(steal, total) CPU time of the host so far, in clock ticks (/proc/stat; 0s if none)."""
    try:
        with open("/proc/stat") as fh:
            fields = [int(v) for v in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return (fields[7] if len(fields) > 7 else 0), sum(fields[:8])


class Steal:
    """The share of the host's CPU time its hypervisor took (steal) while the block ran.

    A slow phase of a virtual host shows here: the figures of that block are the
    host's, not the code's.
    """

    def __enter__(self) -> Steal:
        self._s0, self._t0 = cpu_jiffies()
        self.fraction: float | None = None
        return self

    def __exit__(self, *exc) -> None:
        s1, t1 = cpu_jiffies()
        self.fraction = (s1 - self._s0) / (t1 - self._t0) if t1 > self._t0 else None
