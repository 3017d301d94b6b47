"""The plant's loop, clocks and run record without ROS (plant_sim.plant_loop, clocks, run_record).

The node only moves bytes; what a control does to a run is decided here, so it is tested
here: which controls a step takes in each timing mode, when a step is complete, how u
acts over a realtime step, what counts as late, gaps and ages, the end of a run.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parents[1] / "plant_sim"))  # the source tree

from lpv_core.model import CoupledPlant, DeltaSchedule  # noqa: E402
from lpv_core.scenario import load_scenario  # noqa: E402
from lpv_ros.cdr import ControlEncoder  # noqa: E402
from plant_sim.clocks import DUPLICATE, IGNORE, Lockstep, Realtime  # noqa: E402
from plant_sim.plant_loop import COMPLETE, CONFLICT, TAKEN, Ended, PlantLoop  # noqa: E402
from plant_sim.run_record import RunRecord  # noqa: E402


@pytest.fixture(scope="module")
def sc():
    return load_scenario("paper_example")


def _loop(sc, timing: str, steps: int = 10) -> PlantLoop:
    """A loop whose step 0 went out at wall time 100 s (as the node publishes it)."""
    loop = PlantLoop(sc, DeltaSchedule(sc), timing, 0.005, steps)
    loop.clock.start(0.0)
    loop.record.published(0, 100.0)
    return loop


def _advance(loop: PlantLoop) -> None:
    """Integrate the open step and publish the next, as the node does."""
    loop.advance()
    loop.record.published(loop.k, 100.0 + loop.k * 0.005)
    loop.settle()


def test_lockstep_takes_the_open_step_once_and_completes_with_the_last(sc):
    loop = _loop(sc, "lockstep")
    u = (0.5,)
    assert loop.take(3, 1, u, 100.0) == IGNORE  # not yet published
    for i in range(1, sc.N):
        assert loop.take(i, 0, u, 100.001) == TAKEN
    assert loop.take(1, 0, u, 100.002) == IGNORE  # an equal re-send
    assert loop.take(1, 0, (0.25,), 100.002) == CONFLICT
    assert loop.conflicts == 1
    assert loop.clock.missing(0) == [sc.N]
    assert loop.take(sc.N, 0, u, 100.003) == COMPLETE
    assert loop.clock.missing(1) == list(range(1, sc.N + 1))  # counted afresh for step 1
    assert loop.clock.n_got == 0
    _advance(loop)
    assert loop.record.latency_ms[0, 0] == pytest.approx(1.0)
    assert loop.record.latency_ms[0, sc.N - 1] == pytest.approx(3.0)
    assert loop.record.arrived[0].all()


def test_lockstep_awaits_the_last_to_answer_then_the_highest_missing(sc):
    # the plant's wait set holds the awaited follower's control only (one wake a step)
    clock = Lockstep(sc.N, 0.005)
    assert clock.awaited(7, 0) == 7  # the last to answer the previous step, while missing
    for i in (7, sc.N, sc.N - 1):
        assert not clock.taken(i, 0, 0)
    assert clock.awaited(7, 0) == sc.N - 2  # in: the highest id still missing
    for i in [j for j in range(1, sc.N - 2) if j != 7]:
        assert not clock.taken(i, 0, 0)
    assert clock.awaited(0, 0) == sc.N - 2 and clock.missing(0) == [sc.N - 2]
    assert clock.taken(sc.N - 2, 0, 0)  # complete: every follower is missing from step 1
    assert clock.awaited(0, 0) == sc.N  # (nothing missing from step 0)
    assert clock.awaited(sc.N - 2, 1) == sc.N - 2 and clock.awaited(99, 1) == sc.N


@pytest.mark.parametrize("prepared", [False, True])
def test_lockstep_step_is_the_sampled_reference_step(sc, prepared):
    """The lockstep loop integrates exactly as CoupledPlant.step (the reference's), with
    the step's operators built before its controls came (settle, as the node) or not."""
    loop = _loop(sc, "lockstep")
    ref = CoupledPlant(sc, DeltaSchedule(sc))
    X, J = np.array(sc.x0, float), 0.0
    for k in range(3):
        if prepared:
            loop.settle()
            assert loop.clock._held is not None and loop.clock._held.X is loop.X
        U = np.zeros((sc.N + 1, sc.p))
        for i in range(1, sc.N + 1):
            U[i] = 0.01 * i * (k + 1)
            loop.take(i, k, tuple(U[i]), 100.001 + k * 0.005)
        loop.advance()
        assert loop.clock._held is None  # used once (or never built)
        X, dJ = ref.step(k * 0.005, X, U, 0.005)
        J += dJ
        assert np.array_equal(loop.X, X) and loop.J == J and loop.k == k + 1
        loop.record.published(loop.k, 100.0 + loop.k * 0.005)


def test_lockstep_does_not_apply_a_step_prepared_from_another_state(sc):
    """A prepared step is applied only to the (t, X) it was built from."""
    loop = _loop(sc, "lockstep")
    loop.settle()
    loop.X = loop.X + 1.0  # e.g. a state set again after it was prepared
    U = np.zeros((sc.N + 1, sc.p))
    for i in range(1, sc.N + 1):
        U[i] = 0.02 * i
        loop.take(i, 0, tuple(U[i]), 100.001)
    X0 = loop.X.copy()
    loop.advance()
    X, dJ = CoupledPlant(sc, DeltaSchedule(sc)).step(0.0, X0, U, 0.005)
    assert np.array_equal(loop.X, X) and loop.J == dJ


def test_realtime_takes_the_newest_and_drops_older_steps(sc):
    clock = Realtime(sc.N, 0.005, sc.p)
    assert clock.admit(1, 3, 5) == "accept"
    clock.taken(1, 3, 5)
    assert clock.admit(1, 2, 5) == IGNORE  # older than what agent 1 sent before
    assert clock.admit(1, 3, 5) == DUPLICATE
    assert clock.admit(1, 6, 5) == IGNORE  # a step not published yet
    assert Lockstep(sc.N, 0.005).admit(1, 4, 5) == IGNORE


def test_realtime_applies_u_from_the_median_arrival(sc):
    """[t_k, t_k + d] keeps the previous u, [t_k + d, t_k + h] the new one (d: median delay)."""
    loop = _loop(sc, "realtime")
    U = np.zeros((sc.N + 1, sc.p))
    for i in range(1, sc.N + 1):
        U[i] = 0.02
        delay = 0.001 if i <= sc.N // 2 else 0.003
        assert loop.take(i, 0, (0.02,), 100.0 + delay) == TAKEN
    assert loop.record.median_delay(0) == pytest.approx(0.002)
    loop.close_step()
    _advance(loop)
    plant = CoupledPlant(sc, DeltaSchedule(sc))
    X0 = np.array(sc.x0, float)
    d = loop.record.median_delay(0)
    X, J = plant.step_held(0.0, X0, ((np.zeros_like(U), d), (U, 0.005 - d)))
    assert np.array_equal(loop.X, X) and loop.J == J  # the delayed reference's step
    Xa, Ja = plant.step(0.0, X0, np.zeros_like(U), d)
    Xb, Jb = plant.step(d, Xa, U, 0.005 - d)
    assert np.allclose(loop.X, Xb, rtol=1e-13) and loop.J == pytest.approx(Ja + Jb, rel=1e-13)
    assert not loop.record.missed[0].any()


def test_realtime_late_controls_gaps_and_ages(sc):
    loop = _loop(sc, "realtime", steps=40)
    gap = loop.record.gap_steps
    events = []
    for k in range(gap + 3):
        for i in range(2, sc.N + 1):  # agent 1 is silent
            loop.take(i, k, (0.0,), 100.0 + k * 0.005 + 0.001)
        events += loop.close_step()
        _advance(loop)
    assert loop.record.missed[: gap + 3, 0].all() and not loop.record.missed[:, 1:].any()
    assert [(e.agent, e.opened) for e in events] == [(1, True)]
    assert loop.record.u_age[gap + 2, 0] == gap + 3
    loop.take(1, gap + 3, (0.0,), 200.0)  # rejoins
    assert [(e.agent, e.opened) for e in loop.close_step()] == [(1, False)]
    assert loop.record.gaps == {1: [[0, gap + 2]]}
    s = loop.record.summary(loop.k, realtime=True)
    assert s["missed_per_agent"]["1"] == gap + 3
    assert s["late_controls"] == gap + 3 + (sc.N - 1)  # step gap + 3: only agent 1 sent


def test_a_control_beyond_the_limit_ends_the_run(sc):
    loop = _loop(sc, "realtime")
    with pytest.raises(Ended) as end:
        loop.take(2, 0, (math.inf,), 100.0)
    assert end.value.status == "diverged" and "agent_2" in end.value.reason
    with pytest.raises(Ended):
        loop.take(3, 0, (10 * loop.max_control,), 100.0)


@pytest.mark.parametrize("row, value, words", [
    (0, math.nan, "not finite"), (0, math.inf, "not finite"), (5, math.inf, "not finite"),
    (5, -math.inf, "not finite"), (5, 1e9, "tracking error")])
def test_a_state_that_is_not_finite_or_too_far_ends_the_run(sc, row, value, words):
    loop = _loop(sc, "lockstep")
    good = loop.clock.integrate

    def bad(plant, t, X, U, record, k):
        X1, dJ = good(plant, t, X, U, record, k)
        X1 = X1.copy()
        X1[row, 0] = value  # the leader's (row 0) or a follower's state
        return X1, dJ

    loop.clock.integrate = bad
    k, X = loop.k, loop.X.copy()
    with pytest.raises(Ended) as end:
        loop.advance()
    assert end.value.status == "diverged" and words in end.value.reason
    assert loop.k == k and np.array_equal(loop.X, X)  # the bad state is never taken


def test_end_of_horizon_is_degraded_when_too_many_are_late(sc):
    loop = _loop(sc, "realtime", steps=2)
    for _k in range(2):
        loop.close_step()  # nothing arrived: every control late
        _advance(loop)
    end = loop.end_of_horizon()
    assert end.status == "degraded" and "controls late" in end.reason
    lock = _loop(sc, "lockstep", steps=1)
    assert lock.end_of_horizon() is None
    _advance(lock)
    assert lock.end_of_horizon().status == "done"


def test_record_windows_and_progress_count_what_was_recorded():
    rec = RunRecord(steps=300, N=2, h=0.5, gap_steps=10)
    for k in range(301):
        rec.published(k, float(k))
    for k in range(300):
        rec.control(k, 1, k + 0.002, True)
        if k % 3:
            rec.control(k, 2, k + 0.004, True)
        rec.close(k, np.array([-1, k, k if k % 3 else k - 1]))
    late, frac, p99 = rec.progress(300)
    assert late == 100 and frac == pytest.approx(100 / 600)
    assert 3.9 < p99 < 4.1
    w = rec.windows(300, seconds=60.0)
    assert [x["late_controls"] for x in w] == [40, 40, 20]
    assert sum(x["late_controls"] for x in w) == rec.summary(300, True)["late_controls"]


def test_a_late_control_counts_late_and_still_acts(sc):
    """u_i of step 0 arriving while step 1 is open: late for step 0, held from step 1."""
    loop = _loop(sc, "realtime")
    for i in range(2, sc.N + 1):
        loop.take(i, 0, (0.0,), 100.001)
    loop.close_step()
    _advance(loop)
    assert loop.take(1, 0, (0.125,), 100.007) == TAKEN
    assert loop.record.missed[0, 0] and not loop.record.arrived[0, 0]
    assert loop.record.latency_ms[0, 0] == pytest.approx(7.0)
    assert loop.U[1, 0] == 0.125
    loop.close_step()
    assert loop.record.missed[1].all()  # nothing of step 1 came


def _loop_state(loop: PlantLoop) -> tuple:
    clock = loop.clock
    rec = loop.record
    def seen(a):  # NaN (nothing arrived) compares equal to itself here
        return np.nan_to_num(np.asarray(a, dtype=float), nan=-1.0).tolist()

    return (loop.k, loop.U.tolist(), clock.latest_step.tolist(), getattr(clock, "n_got", None),
            loop.conflicts, seen(rec._lat_row), list(rec._arr_row), seen(rec.latency_ms),
            rec.arrived.tolist())


def _wire(ids, k, U, arrivals, p=1) -> list[tuple[int, bytes, int]]:
    """The batch a wake takes off DDS: (i, the ControlInput's CDR, receive time [ns])."""
    return [(i, ControlEncoder(i, p).encode(step, 0, 0, u, 0, 0), round(a * 1e9))
            for i, step, u, a in zip(ids, np.broadcast_to(k, len(ids)).tolist(),
                                     np.asarray(U).tolist(), arrivals)]


@pytest.mark.parametrize("timing", ["lockstep", "realtime"])
def test_a_plain_batch_is_taken_as_its_controls_one_by_one(sc, timing):
    rng = np.random.default_rng(7)
    plain, single = _loop(sc, timing), _loop(sc, timing)
    for k in range(3):
        for part in (list(range(1, 8)), [12], list(range(8, 12)) + list(range(13, sc.N + 1))):
            U = rng.uniform(-2, 2, size=(len(part), sc.p))
            batch = _wire(part, k, U, [100.0 + k * 0.005 + 0.001 * j for j in range(len(part))])
            # the one-by-one path takes the arrival as the node does: received_ns * 1e-9
            verdicts = [single.take(i, k, tuple(u), ns * 1e-9)
                        for (i, _d, ns), u in zip(batch, U.tolist())]
            got = plain.take_batch(batch)
            assert got == verdicts[-1] and got in (TAKEN, COMPLETE)
            assert _loop_state(plain) == _loop_state(single)
        if timing == "realtime":
            assert plain.close_step() == single.close_step()
            assert plain.record.median_delay(k) == single.record.median_delay(k)
        _advance(plain)
        _advance(single)
        assert (plain.X == single.X).all() and plain.J == single.J  # bit for bit


@pytest.mark.parametrize("timing", ["lockstep", "realtime"])
def test_a_batch_that_is_not_plain_is_not_taken_at_all(sc, timing):
    loop = _loop(sc, timing)
    ids = list(range(1, 6))
    U = np.full((5, sc.p), 0.5)
    at = [100.001] * 5
    assert loop.take(2, 0, (0.5,), 100.0) == TAKEN  # u_2 of step 0 is in already
    before = _loop_state(loop)
    big = U.copy()
    big[3, 0] = 10 * loop.max_control
    nan = U.copy()
    nan[0, 0] = math.nan
    good = _wire([1, 3, 4, 5, 6], 0, U, at)
    swapped = [(3, good[0][1], good[0][2]), *good[1:]]  # u_1's message on topic 3
    truncated = [*good[:4], (6, good[4][1][:-1], good[4][2])]
    big_endian = bytearray(good[2][1])
    big_endian[:2] = b"\x00\x00"
    wider = (6, ControlEncoder(6, sc.p + 1).encode(0, 0, 0, [0.5] * (sc.p + 1), 0, 0), 1)
    for why, batch in {
        "a control already taken": _wire(ids, 0, U, at),
        "one follower twice": _wire([1, 1, 3, 4, 5], 0, U, at),
        "a step not open": _wire([1, 3, 4, 5, 6], np.array([0, 0, 1, 0, 0]), U, at),
        "beyond max_control": _wire([1, 3, 4, 5, 6], 0, big, at),
        "not finite": _wire([1, 3, 4, 5, 6], 0, nan, at),
        "another topic's id": swapped,
        "truncated": truncated,
        "big endian": [*good[:2], (4, bytes(big_endian), 1), *good[3:]],
        "another vector length": [*good[:4], wider],
        "no follower 0": [(0, good[0][1], 1), *good[1:]],
        "beyond N": [*good[:4], (sc.N + 1, good[4][1], 1)],
        "not a tuple": [*good[:4], list(good[4])],
        "more controls than followers": good + _wire(range(7, sc.N + 1), 0, np.zeros(
            (sc.N - 6, sc.p)), [100.001] * (sc.N - 6)) + good[:1],
    }.items():
        assert loop.take_batch(batch) is None, why
        assert _loop_state(loop) == before, why
    with pytest.raises(Ended, match="beyond max_control"):  # the single path still judges
        loop.take(4, 0, (10 * loop.max_control,), 100.0)
