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

The messages of one step at once (a hub's states and controls, the plant's states and
its wake's controls) have their own codecs, :mod:`lpv_ros.cdr_block`.
"""

from __future__ import annotations

import struct

__all__ = ["CdrError", "StateDecoder", "decode_rho", "ControlDecoder", "StateEncoder",
           "RhoEncoder", "ControlEncoder", "ClockEncoder", "state_size", "control_size",
           "RHO_SIZE"]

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
