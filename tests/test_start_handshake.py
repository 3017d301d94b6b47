# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A realtime run's clock starts when step 0 is answered (the start handshake), no ROS.

:class:`plant_sim.stepping.StepLoop` publishes step 0 and looks for its controls; the
deadlines count from the moment its last control is in (step 0 closes then), or from
the end of :data:`plant_sim.stepping.START_GRACE_SECONDS` with the missing ones late.
Driven here with the real :class:`plant_sim.plant_loop.PlantLoop` and stand-ins for
the node and its endpoints.
"""

from __future__ import annotations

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
from lpv_ros.cdr_block import ControlBlockDecoder  # noqa: E402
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
        self.cdec, self.cblock = ControlDecoder(loop.p), ControlBlockDecoder(loop.p)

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


def test_the_clock_starts_when_step_0_is_answered():
    run, loop, io, node = _run()
    run.start(None)
    assert io.sent == [0] and run.deadline() <= time.monotonic() + 0.01  # it looks soon
    run.tick()  # nothing came yet: step 0 stays open
    assert loop.k == 0 and io.sent == [0] and run.handshake.seconds is None
    time.sleep(4 * H)  # longer than a period: counted from step 0's publication, late
    _answer(io, loop, 0)
    before = time.monotonic()
    while loop.k == 0:
        run.tick()
    after = time.monotonic()
    assert io.sent == [0, 1]
    assert run.handshake.seconds >= 4 * H
    assert not loop.record.missed[0].any()  # in time: the step closed at its last control
    assert np.isfinite(loop.record.latency_ms[0]).all()  # latencies from the publication
    assert before + H <= run.deadline() <= after + H  # step 1 closes one period later
    assert any("start handshake" in line for line in node.log.lines)


def test_without_an_answer_the_clock_starts_at_the_grace_and_step_0_is_late(monkeypatch):
    monkeypatch.setattr(stepping, "START_GRACE_SECONDS", 0.02)
    run, loop, io, _node = _run()
    run.start(None)
    _answer(io, loop, 0)
    io.inputs.queue = io.inputs.queue[:-1]  # the last follower never answers
    t_end = time.monotonic() + 5.0
    while loop.k == 0 and time.monotonic() < t_end:
        run.tick()
        time.sleep(0.001)
    assert loop.k == 1 and run.handshake.seconds >= 0.02
    missed = loop.record.missed[0]
    assert missed[-1] and not missed[:-1].any()  # only the one that never came is late
