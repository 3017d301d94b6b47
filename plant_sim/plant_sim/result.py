# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant's result: the summary of a run (the ``result_file``) and its final log line.

Every key is documented in docs/run-report.md (``lpv run`` copies most of them into
run.json).  No rclpy here: the figures are read from the run's loop, record and step loop.
"""

from __future__ import annotations

import math

from lpv_core.jsondata import json_number

__all__ = ["summary", "final_line"]


def summary(plant) -> dict:
    """Return the result of ``plant``'s run (a :class:`plant_sim.plant_sim_node.PlantSim`)."""
    loop, run = plant.loop, plant.stepper
    k, dog = loop.k, run.watchdog  # the watchdog: lockstep, once started
    wall = run.wall_end - run.wall0 - run.paused_seconds if plant.started else 0.0
    return {
        "status": plant.status, "reason": plant.reason,
        "scenario": plant.sc.name, "scenario_hash": plant.sc.content_hash(),
        "timing": plant.timing, "period": loop.h, "horizon": plant.horizon,
        "steps": k, "steps_planned": loop.steps,
        "uncertainty": plant.delta.u["model"], "seed": int(plant.delta.u["seed"]),
        "J": json_number(loop.J), "t_final": k * loop.h,
        "rel_distance_min": json_number(loop.rd_min),
        "rel_distance_max": json_number(loop.rd_max),
        **loop.record.summary(k, loop.clock.realtime),
        "overruns": loop.overruns,
        "on_missing_control": loop.on_missing,
        "controls_rejected": run.rejected,
        # wakes whose controls were taken as one plain batch (PlantLoop.take_batch)
        "plain_batches": run.plain_batches,
        "conflicts": loop.conflicts,
        "events": plant.events,
        "published_steps": run.published_steps,
        "republished_steps": dog.republished if dog else 0,
        # the state topics in those steps sent again (only the missing followers' inputs)
        "republished_states": {str(j): c for j, c in
                               sorted(plant.io.republished_states.items())},
        # the plant's loop, step 0 to the end, without the pauses (the node inactive)
        "wall_seconds": wall,
        "paused_seconds": run.paused_seconds,
        # realtime: step 0's publication to the clock's start (the start handshake)
        "start_handshake_seconds": json_number(math.nan if run.handshake.seconds is None
                                               else run.handshake.seconds),
        "start_handshake_steps": run.handshake.steps,
        "steps_per_second": json_number(k / wall) if wall > 0 else None,
        # simulated seconds per wall second (1 when realtime keeps up)
        "realtime_factor": json_number(k * loop.h / wall) if wall > 0 else None,
        "final_state": [[json_number(v) for v in row] for row in loop.X],
        "rss_mb_last_step": json_number(run.rss_last_step),
        # DDS participants of the plant's process (lpv_ros.shards: beyond 256 endpoints)
        "participants": plant.io.participants,
        # lockstep timeout: wall time (system clock) the step it waited for went out
        "timeout_step_published": json_number(dog.timeout_step_wall if dog else math.nan),
    }


def final_line(plant, r: dict) -> str:
    """The run's last log line: status, steps, t, J, late controls, speed and latency."""
    line = (f"run {plant.status}: {r['steps']}/{plant.loop.steps} steps, t = "
            f"{r['t_final']:g} s, J = {plant.loop.J:.6g}, late {r['late_controls']}, "
            f"{r['steps_per_second'] or 0:.0f} steps/s")
    if r["latency_ms_p50"] is not None:
        line += (f", latency p50 {r['latency_ms_p50']:.3f} ms, "
                 f"p99 {r['latency_ms_p99']:.3f} ms")
    return line
