# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Compiled per-step kernels of lpv_core (issue 34; decision in docs/realtime.md).

:func:`rk4_held_piece` is one sub-interval of :meth:`lpv_core.model.CoupledPlant.step_held`
(the realtime plant's step and the delayed reference's, eq. (all agents dymamic) with u
held): the classical RK4 step of x' = (I (x) A(rho)) x + G x + b, b = B1 u_i (u_0 = 0), and
the cost of eq. (cost function) over it, in one call with no Python object per operation.
Built with ``-O2 -ffp-contract=off`` (no fused multiply-add: the same IEEE operations as
written).  The elementwise updates are numpy's expressions in numpy's order; the products
(A x per agent, G x by CSR row, e'Qe) sum in index order, so the result equals the numpy
step to rounding (tests/test_kernels.py), not bit for bit: every caller of ``step_held``
(the plant and the delayed reference) calls this, so they agree exactly with each other.
"""

import numpy as np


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
    cdef Py_ssize_t i, r, q, s
    cdef double acc, uRu = 0.0, wc
    if out.shape[0] != size or work.shape[0] < 9 * size or U.shape[0] != N1:
        raise ValueError("rk4_held_piece: sizes do not match")
    cdef double* k1 = &work[0]
    cdef double* k2 = &work[size]
    cdef double* k3 = &work[2 * size]
    cdef double* k4 = &work[3 * size]
    cdef double* z2 = &work[4 * size]
    cdef double* z3 = &work[5 * size]
    cdef double* z4 = &work[6 * size]
    cdef double* b = &work[7 * size]
    cdef const double* z = &x[0]
    with nogil:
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
        _rk4(dt, A1, A2, A3, ptr, idx, val, z, b, k1, k2, k3, k4, z2, z3, z4, &out[0], N1, n)
        wc = (_cost(z, Q, N1, n) + 2.0 * _cost(z2, Q, N1, n) + 2.0 * _cost(z3, Q, N1, n)
              + _cost(z4, Q, N1, n))
    return dt / 6 * wc + uRu * dt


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
