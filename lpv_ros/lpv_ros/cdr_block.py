# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The per-step messages of one step at once, on their CDR bytes (no rclpy, no message objects).

The layouts are :mod:`lpv_ros.cdr`'s.  The block codecs (:class:`StateBlockDecoder`,
:class:`ControlBlockDecoder`, :class:`StateBlockEncoder`, :class:`ControlBlockEncoder`)
read or write the messages of one step at once, one numpy record array over their
concatenated bytes: the agents' plain step (:mod:`agent_node.plain_step`), where a hub
takes the states of a step and answers its followers' controls, the plant's states of a
step, a live view's wake; one ``struct`` call and a dozen Python objects per message
otherwise.  The plant takes a wake's controls in one compiled call of its own
(``lpv_core._kernels.take_controls``: decoded, judged and recorded).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

import numpy as np

from lpv_core._kernels import decode_states, encode_controls, encode_states, serve_controls

__all__ = ["StateBlockDecoder", "StateBlockEncoder", "ControlBlockDecoder",
           "ControlBlockEncoder", "COMPILED"]

#: The compiled codecs copy the little-endian wire values as they are: on this host's order.
COMPILED = sys.byteorder == "little"


#: The encapsulation header ``00 01`` (CDR little endian) read as a little-endian uint16.
_LE_WORD = 0x0100


def _record(vector: str, m: int, tail: list) -> np.dtype:
    """Return the packed record of a fixed-layout message with an ``m``-vector (header in)."""
    return np.dtype([("enc", "<u2"), ("opt", "<u2"), ("sec", "<i4"), ("nsec", "<u4"),
                     ("id", "<u4"), ("len", "<u4"), (vector, "<f8", (m,)), *tail])


def _state_record(n: int) -> np.dtype:
    """Return the packed record of an AgentState with an n-vector."""
    return _record("x", n, [("step", "<u8")])


def _control_record(p: int) -> np.dtype:
    """Return the packed record of a ControlInput with a p-vector."""
    return _record("u", p, [("step", "<u8"), ("ssec", "<i4"), ("snsec", "<u4")])


class _BlockDecoder:
    """Several fixed-layout messages of one type decoded at once into one record array."""

    def __init__(self, dtype: np.dtype, m: int) -> None:
        self.dtype, self.size, self.m = dtype, dtype.itemsize, m

    def _joined(self, datas: Sequence[bytes]) -> bytes | None:
        """Return the messages' bytes end to end, None unless each has the record's size."""
        size = self.size
        for d in datas:
            if len(d) != size:
                return None
        return b"".join(datas)

    def decode(self, datas: Sequence[bytes]) -> np.ndarray | None:
        """Return the records of ``datas``, or None unless every one is little endian and right.

        None, not an exception: the caller then decodes them one by one
        (:class:`StateDecoder`, :class:`ControlDecoder`), which names what is wrong
        with which.
        """
        raw = self._joined(datas)
        if raw is None:
            return None
        rec = np.frombuffer(raw, dtype=self.dtype)
        if not ((rec["enc"] == _LE_WORD).all() and (rec["len"] == self.m).all()):
            return None
        return rec


class StateBlockDecoder(_BlockDecoder):
    """Several AgentStates with n-vectors decoded at once into one record array.

    Fields ``sec``, ``nsec``, ``id``, ``len``, ``x`` (shape (messages, n)) and ``step``:
    the layout of the table above, one record per message, in the order given.
    """

    def __init__(self, n: int) -> None:
        super().__init__(_state_record(n), n)
        self.n = n

    def expect(self, ids: Sequence[int]) -> None:
        """Let :meth:`decode_step` expect these ids, message by message."""
        m, size = len(ids), self.size
        # the bytes that are fixed once ids and the step are: the header's first two, id,
        # len and step (sec and nsec are the plant's stamp, x is the state)
        self._cols = np.r_[0:2, 12:20, size - 8:size]
        tmpl = np.zeros(m, dtype=self.dtype)
        tmpl["enc"], tmpl["id"], tmpl["len"] = _LE_WORD, ids, self.n
        self._tmpl = tmpl.view(np.uint8).reshape(m, size)[:, self._cols].copy()
        # what the compiled decoder checks per message: the template's first 10 bytes
        self._fixed = np.ascontiguousarray(self._tmpl[:, :10])

    def decode_rows(self, datas: list[bytes], step: int,
                    rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """``(X, sec, nsec)`` with message k's state and stamp at row ``rows[k]``, or None.

        What :meth:`decode_step` checks, and finite states, in one compiled call
        (``lpv_core._kernels.decode_states``; a little-endian host, :data:`COMPILED`).
        """
        m = len(self._fixed)
        if len(datas) != m:
            return None
        X = np.empty((m, self.n))
        sec, nsec = np.empty(m, dtype=np.int32), np.empty(m, dtype=np.uint32)
        if not decode_states(datas, step, self._fixed, rows, self.n, X, sec, nsec):
            return None
        return X, sec, nsec

    def decode_step(self, datas: Sequence[bytes], step: int) -> np.ndarray | None:
        """:meth:`decode`, and None unless message k is of ``step`` with the k-th id expected."""
        tmpl = self._tmpl
        raw = self._joined(datas) if len(datas) == len(tmpl) else None
        if raw is None:
            return None
        tmpl[:, -8:] = np.frombuffer(step.to_bytes(8, "little"), dtype=np.uint8)
        got = np.frombuffer(raw, dtype=np.uint8).reshape(len(datas), self.size)[:, self._cols]
        if not (got == tmpl).all():
            return None
        return np.frombuffer(raw, dtype=self.dtype)


class ControlBlockDecoder(_BlockDecoder):
    """Several ControlInputs with p-vectors decoded at once into one record array.

    Fields ``sec``, ``nsec``, ``id``, ``len``, ``u`` (shape (messages, p)), ``step``,
    ``ssec`` and ``snsec`` (the state stamp), one record per message.
    """

    def __init__(self, p: int) -> None:
        super().__init__(_control_record(p), p)
        self.p = p


class _BlockEncoder:
    """The messages of agents ``ids`` of one step written into one preallocated record array.

    The header, ids and vector lengths are written once; :meth:`_messages` returns each
    agent's message as the bytes the one-message encoder writes.  On a little-endian host
    (:data:`COMPILED`) one compiled call writes the messages from those fixed bytes
    (``_head``) instead (``lpv_core._kernels.encode_states``, ``encode_controls``): the
    same bytes (tests/test_cdr.py).
    """

    def __init__(self, dtype: np.dtype, ids: Sequence[int], m: int) -> None:
        self.dtype, self.size = dtype, dtype.itemsize
        self._rec = np.zeros(len(ids), dtype=dtype)
        self._rec["enc"], self._rec["id"], self._rec["len"] = _LE_WORD, ids, m
        self._cuts = [(k * self.size, (k + 1) * self.size) for k in range(len(ids))]
        self._head = self._rec.view(np.uint8).reshape(len(ids), self.size).copy()
        self.compiled = COMPILED

    def _messages(self) -> list[bytes]:
        raw = self._rec.tobytes()
        return [raw[a:b] for a, b in self._cuts]


class StateBlockEncoder(_BlockEncoder):
    """The AgentStates of agents ``ids`` (n-vectors) of one step encoded at once, little endian.

    Each message is the bytes :class:`StateEncoder` writes.
    """

    def __init__(self, ids: Sequence[int], n: int) -> None:
        super().__init__(_state_record(n), ids, n)
        self.n = n

    def encode(self, step: int, sec: int, nsec: int, X: np.ndarray) -> list[bytes]:
        """Return the messages of step ``step`` stamped (sec, nsec): x of ids[k] = ``X[k]``."""
        if self.compiled:
            return encode_states(self._head, step, sec, nsec,
                                 np.ascontiguousarray(X, dtype=float))
        rec = self._rec
        rec["sec"], rec["nsec"], rec["step"], rec["x"] = sec, nsec, step, X
        return self._messages()


class ControlBlockEncoder(_BlockEncoder):
    """The ControlInputs of followers ``ids`` (p-vectors) encoded at once, little endian.

    Each message is the bytes :class:`ControlEncoder` writes.
    """

    def __init__(self, ids: Sequence[int], p: int) -> None:
        super().__init__(_control_record(p), ids, p)
        self.p = p
        self._U = np.empty((len(ids), p))  # serve's controls (scratch)

    def serve(self, batch, rho: float, X: np.ndarray, step: int, sec: int, nsec: int,
              state_sec: np.ndarray, state_nsec: np.ndarray) -> list[bytes]:
        """The messages of a hub's plain step: ``batch``'s controls, each with its state's stamp.

        ``batch`` is the followers' :class:`lpv_core.model.ConsensusBatch` (ids in this
        encoder's order), ``X`` the step's states and ``state_sec``, ``state_nsec`` their
        stamps by row (as ``StateBlockDecoder.decode_rows`` returns them).  The bytes of
        ``encode(step, sec, nsec, batch.controls(rho, X), state_sec[own], state_nsec[own])``
        with ``own`` each follower's row; on a little-endian host in one compiled call
        (``lpv_core._kernels.serve_controls``: tests/test_consensus_batch.py).
        """
        if self.compiled:
            return serve_controls(float(rho), *batch.operands, X, self._head, step, sec, nsec,
                                  state_sec, state_nsec, self._U)
        own = batch.operands[2]
        return self.encode(step, sec, nsec, batch.controls(rho, X), state_sec[own],
                           state_nsec[own])

    def encode(self, step: int, sec: int, nsec: int, U, state_sec, state_nsec) -> list[bytes]:
        """Return the messages of step ``step`` made at (sec, nsec): u_i = ``U[k]``.

        ``state_sec``, ``state_nsec``: each follower's own state stamp, in the order of
        ids (arrays or sequences).
        """
        if self.compiled:
            return encode_controls(self._head, step, sec, nsec,
                                   np.ascontiguousarray(U, dtype=float),
                                   np.ascontiguousarray(state_sec, dtype=np.int32),
                                   np.ascontiguousarray(state_nsec, dtype=np.uint32))
        rec = self._rec
        rec["sec"], rec["nsec"], rec["step"] = sec, nsec, step
        rec["u"], rec["ssec"], rec["snsec"] = U, state_sec, state_nsec
        return self._messages()
