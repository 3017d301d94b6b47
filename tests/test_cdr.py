"""The per-step codec (lpv_ros.cdr) against rclpy's own (de)serialization."""

import array
import random
import struct

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="ROS 2 (rclpy) is not installed in this venv")
pytest.importorskip("lpv_msgs.msg", reason="lpv_msgs is not built (tools/setup.sh)")

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from lpv_msgs.msg import AgentState, ControlInput, SchedulingParameter  # noqa: E402
from lpv_ros.cdr import (  # noqa: E402
    CdrError,
    ClockEncoder,
    ControlDecoder,
    ControlEncoder,
    RhoEncoder,
    StateDecoder,
    StateEncoder,
    decode_rho,
)
from lpv_ros.cdr_block import (  # noqa: E402
    ControlBlockDecoder,
    ControlBlockEncoder,
    StateBlockDecoder,
    StateBlockEncoder,
)

RNG = random.Random(20261215)


def _floats(k: int) -> list[float]:
    special = [0.0, -0.0, 1e-308, -1e308, float("inf"), 3.141592653589793]
    return [RNG.choice(special) if RNG.random() < 0.2 else RNG.uniform(-1e6, 1e6)
            for _ in range(k)]


def _stamp() -> tuple[int, int]:
    return RNG.randint(-2**31, 2**31 - 1), RNG.randint(0, 999_999_999)


@pytest.mark.parametrize("trial", range(40))
def test_state_decode_matches_rclpy(trial):
    n = RNG.randint(1, 9)
    m = AgentState(id=RNG.randint(0, 2**32 - 1), x=array.array("d", _floats(n)),
                   step=RNG.randint(0, 2**64 - 1))
    m.stamp.sec, m.stamp.nanosec = _stamp()
    data = serialize_message(m)
    step, ident, sec, nsec, x = StateDecoder(n).decode(data)
    assert (step, ident, sec, nsec) == (m.step, m.id, m.stamp.sec, m.stamp.nanosec)
    assert isinstance(x, tuple)
    np.testing.assert_array_equal(np.asarray(x), np.asarray(m.x))
    # and our encoder writes what rclpy reads back
    enc = StateEncoder(m.id, n).encode(m.step, m.stamp.sec, m.stamp.nanosec, np.asarray(m.x))
    assert enc == data
    back = deserialize_message(enc, AgentState)
    assert back.step == m.step and list(back.x) == list(m.x)


@pytest.mark.parametrize("trial", range(20))
def test_clock_encode_matches_rclpy(trial):
    from rosgraph_msgs.msg import Clock

    c = Clock()
    c.clock.sec, c.clock.nanosec = _stamp()
    assert ClockEncoder().encode(c.clock.sec, c.clock.nanosec) == serialize_message(c)


@pytest.mark.parametrize("trial", range(40))
def test_rho_and_control_decode_match_rclpy(trial):
    r = SchedulingParameter(rho=_floats(1)[0], rho_dot=_floats(1)[0],
                            step=RNG.randint(0, 2**64 - 1))
    r.stamp.sec, r.stamp.nanosec = _stamp()
    data = serialize_message(r)
    assert decode_rho(data) == (r.step, r.rho, r.rho_dot, r.stamp.sec, r.stamp.nanosec)
    assert RhoEncoder().encode(r.step, r.stamp.sec, r.stamp.nanosec, r.rho, r.rho_dot) == data
    p = RNG.randint(1, 5)
    c = ControlInput(id=RNG.randint(0, 2**32 - 1), u=array.array("d", _floats(p)),
                     step=RNG.randint(0, 2**64 - 1))
    c.stamp.sec, c.stamp.nanosec = _stamp()
    c.state_stamp.sec, c.state_stamp.nanosec = _stamp()
    data = serialize_message(c)
    step, ident, u, ssec, snsec = ControlDecoder(p).decode(data)
    assert (step, ident, ssec, snsec) == (c.step, c.id, c.state_stamp.sec,
                                          c.state_stamp.nanosec)
    assert isinstance(u, tuple)
    np.testing.assert_array_equal(np.asarray(u), np.asarray(c.u))
    enc = ControlEncoder(c.id, p).encode(c.step, c.stamp.sec, c.stamp.nanosec, np.asarray(c.u),
                                         c.state_stamp.sec, c.state_stamp.nanosec)
    assert enc == data


def test_wrong_sizes_and_headers_raise_cdr_error():
    data = serialize_message(AgentState(id=1, x=array.array("d", [1.0, 2.0]), step=3))
    bad = bytearray(data)
    bad[4 + 12] = 5  # a length field that lies about the array
    for wrong, n, what in ((data, 3, "expected"), (b"\x07\x07" + data[2:], 2, "encapsulation"),
                           (bytes(bad), 2, "values"), (b"", 2, "expected")):
        with pytest.raises(CdrError, match=what):
            StateDecoder(n).decode(wrong)
    ctrl = serialize_message(ControlInput(id=1, u=array.array("d", [1.0]), step=2))
    bad = bytearray(ctrl)
    bad[4 + 12] = 3
    for wrong, p, what in ((ctrl, 2, "expected"), (b"\x07\x07" + ctrl[2:], 1, "encapsulation"),
                           (bytes(bad), 1, "values"), (b"", 1, "expected"),
                           (data, 1, "values")):  # a state of the same size as u in R^1
        with pytest.raises(CdrError, match=what):
            ControlDecoder(p).decode(wrong)
    rho = serialize_message(SchedulingParameter(rho=0.5, rho_dot=-0.25, step=4))
    for wrong, what in ((rho[:-1], "expected"), (b"\x07\x07" + rho[2:], "encapsulation"),
                        (b"", "expected"), (data, "expected")):
        with pytest.raises(CdrError, match=what):
            decode_rho(wrong)


def test_big_endian_messages_decode_alike():
    x = (1.5, -2.25)
    state = b"\x00\x00\x00\x00" + struct.pack(">iIII2dQ", 7, 8, 3, 2, *x, 99)
    assert StateDecoder(2).decode(state) == (99, 3, 7, 8, x)
    ctrl = b"\x00\x00\x00\x00" + struct.pack(">iIII2dQiI", 7, 8, 3, 2, *x, 99, -5, 6)
    assert ControlDecoder(2).decode(ctrl) == (99, 3, x, -5, 6)
    rho = b"\x00\x00\x00\x00" + struct.pack(">iIddQ", 7, 8, 0.5, -0.25, 99)
    assert decode_rho(rho) == (99, 0.5, -0.25, 7, 8)
    # a big-endian state read as a control of the same size: refused by its length field
    with pytest.raises(CdrError, match="values"):
        ControlDecoder(1).decode(state)


def _random(msg_type, vector: str, m: int):
    """A message of ``msg_type`` with random id, step, stamps and an m-vector ``vector``."""
    msg = msg_type(id=RNG.randint(0, 2**32 - 1), step=RNG.randint(0, 2**64 - 1))
    setattr(msg, vector, array.array("d", _floats(m)))
    msg.stamp.sec, msg.stamp.nanosec = _stamp()
    if hasattr(msg, "state_stamp"):
        msg.state_stamp.sec, msg.state_stamp.nanosec = _stamp()
    return msg


@pytest.mark.parametrize("trial", range(10))
def test_state_block_decodes_what_rclpy_serialized(trial):
    n, m = RNG.randint(1, 6), RNG.randint(1, 25)
    msgs = [_random(AgentState, "x", n) for _ in range(m)]
    rec = StateBlockDecoder(n).decode([serialize_message(s) for s in msgs])
    assert rec is not None and rec.shape == (m,)
    for r, s in zip(rec, msgs):
        assert (int(r["step"]), int(r["id"]), int(r["sec"]), int(r["nsec"])) == \
            (s.step, s.id, s.stamp.sec, s.stamp.nanosec)
        np.testing.assert_array_equal(r["x"], np.asarray(s.x))


def test_state_block_refuses_what_it_cannot_read_at_once():
    data = serialize_message(AgentState(id=1, x=array.array("d", [1.0, 2.0]), step=3))
    block = StateBlockDecoder(2)
    assert block.decode([data, data]) is not None
    lying = bytearray(data)
    lying[4 + 12] = 5  # the length field
    for wrong in (data[:-1], data + b"\0", b"\x00\x00" + data[2:], bytes(lying)):
        assert block.decode([data, wrong]) is None
    assert StateBlockDecoder(3).decode([data]) is None


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("trial", range(10))
def test_control_block_encodes_what_the_encoder_and_rclpy_write(monkeypatch, trial, compiled):
    """Either form (lpv_core._kernels.encode_controls or the record array): the same bytes."""
    from lpv_ros import cdr_block

    monkeypatch.setattr(cdr_block, "COMPILED", compiled)
    p, m = RNG.randint(1, 4), RNG.randint(1, 25)
    ids = [RNG.randint(0, 2**32 - 1) for _ in range(m)]
    U = np.array([_floats(p) for _ in range(m)])
    ssec = np.array([_stamp()[0] for _ in range(m)], dtype=np.int64)
    snsec = np.array([_stamp()[1] for _ in range(m)], dtype=np.int64)
    step, (sec, nsec) = RNG.randint(0, 2**64 - 1), _stamp()
    block = ControlBlockEncoder(ids, p)
    assert block.compiled is compiled
    for _ in range(2):  # the record array is reused: a second step writes over the first
        out = block.encode(step, sec, nsec, U, ssec, snsec)
        assert len(out) == m
        for k, data in enumerate(out):
            assert isinstance(data, bytes)
            assert data == ControlEncoder(ids[k], p).encode(step, sec, nsec, U[k],
                                                              int(ssec[k]), int(snsec[k]))
            back = deserialize_message(data, ControlInput)
            assert (back.id, back.step, back.state_stamp.sec) == (ids[k], step, ssec[k])
        step, U = step // 2, -U


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("trial", range(10))
def test_state_block_encodes_what_the_encoder_writes_and_decodes_back(monkeypatch, trial,
                                                                        compiled):
    """Either form (lpv_core._kernels.encode_states or the record array): the same bytes."""
    from lpv_ros import cdr_block

    monkeypatch.setattr(cdr_block, "COMPILED", compiled)
    n, m = RNG.randint(1, 6), RNG.randint(1, 25)
    ids = list(range(m))
    X = np.array([_floats(n) for _ in range(m)])
    step, (sec, nsec) = RNG.randint(0, 2**64 - 1), _stamp()
    enc = StateBlockEncoder(ids, n)
    assert enc.compiled is compiled
    out = enc.encode(step, sec, nsec, X)
    assert out == [StateEncoder(i, n).encode(step, sec, nsec, X[i]) for i in ids]
    # the states of a plant are rows of a bigger array: a strided view is encoded alike
    wide = np.concatenate([X, -X], axis=1)[:, :n]
    assert enc.encode(step + 1, sec, nsec, wide) == [
        StateEncoder(i, n).encode(step + 1, sec, nsec, X[i]) for i in ids]
    rec = StateBlockDecoder(n).decode(out)
    np.testing.assert_array_equal(rec["x"], X)
    assert rec["id"].tolist() == ids and set(rec["step"].tolist()) == {step}
    back = deserialize_message(out[-1], AgentState)
    assert (back.id, back.step, list(back.x)) == (m - 1, step, X[-1].tolist())


@pytest.mark.parametrize("trial", range(10))
def test_control_block_decodes_what_rclpy_serialized(trial):
    p, m = RNG.randint(1, 4), RNG.randint(1, 25)
    msgs = [_random(ControlInput, "u", p) for _ in range(m)]
    datas = [serialize_message(c) for c in msgs]
    rec = ControlBlockDecoder(p).decode(datas)
    for r, data in zip(rec, datas):
        step, ident, u, ssec, snsec = ControlDecoder(p).decode(data)
        assert (int(r["step"]), int(r["id"]), int(r["ssec"]), int(r["snsec"])) == \
            (step, ident, ssec, snsec)
        np.testing.assert_array_equal(r["u"], np.asarray(u))
    state = serialize_message(AgentState(id=1, x=array.array("d", [1.0]), step=3))
    assert ControlBlockDecoder(p).decode(datas + [state]) is None  # not a control


def test_state_block_decode_step_checks_header_ids_lengths_and_step_at_once():
    ids, n, step = [20, 19, 7, 0], 2, 2**40 + 3
    block = StateBlockDecoder(n)
    block.expect(ids)
    X = np.array([_floats(n) for _ in ids])
    good = [StateEncoder(i, n).encode(step, 5, 6, x) for i, x in zip(ids, X)]
    rec = block.decode_step(good, step)
    np.testing.assert_array_equal(rec["x"], X)
    assert block.decode_step(good, step + 1) is None  # another step
    assert block.decode_step(good[:-1], step) is None  # one missing
    swapped = [good[1], good[0], *good[2:]]
    assert block.decode_step(swapped, step) is None  # ids out of the expected order
    lying, big = bytearray(good[2]), bytearray(good[2])
    lying[4 + 12] = 3  # the length field
    big[:2] = b"\x00\x00"  # big endian
    for wrong in (bytes(lying), bytes(big), good[2][:-1]):
        assert block.decode_step([*good[:2], wrong, good[3]], step) is None
    assert block.decode_step(good, step) is not None  # the template is not spent
