# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The error of `lpv run`: a live run that could not be completed."""

from __future__ import annotations

__all__ = ["RunError"]


class RunError(RuntimeError):
    """A live run could not be completed (reported as one line by the CLI)."""
