"""lpv_ros.spin.WaitLoop services its executor at the start of a turn, in slices.

The node's periodic callbacks (graph checks, /diagnostics, match reports) run right
after the work of a step, for at most ``SLICE_SECONDS`` a turn (one at least), the rest
at the next turns; once none is ready the sources are polled and the next service is
due ``cold_seconds`` later.  A stand-in executor, no ROS graph.
"""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy", reason="rclpy is not importable (tools/setup_ros.sh)")

from rclpy.executors import TimeoutException  # noqa: E402

from lpv_ros import spin  # noqa: E402


class _Clock:
    """The loop's time: it moves only when a callback works or the loop sleeps."""

    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


@pytest.fixture
def clock(monkeypatch) -> _Clock:
    fake = _Clock()
    monkeypatch.setattr(spin, "time", fake)
    return fake


class _Handler:
    def __init__(self, clock: _Clock, log: list, name: str, seconds: float) -> None:
        self.clock, self.log, self.name, self.seconds = clock, log, name, seconds

    def __call__(self) -> None:
        self.log.append(self.name)
        self.clock.now += self.seconds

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


def test_due_callbacks_run_a_slice_a_turn_then_the_sources_are_polled(clock):
    ran: list[str] = []
    executor, source = _Executor(), _Source()
    loop = spin.WaitLoop(executor, lambda: [source], cold_seconds=60.0)
    heavy = 2 * spin.SLICE_SECONDS  # each alone is over a slice
    executor.ready = [_Handler(clock, ran, name, heavy) for name in ("graph", "diagnostics")]
    executor.ready.append(_Handler(clock, ran, "match", 0.0))
    loop.turn(until=clock.now)
    assert ran == ["graph"] and source.polls == 0  # one slice, the rest still due
    loop.turn(until=clock.now)
    assert ran == ["graph", "diagnostics"]
    loop.turn(until=clock.now)
    assert ran == ["graph", "diagnostics", "match"]  # none left: the sources polled
    assert source.polls == 1
    executor.ready = [_Handler(clock, ran, "later", 0.0)]
    loop.turn(until=clock.now)
    assert ran[-1] == "match"  # not due again for cold_seconds


def test_light_callbacks_share_one_slice(clock):
    ran: list[str] = []
    executor, source = _Executor(), _Source()
    loop = spin.WaitLoop(executor, lambda: [source], cold_seconds=60.0)
    light = spin.SLICE_SECONDS / 10
    executor.ready = [_Handler(clock, ran, str(i), light) for i in range(5)]
    loop.turn(until=clock.now)
    assert ran == [str(i) for i in range(5)] and source.polls == 1


def test_the_service_waits_for_the_next_turn_not_in_the_middle_of_one(clock):
    """Due during a wait: the wait is not cut short for it (the next turn starts it)."""
    ran: list[str] = []
    executor, source = _Executor(), _Source()
    loop = spin.WaitLoop(executor, lambda: [source], cold_seconds=0.05)
    loop.turn(until=clock.now)  # nothing ready: next service in 50 ms
    executor.ready = [_Handler(clock, ran, "timer", 0.0)]
    start = clock.now
    loop.turn(until=start + 0.08)  # due at 50 ms: the wait goes on to its end
    assert clock.now - start >= 0.08 and ran == []
    loop.turn(until=clock.now)
    assert ran == ["timer"]
