# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The agent's step buffer without ROS: completeness, the newest step, conflicts, staleness.

``agent_node.step_buffer`` is plain Python; these tests import it from the source tree
with no rclpy (one test checks that importing it and the schedule check pulls in no ROS).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "agent_node") not in sys.path:
    sys.path.insert(0, str(ROOT / "agent_node"))

from agent_node.step_buffer import StepBuffer  # noqa: E402

RHO = "rho"
GAMMA = (-1.0, 1.0)


class Recorder:
    """A listener that records every call as a tuple."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def conflict(self, key, step):
        self.calls.append(("conflict", key, step))

    def stale_step(self, key, step):
        self.calls.append(("stale_step", key, step))

    def new_run(self, last_step):
        self.calls.append(("new_run", last_step))

    def repeated(self, reader, step):
        self.calls.append(("repeated", reader.agent_id, step))

    def stale_input(self, key, lag, seen, step):
        self.calls.append(("stale_input", key, lag, seen, step))

    def fresh_again(self, key, step):
        self.calls.append(("fresh_again", key, step))

    def kinds(self) -> list[str]:
        return [c[0] for c in self.calls]


def chain_buffer(ring: int = 64) -> tuple[StepBuffer, Recorder, object]:
    """Follower 8 of the paper example: x_8, neighbour x_7, pinned (x_0), rho."""
    rec = Recorder()
    buf = StepBuffer(rec, rho_key=RHO, ring=ring)
    reader = buf.add_reader(8, [7], True, GAMMA)
    return buf, rec, reader


def put_step(buf: StepBuffer, k: int, rho: float = 0.5, skip=(), x=None) -> None:
    """Store step k as an agent takes it: x_8, x_7, x_0, then rho (except ``skip``)."""
    for j in (8, 7, 0):
        if j not in skip:
            buf.put_state(j, k, j, k, 100 + j, (x or {}).get(j, (0.1 * j, 0.01 * k)))
    if RHO not in skip:
        buf.put_rho(k, rho)


def test_a_step_is_due_once_when_complete_in_any_order():
    buf, rec, reader = chain_buffer()
    buf.put_state(8, 0, 8, 3, 4, (0.8, 0.0))
    assert buf.due() == []
    buf.put_state(0, 0, 0, 0, 0, (0.0, 0.0))
    buf.put_rho(0, 0.25)
    assert buf.due() == [] and buf.expects(0)  # x_7 of step 0 may still come
    buf.put_state(7, 0, 7, 0, 0, (0.7, 0.0))
    [(r, step, values, stamp, bad)] = buf.due()
    assert (r, step, stamp, bad) == (reader, 0, (3, 4), None)
    assert values[0] == 0.25 and values[r.own] == (0.8, 0.0)
    assert [values[c] for c in r.neighbors] == [(0.7, 0.0)] and values[r.leader] == (0.0, 0.0)
    assert buf.due() == [] and reader.last_step == 0 and not buf.expects(0)
    assert rec.calls == []


def test_the_newest_complete_step_is_answered_and_older_ones_skipped():
    buf, _rec, reader = chain_buffer()
    for k in range(3):
        put_step(buf, k)
    assert [(r.agent_id, step) for r, step, *_ in buf.due()] == [(8, 2)]
    assert reader.skipped == 2
    put_step(buf, 1)  # the same values again: nothing new, nothing due
    assert buf.due() == []


def test_a_step_older_than_the_last_answer_is_never_answered():
    buf, _rec, reader = chain_buffer()
    put_step(buf, 4, skip=(7,))
    put_step(buf, 5)
    assert [step for _r, step, *_ in buf.due()] == [5]
    buf.put_state(7, 4, 7, 0, 0, (0.7, 0.0))  # step 4 complete now, but 5 was answered
    assert buf.due() == [] and reader.last_step == 5 and reader.skipped == 0


def test_an_incomplete_newer_step_does_not_hold_back_a_complete_older_one():
    buf, _rec, _reader = chain_buffer()
    put_step(buf, 3)
    put_step(buf, 4, skip=(8,))
    assert [step for _r, step, *_ in buf.due()] == [3]
    buf.put_state(8, 4, 8, 0, 0, (0.8, 0.0))
    assert [step for _r, step, *_ in buf.due()] == [4]


def test_a_second_different_value_is_a_conflict_and_the_own_state_again_a_repeat():
    buf, rec, _reader = chain_buffer()
    put_step(buf, 0)
    assert len(buf.due()) == 1
    buf.put_rho(0, 0.5)
    buf.put_state(7, 0, 7, 0, 107, (0.1 * 7, 0.0))  # not its own state: no answer again
    assert rec.calls == []
    put_step(buf, 0)  # the lockstep plant sent step 0 again to follower 8: x_8 too
    buf.put_state(7, 0, 7, 0, 0, (9.0, 9.0))
    buf.put_rho(0, 0.9)
    assert rec.calls == [("repeated", 8, 0), ("conflict", 7, 0), ("conflict", RHO, 0)]
    assert buf.due() == []


def test_nan_rho_twice_is_no_conflict():
    buf, rec, _reader = chain_buffer()
    buf.put_rho(0, math.nan)
    buf.put_rho(0, math.nan)
    assert rec.calls == []


@pytest.mark.parametrize(("bad", "why"), [
    ({"x": {7: (math.nan, 0.0)}}, "state of agent 7 is not finite: [nan, 0.0]"),
    ({"rho": 1.5}, "rho = 1.5 is outside the schedule's range [-1, 1]"),
    ({"rho": math.nan}, "rho = nan is outside the schedule's range [-1, 1]"),
])
def test_a_bad_input_makes_the_step_due_without_a_control(bad, why):
    buf, _rec, reader = chain_buffer()
    put_step(buf, 0, **bad)
    [(_r, step, _values, _stamp, reason)] = buf.due()
    assert (step, reason, reader.last_step) == (0, why, 0)


def test_a_state_with_another_id_is_bad():
    buf, _rec, _reader = chain_buffer()
    put_step(buf, 0, skip=(7,))
    buf.put_state(7, 0, 6, 0, 0, (0.7, 0.0))
    assert buf.due()[0][4] == "agent_7/state carries id 6"


def test_an_input_older_than_every_answer_and_the_ring_is_stale():
    buf, rec, _reader = chain_buffer(ring=8)
    for k in range(12):
        put_step(buf, k)
        buf.due()
    buf.put_state(7, 1, 7, 0, 0, (0.7, 0.0))  # slot 1 holds step 9: too old to hold
    buf.put_rho(2, 0.5)  # slot 2 holds step 10
    buf.put_rho(5, 0.5)  # slot 5 still holds step 5: a repeat of an old step, ignored
    assert rec.calls == [("stale_step", 7, 1), ("stale_step", RHO, 2)]


def test_rho_of_step_zero_after_a_later_step_starts_a_new_run():
    """rho, the step clock (one writer, taken in order), tells a new run; its states follow."""
    buf, rec, reader = chain_buffer()
    for k in range(5):
        put_step(buf, k)
    buf.due()
    buf.put_rho(0, 0.5)  # the hub takes a new run's rho first (AgentInputs.inputs)
    put_step(buf, 0, skip=(RHO,))
    assert rec.calls == [("new_run", 4)]
    assert [step for _r, step, *_ in buf.due()] == [0] and reader.last_step == 0


def test_a_late_copy_of_step_zero_on_a_state_topic_is_not_a_new_run():
    """The lockstep plant sends step 0 again until every follower answers it: a copy on
    one state topic may come after step 1 on the others.  It is the step 0 held (the same
    value: nothing happens) or, once its slot holds a later step, too old to hold."""
    buf, rec, reader = chain_buffer(ring=4)
    put_step(buf, 0)
    put_step(buf, 1)
    assert [step for _r, step, *_ in buf.due()] == [1]
    buf.put_state(7, 0, 7, 0, 107, (0.1 * 7, 0.0))  # the same x_7 of step 0, late
    assert rec.calls == [] and buf.due() == [] and reader.last_step == 1
    for k in range(2, 5):
        put_step(buf, k)
    buf.due()
    buf.put_state(7, 0, 7, 0, 107, (0.1 * 7, 0.0))  # slot 0 holds step 4 now
    assert rec.calls == [("stale_step", 7, 0)] and reader.last_step == 4


def test_a_lagging_state_is_reported_once_and_its_return_too():
    buf, rec, reader = chain_buffer()
    for k in range(3):
        put_step(buf, k)
        buf.due()
    for k in range(3, 20):
        put_step(buf, k, skip=(7,))  # neighbour 7 is silent: no step completes
        assert not buf.expects(k) or k == 3  # only x_7 of step 3 was still flowing
    assert buf.due() == [] and reader.last_step == 2
    assert rec.calls == [("stale_input", 7, 11, 2, 13)]
    put_step(buf, 20)
    assert rec.calls[-1] == ("fresh_again", 7, 20)
    assert [step for _r, step, *_ in buf.due()] == [20]


def test_followers_sharing_a_buffer_are_answered_by_their_own_inputs():
    rec = Recorder()
    buf = StepBuffer(rec, rho_key=RHO)
    first = buf.add_reader(1, [], True, GAMMA)  # x_0, x_1
    second = buf.add_reader(2, [1], False, GAMMA)  # x_1, x_2
    assert buf.state_keys(first) == [0, 1] and buf.state_keys(second) == [1, 2]
    assert buf.readers_of(1) == [first, second] and buf.readers_of(RHO) == [first, second]
    buf.put_rho(0, 0.5)
    buf.put_state(0, 0, 0, 0, 0, (0.0, 0.0))
    buf.put_state(1, 0, 1, 0, 0, (0.1, 0.0))
    assert [(r.agent_id, step) for r, step, *_ in buf.due()] == [(1, 0)]
    assert buf.floor == -1 and buf.expects(0)  # x_2 of step 0 may still come
    buf.put_state(2, 0, 2, 0, 0, (0.2, 0.0))
    assert [(r.agent_id, step) for r, step, *_ in buf.due()] == [(2, 0)]
    assert buf.floor == 0 and not buf.expects(0)
    buf.put_state(1, 0, 1, 0, 0, (5.0, 0.0))
    assert rec.calls == [("conflict", 1, 0)]


def test_a_reader_whose_input_never_came_is_not_waited_for():
    rec = Recorder()
    buf = StepBuffer(rec, rho_key=RHO)
    buf.add_reader(1, [], True, GAMMA)
    for k in range(3):
        buf.put_rho(k, 0.5)
        buf.put_state(0, k, 0, 0, 0, (0.0, 0.0))
        buf.put_state(1, k, 1, 0, 0, (0.1, 0.0))
        buf.due()
    late = buf.add_reader(2, [1], False, GAMMA)  # joins: its x_2 is silent so far
    buf.put_rho(3, 0.5)
    buf.put_state(0, 3, 0, 0, 0, (0.0, 0.0))
    buf.put_state(1, 3, 1, 0, 0, (0.1, 0.0))
    assert [(r.agent_id, step) for r, step, *_ in buf.due()] == [(1, 3)]
    assert late.last_step == -1 and not buf.expects(3)


def test_step_buffer_and_schedule_check_import_no_ros():
    """Both plain modules import with rclpy, lpv_ros and lpv_msgs hidden."""
    code = textwrap.dedent("""
        import importlib.abc, sys

        class Hide(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in {"rclpy", "lpv_ros", "lpv_msgs"}:
                    raise ModuleNotFoundError(name)
                return None

        sys.meta_path.insert(0, Hide())
        import agent_node.schedule, agent_node.step_buffer
        print("ok")
    """)
    path = os.pathsep.join([str(ROOT / "agent_node"), str(ROOT / "lpv_core")])
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env={"PYTHONPATH": path}, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
