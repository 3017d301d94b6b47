# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Compiled per-step kernels, numba against Cython, beside the current numpy step (issue 34).

Two kernels, each written twice, the numba one as ``@njit(cache=True)`` (nopython, no
fastmath) and the Cython one as a typed extension built with ``-ffp-contract=off`` (no
fused multiply-add: each ``a * b + c`` rounds twice, as numpy's elementwise operations do):

- ``plant``: the realtime plant's step, :meth:`lpv_core.model.CoupledPlant.step_held`
  with two pieces (the previous u until the median arrival, the new u after,
  :class:`plant_sim.clocks.Realtime`) and the state check of
  :meth:`plant_sim.plant_loop.PlantLoop.advance`: every piece cut at the jumps of
  Delta(t), one classical RK4 step per sub-interval of x' = (I (x) A(rho(t))) x + G x + b
  (eq. all agents dymamic; rho(t) at the three stage times, G the coupling
  B2 Delta_ij C_ij (x_j - x_i) of the sub-interval's piece of Delta, in CSR form), the
  cost's e'Qe at the four stages and u'Ru exact for the held u (eq. cost function), then
  max_i |x_i - x_0| for the divergence check;
- ``hub``: a 20-follower hub's controls, :meth:`lpv_core.model.ConsensusBatch.controls`
  and the plain step's finiteness check: K_i(rho) interpolated on the shared grid
  (eq. final gain, the later entry at a switching point) and
  u_i = -K_i(rho) {sum_j (x_j - x_i) + g_i (x_0 - x_i)} (eq. controller) for every
  follower in one call.

Both modules are written into a temporary folder at start: the numba one as a Python
file (its cache in that folder's ``__pycache__``), the Cython one built there with
setuptools (``setup.py build_ext``, as a colcon-built package would). Cython is run two
ways: free functions taking every array at each call, as numba's (``cython``), and a
``cdef class`` holding the constant arrays, a step passing only the state, the inputs
and the output (``cython, bound``; numba's jitclass cannot be cached, so it has no such
form here). The kernels support rho(t) of kind 'cos' (the paper example's) only.

Each candidate is checked against the current numpy/Python step (max difference
<= 1e-12 relative, and whether the bits are equal) on chosen steps (nominal and random
Delta(t), steps across a jump, splits 0, d, 3 ms, h) and on the paper example's whole
horizon step by step; the hub on grid points, between them, outside the range and at
switching points. The kernels sum left to right without fused multiply-add; numpy's
elementwise operations do the same, its BLAS mat-vec G @ z (OpenBLAS) need not.

Then each is timed beside the current code in the same run, interleaved: hot (the same
call just before) and cold (after an idle gap, as ``bench_cold.py``), median and p90,
with ``empty call`` (a call doing nothing: what any call pays after the gap) and the
hub's whole plain step of ``bench_cold.py`` (decode the 21 states, the controls, encode
the 20 controls: the CDR still numpy) with each way of computing the controls. A fresh
interpreter (``python -c``) measures what importing each kernel module and the first
call of both kernels add to a process that has numpy: numba compiling (empty cache),
numba loading its cache, Cython importing.

No ROS is needed; numba and Cython must be installed. Usage::

    python bench/bench_kernels.py
    python bench/bench_kernels.py --reps 400 --gap 5 --json kernels.json
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

#: The numba candidate, written to ``kern_nb.py`` at start.
NUMBA_SRC = '''
"""numba candidate: the realtime plant's step and a hub's controls (bench_kernels.py)."""
import math

from numba import njit


@njit(cache=True)
def _rho(rp, t):
    # rho(t) = offset + amplitude cos(omega t + phase), RhoSignal 'cos'
    return rp[3] + rp[0] * math.cos(rp[1] * t + rp[2])


@njit(cache=True)
def _a_of(Ac, r, out):
    # A(rho) = sum_k rho^k A_k, as Scenario.A adds the terms
    n = Ac.shape[1]
    for i in range(n):
        for j in range(n):
            out[i, j] = Ac[0, i, j]
    for k in range(1, Ac.shape[0]):
        rk = r ** float(k)
        for i in range(n):
            for j in range(n):
                out[i, j] = out[i, j] + rk * Ac[k, i, j]


@njit(cache=True)
def _deriv(A, ptr, idx, val, s, z, b, k, N1, n):
    # k = (I (x) A) z + G z + b, G of slot s in CSR
    for i in range(N1):
        for r in range(n):
            ya = 0.0
            for c in range(n):
                ya = ya + z[i * n + c] * A[r, c]
            row = i * n + r
            yg = 0.0
            for q in range(ptr[s, row], ptr[s, row + 1]):
                yg = yg + val[s, q] * z[idx[s, q]]
            k[row] = (ya + yg) + b[row]


@njit(cache=True)
def _cost(z, Q, N1, n):
    # sum_i e_i' Q e_i, e_i = x_0 - x_i
    c = 0.0
    for i in range(1, N1):
        for a in range(n):
            for b in range(n):
                c = c + ((z[a] - z[i * n + a]) * Q[a, b]) * (z[b] - z[i * n + b])
    return c


@njit(cache=True)
def _sub(a, dt, rp, Ac, Aw, hold, key0, ptr, idx, val, Q, uru, work, N1, n):
    # one classical RK4 step over [a, a + dt]; z = work[0] updated; the cost increment
    half = dt / 2
    s = int(math.floor((a + half) / hold + 1e-12)) - key0 if hold > 0.0 else 0
    _a_of(Ac, _rho(rp, a), Aw[0])
    _a_of(Ac, _rho(rp, a + half), Aw[1])
    _a_of(Ac, _rho(rp, a + dt), Aw[2])
    z, z2, z3, z4 = work[0], work[1], work[2], work[3]
    k1, k2, k3, k4, b = work[4], work[5], work[6], work[7], work[8]
    size = N1 * n
    _deriv(Aw[0], ptr, idx, val, s, z, b, k1, N1, n)
    for q in range(size):
        z2[q] = z[q] + half * k1[q]
    _deriv(Aw[1], ptr, idx, val, s, z2, b, k2, N1, n)
    for q in range(size):
        z3[q] = z[q] + half * k2[q]
    _deriv(Aw[1], ptr, idx, val, s, z3, b, k3, N1, n)
    for q in range(size):
        z4[q] = z[q] + dt * k3[q]
    _deriv(Aw[2], ptr, idx, val, s, z4, b, k4, N1, n)
    wc = ((_cost(z, Q, N1, n) + 2.0 * _cost(z2, Q, N1, n)) + 2.0 * _cost(z3, Q, N1, n)) \\
        + _cost(z4, Q, N1, n)
    h6 = dt / 6
    for q in range(size):
        z[q] = z[q] + h6 * (((k1[q] + 2.0 * k2[q]) + 2.0 * k3[q]) + k4[q])
    return h6 * wc + uru * dt


@njit(cache=True)
def plant_step(t, X, U, dur, Ac, rp, hold, key0, ptr, idx, val, B1, R, Q, out, work, Aw):
    N1, n = X.shape
    p = U.shape[2]
    z, b = work[0], work[8]
    for i in range(N1):
        for r in range(n):
            z[i * n + r] = X[i, r]
    dJ = 0.0
    lo = t
    for j in range(U.shape[0]):
        for r in range(n):
            b[r] = 0.0  # u_0 = 0
        uru = 0.0
        for i in range(1, N1):
            for r in range(n):
                acc = 0.0
                for q in range(p):
                    acc = acc + U[j, i, q] * B1[r, q]
                b[i * n + r] = acc
            for q in range(p):
                ur = 0.0
                for s in range(p):
                    ur = ur + U[j, i, s] * R[s, q]
                uru = uru + ur * U[j, i, q]
        hi = lo + dur[j]
        a = lo
        if hold > 0.0:  # the jumps of Delta(t) in (lo, hi), DeltaSchedule.breakpoints
            kb = int(math.floor(lo / hold + 1e-12)) + 1
            while kb * hold < hi - 1e-12:
                c = kb * hold
                if c > lo + 1e-12:
                    dJ += _sub(a, c - a, rp, Ac, Aw, hold, key0, ptr, idx, val, Q, uru,
                               work, N1, n)
                    a = c
                kb += 1
        dJ += _sub(a, hi - a, rp, Ac, Aw, hold, key0, ptr, idx, val, Q, uru, work, N1, n)
        lo = hi
    err = 0.0
    for i in range(N1):
        for r in range(n):
            out[i, r] = z[i * n + r]
            if i:
                e = abs(z[i * n + r] - z[r])
                if e > err or e != e:
                    if err == err:
                        err = e
    return dJ, err


@njit(cache=True)
def hub_controls(rho, X, grid, T, own, terms, zw, U):
    finite = True
    for i in range(X.shape[0]):
        for c in range(X.shape[1]):
            if not (X[i, c] - X[i, c] == 0.0):
                finite = False
    G, F, p, n = T.shape
    k0 = 0
    w = 0.0
    mode = 0  # 0: interpolate between k0 and k0 + 1, 1: entry k0 as it is
    if G < 2:
        mode = 1
    else:
        r = rho
        if grid[0] > r:
            r = grid[0]
        if grid[G - 1] < r:
            r = grid[G - 1]
        k = 0
        while k < G and grid[k] <= r:
            k += 1
        k = min(max(k - 1, 0), G - 2)
        g0, g1 = grid[k], grid[k + 1]
        if g1 == g0:
            mode, k0 = 1, k + 1
        else:
            w, k0 = (r - g0) / (g1 - g0), k
    cw = 1 - w
    for f in range(F):
        o = own[f]
        for c in range(n):
            zw[f, c] = 0.0
        for s in range(terms.shape[0]):
            row = terms[s, f]
            for c in range(n):
                zw[f, c] = zw[f, c] + (X[row, c] - X[o, c])
        for q in range(p):
            acc = 0.0
            for c in range(n):
                if mode:
                    kq = T[k0, f, q, c]
                else:
                    kq = cw * T[k0, f, q, c] + w * T[k0 + 1, f, q, c]
                acc = acc + kq * zw[f, c]
            U[f, q] = -acc
    return finite
'''

#: The Cython candidate, built from ``kern_cy.pyx`` at start: the same operations.
CYTHON_SRC = '''
# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True
# cython: initializedcheck=False
"""Cython candidate: the realtime plant's step and a hub's controls (bench_kernels.py)."""
from libc.math cimport cos, floor, pow, fabs


cdef inline double _rho(const double* rp, double t) noexcept nogil:
    return rp[3] + rp[0] * cos(rp[1] * t + rp[2])


cdef void _a_of(const double* Ac, Py_ssize_t nc, Py_ssize_t n, double r,
                double* out) noexcept nogil:
    cdef Py_ssize_t i, k
    cdef double rk
    for i in range(n * n):
        out[i] = Ac[i]
    for k in range(1, nc):
        rk = pow(r, <double>k)
        for i in range(n * n):
            out[i] = out[i] + rk * Ac[k * n * n + i]


cdef void _deriv(const double* A, const Py_ssize_t* ptr, const Py_ssize_t* idx,
                 const double* val, const double* z, const double* b, double* k,
                 Py_ssize_t N1, Py_ssize_t n) noexcept nogil:
    cdef Py_ssize_t i, r, c, q, row
    cdef double ya, yg
    for i in range(N1):
        for r in range(n):
            ya = 0.0
            for c in range(n):
                ya = ya + z[i * n + c] * A[r * n + c]
            row = i * n + r
            yg = 0.0
            for q in range(ptr[row], ptr[row + 1]):
                yg = yg + val[q] * z[idx[q]]
            k[row] = (ya + yg) + b[row]


cdef double _cost(const double* z, const double* Q, Py_ssize_t N1, Py_ssize_t n) noexcept nogil:
    cdef Py_ssize_t i, a, b
    cdef double c = 0.0
    for i in range(1, N1):
        for a in range(n):
            for b in range(n):
                c = c + ((z[a] - z[i * n + a]) * Q[a * n + b]) * (z[b] - z[i * n + b])
    return c


cdef double _sub(double a, double dt, const double* rp, const double* Ac, Py_ssize_t nc,
                 double* Aw, double hold, Py_ssize_t key0, const Py_ssize_t* ptr,
                 const Py_ssize_t* idx, const double* val, Py_ssize_t sp, Py_ssize_t sv,
                 const double* Q, double uru, double* work, Py_ssize_t N1,
                 Py_ssize_t n) noexcept nogil:
    cdef double half = dt / 2
    cdef Py_ssize_t s = 0, q, size = N1 * n, nn = n * n
    if hold > 0.0:
        s = <Py_ssize_t>floor((a + half) / hold + 1e-12) - key0
    _a_of(Ac, nc, n, _rho(rp, a), Aw)
    _a_of(Ac, nc, n, _rho(rp, a + half), Aw + nn)
    _a_of(Ac, nc, n, _rho(rp, a + dt), Aw + 2 * nn)
    cdef double* z = work
    cdef double* z2 = work + size
    cdef double* z3 = work + 2 * size
    cdef double* z4 = work + 3 * size
    cdef double* k1 = work + 4 * size
    cdef double* k2 = work + 5 * size
    cdef double* k3 = work + 6 * size
    cdef double* k4 = work + 7 * size
    cdef double* b = work + 8 * size
    cdef const Py_ssize_t* P = ptr + s * sp
    cdef const Py_ssize_t* I = idx + s * sv
    cdef const double* V = val + s * sv
    _deriv(Aw, P, I, V, z, b, k1, N1, n)
    for q in range(size):
        z2[q] = z[q] + half * k1[q]
    _deriv(Aw + nn, P, I, V, z2, b, k2, N1, n)
    for q in range(size):
        z3[q] = z[q] + half * k2[q]
    _deriv(Aw + nn, P, I, V, z3, b, k3, N1, n)
    for q in range(size):
        z4[q] = z[q] + dt * k3[q]
    _deriv(Aw + 2 * nn, P, I, V, z4, b, k4, N1, n)
    cdef double wc = ((_cost(z, Q, N1, n) + 2.0 * _cost(z2, Q, N1, n))
                      + 2.0 * _cost(z3, Q, N1, n)) + _cost(z4, Q, N1, n)
    cdef double h6 = dt / 6
    for q in range(size):
        z[q] = z[q] + h6 * (((k1[q] + 2.0 * k2[q]) + 2.0 * k3[q]) + k4[q])
    return h6 * wc + uru * dt


cdef double _plant_core(double t, const double[:, ::1] X, const double[:, :, ::1] U,
                        const double[::1] dur, const double[:, :, ::1] Ac,
                        const double[::1] rp, double hold, Py_ssize_t key0,
                        const Py_ssize_t[:, ::1] ptr, const Py_ssize_t[:, ::1] idx,
                        const double[:, ::1] val, const double[:, ::1] B1,
                        const double[:, ::1] R, const double[:, ::1] Q, double[:, ::1] out,
                        double[:, ::1] work, double[:, :, ::1] Aw,
                        double* err_out) noexcept nogil:
    cdef Py_ssize_t N1 = X.shape[0], n = X.shape[1], p = U.shape[2], P = U.shape[0]
    cdef Py_ssize_t nc = Ac.shape[0], sp = ptr.shape[1], sv = idx.shape[1]
    cdef Py_ssize_t i, r, q, s, j, kb
    cdef double* z = &work[0, 0]
    cdef double* b = &work[8, 0]
    cdef double dJ = 0.0, lo = t, hi, a, c, acc, ur, uru, e, err = 0.0
    for i in range(N1):
        for r in range(n):
            z[i * n + r] = X[i, r]
    for j in range(P):
        for r in range(n):
            b[r] = 0.0
        uru = 0.0
        for i in range(1, N1):
            for r in range(n):
                acc = 0.0
                for q in range(p):
                    acc = acc + U[j, i, q] * B1[r, q]
                b[i * n + r] = acc
            for q in range(p):
                ur = 0.0
                for s in range(p):
                    ur = ur + U[j, i, s] * R[s, q]
                uru = uru + ur * U[j, i, q]
        hi = lo + dur[j]
        a = lo
        if hold > 0.0:
            kb = <Py_ssize_t>floor(lo / hold + 1e-12) + 1
            while kb * hold < hi - 1e-12:
                c = kb * hold
                if c > lo + 1e-12:
                    dJ += _sub(a, c - a, &rp[0], &Ac[0, 0, 0], nc, &Aw[0, 0, 0], hold,
                               key0, &ptr[0, 0], &idx[0, 0], &val[0, 0], sp, sv,
                               &Q[0, 0], uru, z, N1, n)
                    a = c
                kb += 1
        dJ += _sub(a, hi - a, &rp[0], &Ac[0, 0, 0], nc, &Aw[0, 0, 0], hold, key0,
                   &ptr[0, 0], &idx[0, 0], &val[0, 0], sp, sv, &Q[0, 0], uru, z, N1, n)
        lo = hi
    for i in range(N1):
        for r in range(n):
            out[i, r] = z[i * n + r]
            if i:
                e = fabs(z[i * n + r] - z[r])
                if e > err or e != e:
                    if err == err:
                        err = e
    err_out[0] = err
    return dJ


cdef bint _hub_core(double rho, const double[:, ::1] X, const double[::1] grid,
                    const double[:, :, :, ::1] T, const Py_ssize_t[::1] own,
                    const Py_ssize_t[:, ::1] terms, double[:, ::1] zw,
                    double[:, ::1] U) noexcept nogil:
    cdef Py_ssize_t G = T.shape[0], F = T.shape[1], p = T.shape[2], n = T.shape[3]
    cdef Py_ssize_t i, c, f, o, s, q, row, k = 0, k0 = 0
    cdef int mode = 0
    cdef bint finite = True
    cdef double r, g0, g1, w = 0.0, cw, acc, kq
    for i in range(X.shape[0]):
        for c in range(X.shape[1]):
            if not (X[i, c] - X[i, c] == 0.0):
                finite = False
    if G < 2:
        mode = 1
    else:
        r = rho
        if grid[0] > r:
            r = grid[0]
        if grid[G - 1] < r:
            r = grid[G - 1]
        while k < G and grid[k] <= r:
            k += 1
        k = min(max(k - 1, 0), G - 2)
        g0 = grid[k]
        g1 = grid[k + 1]
        if g1 == g0:
            mode = 1
            k0 = k + 1
        else:
            w = (r - g0) / (g1 - g0)
            k0 = k
    cw = 1 - w
    for f in range(F):
        o = own[f]
        for c in range(n):
            zw[f, c] = 0.0
        for s in range(terms.shape[0]):
            row = terms[s, f]
            for c in range(n):
                zw[f, c] = zw[f, c] + (X[row, c] - X[o, c])
        for q in range(p):
            acc = 0.0
            for c in range(n):
                if mode:
                    kq = T[k0, f, q, c]
                else:
                    kq = cw * T[k0, f, q, c] + w * T[k0 + 1, f, q, c]
                acc = acc + kq * zw[f, c]
            U[f, q] = -acc
    return finite


def plant_step(double t, const double[:, ::1] X, const double[:, :, ::1] U,
               const double[::1] dur, const double[:, :, ::1] Ac, const double[::1] rp,
               double hold, Py_ssize_t key0, const Py_ssize_t[:, ::1] ptr,
               const Py_ssize_t[:, ::1] idx, const double[:, ::1] val,
               const double[:, ::1] B1, const double[:, ::1] R, const double[:, ::1] Q,
               double[:, ::1] out, double[:, ::1] work, double[:, :, ::1] Aw):
    cdef double err, dJ
    with nogil:
        dJ = _plant_core(t, X, U, dur, Ac, rp, hold, key0, ptr, idx, val, B1, R, Q, out,
                         work, Aw, &err)
    return dJ, err


def hub_controls(double rho, const double[:, ::1] X, const double[::1] grid,
                 const double[:, :, :, ::1] T, const Py_ssize_t[::1] own,
                 const Py_ssize_t[:, ::1] terms, double[:, ::1] zw, double[:, ::1] U):
    cdef bint finite
    with nogil:
        finite = _hub_core(rho, X, grid, T, own, terms, zw, U)
    return finite


cdef class PlantKernel:
    # the constants bound once: a step passes only t, X, the pieces and the output
    cdef const double[:, :, ::1] Ac
    cdef const double[::1] rp
    cdef const double[:, ::1] B1, R, Q
    cdef const Py_ssize_t[:, ::1] ptr, idx
    cdef const double[:, ::1] val
    cdef double[:, ::1] work
    cdef double[:, :, ::1] Aw
    cdef double hold
    cdef public Py_ssize_t key0

    def __init__(self, Ac, rp, double hold, B1, R, Q, work, Aw):
        self.Ac, self.rp, self.hold = Ac, rp, hold
        self.B1, self.R, self.Q, self.work, self.Aw = B1, R, Q, work, Aw
        self.key0 = -1

    def couple(self, Py_ssize_t key0, ptr, idx, val):
        self.key0, self.ptr, self.idx, self.val = key0, ptr, idx, val

    def step(self, double t, const double[:, ::1] X, const double[:, :, ::1] U,
             const double[::1] dur, double[:, ::1] out):
        cdef double err, dJ
        with nogil:
            dJ = _plant_core(t, X, U, dur, self.Ac, self.rp, self.hold, self.key0, self.ptr,
                             self.idx, self.val, self.B1, self.R, self.Q, out, self.work,
                             self.Aw, &err)
        return dJ, err


cdef class HubKernel:
    # the constants bound once: a step passes only rho, X and the output
    cdef const double[::1] grid
    cdef const double[:, :, :, ::1] T
    cdef const Py_ssize_t[::1] own
    cdef const Py_ssize_t[:, ::1] terms
    cdef double[:, ::1] zw

    def __init__(self, grid, T, own, terms, zw):
        self.grid, self.T, self.own, self.terms, self.zw = grid, T, own, terms, zw

    def controls(self, double rho, const double[:, ::1] X, double[:, ::1] U):
        cdef bint finite
        with nogil:
            finite = _hub_core(rho, X, self.grid, self.T, self.own, self.terms, self.zw, U)
        return finite
'''

#: setup.py of the Cython candidate (what a colcon-built package would run).
SETUP_SRC = '''
from Cython.Build import cythonize
from setuptools import Extension, setup

setup(name="kern_cy", ext_modules=cythonize(
    [Extension("kern_cy", ["kern_cy.pyx"], extra_compile_args=["-O2", "-ffp-contract=off"])],
    quiet=True))
'''

#: A fresh process: import numpy, then the kernel module, then call both kernels once
#: with arguments of the types the bench passes (so numba compiles or loads the same
#: signatures). Prints [numpy import, module import, first calls] in seconds.
FRESH_SRC = '''
import json, sys, time
t0 = time.perf_counter()
import numpy as np
t1 = time.perf_counter()
sys.path.insert(0, sys.argv[1])
kern = __import__(sys.argv[2])
t2 = time.perf_counter()
N1, n, p, F, G = 21, 2, 1, 20, 33
size = N1 * n
kern.plant_step(0.0, np.zeros((N1, n)), np.zeros((2, N1, p)), np.array([0.002, 0.003]),
                np.zeros((2, n, n)), np.array([1.0, 1.0, 0.0, 0.0]), 0.0, 0,
                np.zeros((1, size + 1), np.intp), np.zeros((1, 1), np.intp), np.zeros((1, 1)),
                np.zeros((n, p)), np.eye(p), np.eye(n), np.empty((N1, n)),
                np.empty((9, size)), np.empty((3, n, n)))
kern.hub_controls(0.1, np.zeros((N1, n)), np.linspace(-1.0, 1.0, G), np.zeros((G, F, p, n)),
                  np.arange(1, F + 1), np.zeros((2, F), np.intp), np.empty((F, n)),
                  np.empty((F, p)))
t3 = time.perf_counter()
print(json.dumps([t1 - t0, t2 - t1, t3 - t2]))
'''

H = 0.005  #: the control period of the realtime plant [s]
D = 0.0017  #: the median arrival delay of the step: the split of the two pieces [s]


# ------------------------------------------------------------------------- building
def build(tmp: Path) -> dict:
    """Write both candidates into ``tmp`` and build the Cython one; the seconds it took."""
    (tmp / "kern_nb.py").write_text(NUMBA_SRC)
    (tmp / "kern_cy.pyx").write_text(CYTHON_SRC)
    (tmp / "setup.py").write_text(SETUP_SRC)
    t = time.perf_counter()
    r = subprocess.run([sys.executable, "setup.py", "build_ext", "--inplace"], cwd=tmp,
                       capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"the Cython build failed:\n{r.stdout}\n{r.stderr}")
    return {"cython build [s]": time.perf_counter() - t}


def fresh(tmp: Path, module: str) -> list[float]:
    """[numpy import, kernel module import, first calls] of a fresh interpreter [s]."""
    r = subprocess.run([sys.executable, "-c", FRESH_SRC, str(tmp), module],
                       capture_output=True, text=True, cwd=tmp)
    if r.returncode:
        raise SystemExit(f"fresh import of {module} failed:\n{r.stderr}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def startup(tmp: Path, runs: int) -> dict:
    """What importing and first calling each kernel module adds to a process with numpy.

    numba first with its cache empty (the compile a set-up step would do), then ``runs``
    times with the cache built (median, and the slowest); Cython ``runs`` times.
    """
    t = time.perf_counter()
    imp, call = fresh(tmp, "kern_nb")[1:]
    out = {"numba, first compile": {"import": imp, "first calls": call, "total": imp + call,
                                    "process wall": time.perf_counter() - t}}
    for name, mod in (("numba, cache built", "kern_nb"), ("cython", "kern_cy")):
        rows = [fresh(tmp, mod)[1:] for _ in range(runs)]
        out[name] = {"import": statistics.median(r[0] for r in rows),
                     "first calls": statistics.median(r[1] for r in rows),
                     "total": statistics.median(r[0] + r[1] for r in rows),
                     "total max": max(r[0] + r[1] for r in rows)}
    return out


# ---------------------------------------------------------------------- the problems
def csr_stack(mats: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Couplings G (dense or sparse) as one CSR stack: indptr, indices, data by slot."""
    from scipy.sparse import csr_matrix

    csr = [csr_matrix(G) for G in mats]
    nnz = max(1, max(c.nnz for c in csr))
    ptr = np.stack([c.indptr.astype(np.intp) for c in csr])
    idx = np.zeros((len(csr), nnz), np.intp)
    val = np.zeros((len(csr), nnz))
    for s, c in enumerate(csr):
        idx[s, :c.nnz], val[s, :c.nnz] = c.indices, c.data
    return ptr, idx, val


class PlantCase:
    """The realtime plant's step: the current numpy code, and the arguments of a kernel.

    Each way is a callable ``step(t, X, Ust, dur)`` returning the state at t + h, the
    step's cost, max_i |x_i - x_0| and whether the state passes PlantLoop.advance's
    check (else PlantLoop._check_state ends the run); ``Ust`` holds the inputs of the
    pieces (pieces, N+1, p), ``dur`` their durations.

    Parameters
    ----------
    sc : lpv_core.scenario.Scenario
        The scenario (rho(t) of kind 'cos', the paper example's).
    delta : lpv_core.model.DeltaSchedule
        Delta(t).
    """

    def __init__(self, sc, delta) -> None:
        from lpv_core.model import CoupledPlant

        if sc.rho.kind != "cos":
            raise ValueError("the study kernels take rho(t) of kind 'cos'")
        self.sc, self.delta = sc, delta
        self.plant = CoupledPlant(sc, delta)
        p = sc.rho.params
        self.rp = np.array([p["amplitude"], p["omega"], p["phase"], p["offset"]], float)
        self.Ac = np.ascontiguousarray(np.stack(sc.A_coeffs), dtype=float)
        self.B1 = np.ascontiguousarray(sc.B1, dtype=float)
        self.R = np.ascontiguousarray(sc.R, dtype=float)
        self.Q = np.ascontiguousarray(self.plant.Qe, dtype=float)
        N1, n = sc.N + 1, sc.n
        self.out = np.empty((N1, n))
        self.work = np.empty((9, N1 * n))
        self.Aw = np.empty((3, n, n))
        self.random = delta.u["model"] == "random"
        self.hold = float(delta.hold) if self.random else 0.0
        self.max_error = float(sc.simulation.max_tracking_error)
        self._slots: dict[int, tuple] = {}
        if not self.random:
            self._fixed = (0, *csr_stack([self.plant.coupling_matrix(0.0)]))

    def couplings(self, t: float) -> tuple:
        """(key0, CSR stack) of the pieces of Delta(t) a step from t can use (h < hold)."""
        if not self.random:
            return self._fixed
        k0 = self.delta.key(t)
        if k0 not in self._slots:
            mats = [self.plant.coupling_matrix(k * self.hold).copy() for k in (k0, k0 + 1)]
            self._slots[k0] = (k0, *csr_stack(mats))
        return self._slots[k0]

    def python(self, t: float, X: np.ndarray, pieces) -> tuple:
        """The current step on ``pieces`` ((U, seconds) each): step_held, then the check."""
        X1, dJ = self.plant.step_held(t, X, pieces)
        err = float(np.abs(X1[1:] - X1[0]).max())
        return X1, dJ, err, err <= self.max_error and math.isfinite(err + dJ)

    def via(self, fn):
        """The step through the free kernel ``fn``: every argument passed at each call."""
        Ac, rp, hold, B1, R, Q = self.Ac, self.rp, self.hold, self.B1, self.R, self.Q
        out, work, Aw, lim = self.out, self.work, self.Aw, self.max_error

        def step(t, X, Ust, dur):
            key0, ptr, idx, val = self.couplings(t)
            dJ, err = fn(t, X, Ust, dur, Ac, rp, hold, key0, ptr, idx, val, B1, R, Q, out,
                         work, Aw)
            return out, dJ, err, err <= lim and math.isfinite(err + dJ)
        return step

    def bound(self, cls):
        """The step through a kernel object ``cls`` holding the constants once."""
        k = cls(self.Ac, self.rp, self.hold, self.B1, self.R, self.Q, self.work, self.Aw)
        out, lim = self.out, self.max_error

        def step(t, X, Ust, dur):
            key0, ptr, idx, val = self.couplings(t)
            if k.key0 != key0:  # a new piece of Delta(t)
                k.couple(key0, ptr, idx, val)
            dJ, err = k.step(t, X, Ust, dur, out)
            return out, dJ, err, err <= lim and math.isfinite(err + dJ)
        return step


def realtime_pieces(U_prev: np.ndarray, U: np.ndarray, d: float) -> list:
    """The pieces of plant_sim.clocks.Realtime.integrate for a split at d."""
    pieces = [(U_prev, d)] if d > 0 else []
    if d < H:
        pieces.append((U, H - d))
    return pieces


class HubCase:
    """A hub's controls: the current ConsensusBatch, and the arguments of a kernel.

    Each way is a callable ``controls(rho, X)`` returning the (followers, p) controls and
    whether every state of X is finite (the plain step's check).

    Parameters
    ----------
    sc : lpv_core.scenario.Scenario
        Its communication graph and pinned followers make the brackets.
    grid : ndarray
        The shared rho grid (timing stand-in tables of random gains on it).
    seed : int
        Of the stand-in gains.
    """

    def __init__(self, sc, grid: np.ndarray, seed: int = 0) -> None:
        from lpv_core.gaintable import GainTable
        from lpv_core.model import ConsensusBatch

        N, n, p = sc.N, sc.n, sc.p
        rng = np.random.default_rng(seed)
        tables = [GainTable(grid, rng.normal(size=(grid.size, p * n)), p, n)
                  for _ in range(N)]
        own = list(range(1, N + 1))
        nbs = [[j for j, i2 in sc.comm_edges if i2 == i] for i in own]
        leaders = [0 if i in sc.pinned else None for i in own]
        self.batch = ConsensusBatch(tables, own, nbs, leaders)
        # the kernels' arguments, made by ConsensusBatch's rules: the bracket's terms
        # by slot (a shorter follower padded with x_i - x_i), the tables by grid point
        slots = max(len(nb) for nb in nbs)
        terms = [[*nb, *[o] * (slots - len(nb)), o if g is None else g]
                 for o, nb, g in zip(own, nbs, leaders)]
        self.terms = np.ascontiguousarray(np.array(terms, dtype=np.intp).T)
        self.grid = np.ascontiguousarray(grid, dtype=float)
        self.T = np.ascontiguousarray(np.stack(
            [np.asarray(t.values, float).reshape(-1, p, n) for t in tables], axis=1))
        self.own = np.array(own, dtype=np.intp)
        self.zw = np.empty((N, n))
        self.U = np.empty((N, p))

    def python(self, rho: float, X: np.ndarray) -> tuple:
        """The current controls and the plain step's finiteness check."""
        finite = bool(np.isfinite(X).all())
        return self.batch.controls(rho, X), finite

    def via(self, fn):
        """The controls through the free kernel ``fn``."""
        grid, T, own, terms, zw, U = self.grid, self.T, self.own, self.terms, self.zw, self.U

        def controls(rho, X):
            return U, fn(rho, X, grid, T, own, terms, zw, U)
        return controls

    def bound(self, cls):
        """The controls through a kernel object ``cls`` holding the constants once."""
        k = cls(self.grid, self.T, self.own, self.terms, self.zw)
        run, U = k.controls, self.U

        def controls(rho, X):
            return U, run(rho, X, U)
        return controls


# --------------------------------------------------------------------------- checks
def rel(a, b) -> float:
    """max |a - b| / max(|b|, tiny)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / max(np.abs(b).max(), 1e-300))


def check_plant(impls: dict, sc) -> dict:
    """Each kernel against step_held: nominal and random Delta(t), splits 0, d, 3 ms, h.

    Asserts every difference <= 1e-12 relative; says whether the bits are equal, to
    the current step and between the kernels.
    """
    from lpv_core.model import DeltaSchedule

    rng = np.random.default_rng(7)
    cases = [(DeltaSchedule(sc), t) for t in (0.0, 0.005 * 417, 3.21)]
    rnd = DeltaSchedule(sc, model="random", seed=3)
    cases += [(rnd, t) for t in (0.4975, 0.4985, 0.9971, 1.7)]  # jumps at 0.5 and 1.0
    res: dict = {name: {"max rel diff": 0.0, "bit-identical": True} for name in impls}
    same = True
    steps = 0
    for delta, t in cases:
        pc = PlantCase(sc, delta)
        ways = {name: mk[0](pc) for name, mk in impls.items()}
        for d in (0.0, D, 0.003, H):
            X = np.ascontiguousarray(rng.normal(size=(sc.N + 1, sc.n)))
            U0, U1 = rng.normal(size=(2, sc.N + 1, sc.p))
            pieces = realtime_pieces(U0, U1, d)
            Xp, dJp, errp, okp = pc.python(t, X, pieces)
            Xp = Xp.copy()
            Ust = np.ascontiguousarray(np.stack([U for U, _ in pieces]))
            dur = np.array([dd for _, dd in pieces])
            got = []
            for name, step in ways.items():
                Xk, dJk, errk, okk = step(t, X, Ust, dur)
                got.append((Xk.copy(), dJk, errk))
                r = max(rel(Xk, Xp), rel(dJk, dJp), rel(errk, errp))
                assert r <= 1e-12 and okk == okp, \
                    f"{name}: the plant's step off by {r:.3g} (t={t}, d={d})"
                res[name]["max rel diff"] = max(res[name]["max rel diff"], r)
                res[name]["bit-identical"] &= bool(
                    np.array_equal(Xk, Xp) and dJk == dJp and errk == errp)
            same &= all(np.array_equal(g[0], got[0][0]) and g[1:] == got[0][1:] for g in got)
            steps += 1
    # the paper example's horizon, step by step from x0 as the realtime plant runs it,
    # each kernel from the current step's state: how often a bit differs
    pc = PlantCase(sc, DeltaSchedule(sc))
    ways = {name: mk[0](pc) for name, mk in impls.items()}
    X = np.array(sc.x0, dtype=float)
    Up = np.zeros((sc.N + 1, sc.p))
    n_run = int(round(sc.simulation.horizon / H))
    for name in ways:
        res[name]["run steps differing"] = 0
    for k in range(n_run):
        U = 0.1 * rng.normal(size=(sc.N + 1, sc.p))
        pieces = realtime_pieces(Up, U, D)
        Xp, dJp, errp, _ = pc.python(k * H, X, pieces)
        Ust = np.ascontiguousarray(np.stack([Up, U]))
        dur = np.array([D, H - D])
        got = []
        for name, step in ways.items():
            Xk, dJk, errk, _ = step(k * H, X, Ust, dur)
            got.append((Xk.copy(), dJk, errk))
            r = max(rel(Xk, Xp), rel(dJk, dJp), rel(errk, errp))
            assert r <= 1e-12, f"{name}: the plant's step {k} off by {r:.3g}"
            res[name]["max rel diff"] = max(res[name]["max rel diff"], r)
            if not (np.array_equal(Xk, Xp) and dJk == dJp and errk == errp):
                res[name]["run steps differing"] += 1
                res[name]["bit-identical"] = False
        same &= all(np.array_equal(g[0], got[0][0]) and g[1:] == got[0][1:] for g in got)
        X, Up = Xp, U
    res["kernels bit-identical to each other"] = same
    res["steps"] = steps
    res["run steps"] = n_run
    return res


def check_hub(impls: dict, sc) -> dict:
    """Each kernel against ConsensusBatch.controls: grid points, between, outside, jumps."""
    rng = np.random.default_rng(8)
    grids = [np.linspace(-1.0, 1.0, 33),
             np.array([-1.0, -2 / 3, -2 / 3, 0.0, 0.0, 2 / 3, 2 / 3, 1.0])]  # switching
    res: dict = {name: {"max rel diff": 0.0, "bit-identical": True} for name in impls}
    calls = 0
    for grid in grids:
        hc = HubCase(sc, grid, seed=int(rng.integers(1 << 30)))
        ways = {name: mk[1](hc) for name, mk in impls.items()}
        rhos = [*grid, *(0.5 * (grid[1:] + grid[:-1])), -1.5, 1.5, *rng.uniform(-1, 1, 20)]
        for rho in rhos:
            X = np.ascontiguousarray(rng.normal(size=(sc.N + 1, sc.n)))
            Up, fp = hc.python(float(rho), X)
            for name, controls in ways.items():
                Uk, fk = controls(float(rho), X)
                r = rel(Uk, Up)
                assert r <= 1e-12 and fk == fp, f"{name}: the hub off by {r:.3g} (rho={rho})"
                res[name]["max rel diff"] = max(res[name]["max rel diff"], r)
                res[name]["bit-identical"] &= bool(np.array_equal(Uk, Up))
            calls += 1
        X[3, 1] = math.nan
        assert not hc.python(0.1, X)[1]
        for controls in ways.values():
            assert not controls(0.1, X)[1]
    res["calls"] = calls
    return res


# --------------------------------------------------------------------------- timing
def pct(v: list[float], q: float) -> float:
    """The q-quantile of v."""
    return float(np.quantile(np.asarray(v), q))


def timed(cands: dict, gap: float, reps: int) -> dict:
    """Median and p90 [us] of each candidate hot and after ``gap`` seconds, interleaved.

    ``cands``: name -> (fn(k), prepare(k) or None). Cold: prepare, sleep, one timed call.
    Hot: prepare, one call, then the same call timed. The order rotates every repetition.
    """
    names = list(cands)
    cold: dict = {m: [] for m in names}
    hot: dict = {m: [] for m in names}
    clock = time.perf_counter_ns
    for k in range(reps):
        j = k % len(names)
        for m in names[j:] + names[:j]:
            fn, prep = cands[m]
            if prep is not None:
                prep(k)
            time.sleep(gap)
            t = clock()
            fn(k)
            cold[m].append((clock() - t) / 1e3)
    for k in range(reps):
        j = k % len(names)
        for m in names[j:] + names[:j]:
            fn, prep = cands[m]
            if prep is not None:
                prep(k)
            fn(k)
            t = clock()
            fn(k)
            hot[m].append((clock() - t) / 1e3)
    return {m: {"hot median": pct(hot[m], 0.5), "hot p90": pct(hot[m], 0.9),
                "cold median": pct(cold[m], 0.5), "cold p90": pct(cold[m], 0.9)}
            for m in names}


def candidates(impls: dict, sc) -> dict:
    """The timed calls: the plant's step, the hub's controls, the hub's step with its CDR.

    ``impls``: name -> (PlantCase -> step, HubCase -> controls). Each work's python row
    is the current code on the same inputs; ``empty call`` is a call doing nothing (what
    a cold call costs whatever it does).
    """
    from lpv_core.model import DeltaSchedule
    from lpv_ros.cdr_block import ControlBlockEncoder, StateBlockDecoder, StateBlockEncoder

    N, n, p = sc.N, sc.n, sc.p
    rng = np.random.default_rng(0)
    out: dict = {"empty call / -": (lambda k: None, None)}
    pc = PlantCase(sc, DeltaSchedule(sc))
    X0 = np.array(sc.x0, dtype=float)
    U0, U1 = rng.normal(size=(2, N + 1, p))
    pieces = ((U0, D), (U1, H - D))
    Ust = np.ascontiguousarray(np.stack([U0, U1]))
    dur = np.array([D, H - D])
    out["plant step / python"] = (lambda k: pc.python(k * H, X0, pieces), None)
    for name, step in {name: mk[0](pc) for name, mk in impls.items()}.items():
        out[f"plant step / {name}"] = (lambda k, s=step: s(k * H, X0, Ust, dur), None)

    hc = HubCase(sc, np.linspace(-1.0, 1.0, 33))
    ways = {"python": hc.python, **{name: mk[1](hc) for name, mk in impls.items()}}
    X = rng.normal(size=(N + 1, n))
    for name, controls in ways.items():
        out[f"hub controls / {name}"] = (lambda k, c=controls: c(math.cos(k * H), X), None)

    # bench_cold's hub step: decode the 21 states, the controls, encode the 20 controls
    states = StateBlockEncoder(range(N + 1), n)
    dec = StateBlockDecoder(n)
    dec.expect(list(range(N + 1)))
    enc = ControlBlockEncoder(list(range(1, N + 1)), p)
    perm = np.arange(N + 1, dtype=np.intp)
    msgs: dict = {}

    def prepare(k: int) -> None:  # the messages of step k, made before the clock starts
        msgs.clear()
        msgs[k] = [bytes(m) for m in states.encode(k, 1, 2, X)]

    def full(controls):
        def step(k: int) -> None:
            rec = dec.decode_step(msgs[k], k)
            Xr = rec["x"][perm]  # as PlainStep._vector: a contiguous copy
            U, _finite = controls(math.cos(k * H), Xr)
            enc.encode(k, 1, 2, U, rec["sec"][1:], rec["nsec"][1:])
        return step

    for name, controls in ways.items():
        out[f"hub step with CDR / {name}"] = (full(controls), prepare)
    return out


# ----------------------------------------------------------------------------- main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=400, help="timed calls per candidate")
    ap.add_argument("--gap", type=float, default=5.0, help="idle gap before a cold call [ms]")
    ap.add_argument("--fresh", type=int, default=5, help="fresh processes per start-up row")
    ap.add_argument("--json", metavar="FILE", help="also write the figures here")
    a = ap.parse_args()

    import Cython
    import numba
    from host import cpu_model

    from lpv_core.scenario import load_scenario

    load = os.getloadavg()
    print(f"# bench_kernels  {time.strftime('%Y-%m-%d %H:%M')}  {cpu_model()}  "
          f"{len(os.sched_getaffinity(0))} cores  load {load[0]:.2f}  numba {numba.__version__}"
          f"  Cython {Cython.__version__}  numpy {np.__version__}", flush=True)
    result: dict = {"date": time.strftime("%Y-%m-%d %H:%M"), "cpu": cpu_model(),
                    "cores": len(os.sched_getaffinity(0)), "load": load, "reps": a.reps,
                    "gap ms": a.gap, "versions": {"numba": numba.__version__,
                                                  "Cython": Cython.__version__,
                                                  "numpy": np.__version__}}
    with tempfile.TemporaryDirectory(prefix="bench_kernels_") as d:
        tmp = Path(d)
        result["build"] = build(tmp)
        result["startup"] = startup(tmp, a.fresh)  # the numba cache is built here
        sys.path.insert(0, str(tmp))
        import kern_cy
        import kern_nb

        impls = {
            "numba": (lambda pc: pc.via(kern_nb.plant_step),
                      lambda hc: hc.via(kern_nb.hub_controls)),
            "cython": (lambda pc: pc.via(kern_cy.plant_step),
                       lambda hc: hc.via(kern_cy.hub_controls)),
            "cython, bound": (lambda pc: pc.bound(kern_cy.PlantKernel),
                              lambda hc: hc.bound(kern_cy.HubKernel)),
        }
        sc = load_scenario("paper_example")
        result["check plant"] = check_plant(impls, sc)
        result["check hub"] = check_hub(impls, sc)
        result["timing"] = timed(candidates(impls, sc), a.gap * 1e-3, a.reps)
        result["numba signatures"] = {"plant": len(kern_nb.plant_step.signatures),
                                      "hub": len(kern_nb.hub_controls.signatures)}
    result["load after"] = os.getloadavg()
    report(result)
    if a.json:
        Path(a.json).write_text(json.dumps(result, indent=1))


def report(res: dict) -> None:
    """Print the figures as markdown tables."""
    print(f"\nCython build (cythonize + gcc -O2 -ffp-contract=off, one process): "
          f"{res['build']['cython build [s]']:.1f} s")
    print("\n| start-up in a fresh process with numpy | import [s] | first calls [s] | "
          "total [s] |")
    print("|---|---|---|---|")
    for name, r in res["startup"].items():
        print(f"| {name} | {r['import']:.3f} | {r['first calls']:.3f} | {r['total']:.3f} |")
    cp, ch = res["check plant"], res["check hub"]
    print(f"\n| against the current step | plant ({cp['steps']} steps + a {cp['run steps']}"
          f"-step run): max rel diff | bit-identical (run steps differing) | "
          f"hub ({ch['calls']} calls): max rel diff | bit-identical |")
    print("|---|---|---|---|---|")
    for name, p in cp.items():
        if isinstance(p, dict):
            h = ch[name]
            print(f"| {name} | {p['max rel diff']:.2g} | "
                  f"{'yes' if p['bit-identical'] else 'no'} ({p['run steps differing']}) | "
                  f"{h['max rel diff']:.2g} | {'yes' if h['bit-identical'] else 'no'} |")
    print("plant kernels bit-identical to each other: "
          f"{'yes' if cp['kernels bit-identical to each other'] else 'no'}")
    tm = res["timing"]
    print(f"\n| work / candidate | hot median / p90 [us] | cold ({res['gap ms']:g} ms gap) "
          "median / p90 [us] | cold / hot (target <= 2) | cold <= 100 us | "
          "python / this: hot, cold |")
    print("|---|---|---|---|---|---|")
    for name, r in tm.items():
        py = tm.get(f"{name.split(' / ')[0]} / python")
        ratio = r["cold median"] / r["hot median"]
        vs = (f"{py['hot median'] / r['hot median']:.1f}, "
              f"{py['cold median'] / r['cold median']:.1f}") if py else "-"
        print(f"| {name} | {r['hot median']:.1f} / {r['hot p90']:.1f} | "
              f"{r['cold median']:.1f} / {r['cold p90']:.1f} | {ratio:.1f} | "
              f"{'yes' if r['cold median'] <= 100 else 'no'} | {vs} |")
    print(f"\nnumba signatures compiled: {res['numba signatures']} (1 each: no recompile); "
          f"load {res['load'][0]:.2f} before, {res['load after'][0]:.2f} after")


if __name__ == "__main__":
    main()
