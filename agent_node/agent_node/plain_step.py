# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plain step: every input of one step taken at once, decoded and checked at once; no ROS.

Almost every wake of an agent (or of a hub holding the inputs of a process's followers)
takes exactly one message per input, all of the same new step, with right ids, finite
states and rho inside the schedule's range.  :class:`PlainStep` recognises that case
from the batch the wait loop took, decodes it in one go (for many states one numpy
record array, :class:`lpv_ros.cdr_block.StateBlockDecoder`) and stores it in the
:class:`agent_node.step_buffer.StepBuffer` with one call (:meth:`StepBuffer.put_step`),
instead of one decode, one store and one completeness scan per message.  Anything else
(a backlog, a lost or repeated input, a bad value, a new run, a stale state) is refused
before anything is stored and goes, message by message, through the general path,
which reports it: the plain step changes the cost of a step, never its outcome
(``tests/test_plain_step.py`` drives both paths with the same steps and compares).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from agent_node.step_buffer import StepBuffer
from lpv_ros.cdr import CdrError, StateDecoder, decode_rho
from lpv_ros.cdr_block import COMPILED, StateBlockDecoder

__all__ = ["PlainStep", "Plain"]

_isfinite = math.isfinite


class Plain:
    """One plain step as stored: its step, rho, states and stamps by column (1..).

    ``X`` is the (columns, n) array of the states (None when decoded one by one),
    ``sec`` and ``nsec`` the stamps' arrays by column (None likewise).  :meth:`values`
    gives the states as tuples and the stamps as (sec, nsec) pairs, made from the
    arrays only when asked (the buffer asks only if the step comes again or a reader
    added later needs it).
    """

    __slots__ = ("step", "rho", "xs", "stamps", "X", "sec", "nsec")

    def __init__(self, step, rho, xs, stamps, X=None, sec=None, nsec=None) -> None:
        self.step, self.rho, self.xs, self.stamps = step, rho, xs, stamps
        self.X, self.sec, self.nsec = X, sec, nsec

    def values(self) -> tuple[list, list]:
        """Return ``(xs, stamps)``: the state tuples and stamp pairs by column."""
        if self.xs is None:
            self.xs = list(map(tuple, self.X.tolist()))
            self.stamps = list(zip(self.sec.tolist(), self.nsec.tolist()))
        return self.xs, self.stamps


class PlainStep:
    """Recognises, decodes and stores the plain step of a :class:`StepBuffer`'s readers.

    Parameters
    ----------
    buffer : StepBuffer
        The readers' buffer (its columns and readers as they are now: build a new
        PlainStep when they change).
    order : sequence
        The input keys in the order the wait loop takes them (one message each).
    n : int
        State dimension.
    vector : bool
        Decode the states into arrays (:attr:`Plain.X`: the readers' controls are
        computed together, :class:`lpv_core.model.ConsensusBatch`), else one by one
        into tuples (a follower on its own).
    """

    def __init__(self, buffer: StepBuffer, order: Sequence, n: int,
                 vector: bool = False) -> None:
        self.buffer = buffer
        self.order = list(order)
        rho_key = buffer.rho_key
        if sorted(map(str, self.order)) != sorted(map(str, buffer.keys)):
            raise ValueError("the take order must hold every input of the buffer once")
        self._rho_at = self.order.index(rho_key)
        states = [k for k in self.order if k != rho_key]
        self._id_list = states  # the id each state of the batch must carry, in take order
        # take order -> column order (column c is row c - 1 of X)
        self._perm = np.array(sorted(range(len(states)), key=lambda r: buffer.column[states[r]]),
                              dtype=np.intp)
        self._perm_list = self._perm.tolist()
        self._block = StateBlockDecoder(n) if vector else None
        self.compiled = vector and COMPILED
        if self._block is not None:
            self._block.expect(states)
            self._rows = np.argsort(self._perm).astype(np.intp)  # take order -> row of X
        self._one = StateDecoder(n)
        ranges = [r.rho_range for r in buffer.readers]
        self._lo = max((lo for lo, _ in ranges), default=-math.inf)
        self._hi = min((hi for _, hi in ranges), default=math.inf)

    def store(self, batch: Sequence[tuple[object, bytes]]) -> Plain | None:
        """Store ``batch`` ((key, CDR bytes) as taken) if it is a plain step; else None.

        None stores nothing: the caller hands the batch to the general path.
        """
        if len(batch) != len(self.order) or [k for k, _ in batch] != self.order:
            return None
        datas = [d for _, d in batch]
        try:
            step, rho, _rho_dot, _sec, _nsec = decode_rho(datas.pop(self._rho_at))
        except CdrError:
            return None
        if not self._lo <= rho <= self._hi:  # also false for NaN
            return None
        plain = self._vector(step, rho, datas) if self._block is not None \
            else self._scalar(step, rho, datas)
        if plain is None or not self.buffer.put_step(step, rho, plain.values):
            return None
        self.buffer.answered(step)
        return plain

    def _vector(self, step: int, rho: float, datas: list[bytes]) -> Plain | None:
        """Decode the states into one array (many states: a hub), in one compiled call.

        :meth:`lpv_ros.cdr_block.StateBlockDecoder.decode_rows` checks what
        :meth:`_vector_numpy` checks (sizes, header, ids, lengths, the step, finite
        states) and writes the same arrays.
        """
        if not self.compiled:
            return self._vector_numpy(step, rho, datas)
        got = self._block.decode_rows(datas, step, self._rows)
        return None if got is None else Plain(step, rho, None, None, *got)

    def _vector_numpy(self, step: int, rho: float, datas: list[bytes]) -> Plain | None:
        """Decode the states as one record array (numpy: the compiled form's oracle)."""
        rec = self._block.decode_step(datas, step)  # header, ids, lengths and step checked
        if rec is None:
            return None
        perm = self._perm
        X = rec["x"][perm]
        if not np.isfinite(X).all():
            return None
        return Plain(step, rho, None, None, X, rec["sec"][perm], rec["nsec"][perm])

    def _scalar(self, step: int, rho: float, datas: list[bytes]) -> Plain | None:
        """Decode the states one ``struct`` call each (a follower on its own)."""
        decode = self._one.decode
        got = []
        try:
            for data, j in zip(datas, self._id_list):
                s, ident, sec, nsec, x = decode(data)
                if s != step or ident != j or not all(map(_isfinite, x)):
                    return None
                got.append((x, (sec, nsec)))
        except CdrError:
            return None
        by_col = [got[r] for r in self._perm_list]
        return Plain(step, rho, [g[0] for g in by_col], [g[1] for g in by_col])
