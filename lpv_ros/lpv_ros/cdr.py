# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Codec of the fixed-layout per-step messages on their CDR bytes (no rclpy, no message objects).

AgentState, SchedulingParameter and ControlInput have a fixed layout once n and p are
known, so the nodes read and write their CDR bytes (what a ``raw=True`` subscription
delivers and ``Publisher.publish(bytes)`` sends) directly: a 4-byte encapsulation header
(``00 01`` little endian, ``00 00`` big endian, then two option bytes) and the fields,
aligned relative to the end of the header (XCDR1, what Fast DDS writes for ROS 2):

======================  ========================================================
AgentState              sec i4 @0, nanosec u4 @4, id u4 @8, len u4 @12,
                        x f8[len] @16, step u8 @16+8len
SchedulingParameter     sec i4 @0, nanosec u4 @4, rho f8 @8, rho_dot f8 @16,
                        step u8 @24
ControlInput            sec i4 @0, nanosec u4 @4, id u4 @8, len u4 @12,
                        u f8[len] @16, step u8 @16+8len,
                        state sec i4 @24+8len, state nanosec u4 @28+8len
rosgraph_msgs/Clock     sec i4 @0, nanosec u4 @4 (encoded only: the plant's /clock)
======================  ========================================================

Decoders validate the header, the total size and the array length and raise
:class:`CdrError` (a ValueError) otherwise.  ``tests/test_cdr.py`` checks them against
rclpy's own (de)serialization on random messages.

The block codecs (:class:`StateBlockDecoder`, :class:`StateBlockEncoder`,
:class:`ControlBlockEncoder`) read or write the messages of one step at once, one numpy
record array over their concatenated bytes: the agents' plain step
(:mod:`agent_node.plain_step`), where a hub takes twenty-one states and answers twenty
controls, and the plant's states of a step; one ``struct`` call and a dozen Python
objects per message otherwise.
"""

from __future__ import annotations

import struct
import sys
from collections.abc import Sequence

import numpy as np

from lpv_core._kernels import decode_controls

__all__ = ["CdrError", "StateDecoder", "decode_rho", "ControlDecoder", "StateEncoder",
           "RhoEncoder", "ControlEncoder", "ClockEncoder", "StateBlockDecoder",
           "StateBlockEncoder", "ControlBlockDecoder", "ControlBlockEncoder", "state_size",
           "control_size", "RHO_SIZE"]

#: The compiled decoders copy the little-endian wire values as they are: on this host's order.
_COMPILED = sys.byteorder == "little"
_LE = b"\x00\x01"
_BE = b"\x00\x00"
_HDR = 4
#: Size in bytes of a serialized SchedulingParameter.
RHO_SIZE = _HDR + 32


class CdrError(ValueError):
    """Bytes that are not the expected fixed-layout message."""


def state_size(n: int) -> int:
    """Bytes of a serialized AgentState with an n-vector."""
    return _HDR + 24 + 8 * n


def control_size(p: int) -> int:
    """Bytes of a serialized ControlInput with a p-vector."""
    return _HDR + 32 + 8 * p


def _order(data: bytes) -> str:
    head = bytes(data[:2])
    if head == _LE:
        return "<"
    if head == _BE:
        return ">"
    raise CdrError(f"not a CDR encapsulation header: {bytes(data[:4]).hex() or 'empty'}")


class _StructDecoder:
    """One fixed-layout message with an ``m``-vector, unpacked by a single ``struct`` call.

    ``body`` is the struct format after the header with ``{m}`` for the vector: its four
    leading fields are sec, nanosec, id and the vector length.  :meth:`_unpack` checks
    size, header and length, raising :class:`CdrError`, and returns every field.
    """

    def __init__(self, kind: str, sym: str, m: int, size: int, body: str) -> None:
        self.kind, self.sym, self.m, self.size = kind, sym, m, size
        self._le = struct.Struct("<" + body.format(m=m))
        self._be = struct.Struct(">" + body.format(m=m))

    def _unpack(self, data: bytes) -> tuple:
        if len(data) != self.size:
            raise CdrError(f"{self.kind} of {len(data)} bytes, expected {self.size} "
                           f"({self.sym} = {self.m})")
        head = data[:2]
        if head == _LE:
            v = self._le.unpack_from(data, _HDR)
        elif head == _BE:
            v = self._be.unpack_from(data, _HDR)
        else:
            _order(data)  # raises with the header in the message
        if v[3] != self.m:
            raise CdrError(f"{self.kind} with {v[3]} values, expected {self.sym} = {self.m}")
        return v


class StateDecoder(_StructDecoder):
    """AgentState with an n-vector in a single ``struct`` call, x as a tuple of floats.

    The agents' per-step decoder: no array per message (the agent stores the tuple into
    its preallocated buffer).
    """

    def __init__(self, n: int) -> None:
        super().__init__("AgentState", "n", n, state_size(n), "iIII{m}dQ")
        self.n = n

    def decode(self, data: bytes) -> tuple[int, int, int, int, tuple[float, ...]]:
        """``(step, id, sec, nanosec, x)`` with x a tuple of n floats.

        Raises
        ------
        CdrError
            Wrong header, size or vector length.
        """
        v = self._unpack(data)
        return v[-1], v[2], v[0], v[1], v[4:-1]


def decode_rho(data: bytes) -> tuple[int, float, float, int, int]:
    """Decode a SchedulingParameter: ``(step, rho, rho_dot, sec, nanosec)``.

    Raises
    ------
    CdrError
        Wrong header or size.
    """
    if len(data) != RHO_SIZE:
        raise CdrError(f"SchedulingParameter of {len(data)} bytes, expected {RHO_SIZE}")
    sec, nsec, rho, rho_dot, step = struct.unpack_from(_order(data) + "iIddQ", data, _HDR)
    return step, rho, rho_dot, sec, nsec


class ControlDecoder(_StructDecoder):
    """ControlInput with a p-vector in a single ``struct`` call, u as a tuple of floats.

    The plant's per-step decoder (one control per follower and step).
    """

    def __init__(self, p: int) -> None:
        super().__init__("ControlInput", "p", p, control_size(p), "iIII{m}dQiI")
        self.p = p

    def decode(self, data: bytes) -> tuple[int, int, tuple[float, ...], int, int]:
        """``(step, id, u, state_sec, state_nanosec)`` with u a tuple of p floats.

        Raises
        ------
        CdrError
            Wrong header, size or vector length.
        """
        v = self._unpack(data)
        return v[-3], v[2], v[4:-3], v[-2], v[-1]


class _Encoder:
    """A preallocated little-endian message buffer, filled in place and sent as bytes."""

    def __init__(self, size: int) -> None:
        self.buf = bytearray(size)
        self.buf[:4] = b"\x00\x01\x00\x00"


class StateEncoder(_Encoder):
    """AgentState of agent ``ident`` with an n-vector."""

    def __init__(self, ident: int, n: int) -> None:
        super().__init__(state_size(n))
        self.ident, self.n = ident, n
        self._body = struct.Struct(f"<iIII{n}dQ")  # the whole message in one call

    def encode(self, step: int, sec: int, nsec: int, x) -> bytes:
        """Return the serialized message for step ``step`` at stamp (sec, nsec) with state x.

        ``x`` is any sequence of n floats (a list, or an array row).
        """
        self._body.pack_into(self.buf, _HDR, sec, nsec, self.ident, self.n, *x, step)
        return bytes(self.buf)


class RhoEncoder(_Encoder):
    """SchedulingParameter."""

    def __init__(self) -> None:
        super().__init__(RHO_SIZE)

    def encode(self, step: int, sec: int, nsec: int, rho: float, rho_dot: float) -> bytes:
        """Return the serialized message of rho(t_k), d rho/dt (t_k) at step k."""
        struct.pack_into("<iIddQ", self.buf, _HDR, sec, nsec, rho, rho_dot, step)
        return bytes(self.buf)


class ClockEncoder(_Encoder):
    """rosgraph_msgs/Clock (the plant publishes the simulated time every step)."""

    def __init__(self) -> None:
        super().__init__(_HDR + 8)

    def encode(self, sec: int, nsec: int) -> bytes:
        """Return the serialized Clock of time (sec, nsec)."""
        struct.pack_into("<iI", self.buf, _HDR, sec, nsec)
        return bytes(self.buf)


class ControlEncoder(_Encoder):
    """ControlInput of follower ``ident`` with a p-vector."""

    def __init__(self, ident: int, p: int) -> None:
        super().__init__(control_size(p))
        self.ident, self.p = ident, p
        self._body = struct.Struct(f"<iIII{p}dQiI")  # the whole message in one call

    def encode(self, step: int, sec: int, nsec: int, u, state_sec: int,
               state_nsec: int) -> bytes:
        """Return the serialized u_i of step k, made at (sec, nsec) from that stamped state.

        ``u`` is any sequence of p floats (the agent's tuple, or an array).
        """
        if len(u) != self.p:
            raise ValueError(f"u has {len(u)} values, expected p = {self.p}")
        self._body.pack_into(self.buf, _HDR, sec, nsec, self.ident, self.p, *u, step,
                             state_sec, state_nsec)
        return bytes(self.buf)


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

    def fixed_bytes(self) -> np.ndarray:
        """Per expected message, the bytes its ids fix: the encapsulation's first two, id, len.

        Shape (messages, 10), uint8: offsets 0-1 and 12-19 of the one-message encoder's
        bytes (the compiled decoder's check, ``lpv_core._kernels.decode_states``).
        """
        return np.ascontiguousarray(self._tmpl[:, :10])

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

    def decode_plain(self, datas: list[bytes], ids: list[int]) -> tuple | None:
        """``(steps, U)`` of a plant's wake, or None unless each message is well formed.

        Message j must be a little-endian ControlInput with a p-vector and id ``ids[j]``
        (its topic's).  On a little-endian host one compiled call
        (``lpv_core._kernels.decode_controls``), else :meth:`decode` and the ids compared;
        the same arrays either way (tests/test_cdr.py).
        """
        m = len(datas)
        if len(ids) != m:
            return None
        if _COMPILED:
            steps, U = np.empty(m, dtype=np.uint64), np.empty((m, self.p))
            return (steps, U) if decode_controls(datas, ids, self.p, steps, U) else None
        rec = self.decode(datas)
        if rec is None or rec["id"].tolist() != ids:
            return None
        return rec["step"], rec["u"]


class _BlockEncoder:
    """The messages of agents ``ids`` of one step written into one preallocated record array.

    The header, ids and vector lengths are written once; :meth:`_messages` returns each
    agent's message as the bytes the one-message encoder writes.
    """

    def __init__(self, dtype: np.dtype, ids: Sequence[int], m: int) -> None:
        self.dtype, self.size = dtype, dtype.itemsize
        self._rec = np.zeros(len(ids), dtype=dtype)
        self._rec["enc"], self._rec["id"], self._rec["len"] = _LE_WORD, ids, m
        self._cuts = [(k * self.size, (k + 1) * self.size) for k in range(len(ids))]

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

    def encode(self, step: int, sec: int, nsec: int, U, state_sec, state_nsec) -> list[bytes]:
        """Return the messages of step ``step`` made at (sec, nsec): u_i = ``U[k]``.

        ``state_sec``, ``state_nsec``: each follower's own state stamp, in the order of
        ids (arrays or sequences).
        """
        rec = self._rec
        rec["sec"], rec["nsec"], rec["step"] = sec, nsec, step
        rec["u"], rec["ssec"], rec["snsec"] = U, state_sec, state_nsec
        return self._messages()
