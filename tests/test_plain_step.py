# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The agents' plain step against the general path, without ROS.

A wake that took one message per input, all of one new step and all sound, is stored in
one go (``agent_node.plain_step``); everything else must be refused untouched, so that
the general path (``StepBuffer.put_state`` / ``put_rho`` / ``due``) sees and reports it.
Both paths are driven with the same messages and their buffers compared.
"""

from __future__ import annotations

import random
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("agent_node", "lpv_ros"):
    if str(ROOT / pkg) not in sys.path:
        sys.path.insert(0, str(ROOT / pkg))

from agent_node.plain_step import PlainStep  # noqa: E402
from agent_node.step_buffer import StepBuffer  # noqa: E402
from lpv_ros.cdr import RhoEncoder, StateEncoder  # noqa: E402

RHO = "rho"
GAMMA = (-1.0, 1.0)
N_STATE = 2


class Listener:
    """Records every report of a buffer."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def __getattr__(self, kind):
        return lambda *args: self.calls.append((kind, *[getattr(a, "agent_id", a)
                                                        for a in args]))


def network(followers: int, seed: int) -> list[tuple[int, list[int], bool]]:
    """Followers 1..F of a random communication graph: (i, S^c_i, pinned)."""
    rng = random.Random(seed)
    out = []
    for i in range(1, followers + 1):
        others = [j for j in range(1, followers + 2) if j != i]
        out.append((i, sorted(rng.sample(others, rng.randint(0, 3))), rng.random() < 0.3))
    return out


def buffer_of(graph) -> tuple[StepBuffer, Listener]:
    listener = Listener()
    buf = StepBuffer(listener, rho_key=RHO)
    for i, nb, pinned in graph:
        buf.add_reader(i, nb, pinned, GAMMA)
    return buf, listener


def take_order(buf: StepBuffer) -> list:
    """The wait loop's order: the states by descending id, then rho."""
    return sorted((k for k in buf.keys if k != RHO), reverse=True) + [RHO]


def messages(order, step: int, rng: random.Random, rho: float | None = None) -> list:
    """One message per input key of ``step``, as the plant encodes them."""
    out = []
    for key in order:
        if key == RHO:
            out.append((key, RhoEncoder().encode(step, step, 7, rng.uniform(-0.9, 0.9)
                                                 if rho is None else rho, 0.0)))
        else:
            x = [rng.uniform(-5, 5) for _ in range(N_STATE)]
            out.append((key, StateEncoder(key, N_STATE).encode(step, step, 1000 + key, x)))
    return out


def general(buf: StepBuffer, batch) -> list:
    """The general path: every message decoded and stored, then what is due."""
    from lpv_ros.cdr import StateDecoder, decode_rho

    dec = StateDecoder(N_STATE)
    for key, data in batch:
        if key == RHO:
            step, rho, *_ = decode_rho(data)
            buf.put_rho(step, rho)
        else:
            step, ident, sec, nsec, x = dec.decode(data)
            buf.put_state(key, step, ident, sec, nsec, x)
    return buf.due()


def state_of(buf: StepBuffer) -> tuple:
    """What the next step's handling depends on."""
    return (buf.floor, buf._top, buf._newest, list(buf._seen), sorted(buf._stale),
            [(r.last_step, r.skipped) for r in buf.readers],
            [buf.newest(k) for k in buf.keys])


@pytest.mark.parametrize("vector", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_plain_steps_store_and_answer_what_the_general_path_does(vector, seed):
    graph = network(12, seed)
    plain_buf, plain_calls = buffer_of(graph)
    ref_buf, ref_calls = buffer_of(graph)
    plain = PlainStep(plain_buf, take_order(plain_buf), N_STATE, vector=vector)
    rng = random.Random(seed)
    for step in [0, 1, 2, 5, 6, 7]:  # a gap too: steps 3 and 4 never came
        batch = messages(plain.order, step, rng)
        got = plain.store(batch)
        assert got is not None and got.step == step
        due = general(ref_buf, batch)
        assert [(r.agent_id, s, bad) for r, s, _v, _st, bad in due] == \
            [(i, step, None) for i, _nb, _p in graph]
        xs, stamps = got.values()
        for r, _s, values, stamp, _bad in due:
            assert got.rho == values[0]
            assert xs == values[1:]  # tuples, by column
            assert stamps[r.own - 1] == stamp
        if vector:
            np.testing.assert_array_equal(got.X, np.array(values[1:]))
            assert list(zip(got.sec.tolist(), got.nsec.tolist())) == stamps
        assert state_of(plain_buf) == state_of(ref_buf)
    assert plain_calls.calls == ref_calls.calls == []


def _snapshot(buf: StepBuffer) -> tuple:
    return (state_of(buf), list(buf._step), list(buf._got), list(buf._bad))


def _broken(order, rng):
    """Batches of step 3 that are not plain, each with what is wrong."""
    good = messages(order, 3, rng, rho=0.5)
    states = [i for i, (k, _d) in enumerate(good) if k != RHO]
    s0 = states[0]
    key0 = good[s0][0]

    def with_state(ident=None, step=3, x=(0.1, 0.2)):
        b = list(good)
        b[s0] = (key0, StateEncoder(key0 if ident is None else ident, N_STATE)
                 .encode(step, 0, 0, list(x)))
        return b

    big_endian = bytearray(good[s0][1])
    big_endian[:2] = b"\x00\x00"
    return {
        "an input missing": good[:-2] + good[-1:],
        "a second message of one input (a backlog)": good[:1] + good,
        "another take order": good[::-1],
        "a state of another step": with_state(step=4),
        "a state with another id": with_state(ident=key0 + 100),
        "a state that is not finite": with_state(x=(float("nan"), 0.0)),
        "an infinite state": with_state(x=(0.0, float("inf"))),
        "rho outside Gamma": messages(order, 3, rng, rho=1.5),
        "rho NaN": messages(order, 3, rng, rho=float("nan")),
        "a big-endian state": good[:s0] + [(key0, bytes(big_endian))] + good[s0 + 1:],
        "a state of the wrong size": good[:s0] + [(key0, good[s0][1][:-8])] + good[s0 + 1:],
        "a truncated rho": good[:-1] + [(RHO, good[-1][1][:-1])],
    }


@pytest.mark.parametrize("vector", [False, True])
def test_a_batch_that_is_not_plain_is_refused_and_nothing_is_stored(vector):
    graph = network(8, 11)
    rng = random.Random(5)
    for why, batch in _broken(take_order(buffer_of(graph)[0]), rng).items():
        buf, calls = buffer_of(graph)
        plain = PlainStep(buf, take_order(buf), N_STATE, vector=vector)
        assert plain.store(messages(plain.order, 2, rng)) is not None
        before = _snapshot(buf)
        assert plain.store(batch) is None, why
        assert _snapshot(buf) == before, why
        assert calls.calls == [], why


def test_a_step_not_newer_than_the_stored_ones_is_not_plain():
    graph = network(6, 3)
    buf, _calls = buffer_of(graph)
    plain = PlainStep(buf, take_order(buf), N_STATE)
    rng = random.Random(1)
    batch = messages(plain.order, 4, rng)
    assert plain.store(batch) is not None
    assert plain.store(batch) is None  # the lockstep plant sent step 4 again
    assert plain.store(messages(plain.order, 3, rng)) is None  # an old step
    assert plain.store(messages(plain.order, 0, rng)) is None  # a new run
    buf.put_state(plain.order[0], 6, plain.order[0], 0, 0, (0.0, 0.0))  # part of step 6
    assert plain.store(messages(plain.order, 6, rng)) is None
    assert plain.store(messages(plain.order, 7, rng)) is not None


@pytest.mark.parametrize("vector", [False, True])
def test_a_plain_step_sent_again_is_a_repeat_and_a_changed_value_a_conflict(vector):
    graph = network(6, 8)
    buf, calls = buffer_of(graph)
    plain = PlainStep(buf, take_order(buf), N_STATE, vector=vector)
    batch = messages(plain.order, 9, random.Random(2))
    assert plain.store(batch) is not None
    assert general(buf, batch) == []  # the same step again: answered already
    assert [c[0] for c in calls.calls] == ["repeated"] * len(graph)  # no conflict
    calls.calls.clear()
    key = plain.order[0]
    buf.put_state(key, 9, key, 0, 0, (123.0, 0.0))
    assert calls.calls == [("conflict", key, 9)]


def test_a_reader_added_after_a_plain_step_is_answered_from_its_values():
    graph = [(1, [2], True), (2, [1], False)]
    buf, _calls = buffer_of(graph)
    ref, _ref_calls = buffer_of(graph)
    plain = PlainStep(buf, take_order(buf), N_STATE, vector=True)
    batch = messages(plain.order, 5, random.Random(9))
    assert plain.store(batch) is not None  # its state tuples are deferred
    general(ref, batch)
    again = buf.add_reader(1, [2], True, GAMMA)  # a new reader of columns all held
    ref.add_reader(1, [2], True, GAMMA)
    [(r, step, values, stamp, bad)] = buf.due()
    [(_r, _step, ref_values, ref_stamp, _bad)] = ref.due()
    assert (r, step, bad) == (again, 5, None)
    assert values == ref_values and stamp == ref_stamp
    # a reader with a column of its own, after a deferred step: the slot keeps its width
    batch = messages(plain.order, 6, random.Random(3))
    assert plain.store(batch) is not None
    buf.add_reader(3, [2], False, GAMMA)  # x_3: a new column
    buf.put_state(2, 6, 2, 0, 0, (99.0, 0.0))  # a conflict makes the deferred values now
    for slot_row in (buf._val[6], buf._stamp[6]):
        assert len(slot_row) == len(buf.keys)
    buf.put_state(3, 6 + 64, 3, 0, 0, (0.3, 0.0))  # the slot reused, the new column written
    assert buf._val[6][buf.column[3]] == (0.3, 0.0)


def test_a_stale_episode_takes_the_general_path_until_it_is_reported_over():
    graph = [(1, [2], True), (2, [1], False)]
    buf, calls = buffer_of(graph)
    plain = PlainStep(buf, take_order(buf), N_STATE)
    rng = random.Random(4)
    for step in range(14):  # x_2 falls silent after step 0: stale after 10 steps
        batch = messages(plain.order, step, rng)
        if step:
            batch = [(k, d) for k, d in batch if k != 2]
        if plain.store(batch) is None:
            general(buf, batch)
    assert ("stale_input", 2, 11, 0, 11) in calls.calls
    batch = messages(plain.order, 14, rng)
    assert plain.store(batch) is None  # the state is back: the general path says so
    general(buf, batch)
    assert calls.calls[-1] == ("fresh_again", 2, 14)
    assert plain.store(messages(plain.order, 15, rng)) is not None


def test_the_take_order_must_name_every_input():
    buf, _calls = buffer_of(network(4, 1))
    with pytest.raises(ValueError, match="every input"):
        PlainStep(buf, take_order(buf)[:-1], N_STATE)


def test_the_compiled_decode_writes_and_refuses_what_the_numpy_decode_does():
    """decode_states (lpv_core._kernels) against the record-array decode it replaced: the
    same X and stamps, bit for bit, for plain steps; None for each broken batch."""
    graph = network(9, 4)
    rng = random.Random(8)
    forms = {}
    for compiled in (True, False):
        buf, _ = buffer_of(graph)
        plain = PlainStep(buf, take_order(buf), N_STATE, vector=True)
        assert plain.compiled  # this host: little endian
        plain.compiled = compiled
        forms[compiled] = plain
    for step in range(1, 6):
        batch = messages(forms[True].order, step, rng)
        got = [forms[c].store(batch) for c in (True, False)]
        assert all(g is not None for g in got)
        for field in ("X", "sec", "nsec"):
            a, b = (getattr(g, field) for g in got)
            assert a.dtype == b.dtype and np.array_equal(a, b), field
        assert got[0].values() == got[1].values()
    rho_only = {"rho outside Gamma", "rho NaN", "a truncated rho"}  # the states are sound
    checked = 0
    for why, batch in _broken(forms[True].order, random.Random(2)).items():
        if [k for k, _ in batch] != forms[True].order:
            continue  # refused before decoding (a missing, repeated or reordered input)
        datas = [d for k, d in batch if k != RHO]
        got = {c: f._vector(3, 0.5, datas) if c else f._vector_numpy(3, 0.5, datas)
               for c, f in forms.items()}
        assert (got[True] is None) == (got[False] is None) == (why not in rho_only), why
        checked += 1
    assert checked >= 7
