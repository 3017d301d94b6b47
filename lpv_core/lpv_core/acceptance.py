# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The one acceptance test of a design point, shared by the synthesis and the proof check.

Its own module so that the solver (:mod:`lpv_core.solver`, :mod:`lpv_core.joint`) and the
proof (:mod:`lpv_core.proof`, which builds designs) import it without importing each
other.  Decision: Pi_i <= -PI_FRACTION * margin, the design's margin less half for the
solver's residual (docs/integrity.md).
"""

from __future__ import annotations

__all__ = ["PI_FRACTION", "lmi_certified"]

#: Pi_i must be <= -PI_FRACTION * margin at every design point (see the module).
PI_FRACTION = 0.5


def lmi_certified(max_eig_pi: float, max_eig_ari: float, min_eig_y: float,
                  margin: float) -> bool:
    """Whether a point's LMIs of Theorem 1 hold with the margin the proof asks.

    The one acceptance test of a design point: the synthesis (:mod:`lpv_core.solver`,
    :mod:`lpv_core.joint`) and the proof check (:func:`verify_proof`) both use it, so a
    point the synthesis keeps is a point the proof accepts.

    Parameters
    ----------
    max_eig_pi : float
        Largest eigenvalue of Pi_i over the nodes (eq. LMI Dircted).
    max_eig_ari : float
        Largest eigenvalue of the Riccati forms (the Schur complements of Pi_i).
    min_eig_y : float
        Smallest eigenvalue of Y_s.
    margin : float
        The scenario's ``design.margin``.

    Returns
    -------
    bool
        ``max_eig_pi <= -PI_FRACTION * margin``, ``max_eig_ari < 0`` and ``min_eig_y > 0``.
    """
    return bool(max_eig_pi <= -PI_FRACTION * margin and max_eig_ari < 0 and min_eig_y > 0)
