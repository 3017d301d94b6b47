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
