# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Corner points chosen by the design: the interpolation windows that give the tightest bound.

Once the LMIs of Theorem 1 are solved at the design points, the Theorem 2 bound of
eq. (cost function TH2), lambda_hat/((1 - q) sigma^2) sum_i e_i(0)' Y_{rho(0)}^-1 e_i(0),
depends on the corners underline rho_{s+1} < bar rho_s only through q (and through
Y_{rho(0)} when rho(0) lies inside a window).  This module chooses them.

What is optimised (docs/reproduction.md, "Decisions (paper errata)" 7 and 13)
-----------------------------------------------------------------------------
The proof of Theorem 2 needs, at every t, ||d/dt Y_rho^-1|| <= q lambda_min(M(rho(t)))
with M(rho) = Y_rho^-1 B1 R^-1 B1' Y_rho^-1 + Qbar (the inequality after eq. (V1-V1) is
derived from it); eq. (condition TH3) is one sufficient condition for it, with the global
sup|rho_dot|, the global varrho and the global eta.  Two rate conditions are implemented:

* ``uniform`` -- eq. (condition TH3) as printed: q = sup|rho_dot| varrho / eta.  On window
  s, ||d Y^-1/d rho|| = ||Y_gamma^-1 (Y_s - Y_{s+1}) Y_gamma^-1|| / w_s with
  w_s = bar rho_s - underline rho_{s+1} (eq. Smooth 2 with errata 5), and eta does not
  depend on the corners (Y_gamma spans the same segment for every window), so q is
  minimised by the widest window: **closed form**, the whole overlap less the strictness
  margin, position irrelevant.
* ``pointwise`` (default) -- the proof's own inequality along the scenario's rho(t):
  q = max_s sup_{rho in window s} r(rho) ||d Y^-1/d rho|| / lambda_min(M(rho)), with the
  rate envelope r(rho) = sup{|rho_dot(t)| : t >= 0, rho(t) = rho} (outside the windows
  Y_rho is constant and nothing is required).  It is never larger than the uniform q.
  For rho(t) = cos t, r(rho) = sqrt(1 - rho^2) is small near rho = +-1, so the position
  of each window matters as well as its width: no closed form; each window is a bounded
  2-D problem (width fraction f, position t), solved by a grid over (f, t) that contains
  every centred fixed fraction, polished by ``scipy.optimize.minimize`` (Powell, bounds).

The windows are independent (q is the max over windows of a per-window q_s, and each q_s
depends only on that window's two corners), so each q_s is minimised separately; the one
window that may contain rho(0) is optimised for the bound itself.  The LMIs are not
re-solved.  Lemma 1's conditions: every corner lies at least ``CORNER_MARGIN`` times the
overlap width inside the overlap of U_s and U_{s+1} between rho_s and rho_{s+1} (so the
widest window is the centred 99.5 %), which keeps both end points of every window feasible
for the reduced LMIs (LMI Dircted uncertain); the design re-verifies Upsilon_i < 0 on the
grid for the chosen corners (:func:`lpv_core.design.interpolation_check`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from .scenario import RhoSignal

__all__ = [
    "CORNER_MARGIN",
    "RATE_CONDITIONS",
    "rate_envelope",
    "envelope_breaks",
    "WindowProfile",
    "window_profiles",
    "window_q",
    "optimise_corners",
]

CORNER_MARGIN = 0.0025
"""Corners stay this fraction of the overlap width inside the overlap (strict ordering)."""

RATE_CONDITIONS = ("pointwise", "uniform")


def rate_envelope(sig: RhoSignal, rho: np.ndarray | float) -> np.ndarray:
    """r(rho) = sup{|rho_dot(t)| : t >= 0, rho(t) = rho}: eq. (condition TH3) pointwise.

    Values of rho that rho(t) never takes get 0 (nothing is required there).  For a
    ``table`` the envelope is the largest |slope| of the segments whose closed rho-range
    contains rho (upper semicontinuous); a ``ramp`` gets its |rate| everywhere.

    Parameters
    ----------
    sig : RhoSignal
    rho : float or ndarray

    Returns
    -------
    ndarray
        Same shape as ``rho``.
    """
    r = np.asarray(rho, dtype=float)
    p = sig.params
    if sig.kind == "cos":
        a, w, off = abs(p["amplitude"]), abs(p["omega"]), p["offset"]
        if a == 0.0 or w == 0.0:
            return np.zeros_like(r)
        u = (r - off) / a
        inside = np.abs(u) <= 1.0
        # rho = off + a cos(phi): |rho_dot| = a w |sin(phi)| = w sqrt(a^2 - (rho - off)^2)
        return np.where(inside, a * w * np.sqrt(np.clip(1.0 - u * u, 0.0, None)), 0.0)
    if sig.kind == "constant":
        return np.zeros_like(r)
    if sig.kind == "ramp":
        return np.full_like(r, abs(p["rate"]))
    ts, rs = np.asarray(p["t"]), np.asarray(p["rho"])
    out = np.zeros_like(r)
    for k in range(len(ts) - 1):
        lo, hi = min(rs[k], rs[k + 1]), max(rs[k], rs[k + 1])
        slope = abs((rs[k + 1] - rs[k]) / (ts[k + 1] - ts[k]))
        out = np.where((r >= lo) & (r <= hi), np.maximum(out, slope), out)
    return out


def envelope_breaks(sig: RhoSignal) -> list[float]:
    """Return the rho values where :func:`rate_envelope` may jump (a table's values)."""
    if sig.kind == "table":
        return sorted({float(v) for v in sig.params["rho"]})
    if sig.kind == "cos":
        a, off = abs(sig.params["amplitude"]), sig.params["offset"]
        return [off - a, off + a]
    return []


@dataclass
class WindowProfile:
    """Corner-independent functions of gamma on window s (gamma = 1 at rho_s's side).

    ``dnorm[k]`` = ||Y_g^-1 (Y_s - Y_{s+1}) Y_g^-1||_2 (eq. Smooth 2, without the
    1/w_s of errata 5) and ``lam[k]`` = lambda_min(Y_g^-1 B1 R^-1 B1' Y_g^-1 + Qbar)
    (the integrand of eta, eq. condition TH3), with Y_g = g Y_s + (1 - g) Y_{s+1}.
    """

    s: int
    overlap: tuple[float, float]
    Ys: np.ndarray
    Yn: np.ndarray
    gamma: np.ndarray
    dnorm: np.ndarray
    lam: np.ndarray


def _profile_values(Ys: np.ndarray, Yn: np.ndarray, BRB: np.ndarray, Qbar: np.ndarray,
                    g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(dnorm, lam) of :class:`WindowProfile` at the gammas ``g`` (batched)."""
    Yg = g[:, None, None] * Ys + (1.0 - g)[:, None, None] * Yn  # eq. (definitionY)
    Yi = np.linalg.inv(Yg)
    D = Yi @ (Ys - Yn) @ Yi
    dn = np.linalg.norm(D, ord=2, axis=(1, 2))
    lam = np.linalg.eigvalsh(Yi @ BRB @ Yi + Qbar).min(axis=1)
    return dn, lam


def window_profiles(Ys_list: list[np.ndarray], overlaps: list[tuple[float, float]],
                    BRB: np.ndarray, Qbar: np.ndarray, samples: int = 401) -> list[WindowProfile]:
    """The :class:`WindowProfile` of every window between consecutive design points."""
    g = np.linspace(0.0, 1.0, samples)
    out = []
    for s, ov in enumerate(overlaps):
        dn, lam = _profile_values(Ys_list[s], Ys_list[s + 1], BRB, Qbar, g)
        out.append(WindowProfile(s, ov, Ys_list[s], Ys_list[s + 1], g, dn, lam))
    return out


def window_q(prof: WindowProfile, under: np.ndarray, bar: np.ndarray, sig: RhoSignal,
             condition: str, eta: float) -> np.ndarray:
    """q_s of window s for corner pairs (underline rho_{s+1}, bar rho_s) (batched, on the grid).

    ``pointwise``: max_g r(rho(g)) dnorm(g) / (w lam(g)) with rho(g) = bar - g w,
    w = bar - under (gamma of Section 3.2, |d gamma/d rho| = 1/w, errata 5).
    ``uniform``: sup|rho_dot| max_g dnorm(g) / (w eta) (eq. condition TH3).
    """
    under = np.atleast_1d(np.asarray(under, dtype=float))
    bar = np.atleast_1d(np.asarray(bar, dtype=float))
    w = bar - under
    if condition == "uniform":
        return sig.sup_rate() * float(prof.dnorm.max()) / (w * eta)
    rho = bar[:, None] - prof.gamma[None, :] * w[:, None]
    ratio = rate_envelope(sig, rho) * (prof.dnorm / prof.lam)[None, :]
    return ratio.max(axis=1) / w


def _corners_of(ov: tuple[float, float], f: np.ndarray, t: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """Corners from width fraction f in (0, 1 - 2 margin] and position t in [0, 1]."""
    lo, hi = ov
    L = hi - lo
    w = f * L
    under = lo + CORNER_MARGIN * L + t * (L * (1.0 - 2.0 * CORNER_MARGIN) - w)
    return under, under + w


def optimise_corners(profiles: list[WindowProfile], sig: RhoSignal, condition: str, eta: float,
                     rho0: float, base_of_Y, fractions: list[float] | None = None) -> dict:
    """Corners minimising the certified Theorem 2 bound (see the module docstring).

    Parameters
    ----------
    profiles : list of WindowProfile
    sig : RhoSignal
        The scenario's rho(t).
    condition : {'pointwise', 'uniform'}
    eta : float
        eta of eq. (condition TH3) (used by the uniform condition only).
    rho0 : float
        rho(0): the window containing it is optimised for the bound itself.
    base_of_Y : callable
        Y -> lambda_hat/sigma^2 sum_i e_i(0)' Y^-1 e_i(0) (eq. cost function TH2 without
        the 1/(1 - q)).
    fractions : list of float, optional
        Centred fixed fractions always tried (the grid contains them).

    Returns
    -------
    dict
        ``corners`` (list of pairs), ``q_windows`` (grid estimate per window),
        ``method`` per window and ``seconds``.
    """
    t0 = time.perf_counter()
    fmax = 1.0 - 2.0 * CORNER_MARGIN
    fr = np.unique(np.concatenate([np.linspace(0.02, fmax, 50),
                                   [f for f in (fractions or []) if 0 < f <= fmax]]))
    tt = np.linspace(0.0, 1.0, 41)
    F, T = (a.ravel() for a in np.meshgrid(fr, tt, indexing="ij"))

    def q_of(prof, f, t):
        u, b = _corners_of(prof.overlap, np.atleast_1d(f), np.atleast_1d(t))
        return window_q(prof, u, b, sig, condition, eta)

    def solve(prof, objective):
        vals = objective(F, T)
        k = int(np.argmin(vals))
        best = (float(vals[k]), float(F[k]), float(T[k]))
        centred = float(objective(np.array([fmax]), np.array([0.5]))[0])
        if centred <= best[0] * (1 + 1e-12):  # ties (e.g. constant rho): the widest window
            return (centred, fmax, 0.5), "grid (widest window ties)"
        if not math.isfinite(best[0]):
            return best, "grid"
        res = minimize(lambda z: float(objective(np.array([z[0]]), np.array([z[1]]))[0]),
                       x0=[best[1], best[2]], method="Powell",
                       bounds=[(fr[0], fmax), (0.0, 1.0)], options={"xtol": 1e-6, "ftol": 1e-10})
        if res.success and float(res.fun) < best[0]:
            return (float(res.fun), float(res.x[0]), float(res.x[1])), "grid + Powell"
        return best, "grid"

    corners, qs, methods, s0 = [], [], [], None
    for prof in profiles:
        lo, hi = prof.overlap
        if lo < rho0 < hi:
            s0 = prof.s
        if condition == "uniform" and prof.s != s0:
            # closed form: q_s is proportional to 1/w_s (eq. condition TH3 with errata 5)
            u, b = _corners_of(prof.overlap, np.array([fmax]), np.array([0.5]))
            corners.append((float(u[0]), float(b[0])))
            qs.append(float(q_of(prof, fmax, 0.5)[0]))
            methods.append("closed form (widest window)")
            continue
        (qv, f, t), how = solve(prof, lambda f, t, prof=prof: q_of(prof, f, t))
        u, b = _corners_of(prof.overlap, np.array([f]), np.array([t]))
        corners.append((float(u[0]), float(b[0])))
        qs.append(qv)
        methods.append(how)
    if s0 is not None:
        prof = profiles[s0]
        q_rest = max([q for k, q in enumerate(qs) if k != s0], default=0.0)

        def bound_obj(f, t, prof=prof):
            u, b = _corners_of(prof.overlap, f, t)
            q = np.maximum(window_q(prof, u, b, sig, condition, eta), q_rest)
            g0 = np.clip((b - rho0) / (b - u), 0.0, 1.0)  # gamma(rho(0)), Section 3.2
            base = np.array([base_of_Y(g * prof.Ys + (1 - g) * prof.Yn) for g in g0])
            return np.where(q < 1, base / np.maximum(1 - q, 1e-300), np.inf)

        (_, f, t), how = solve(prof, bound_obj)
        u, b = _corners_of(prof.overlap, np.array([f]), np.array([t]))
        corners[s0] = (float(u[0]), float(b[0]))
        qs[s0] = float(q_of(prof, f, t)[0])
        methods[s0] = how + " (window holds rho(0): bound minimised)"
    return {"corners": corners, "q_windows": qs, "method": methods,
            "seconds": time.perf_counter() - t0}
