# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Design grid, beta_s, neighbourhoods U_s, corner points, Lemma 1 interpolation, gain tables.

Section 3.2 of the paper.  Decisions where the paper is silent (errata 7-9):

* **beta_s** (``auto``): the largest ||A(rho) - A(rho_s)||_2 over the *full* spacing to the
  neighbouring design points, [rho_{s-1}, rho_{s+1}] (Gamma's ends for the outer points),
  so neighbouring U_s overlap on a whole interval (errata 8; gives 0.3111 in Section 4).
* **U_s**: the largest connected interval around rho_s inside Gamma where eq.
  (designpoints) holds, found on a dense grid and refined by bisection.
* **corners** underline rho_{s+1} < bar rho_s: for a fixed ``design.corners`` fraction
  the interpolation window is that centred fraction of the overlap
  [max(rho_s, inf U_{s+1}), min(rho_{s+1}, sup U_s)] (:func:`corner_points`); with
  ``auto`` (the default) :mod:`lpv_core.corners` chooses them.  Wider windows give a
  smaller d(Y^-1)/d rho and so a larger admissible rate in Theorem 2.
* **switching** rule (baseline): the nearest design point; the switch between s and s+1 is
  at the midpoint (rho_s + rho_{s+1})/2 (which must lie in U_s and U_{s+1}); at the
  midpoint itself the upper point's gain applies.

Interpolation (Lemma 1): on [underline rho_{s+1}, bar rho_s], with
gamma = (bar rho_s - rho)/(bar rho_s - underline rho_{s+1}), Y_gamma and the
*reciprocals* of every multiplier are convex combinations, i.e. the whole decision vector
x (see :mod:`lmi`) is, which is exactly eqs. (definitionY)-(definitionY.d_i=0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import LPVError

__all__ = [
    "auto_design_points",
    "auto_beta",
    "neighbourhood",
    "corner_points",
    "Interpolation",
    "switch_points",
    "build_table",
    "table_eval",
]


def _anorm(A_fn, rho: np.ndarray, A_s: np.ndarray) -> np.ndarray:
    """||A(rho) - A(rho_s)||_2 for every rho (batched spectral norms)."""
    stack = A_fn(np.atleast_1d(np.asarray(rho, dtype=float))) - A_s
    return np.linalg.norm(stack, ord=2, axis=(1, 2))


def auto_design_points(gamma: tuple[float, float], count: int) -> list[float]:
    """``count`` equally spaced design points covering Gamma, ends included (Section 4)."""
    if count == 1:
        return [0.5 * (gamma[0] + gamma[1])]
    return list(np.linspace(gamma[0], gamma[1], count))


def auto_beta(A_fn, points: list[float], gamma: tuple[float, float],
              samples: int = 2001) -> list[float]:
    """beta_s = max ||A(rho) - A(rho_s)||_2 over [rho_{s-1}, rho_{s+1}] (errata 8)."""
    out = []
    M = len(points)
    for s, r in enumerate(points):
        lo = points[s - 1] if s > 0 else gamma[0]
        hi = points[s + 1] if s < M - 1 else gamma[1]
        grid = np.linspace(lo, hi, samples)
        out.append(float(_anorm(A_fn, grid, A_fn(r)).max()) * (1 + 1e-9) + 1e-12)
    return out


def neighbourhood(A_fn, rho_s: float, beta: float, gamma: tuple[float, float],
                  samples: int = 2001) -> tuple[float, float]:
    """U_s: the largest connected interval around rho_s in Gamma with eq. (designpoints)."""
    A_s = A_fn(rho_s)

    def ok(r: float) -> bool:
        return np.linalg.norm(A_fn(r) - A_s, 2) <= beta

    ends = []
    for end in (gamma[0], gamma[1]):
        grid = np.linspace(rho_s, end, samples)
        good = _anorm(A_fn, grid, A_s) <= beta
        if good.all():
            ends.append(end)
            continue
        k = int(np.argmin(good))  # first failing sample
        a, b = grid[k - 1], grid[k]
        for _ in range(60):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if ok(mid) else (a, mid)
        ends.append(float(a))
    return ends[0], ends[1]


def corner_points(points: list[float], U: list[tuple[float, float]],
                  fraction: float) -> list[tuple[float, float]]:
    """Corners (underline rho_{s+1}, bar rho_s) of each interpolation window (errata 7).

    Raises
    ------
    LPVError
        If U_s and U_{s+1} do not overlap between rho_s and rho_{s+1}.
    """
    out = []
    for s in range(len(points) - 1):
        lo = max(points[s], U[s + 1][0])
        hi = min(points[s + 1], U[s][1])
        if not hi > lo:
            raise LPVError(
                f"U_{s + 1} = [{U[s][0]:.4g}, {U[s][1]:.4g}] and U_{s + 2} = "
                f"[{U[s + 1][0]:.4g}, {U[s + 1][1]:.4g}] do not overlap between design points "
                f"{points[s]:.4g} and {points[s + 1]:.4g}: interpolation is impossible "
                "(add design points or increase beta)")
        mid, half = 0.5 * (lo + hi), 0.5 * fraction * (hi - lo)
        out.append((mid - half, mid + half))
    return out


def switch_points(points: list[float]) -> list[float]:
    """Switching rule (baseline): nearest design point, switching at the midpoints."""
    return [0.5 * (points[s] + points[s + 1]) for s in range(len(points) - 1)]


@dataclass
class Interpolation:
    """The continuous schedule rho -> x_rho (Lemma 1) and rho -> Y_rho (eq. definitionY)."""

    points: list[float]
    corners: list[tuple[float, float]]
    xs: list[np.ndarray]

    def weights(self, rho: float) -> tuple[int, float]:
        """(s, gamma): x_rho = gamma x_s + (1 - gamma) x_{s+1} (0-based s)."""
        M = len(self.points)
        if M == 1:
            return 0, 1.0
        for s in range(M - 1):
            under, bar = self.corners[s]
            if rho < under:
                return s, 1.0
            if rho <= bar:
                return s, (bar - rho) / (bar - under)  # gamma(rho) of Section 3.2
        return M - 2, 0.0

    def x(self, rho: float) -> np.ndarray:
        """The interpolated decision vector x_rho."""
        s, g = self.weights(rho)
        if g == 1.0:
            return self.xs[s]
        return g * self.xs[s] + (1.0 - g) * self.xs[s + 1]

    def switching_index(self, rho: float) -> int:
        """Design point used by the switching protocol at rho."""
        sw = switch_points(self.points)
        return int(np.searchsorted(sw, rho, side="right"))


def table_eval(grid: np.ndarray, values: np.ndarray, rho: float) -> np.ndarray:
    """Evaluate a gain table by linear interpolation (rho clipped to the grid).

    At a repeated grid point the later entry applies for rho >= that point, which is how
    a switching schedule encodes its jumps exactly.  ``values`` has one row per grid point.
    """
    grid = np.asarray(grid)
    r = min(max(rho, grid[0]), grid[-1])
    k = int(np.searchsorted(grid, r, side="right")) - 1
    k = min(max(k, 0), len(grid) - 2)
    g0, g1 = grid[k], grid[k + 1]
    if g1 == g0:
        return values[k + 1]
    w = (r - g0) / (g1 - g0)
    return (1 - w) * values[k] + w * values[k + 1]


def build_table(K_fn, gamma: tuple[float, float], breakpoints: list[float],
                curved: list[tuple[float, float]], tol: float,
                max_points: int = 20000) -> tuple[np.ndarray, np.ndarray]:
    """Sample K(rho) on a grid containing every breakpoint, refined where K is curved.

    Inside each ``curved`` interval (the interpolation windows, where K_i = c Y_rho^-1 is
    non-linear in rho) intervals are bisected until linear interpolation matches K at the
    midpoint and quarter points within relative error ``tol``.

    Returns
    -------
    grid : ndarray
    values : ndarray, shape (len(grid), p*n), row-major K per grid point
    """
    pts = sorted({gamma[0], gamma[1], *[b for b in breakpoints if gamma[0] <= b <= gamma[1]]})
    grid = [pts[0]]
    for a, b in zip(pts[:-1], pts[1:]):
        is_curved = any(lo - 1e-15 <= a and b <= hi + 1e-15 for lo, hi in curved)
        if not is_curved:
            grid.append(b)
            continue
        stack = [(a, b)]
        seg = []
        while stack:
            lo, hi = stack.pop()
            Klo, Khi = K_fn(lo).ravel(), K_fn(hi).ravel()
            bad = False
            for w in (0.25, 0.5, 0.75):
                r = lo + w * (hi - lo)
                exact = K_fn(r).ravel()
                lin = (1 - w) * Klo + w * Khi
                if np.abs(lin - exact).max() > tol * max(np.abs(exact).max(), 1e-300):
                    bad = True
                    break
            if bad and (hi - lo) > 1e-9 and len(seg) + len(grid) < max_points:
                mid = 0.5 * (lo + hi)
                stack.append((mid, hi))
                stack.append((lo, mid))
            else:
                seg.append(hi)
        grid.extend(sorted(seg))
    g = np.array(grid)
    return g, np.array([K_fn(r).ravel() for r in g])
