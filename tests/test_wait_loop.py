"""lpv_ros.spin.WaitLoop services its executor at the start of a turn, in slices.

The node's periodic callbacks (graph checks, /diagnostics, match reports) run right
after the work of a step, for at most ``SLICE_SECONDS`` a turn (one at least), the rest
at the next turns; once none is ready the sources are polled and the next service is
due ``cold_seconds`` later.  A stand-in executor, no ROS graph.
"""

from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")

from rclpy.executors import TimeoutException  # noqa: E402

from lpv_ros import spin  # noqa: E402


class _Handler:
    def __init__(self, log: list, name: str, seconds: float) -> None:
        self.log, self.name, self.seconds = log, name, seconds

    def __call__(self) -> None:
        self.log.append(self.name)
        time.sleep(self.seconds)

    def exception(self):
        return None


class _Executor:
    """Ready callbacks from a list; none: rclpy's TimeoutException."""

    def __init__(self) -> None:
        self.ready: list[_Handler] = []

    def wait_for_ready_callbacks(self, timeout_sec: float):
        if not self.ready:
            raise TimeoutException()
        return self.ready.pop(0), None, None


class _Source:
    """A wake source with no subscription (as the realtime plant between ticks)."""

    def __init__(self) -> None:
        self.polls = 0

    def wake_subscriptions(self) -> list:
        return []

    def wake_timeout(self) -> float:
        return float("inf")

    def on_wake(self, ready) -> None:
        self.polls += 1


def test_due_callbacks_run_a_slice_a_turn_then_the_sources_are_polled():
    ran: list[str] = []
    executor, source = _Executor(), _Source()
    loop = spin.WaitLoop(executor, lambda: [source], cold_seconds=60.0)
    heavy = 2 * spin.SLICE_SECONDS  # each alone is over a slice
    executor.ready = [_Handler(ran, name, heavy) for name in ("graph", "diagnostics")]
    executor.ready.append(_Handler(ran, "match", 0.0))
    loop.turn(until=time.monotonic())
    assert ran == ["graph"] and source.polls == 0  # one slice, the rest still due
    loop.turn(until=time.monotonic())
    assert ran == ["graph", "diagnostics"]
    loop.turn(until=time.monotonic())
    assert ran == ["graph", "diagnostics", "match"]  # none left: the sources polled
    assert source.polls == 1
    executor.ready = [_Handler(ran, "later", 0.0)]
    loop.turn(until=time.monotonic())
    assert ran[-1] == "match"  # not due again for cold_seconds


def test_light_callbacks_share_one_slice():
    ran: list[str] = []
    executor, source = _Executor(), _Source()
    loop = spin.WaitLoop(executor, lambda: [source], cold_seconds=60.0)
    executor.ready = [_Handler(ran, str(i), 0.0) for i in range(5)]
    loop.turn(until=time.monotonic())
    assert ran == [str(i) for i in range(5)] and source.polls == 1


def test_the_service_waits_for_the_next_turn_not_in_the_middle_of_one():
    """Due during a wait: the wait is not cut short for it (the next turn starts it)."""
    ran: list[str] = []
    executor, source = _Executor(), _Source()
    loop = spin.WaitLoop(executor, lambda: [source], cold_seconds=0.05)
    loop.turn(until=time.monotonic())  # nothing ready: next service in 50 ms
    executor.ready = [_Handler(ran, "timer", 0.0)]
    start = time.monotonic()
    loop.turn(until=start + 0.08)  # due at 50 ms: the wait goes on to its end
    assert time.monotonic() - start >= 0.08 and ran == []
    loop.turn(until=time.monotonic())
    assert ran == ["timer"]
