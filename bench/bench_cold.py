# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""What an idle gap does to the next piece of work on this host: cold against hot.

A realtime process sleeps between its steps (5 ms at 200 Hz). On a virtual host the
caches and branch predictors it leaves are not there when it wakes, so the first
instructions of each step run far slower than in a tight loop. This prints, for idle
gaps from none to 20 ms, the median time of the per-step work of each role run once
after the gap, beside the same work in a tight loop (hot):

- ``numpy op``: one small numpy operation (what any numpy call pays first);
- ``plant step``: the realtime plant's integration of one 5 ms step in two pieces
  (:meth:`lpv_core.model.CoupledPlant.step_held`, paper example, N = 20);
- ``plant tick``: everything the realtime plant does at a tick but DDS, as its node does
  it (:class:`plant_sim.plant_loop.PlantLoop`: a wake's 20 controls taken, the step
  closed and integrated, the next step's messages encoded, the loop settled);
- ``hub step``: a hub's plain step for 20 followers as the hub runs it: decoding the 21
  states in one compiled call (``StateBlockDecoder.decode_rows``, as
  :class:`agent_node.plain_step.PlainStep`), then eq. (controller) for all and the 20
  controls encoded in one more (``ControlBlockEncoder.serve``); ``hub step, two calls``:
  the controls (:class:`lpv_core.model.ConsensusBatch`) and the encoding one after the
  other, as before; ``hub step, numpy decode``: with the record-array decoding too.

No node runs (the packages come from the workspace: after ``source
tools/ros_env.sh``).  Usage::

    python bench/bench_cold.py
    python bench/bench_cold.py --reps 400 --gaps 0 1 5
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from host import cpu_model

from lpv_core.gaintable import GainTable
from lpv_core.model import ConsensusBatch, CoupledPlant, DeltaSchedule
from lpv_core.scenario import load_scenario
from lpv_ros.cdr import ClockEncoder, ControlEncoder, RhoEncoder
from lpv_ros.cdr_block import ControlBlockEncoder, StateBlockDecoder, StateBlockEncoder
from plant_sim.plant_loop import PlantLoop

TICK_STEPS = 6000  # the plant tick's steps with their controls made beforehand


def work() -> dict:
    """The per-step work of each role, as callables taking the step number."""
    sc = load_scenario("paper_example")
    N, n, p = sc.N, sc.n, sc.p
    rng = np.random.default_rng(0)
    a = np.zeros((21, 48), np.uint8)
    plant = CoupledPlant(sc, DeltaSchedule(sc))
    X0 = np.array(sc.x0, dtype=float)
    U0, U1 = rng.normal(size=(2, N + 1, p))

    def plant_step(k: int) -> None:
        plant.step_held(k * 0.005, X0, ((U0, 0.0017), (U1, 0.0033)))

    grid = np.linspace(0.0, 1.0, 11)  # a stand-in schedule: timing only
    tables = [GainTable(grid, rng.normal(size=(grid.size, p * n)), p, n) for _ in range(N)]
    nbs = [[c - 1] if c > 1 else [] for c in range(1, N + 1)]  # a chain, rows 0..N-1
    batch = ConsensusBatch(tables, list(range(1, N + 1)), nbs,
                           [0 if i in sc.pinned else None for i in range(1, N + 1)])
    states = StateBlockEncoder(range(N + 1), n)
    X = rng.normal(size=(N + 1, n))
    dec = StateBlockDecoder(n)
    dec.expect(list(range(N + 1)))
    enc = ControlBlockEncoder(list(range(1, N + 1)), p)
    msgs = {}

    def hub_step_numpy(k: int) -> None:
        rec = dec.decode_step(msgs[k], k)
        Xr = rec["x"]
        np.isfinite(Xr).all()
        U = batch.controls(0.3, Xr)
        enc.encode(k, 1, 2, U, rec["sec"][1:], rec["nsec"][1:])

    rows = np.arange(N + 1, dtype=np.intp)

    def hub_step_two(k: int) -> None:
        Xr, sec, nsec = dec.decode_rows(msgs[k], k, rows)
        U = batch.controls(0.3, Xr)
        enc.encode(k, 1, 2, U, sec[1:], nsec[1:])

    def hub_step(k: int) -> None:
        Xr, sec, nsec = dec.decode_rows(msgs[k], k, rows)
        enc.serve(batch, 0.3, Xr, k, 1, 2, sec, nsec)

    def prepare(k: int) -> None:  # the messages of step k, made before the clock starts
        msgs.clear()
        msgs[k] = [bytes(m) for m in states.encode(k, 1, 2, X)]

    return {"numpy op": (lambda k: np.add(a, 1), None), "plant step": (plant_step, None),
            "plant tick": (plant_tick(sc), None), "hub step": (hub_step, prepare),
            "hub step, two calls": (hub_step_two, prepare),
            "hub step, numpy decode": (hub_step_numpy, prepare)}


def plant_tick(sc):
    """The realtime plant's tick without DDS, as :class:`plant_sim.stepping.StepLoop` runs it."""
    h, N, p = 0.005, sc.N, sc.p
    loop = PlantLoop(sc, DeltaSchedule(sc), "realtime", h, 2 * TICK_STEPS)
    loop.clock.start(time.monotonic())
    loop.record.published(0, time.time())
    encs = [ControlEncoder(i, p) for i in range(1, N + 1)]
    u = [0.001] * p
    wakes = [[(e.ident, e.encode(k, 0, 0, u, 0, 0), time.time_ns()) for e in encs]
             for k in range(TICK_STEPS)]
    states, rho_enc, clock_enc = StateBlockEncoder(range(N + 1), sc.n), RhoEncoder(), \
        ClockEncoder()

    def tick(_k: int) -> None:
        loop.take_batch(wakes[loop.k])
        loop.close_step()
        loop.advance()
        loop.record.published(loop.k, time.time_ns() * 1e-9)
        k, rho, rho_dot, X = loop.step_message()
        t_ns = round(k * h * 1e9)
        sec, nsec = t_ns // 1_000_000_000, t_ns % 1_000_000_000
        clock_enc.encode(sec, nsec)
        rho_enc.encode(k, sec, nsec, rho, rho_dot)
        states.encode(k, sec, nsec, X)
        loop.settle()

    return tick


def measure(fn, prepare, gap: float, reps: int) -> float:
    """Median microseconds of ``fn`` run once after ``gap`` seconds of sleep."""
    times = []
    for k in range(reps):
        if prepare is not None:
            prepare(k)
        if gap:
            time.sleep(gap)
        t = time.perf_counter_ns()
        fn(k)
        times.append(time.perf_counter_ns() - t)
    return float(np.median(times)) / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=300, help="runs per gap")
    ap.add_argument("--gaps", type=float, nargs="+", default=[0, 0.1, 0.5, 1, 2, 5, 20],
                    help="idle gaps [ms]")
    a = ap.parse_args()
    print(f"# bench_cold  {time.strftime('%Y-%m-%d %H:%M')}  {cpu_model()}  "
          f"{len(os.sched_getaffinity(0))} cores")
    roles = work()
    print("| gap [ms] | " + " | ".join(f"{r} [us]" for r in roles) + " |")
    print("|---|" + "---|" * len(roles))
    for gap in a.gaps:
        row = [measure(fn, prep, gap * 1e-3, a.reps) for fn, prep in roles.values()]
        print(f"| {gap:g} | " + " | ".join(f"{v:.1f}" for v in row) + " |", flush=True)
    hot = []
    for fn, prep in roles.values():
        times = []
        for k in range(200):
            if prep is not None:
                prep(k)
            fn(k)  # warm: the same work just before
            t = time.perf_counter_ns()
            fn(k)
            times.append(time.perf_counter_ns() - t)
        hot.append(float(np.median(times)) / 1e3)
    print("| hot (a tight loop) | " + " | ".join(f"{v:.1f}" for v in hot) + " |")


if __name__ == "__main__":
    main()
