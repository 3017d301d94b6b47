# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Compiled per-step kernels of lpv_core (issue 34; decision in docs/realtime.md).

:func:`rk4_held_piece` is one sub-interval of :meth:`lpv_core.model.CoupledPlant.step_held`
(the realtime plant's step and the delayed reference's, eq. (all agents dymamic) with u
held): the classical RK4 step of x' = (I (x) A(rho)) x + G x + b, b = B1 u_i (u_0 = 0), and
the cost of eq. (cost function) over it, in one call with no Python object per operation.
:func:`rk4_free_piece` and :func:`rk4_input_piece` are the lockstep held step's two parts
(``CoupledPlant.held``, ``HeldStep.apply``).  :func:`consensus_batch` is eq. (controller)
for a hub's followers (``ConsensusBatch.controls``) and :func:`decode_states` the hub's
plain step's decoding (``agent_node.plain_step``); :func:`encode_states` and
:func:`encode_controls` write a step's messages (``lpv_ros.cdr_block``'s block encoders),
:func:`chunk_records` a recorder's MCAP chunk (``lpv_bag.mcap_file.McapFile.add_chunk``),
:func:`poly_matrices` A(rho) at a step's stage times; :func:`take_controls`,
:func:`close_row`, :func:`tracking_error` and :func:`adjacent_range` the plant loop's
bookkeeping of a step (``plant_sim.plant_loop``, ``plant_sim.run_record``).
Built with ``-O2 -ffp-contract=off`` (no fused multiply-add: the same IEEE operations as
written).  The elementwise updates are numpy's expressions in numpy's order; the products
(A x per agent, G x by CSR row, e'Qe) sum in index order, so the result equals the numpy
step to rounding (tests/test_kernels.py), not bit for bit: every caller of ``step_held``
(the plant and the delayed reference) calls this, so they agree exactly with each other.
"""

import numpy as np

from cpython.bytes cimport PyBytes_AS_STRING, PyBytes_FromStringAndSize, PyBytes_GET_SIZE
from libc.math cimport NAN, cos
from libc.stdlib cimport qsort
from libc.string cimport memcmp, memcpy


cdef void _deriv(const double[:, ::1] A, const int[::1] ptr, const int[::1] idx,
                 const double[::1] val, const double* z, const double* b,
                 double* out, Py_ssize_t N1, Py_ssize_t n) noexcept nogil:
    # out = (I (x) A) z + G z + b (b NULL: b = 0, the input-free part of a held step)
    cdef Py_ssize_t i, r, c, q, row
    cdef double acc
    for i in range(N1):
        for r in range(n):
            acc = 0.0
            for c in range(n):
                acc = acc + A[r, c] * z[i * n + c]
            out[i * n + r] = acc
    for row in range(N1 * n):
        acc = 0.0
        for q in range(ptr[row], ptr[row + 1]):
            acc = acc + val[q] * z[idx[q]]
        if b != NULL:
            out[row] = out[row] + acc + b[row]
        else:
            out[row] = out[row] + acc


cdef double _cost(const double* z, const double[:, ::1] Q, Py_ssize_t N1,
                  Py_ssize_t n) noexcept nogil:
    # sum_i e_i' Q e_i, e_i = x_0 - x_i (eq. cost function's integrand, the state part)
    cdef Py_ssize_t i, a, c
    cdef double total = 0.0, ea, row
    for i in range(1, N1):
        for a in range(n):
            ea = z[a] - z[i * n + a]
            row = 0.0
            for c in range(n):
                row = row + Q[a, c] * (z[c] - z[i * n + c])
            total = total + ea * row
    return total


cdef double _cost_sum(const double* v, const double* w, const double[:, ::1] Q,
                      Py_ssize_t N1, Py_ssize_t n) noexcept nogil:
    # _cost of the stage state z = v + w (the held step's two parts), z formed as numpy's V + W
    cdef Py_ssize_t i, a, c
    cdef double total = 0.0, ea, row
    for i in range(1, N1):
        for a in range(n):
            ea = (v[a] + w[a]) - (v[i * n + a] + w[i * n + a])
            row = 0.0
            for c in range(n):
                row = row + Q[a, c] * ((v[c] + w[c]) - (v[i * n + c] + w[i * n + c]))
            total = total + ea * row
    return total


cdef void _rk4(double dt, const double[:, ::1] A1, const double[:, ::1] A2,
               const double[:, ::1] A3, const int[::1] ptr, const int[::1] idx,
               const double[::1] val, const double* z, const double* b, double* k1,
               double* k2, double* k3, double* k4, double* z2, double* z3, double* z4,
               double* out, Py_ssize_t N1, Py_ssize_t n) noexcept nogil:
    # one classical RK4 step of z' = (I (x) A(rho)) z + G z + b: stage states z2..z4, end out
    cdef Py_ssize_t r, size = N1 * n
    cdef double half = dt / 2
    _deriv(A1, ptr, idx, val, z, b, k1, N1, n)
    for r in range(size):
        z2[r] = z[r] + half * k1[r]
    _deriv(A2, ptr, idx, val, z2, b, k2, N1, n)
    for r in range(size):
        z3[r] = z[r] + half * k2[r]
    _deriv(A2, ptr, idx, val, z3, b, k3, N1, n)
    for r in range(size):
        z4[r] = z[r] + dt * k3[r]
    _deriv(A3, ptr, idx, val, z4, b, k4, N1, n)
    for r in range(size):  # numpy's z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[r] = z[r] + dt / 6 * (k1[r] + 2 * k2[r] + 2 * k3[r] + k4[r])


def rk4_held_piece(double dt, const double[:, ::1] A1, const double[:, ::1] A2,
                   const double[:, ::1] A3, const int[::1] ptr, const int[::1] idx,
                   const double[::1] val, const double[::1] x, const double[:, ::1] U,
                   const double[:, ::1] B1, const double[:, ::1] R,
                   const double[:, ::1] Q, double[::1] out, double[::1] work) -> float:
    """One RK4 sub-interval of ``CoupledPlant.step_held`` with U held; returns its cost.

    Parameters
    ----------
    dt : float
        Length of the sub-interval [s].
    A1, A2, A3 : ndarray, shape (n, n)
        A(rho) at the start, the middle and the end of the sub-interval.
    ptr, idx, val : ndarray
        The coupling G of the sub-interval's piece of Delta(t) in CSR form (int32 indices).
    x : ndarray, shape ((N+1) n,)
        The state at the start, row-major flattened.
    U : ndarray, shape (N+1, p)
        The inputs held over the sub-interval (row 0, the leader's, is not used: u_0 = 0).
    B1, R, Q : ndarray
        The input matrix, and the input and tracking weights of eq. (cost function).
    out : ndarray, shape ((N+1) n,)
        Receives the state at the end (may not be ``x``).
    work : ndarray, at least 9 (N+1) n
        Scratch space.

    Returns
    -------
    float
        dt / 6 (c_1 + 2 c_2 + 2 c_3 + c_4) + dt sum_i u_i' R u_i: the e'Qe part at the four
        stage states (as the numpy step weighs them) and the exact u'Ru part.
    """
    cdef Py_ssize_t n = A1.shape[0], size = x.shape[0], N1 = size // n, p = U.shape[1]
    if out.shape[0] != size or work.shape[0] < 9 * size or U.shape[0] != N1:
        raise ValueError("rk4_held_piece: sizes do not match")
    cdef double dJ
    with nogil:
        dJ = _held_piece(dt, A1, A2, A3, ptr, idx, val, &x[0], U, B1, R, Q, &out[0], &work[0],
                         N1, n, p)
    return dJ


cdef double _held_piece(double dt, const double[:, ::1] A1, const double[:, ::1] A2,
                        const double[:, ::1] A3, const int[::1] ptr, const int[::1] idx,
                        const double[::1] val, const double* z, const double[:, ::1] U,
                        const double[:, ::1] B1, const double[:, ::1] R,
                        const double[:, ::1] Q, double* out, double* work, Py_ssize_t N1,
                        Py_ssize_t n, Py_ssize_t p) noexcept nogil:
    # rk4_held_piece's work: b = B1 u_i, u'Ru, the RK4 step into out and its e'Qe weights
    cdef Py_ssize_t i, r, q, s, size = N1 * n
    cdef double acc, uRu = 0.0, wc
    cdef double* k1 = work
    cdef double* k2 = work + size
    cdef double* k3 = work + 2 * size
    cdef double* k4 = work + 3 * size
    cdef double* z2 = work + 4 * size
    cdef double* z3 = work + 5 * size
    cdef double* z4 = work + 6 * size
    cdef double* b = work + 7 * size
    for r in range(n):  # b_0 = 0: the leader is not controlled
        b[r] = 0.0
    for i in range(1, N1):  # b_i = B1 u_i
        for r in range(n):
            acc = 0.0
            for q in range(p):
                acc = acc + U[i, q] * B1[r, q]
            b[i * n + r] = acc
    for i in range(1, N1):  # sum_i u_i' R u_i
        for q in range(p):
            acc = 0.0
            for s in range(p):
                acc = acc + U[i, q] * R[q, s] * U[i, s]
            uRu = uRu + acc
    _rk4(dt, A1, A2, A3, ptr, idx, val, z, b, k1, k2, k3, k4, z2, z3, z4, out, N1, n)
    wc = (_cost(z, Q, N1, n) + 2.0 * _cost(z2, Q, N1, n) + 2.0 * _cost(z3, Q, N1, n)
          + _cost(z4, Q, N1, n))
    return dt / 6 * wc + uRu * dt


cdef inline double _rho_at(int kind, const double[::1] c, double t) noexcept nogil:
    # RhoSignal.values' closed forms, in their order: 0 cos, 1 constant, 2 ramp
    if kind == 0:
        return c[0] + c[1] * cos(c[2] * t + c[3])
    if kind == 1:
        return c[0] + 0.0 * t
    return c[0] + c[1] * t


cdef void _poly(double x, const double[:, :, ::1] coeffs, double[:, ::1] out) noexcept nogil:
    # poly_matrices for one rho: A_0, then + rho^k A_k
    cdef Py_ssize_t K = coeffs.shape[0], n = coeffs.shape[1], k, i, j
    cdef double pk
    for i in range(n):
        for j in range(n):
            out[i, j] = coeffs[0, i, j]
    for k in range(1, K):
        pk = x ** <double>k  # as Python's float ** int: C pow
        for i in range(n):
            for j in range(n):
                out[i, j] = out[i, j] + pk * coeffs[k, i, j]


def rk4_held_step(double t, object pieces, int kind, const double[::1] rho_c,
                  const double[:, :, ::1] coeffs, const int[::1] ptr, const int[::1] idx,
                  const double[::1] val, const double[:, ::1] X, const double[:, ::1] B1,
                  const double[:, ::1] R, const double[:, ::1] Q, double[:, ::1] Xout,
                  double[::1] work, double[:, :, ::1] As) -> float:
    """``CoupledPlant.step_held`` in one call where Delta(t) never jumps and rho(t) is closed form.

    Each piece (U held for ``dur``) is one sub-interval, as ``CoupledPlant._subintervals``
    cuts it with no jump ([lo, lo + dur], its length ``(lo + dur) - lo``); rho at its three
    stage times is ``RhoSignal.values``' (``kind`` 0 cos: ``c0 + c1 cos(c2 t + c3)``, 1
    constant: ``c0 + 0.0 t``, 2 ramp: ``c0 + c1 t``; C's cos is ``math.cos``), A(rho) is
    :func:`poly_matrices`' and each sub-interval :func:`rk4_held_piece`'s: the general
    path's operations, so its result bit for bit (tests/test_kernels.py), with no Python
    object per operation (the realtime plant's step after an idle gap).

    Parameters
    ----------
    t : float
        Start of the step [s].
    pieces : sequence of (ndarray (N+1, p), float)
        (U held, seconds) in turn.
    kind : int
        rho(t)'s form (0 cos, 1 constant, 2 ramp) with ``rho_c`` its constants (4).
    coeffs : ndarray, shape (K, n, n)
        A_0 .. A_{K-1} of A(rho).
    ptr, idx, val : ndarray
        The coupling G (the one piece of Delta) in CSR form (int32 indices).
    X : ndarray, shape (N+1, n)
        The state at t.
    B1, R, Q : ndarray
        The input matrix, and the weights of eq. (cost function).
    Xout : ndarray, shape (N+1, n)
        Receives the state at the end.
    work : ndarray, at least 11 (N+1) n
        Scratch space.
    As : ndarray, shape (3, n, n)
        Scratch for A at the stage times.

    Returns
    -------
    float
        The cost of eq. (cost function) over the step.
    """
    cdef Py_ssize_t N1 = X.shape[0], n = X.shape[1], size = N1 * n, m = len(pieces), j, s
    cdef double lo = t, dur, dt, a, dJ = 0.0
    cdef const double[:, ::1] U
    cdef const double* z = &X[0, 0]
    cdef double* out
    if (Xout.shape[0] != N1 or Xout.shape[1] != n or work.shape[0] < 11 * size
            or As.shape[0] < 3 or As.shape[1] != n or As.shape[2] != n or rho_c.shape[0] < 4
            or coeffs.shape[1] != n or coeffs.shape[2] != n or coeffs.shape[0] < 1
            or B1.shape[0] != n or not 0 <= kind <= 2 or m < 1):
        raise ValueError("rk4_held_step: sizes do not match")
    for j in range(m):
        U = pieces[j][0]
        dur = pieces[j][1]
        if U.shape[0] != N1 or U.shape[1] != B1.shape[1]:
            raise ValueError("rk4_held_step: sizes do not match")
        with nogil:
            a = lo
            dt = (lo + dur) - a  # the sub-interval [lo, lo + dur] as cut
            for s in range(3):  # the stage times a, a + dt / 2, a + dt
                _poly(_rho_at(kind, rho_c, a if s == 0 else (a + dt / 2 if s == 1 else a + dt)),
                      coeffs, As[s])
            out = &work[9 * size + (j % 2) * size]
            dJ = dJ + _held_piece(dt, As[0], As[1], As[2], ptr, idx, val, z, U, B1, R, Q, out,
                                  &work[0], N1, n, U.shape[1])
            z = out
            lo = lo + dur
    memcpy(&Xout[0, 0], z, size * sizeof(double))
    return dJ


def rk4_free_piece(double dt, const double[:, ::1] A1, const double[:, ::1] A2,
                   const double[:, ::1] A3, const int[::1] ptr, const int[::1] idx,
                   const double[::1] val, const double[::1] z, double[:, ::1] stages,
                   double[::1] out, double[::1] work) -> None:
    """The input-free part of one RK4 sub-interval of ``CoupledPlant.held`` (u = 0).

    The lockstep plant's step before its controls are in (eq. (all agents dymamic),
    x' = (I (x) A(rho)) x + G x): RK4 is linear in (x, u), so every stage state is
    v_s + w_s, v_s from the state with no input (this) and w_s from a zero state with
    the input (:func:`rk4_input_piece`).

    Parameters
    ----------
    dt, A1, A2, A3, ptr, idx, val :
        As :func:`rk4_held_piece`.
    z : ndarray, shape ((N+1) n,)
        The state at the start, row-major flattened.
    stages : ndarray, shape (4, (N+1) n)
        Receives the four stage states v_1..v_4 (the first is ``z``).
    out : ndarray, shape ((N+1) n,)
        Receives the input-free state at the end (may not be ``z``).
    work : ndarray, at least 4 (N+1) n
        Scratch space (the stage derivatives).
    """
    cdef Py_ssize_t n = A1.shape[0], size = z.shape[0], N1 = size // n, r
    if (out.shape[0] != size or stages.shape[0] != 4 or stages.shape[1] != size
            or work.shape[0] < 4 * size):
        raise ValueError("rk4_free_piece: sizes do not match")
    with nogil:
        for r in range(size):
            stages[0, r] = z[r]
        _rk4(dt, A1, A2, A3, ptr, idx, val, &z[0], NULL, &work[0], &work[size],
             &work[2 * size], &work[3 * size], &stages[1, 0], &stages[2, 0], &stages[3, 0],
             &out[0], N1, n)


def rk4_input_piece(double dt, const double[:, ::1] A1, const double[:, ::1] A2,
                    const double[:, ::1] A3, const int[::1] ptr, const int[::1] idx,
                    const double[::1] val, const double[::1] w, const double[::1] b,
                    const double[:, ::1] V, const double[:, ::1] Q, double[::1] out,
                    double[::1] work) -> float:
    """The input's part of one RK4 sub-interval of ``HeldStep.apply``; returns its e'Qe cost.

    RK4 of w' = (I (x) A(rho)) w + G w + b from ``w`` (zero at the step's start), b = B1 u
    held; the stage states of the whole step are V_s + W_s (``V``: the input-free stages
    of :func:`rk4_free_piece`), at which eq. (cost function)'s e'Qe is taken.

    Parameters
    ----------
    dt, A1, A2, A3, ptr, idx, val :
        As :func:`rk4_held_piece`.
    w : ndarray, shape ((N+1) n,)
        The input's part of the state at the start of the sub-interval.
    b : ndarray, shape ((N+1) n,)
        B1 u_i per agent, flattened (b_0 = 0: the leader is not controlled).
    V : ndarray, shape (4, (N+1) n)
        The sub-interval's input-free stage states.
    Q : ndarray, shape (n, n)
        The tracking weight of eq. (cost function).
    out : ndarray, shape ((N+1) n,)
        Receives the input's part at the end (may not be ``w``).
    work : ndarray, at least 7 (N+1) n
        Scratch space.

    Returns
    -------
    float
        dt / 6 (c_1 + 2 c_2 + 2 c_3 + c_4), c_s the e'Qe sum at the stage state V_s + W_s.
    """
    cdef Py_ssize_t n = A1.shape[0], size = w.shape[0], N1 = size // n
    cdef double wc
    if (out.shape[0] != size or b.shape[0] != size or V.shape[0] != 4
            or V.shape[1] != size or work.shape[0] < 7 * size):
        raise ValueError("rk4_input_piece: sizes do not match")
    cdef double* z2 = &work[4 * size]
    cdef double* z3 = &work[5 * size]
    cdef double* z4 = &work[6 * size]
    with nogil:
        _rk4(dt, A1, A2, A3, ptr, idx, val, &w[0], &b[0], &work[0], &work[size],
             &work[2 * size], &work[3 * size], z2, z3, z4, &out[0], N1, n)
        wc = (_cost_sum(&V[0, 0], &w[0], Q, N1, n) + 2.0 * _cost_sum(&V[1, 0], z2, Q, N1, n)
              + 2.0 * _cost_sum(&V[2, 0], z3, Q, N1, n) + _cost_sum(&V[3, 0], z4, Q, N1, n))
    return dt / 6 * wc


def csr_int32(G):
    """The CSR arrays (indptr, indices, data) of a coupling ``G`` (dense or scipy.sparse).

    A dense ``G`` (a small network) is converted with numpy alone: importing scipy.sparse
    for it cost the realtime plant's first step 160 ms (measured), 30 steps late.
    """
    if hasattr(G, "indptr"):
        return (np.ascontiguousarray(G.indptr, dtype=np.int32),
                np.ascontiguousarray(G.indices, dtype=np.int32),
                np.ascontiguousarray(G.data, dtype=float))
    D = np.asarray(G, dtype=float)
    rows, cols = np.nonzero(D)  # row-major: each row's columns ascending, as CSR's
    ptr = np.zeros(D.shape[0] + 1, dtype=np.int32)
    np.cumsum(np.bincount(rows, minlength=D.shape[0]), out=ptr[1:])
    return ptr, cols.astype(np.int32), np.ascontiguousarray(D[rows, cols])


def consensus_batch(double rho, const double[::1] grid, const double[:, :, :, ::1] T,
                    const double[:, ::1] X, const Py_ssize_t[::1] own,
                    const Py_ssize_t[:, ::1] terms, double[:, ::1] U) -> None:
    """eq. (controller) for several followers: ``ConsensusBatch.controls`` in one call.

    K_i(rho) interpolated on the shared grid as ``GainTable.K_rows`` does it (rho clamped
    to the grid, the segment found by bisection, ``(1 - w) a + w b`` with Lemma 1's
    weight w, eq. final gain; at a switching point, two equal grid values, the later
    entry: eq. switching protocol), then u_i = -K_i(rho) {sum_j (x_j - x_i) + g_i (x_0 -
    x_i)}: the bracket term by term from +0.0, each row product summed left to right.
    The same IEEE operations in the same order as :func:`lpv_core.model.consensus_control`
    and the numpy form, so the result is theirs bit for bit.

    Parameters
    ----------
    rho : float
        The step's scheduling parameter (finite; the caller checks its range).
    grid : ndarray, shape (G,)
        The followers' shared gain grid, ascending.
    T : ndarray, shape (G, followers, p, n)
        K_i at every grid point.
    X : ndarray, shape (rows, n)
        The states ``own`` and ``terms`` index.
    own : ndarray of intp, shape (followers,)
        Row of x_i per follower.
    terms : ndarray of intp, shape (slots, followers)
        Row of each bracket term per follower (``consensus_terms``: padded with x_i).
    U : ndarray, shape (followers, p)
        Receives u_i.
    """
    _consensus(rho, grid, T, X, own, terms, U)


cdef void _consensus(double rho, const double[::1] grid, const double[:, :, :, ::1] T,
                     const double[:, ::1] X, const Py_ssize_t[::1] own,
                     const Py_ssize_t[:, ::1] terms, double[:, ::1] U) except *:
    # consensus_batch's work: the sizes checked, K_i(rho) interpolated, u_i into U
    cdef Py_ssize_t G = grid.shape[0], F = own.shape[0], p = T.shape[2], n = T.shape[3]
    cdef Py_ssize_t S = terms.shape[0], rows = X.shape[0]
    cdef Py_ssize_t f, q, c, t, lo, hi, mid, k = 0, k1 = 0, i
    cdef double r, w = 0.0, acc, kv, z[64]
    cdef bint interp = False
    if (G < 1 or T.shape[0] != G or T.shape[1] != F or X.shape[1] != n
            or terms.shape[1] != F or U.shape[0] != F or U.shape[1] != p or n > 64):
        raise ValueError("consensus_batch: sizes do not match")
    for f in range(F):
        if not 0 <= own[f] < rows:
            raise ValueError("consensus_batch: a row outside the states")
        for t in range(S):
            if not 0 <= terms[t, f] < rows:
                raise ValueError("consensus_batch: a row outside the states")
    if G >= 2:
        # min(max(rho, g[0]), g[-1]) as Python's min and max compare
        r = grid[0] if grid[0] > rho else rho
        r = grid[G - 1] if grid[G - 1] < r else r
        lo, hi = 0, G  # bisect_right(grid, r)
        while lo < hi:
            mid = (lo + hi) // 2
            if r < grid[mid]:
                hi = mid
            else:
                lo = mid + 1
        k = min(max(lo - 1, 0), G - 2)
        if grid[k + 1] == grid[k]:  # a switching point: the later entry
            k = k + 1
        else:
            w = (r - grid[k]) / (grid[k + 1] - grid[k])
            interp = True
        k1 = k + 1
    with nogil:
        for f in range(F):
            i = own[f]
            for c in range(n):  # the bracket of eq. (controller), term by term
                z[c] = 0.0
                for t in range(S):
                    z[c] = z[c] + (X[terms[t, f], c] - X[i, c])
            for q in range(p):  # the row products, left to right
                acc = 0.0
                for c in range(n):
                    if interp:
                        kv = (1 - w) * T[k, f, q, c] + w * T[k1, f, q, c]
                    else:
                        kv = T[k, f, q, c]
                    acc = acc + kv * z[c]
                U[f, q] = -acc


def decode_states(list datas, unsigned long long step, const unsigned char[:, ::1] fixed,
                  const Py_ssize_t[::1] rows, Py_ssize_t n, double[:, ::1] X,
                  int[::1] sec, unsigned int[::1] nsec) -> bool:
    """Decode a step's AgentStates (CDR, little endian) into ``X`` if each is as expected.

    The hub's plain step (``agent_node.plain_step``): message j must have the record's
    size (``lpv_ros.cdr``'s AgentState layout with an n-vector), the little-endian
    encapsulation, the id ``fixed`` expects for it, n values, the step ``step`` and a
    finite state; then its x goes to row ``rows[j]`` of ``X`` and its stamp to ``sec``,
    ``nsec`` at that row.  Returns False (X partly written) at the first that is not.

    Parameters
    ----------
    datas : list of bytes
        The messages in take order.
    step : int
        The step every message must carry.
    fixed : ndarray of uint8, shape (messages, 10)
        Per message the bytes a plain step fixes: the encapsulation's two (offset 0) and
        id and vector length (offsets 12-19), as the one-message encoder writes them.
    rows : ndarray of intp, shape (messages,)
        The row of ``X`` each message's state goes to.
    n : int
        State dimension.
    X : ndarray, shape (rows, n)
        Receives the states.
    sec, nsec : ndarray of int32 and uint32, shape (rows,)
        Receive the plant's stamps.
    """
    cdef Py_ssize_t m = len(datas), size = 20 + 8 * n + 8, j, c, row
    cdef const char* d
    cdef object item
    cdef double v
    cdef unsigned long long got_step
    if (fixed.shape[0] != m or fixed.shape[1] != 10 or rows.shape[0] != m
            or X.shape[1] != n or sec.shape[0] != X.shape[0] or nsec.shape[0] != X.shape[0]):
        raise ValueError("decode_states: sizes do not match")
    for j in range(m):
        item = datas[j]
        if type(item) is not bytes or PyBytes_GET_SIZE(item) != size:
            return False
        row = rows[j]
        if not 0 <= row < X.shape[0]:
            raise ValueError("decode_states: a row outside X")
        d = PyBytes_AS_STRING(item)
        if memcmp(d, &fixed[j, 0], 2) != 0 or memcmp(d + 12, &fixed[j, 2], 8) != 0:
            return False
        memcpy(&got_step, d + size - 8, 8)  # little endian: this host's order (x86-64)
        if got_step != step:
            return False
        for c in range(n):
            memcpy(&v, d + 20 + 8 * c, 8)
            if not (v - v == 0.0):  # false for inf and NaN
                return False
            X[row, c] = v
        memcpy(&sec[row], d + 4, 4)
        memcpy(&nsec[row], d + 8, 4)
    return True


cdef inline object _stamped(const unsigned char* head, Py_ssize_t size, int sec,
                            unsigned int nsec, const double* v, Py_ssize_t m,
                            unsigned long long step):
    """A message from its fixed bytes: the stamp at 4, the m-vector at 20, the step after."""
    b = PyBytes_FromStringAndSize(NULL, size)
    cdef char* d = PyBytes_AS_STRING(b)
    memcpy(d, head, size)  # little endian: this host's order (x86-64)
    memcpy(d + 4, &sec, 4)
    memcpy(d + 8, &nsec, 4)
    if m:
        memcpy(d + 20, v, 8 * m)
    memcpy(d + 20 + 8 * m, &step, 8)
    return b


cdef inline object _control(const unsigned char* head, Py_ssize_t size, int sec,
                            unsigned int nsec, const double* u, Py_ssize_t p,
                            unsigned long long step, int state_sec, unsigned int state_nsec):
    """A ControlInput from its fixed bytes: :func:`_stamped`, then its state's stamp."""
    b = _stamped(head, size, sec, nsec, u, p, step)
    cdef char* d = PyBytes_AS_STRING(b)
    memcpy(d + 28 + 8 * p, &state_sec, 4)
    memcpy(d + 32 + 8 * p, &state_nsec, 4)
    return b


def encode_states(const unsigned char[:, ::1] head, unsigned long long step, int sec,
                  unsigned int nsec, const double[:, ::1] X) -> list:
    """The AgentStates of one step (CDR, little endian), one ``bytes`` per row of ``X``.

    The plant's states of a step (``lpv_ros.cdr_block.StateBlockEncoder``): message k is
    ``head[k]`` (the record with its header, id and vector length written, the rest zero)
    with the stamp (sec, nsec), x = ``X[k]`` and the step: the bytes
    ``lpv_ros.cdr.StateEncoder`` writes.

    Parameters
    ----------
    head : ndarray of uint8, shape (messages, 20 + 8 n + 8)
        The messages' fixed bytes.
    step : int
        The step.
    sec, nsec : int
        The stamp of every message.
    X : ndarray, shape (messages, n)
        The states.
    """
    cdef Py_ssize_t m = head.shape[0], size = head.shape[1], n = X.shape[1], k
    if X.shape[0] != m or size != 20 + 8 * n + 8:
        raise ValueError("encode_states: sizes do not match")
    cdef list out = [None] * m
    for k in range(m):
        out[k] = _stamped(&head[k, 0], size, sec, nsec, &X[k, 0] if n else NULL, n, step)
    return out


def encode_controls(const unsigned char[:, ::1] head, unsigned long long step, int sec,
                    unsigned int nsec, const double[:, ::1] U, const int[::1] state_sec,
                    const unsigned int[::1] state_nsec) -> list:
    """The ControlInputs of one step (CDR, little endian), one ``bytes`` per row of ``U``.

    A hub's controls of a step (``lpv_ros.cdr_block.ControlBlockEncoder``): message k is
    ``head[k]`` (header, id and vector length written) with the stamp (sec, nsec),
    u = ``U[k]``, the step and its follower's state stamp (``state_sec[k]``,
    ``state_nsec[k]``): the bytes ``lpv_ros.cdr.ControlEncoder`` writes.

    Parameters
    ----------
    head : ndarray of uint8, shape (messages, 20 + 8 p + 16)
        The messages' fixed bytes.
    step : int
        The step.
    sec, nsec : int
        The stamp of every message (when the controls were made).
    U : ndarray, shape (messages, p)
        The controls.
    state_sec, state_nsec : ndarray of int32 and uint32, shape (messages,)
        Each follower's own state stamp.
    """
    cdef Py_ssize_t m = head.shape[0], size = head.shape[1], p = U.shape[1], k
    if (U.shape[0] != m or size != 20 + 8 * p + 16 or state_sec.shape[0] != m
            or state_nsec.shape[0] != m):
        raise ValueError("encode_controls: sizes do not match")
    cdef list out = [None] * m
    for k in range(m):
        out[k] = _control(&head[k, 0], size, sec, nsec, &U[k, 0] if p else NULL, p, step,
                          state_sec[k], state_nsec[k])
    return out


def serve_controls(double rho, const double[::1] grid, const double[:, :, :, ::1] T,
                   const Py_ssize_t[::1] own, const Py_ssize_t[:, ::1] terms,
                   const double[:, ::1] X, const unsigned char[:, ::1] head,
                   unsigned long long step, int sec, unsigned int nsec,
                   const int[::1] state_sec, const unsigned int[::1] state_nsec,
                   double[:, ::1] U) -> list:
    """A hub's answer to a plain step in one call: :func:`consensus_batch`, then
    :func:`encode_controls` with each follower's own state stamp.

    u_i as ``consensus_batch`` computes it into ``U`` (scratch: read it, do not keep it),
    then message k as ``encode_controls`` writes it, with the stamp of state row
    ``own[k]`` (``state_sec``, ``state_nsec`` by row of ``X``, as ``decode_states`` fills
    them): the bytes of the two calls with the stamps picked out between them.

    Parameters
    ----------
    rho, grid, T, own, terms, X
        As :func:`consensus_batch` (``ConsensusBatch.operands``: grid, T, own, terms).
    head : ndarray of uint8, shape (followers, 20 + 8 p + 16)
        The controls' fixed bytes (``ControlBlockEncoder``), in the order of ``own``.
    step, sec, nsec : int
        The step and the stamp of every message.
    state_sec, state_nsec : ndarray of int32 and uint32, shape (rows,)
        The plant's stamps of the states, by row of ``X``.
    U : ndarray, shape (followers, p)
        Scratch for the controls.
    """
    cdef Py_ssize_t F = own.shape[0], size = head.shape[1], p = U.shape[1], k, r
    if (head.shape[0] != F or size != 20 + 8 * p + 16 or state_sec.shape[0] != X.shape[0]
            or state_nsec.shape[0] != X.shape[0]):
        raise ValueError("serve_controls: sizes do not match")
    _consensus(rho, grid, T, X, own, terms, U)  # checks the rows of own against X
    cdef list out = [None] * F
    for k in range(F):
        r = own[k]
        out[k] = _control(&head[k, 0], size, sec, nsec, &U[k, 0] if p else NULL, p, step,
                          state_sec[r], state_nsec[r])
    return out


def chunk_records(bytes prefix, const unsigned short[::1] channels,
                  const unsigned long long[::1] log_times, list data,
                  long long[::1] offsets) -> bytes:
    """The records of an MCAP chunk: ``prefix``, then one Message record per message.

    The recorder's chunk (``lpv_bag.mcap_file.McapFile.add_chunk``): message k is the
    Message record (opcode 0x05, record length, channel id, sequence 0, log time, publish
    time = log time, little endian) followed by ``data[k]``; its offset in the records
    goes to ``offsets[k]``.

    Parameters
    ----------
    prefix : bytes
        Records that open the chunk (the Schema and Channel records of new topics).
    channels : ndarray of uint16, shape (messages,)
        Channel id of each message.
    log_times : ndarray of uint64, shape (messages,)
        Log time of each message [ns].
    data : list of bytes
        The messages' bytes.
    offsets : ndarray of int64, shape (messages,)
        Receives each record's offset.
    """
    cdef Py_ssize_t m = len(data), k, total = len(prefix), size, at
    cdef unsigned long long length
    cdef unsigned int sequence = 0
    cdef unsigned char opcode = 0x05
    cdef object item
    cdef char* d
    if channels.shape[0] != m or log_times.shape[0] != m or offsets.shape[0] != m:
        raise ValueError("chunk_records: sizes do not match")
    for k in range(m):
        item = data[k]
        if type(item) is not bytes:
            raise TypeError("chunk_records: every message must be bytes")
        total += 31 + PyBytes_GET_SIZE(item)
    out = PyBytes_FromStringAndSize(NULL, total)
    d = PyBytes_AS_STRING(out)
    memcpy(d, PyBytes_AS_STRING(prefix), len(prefix))
    at = len(prefix)
    for k in range(m):  # little endian: this host's order (x86-64)
        item = data[k]
        size = PyBytes_GET_SIZE(item)
        offsets[k] = at
        length = 22 + size
        d[at] = opcode
        memcpy(d + at + 1, &length, 8)
        memcpy(d + at + 9, &channels[k], 2)
        memcpy(d + at + 11, &sequence, 4)
        memcpy(d + at + 15, &log_times[k], 8)
        memcpy(d + at + 23, &log_times[k], 8)
        memcpy(d + at + 31, PyBytes_AS_STRING(item), size)
        at += 31 + size
    return out


def poly_matrices(object rho, const double[:, :, ::1] coeffs,
                  double[:, :, ::1] out) -> None:
    """A(rho_r) = sum_k rho_r^k A_k for every r (eq. all agents dymamic), into ``out[r]``.

    The operations of ``Scenario.A`` for one rho, in its order (A_0, then + rho^k A_k for
    k = 1, 2, ...): each ``out[r]`` is ``Scenario.A(rho[r])`` bit for bit
    (tests/test_kernels.py).  The plant's steps take A at every stage time of a step.

    Parameters
    ----------
    rho : list of float or ndarray, shape (m,)
        The values of rho (the plant passes a list: no array to make per step).
    coeffs : ndarray, shape (K, n, n)
        A_0 .. A_{K-1}.
    out : ndarray, shape (m, n, n)
        Receives the matrices.
    """
    cdef list vals = rho if type(rho) is list else np.asarray(rho, dtype=float).tolist()
    cdef Py_ssize_t m = len(vals), K = coeffs.shape[0], n = coeffs.shape[1], r
    if (coeffs.shape[2] != n or out.shape[0] != m or out.shape[1] != n or out.shape[2] != n
            or K < 1):
        raise ValueError("poly_matrices: sizes do not match")
    for r in range(m):
        _poly(vals[r], coeffs, out[r])


def take_controls(list batch, long long k, long long[::1] latest, double max_control,
                  Py_ssize_t p, double[:, ::1] U, double[::1] lat_row,
                  unsigned char[::1] arr_row, double row_wall, long long[::1] old) -> Py_ssize_t:
    """Take a wake's controls of the open step k at once, or none (``PlantLoop.take_batch``).

    ``batch`` holds ``(i, cdr_bytes, received_ns)`` as taken (``lpv_ros.drain``).  Every
    message must be a little-endian ControlInput with a p-vector and the id ``i`` of its
    topic (the CDR layout of ``lpv_ros.cdr``), of step k, from a follower 1..N whose newest
    control is older than k (each once), with every value within ``max_control`` (false
    for NaN).  Then, for each: ``latest[i] = k``, ``U[i] = u``, ``lat_row[i - 1] =
    (received_ns * 1e-9 - row_wall) * 1e3`` (the arithmetic of ``RunRecord.control``, the
    one-by-one path) and ``arr_row[i - 1] = 1``; returns the count.  If one
    is not, nothing is written (``latest`` restored) and -1 returned: the caller takes
    them one by one, which judges and reports each.

    Parameters
    ----------
    batch : list of tuple
        The messages: (follower, bytes, receive time [ns]).
    k : int
        The open step.
    latest : ndarray of int64, shape (N + 1,)
        The newest step taken of each u_i (the clock's).
    max_control : float
        ``simulation.max_control``.
    p : int
        Input dimension.
    U : ndarray, shape (N + 1, p)
        The newest u of every agent.
    lat_row, arr_row : ndarray, shape (N,)
        The open step's latencies [ms] and arrivals (uint8 view of the bool row).
    row_wall : float
        Wall time [s] the open step went out.
    old : ndarray of int64, shape (N + 1,)
        Scratch: ``latest`` before this call.
    """
    cdef Py_ssize_t m = len(batch), size = 20 + 8 * p + 16, j, c, N1 = latest.shape[0]
    cdef Py_ssize_t i
    cdef const char* d
    cdef object item, data
    cdef unsigned int ident, length
    cdef unsigned long long step
    cdef double v
    cdef bint ok = True
    if old.shape[0] < N1 or U.shape[0] != N1 or U.shape[1] != p or lat_row.shape[0] != N1 - 1 \
            or arr_row.shape[0] != N1 - 1:
        raise ValueError("take_controls: sizes do not match")
    if m >= N1:  # more than one control of some follower (a late one and its successor)
        return -1
    for j in range(m):  # judge each, marking its follower as taken (restored on a refusal)
        item = batch[j]
        if type(item) is not tuple or len(<tuple>item) != 3:
            ok = False
            break
        i = item[0]
        data = item[1]
        if i < 1 or i >= N1 or type(data) is not bytes or PyBytes_GET_SIZE(data) != size:
            ok = False
            break
        d = PyBytes_AS_STRING(data)
        memcpy(&ident, d + 12, 4)  # little endian: this host's order (x86-64)
        memcpy(&length, d + 16, 4)
        memcpy(&step, d + 20 + 8 * p, 8)
        if d[0] != 0 or d[1] != 1 or ident != i or length != p or step != <unsigned long long>k \
                or latest[i] >= k:
            ok = False
            break
        for c in range(p):
            memcpy(&v, d + 20 + 8 * c, 8)
            if not (-max_control <= v <= max_control):
                ok = False
                break
        if not ok:
            break
        old[j] = latest[i]
        latest[i] = k
    if not ok:
        while j > 0:
            j -= 1
            latest[<Py_ssize_t>batch[j][0]] = old[j]
        return -1
    for j in range(m):
        item = batch[j]
        i = item[0]
        d = PyBytes_AS_STRING(item[1])
        for c in range(p):
            memcpy(&U[i, c], d + 20 + 8 * c, 8)
        lat_row[i - 1] = (<double>(<long long>item[2]) * 1e-9 - row_wall) * 1e3
        arr_row[i - 1] = 1
    return m


cdef int _cmp_double(const void* a, const void* b) noexcept nogil:
    cdef double x = (<const double*>a)[0], y = (<const double*>b)[0]
    return (x > y) - (x < y)


def close_row(long long k, double[::1] lat_row, unsigned char[::1] arr_row,
              double[:, ::1] latency, unsigned char[:, ::1] arrived,
              unsigned char[:, ::1] missed, const long long[::1] latest, int[:, ::1] age,
              const unsigned char[::1] in_gap, long long gap_steps,
              double[::1] work) -> tuple:
    """Realtime: close step k's row; its median delay and the followers whose gap changes.

    ``RunRecord.close`` in one call, with the arithmetic of ``RunRecord.median_delay``:
    the open row goes to row k of ``latency`` and
    ``arrived``, what has not arrived is missed, the age of each u_i at step k is
    ``k - latest[i]`` (-1, none yet: k + 1), and a follower whose age reaches
    ``gap_steps`` while not in a gap (or is fresh again while in one) is listed.  The open
    row is left empty for the next step (NaN, 0), as :func:`flush_row` leaves it.

    Parameters
    ----------
    k : int
        The step closing (a row of the record's arrays).
    lat_row, arr_row : ndarray, shape (N,)
        The open row: latencies [ms], arrivals (uint8 view of the bool row).
    latency, arrived, missed, age : ndarray, shape (steps, N)
        The record's arrays (bool ones as uint8 views); row k is written.
    latest : ndarray of int64, shape (N + 1,)
        The newest step of each u_i taken (-1: none).
    in_gap : ndarray of uint8, shape (N + 1,)
        Whether follower i is in a gap now.
    gap_steps : int
        ``simulation.gap_steps``.
    work : ndarray, shape (>= N,)
        Scratch for the sort.

    Returns
    -------
    median_ms : float
        The median latency [ms] of the in-time controls (the mean of the middle two for an
        even count; 0.0 when none arrived).
    changed : list of int
        Followers (1..N) whose gap opens or closes at step k (the caller keeps the gaps).
    """
    cdef Py_ssize_t N = lat_row.shape[0], i, got = 0, mid
    cdef long long a
    cdef double median = 0.0
    cdef list changed = []
    if (arr_row.shape[0] != N or latency.shape[1] != N or arrived.shape[1] != N
            or missed.shape[1] != N or age.shape[1] != N or latest.shape[0] != N + 1
            or in_gap.shape[0] != N + 1 or work.shape[0] < N or not 0 <= k < latency.shape[0]
            or arrived.shape[0] <= k or missed.shape[0] <= k or age.shape[0] <= k):
        raise ValueError("close_row: sizes do not match")
    for i in range(N):
        latency[k, i] = lat_row[i]
        arrived[k, i] = arr_row[i]
        missed[k, i] = not arr_row[i]
        if arr_row[i]:
            work[got] = lat_row[i]
            got += 1
        lat_row[i] = NAN
        arr_row[i] = 0
        a = k - latest[i + 1]
        age[k, i] = <int>a
        if (a >= gap_steps) != (in_gap[i + 1] != 0):
            changed.append(i + 1)
    if got:
        qsort(&work[0], got, sizeof(double), _cmp_double)
        mid = got // 2
        median = work[mid] if got % 2 else 0.5 * (work[mid - 1] + work[mid])
    return median, changed


def flush_row(long long k, double[::1] lat_row, unsigned char[::1] arr_row,
              double[:, ::1] latency, unsigned char[:, ::1] arrived) -> None:
    """Write the open row (latencies [ms], arrivals as uint8) to row k, and empty it (NaN, 0).

    ``RunRecord.flush``: the record's arrays get the step's row once, and the row is ready
    for the next step without a fill.
    """
    cdef Py_ssize_t N = lat_row.shape[0], i
    if (arr_row.shape[0] != N or latency.shape[1] != N or arrived.shape[1] != N
            or not 0 <= k < latency.shape[0] or arrived.shape[0] <= k):
        raise ValueError("flush_row: sizes do not match")
    for i in range(N):
        latency[k, i] = lat_row[i]
        arrived[k, i] = arr_row[i]
        lat_row[i] = NAN
        arr_row[i] = 0


def tracking_error(const double[:, ::1] X) -> float:
    """max_i |x_i - x_0| over every entry (NaN if one is NaN): ``np.abs(X[1:] - X[0]).max()``."""
    cdef Py_ssize_t N1 = X.shape[0], n = X.shape[1], i, c
    cdef double worst = -1.0, e
    for i in range(1, N1):
        for c in range(n):
            e = X[i, c] - X[0, c]
            if e < 0:
                e = -e
            if e != e:
                return e
            if e > worst:
                worst = e
    return worst


def adjacent_range(const double[:, ::1] X, Py_ssize_t col) -> tuple:
    """(min, max) of X[i, col] - X[i - 1, col], i = 1.. (NaN propagated as numpy's min, max)."""
    cdef Py_ssize_t N1 = X.shape[0], i
    cdef double lo = 0.0, hi = 0.0, d
    if N1 < 2 or not 0 <= col < X.shape[1]:
        raise ValueError("adjacent_range: needs two rows and the column")
    for i in range(1, N1):
        d = X[i, col] - X[i - 1, col]
        if d != d:
            return d, d
        if i == 1 or d < lo:
            lo = d
        if i == 1 or d > hi:
            hi = d
    return lo, hi
