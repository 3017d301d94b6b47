# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Domain errors of lpv_core: one-line, user-facing messages."""

from __future__ import annotations

__all__ = ["LPVError", "ScenarioError", "GraphError", "InfeasibleError"]


class LPVError(ValueError):
    """Base class of every error the ``lpv`` CLI reports as a single line."""


def one_line(text: str) -> str:
    """``text`` itself if printable, else with its control characters escaped (one line)."""
    text = str(text)
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii")
                   for c in text)


class ScenarioError(LPVError):
    """A scenario file is malformed: names the file and the key, always on one line."""

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = one_line(source)
        self.key = one_line(key)
        super().__init__(f"{self.source}: {self.key}: {one_line(message)}")


class GraphError(LPVError):
    """A graph violates the paper's standing assumptions (self-loop, Assumption 1)."""


class InfeasibleError(LPVError):
    """The LMIs of Theorem 1 are infeasible at a design point."""

    def __init__(self, message: str, rho: float | None = None, node: int | None = None,
                 beta_feasible: float | None = None) -> None:
        self.rho = rho
        self.node = node
        self.beta_feasible = beta_feasible
        super().__init__(message)
