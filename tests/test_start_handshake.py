# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A realtime run's clock starts once its first steps are answered (the start handshake).

:class:`plant_sim.stepping.StepLoop` publishes step 0 and looks for its controls; each of
the first :data:`plant_sim.stepping.START_STEPS` steps closes when its last control is
in and the next goes out then; the deadlines count from the last of them, or from the
end of :data:`plant_sim.stepping.START_GRACE_SECONDS` with the missing controls late.
No ROS.
Driven here with the real :class:`plant_sim.plant_loop.PlantLoop` and stand-ins for
the node and its endpoints.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("plant_sim", "lpv_ros"):
    if str(ROOT / pkg) not in sys.path:
        sys.path.insert(0, str(ROOT / pkg))

from lpv_core.model import DeltaSchedule  # noqa: E402
from lpv_core.scenario import load_scenario  # noqa: E402
from lpv_ros.cdr import ControlDecoder, ControlEncoder  # noqa: E402
from plant_sim import stepping  # noqa: E402
from plant_sim.plant_loop import PlantLoop  # noqa: E402
from plant_sim.stepping import StepLoop  # noqa: E402

H = 0.005


class _Log:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, text: str, **_kw) -> None:
        self.lines.append(text)

    warning = error = info


class _Node:
    def __init__(self) -> None:
        self.log = _Log()

    def get_logger(self) -> _Log:
        return self.log


class _Inputs:
    """Drained control readers: what the test queued, taken at once."""

    def __init__(self) -> None:
        self.queue: list[tuple[int, bytes, int]] = []

    def take(self, received: bool = False) -> list:
        got, self.queue = self.queue, []
        return got


class _IO:
    def __init__(self, loop: PlantLoop) -> None:
        self.loop, self.sent = loop, []
        self.inputs = _Inputs()
        self.wake_one = [None] * (loop.N + 1)
        self.cdec = ControlDecoder(loop.p)

    def subscribe_controls(self, _callback) -> None:
        """The stand-in's readers are its queue."""

    def send_step(self, states=None) -> None:
        self.sent.append(self.loop.k)


def _run() -> tuple[StepLoop, PlantLoop, _IO, _Node]:
    sc = load_scenario("paper_example")
    loop = PlantLoop(sc, DeltaSchedule(sc), "realtime", H, 100)
    io, node = _IO(loop), _Node()
    ended: list = []
    run = StepLoop(node, loop, io, 5.0, lambda status, reason: ended.append(status),
                   lambda i, step: None)
    return run, loop, io, node


def _answer(io: _IO, loop: PlantLoop, step: int) -> None:
    now = time.time_ns()
    for i in range(1, loop.N + 1):
        io.inputs.queue.append((i, ControlEncoder(i, loop.p).encode(
            step, now // 10**9, now % 10**9, [0.0] * loop.p, 0, 0), now))


def _close(run: StepLoop, loop: PlantLoop, k: int) -> None:
    t_end = time.monotonic() + 5.0
    while loop.k == k and time.monotonic() < t_end:
        run.tick()


def test_the_first_steps_close_when_answered_then_the_clock_starts(monkeypatch):
    monkeypatch.setattr(stepping, "START_STEPS", 3)
    run, loop, io, node = _run()
    run.start(None)
    assert io.sent == [0] and run.deadline() <= time.monotonic() + 0.01  # it looks soon
    run.tick()  # nothing came yet: step 0 stays open
    assert loop.k == 0 and io.sent == [0] and run.handshake.seconds is None
    for k in range(3):
        time.sleep(4 * H)  # longer than a period: counted from the publication, late
        run.tick()
        assert loop.k == k and io.sent == list(range(k + 1))  # still open, unanswered
        _answer(io, loop, k)
        before = time.monotonic()
        _close(run, loop, k)
        after = time.monotonic()
        assert io.sent == list(range(k + 2))  # the next step went out when k closed
        assert not loop.record.missed[k].any()  # in time: closed at its last control
        assert np.isfinite(loop.record.latency_ms[k]).all()  # from the publication
    assert run.handshake.seconds >= 12 * H
    assert before + H <= run.deadline() <= after + H  # step 3 closes one period later
    time.sleep(2 * H)
    _close(run, loop, 3)  # unanswered: it closes at its deadline, late
    assert loop.record.missed[3].all()
    assert sum("start handshake" in line for line in node.log.lines) == 1


def test_without_an_answer_the_clock_starts_at_the_grace_and_step_1_is_late(monkeypatch):
    monkeypatch.setattr(stepping, "START_GRACE_SECONDS", 0.02)
    run, loop, io, _node = _run()
    run.start(None)
    _answer(io, loop, 0)
    _close(run, loop, 0)
    _answer(io, loop, 1)
    io.inputs.queue = io.inputs.queue[:-1]  # the last follower never answers step 1
    t_end = time.monotonic() + 5.0
    while loop.k == 1 and time.monotonic() < t_end:
        run.tick()
        time.sleep(0.001)
    assert loop.k == 2 and run.handshake.seconds >= 0.02
    assert run.handshake.poll_at == math.inf  # over: step 2 has a deadline of its own
    missed = loop.record.missed[1]
    assert missed[-1] and not missed[:-1].any()  # only the one that never came is late
    assert not loop.record.missed[0].any()
