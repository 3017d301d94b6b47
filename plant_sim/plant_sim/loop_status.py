# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The plant's ``/diagnostics``: the status ``plant_sim: loop`` of its run, once a second.

The figures come from the run's loop and record (:class:`lpv_ros.diagnostics.PlantStats`,
judged by :func:`lpv_ros.diagnostics.plant_status`); the array goes out from the node's
timer (:class:`lpv_ros.diagnostics_publisher.DiagnosticsPublisher`) and once more at the
end of the run.
"""

from __future__ import annotations

import math

from lpv_ros.diagnostics import PlantStats, hardware_id, plant_status, restarts_known
from lpv_ros.diagnostics_publisher import DiagnosticsPublisher

__all__ = ["LoopDiagnostics"]


class LoopDiagnostics:
    """The plant's status, published at 1 Hz from ``plant`` while it is configured.

    Parameters
    ----------
    plant : plant_sim.plant_sim_node.PlantSim
        The node: its run (loop, step loop, events, status) is read at every array.
    """

    def __init__(self, plant) -> None:
        self.plant = plant
        self._k = 0  # the step of the last call: the steps since are the last second's
        # what does not change over the run
        self._fixed = (hardware_id(), restarts_known(), plant.sc.content_hash())
        self.publisher = DiagnosticsPublisher(plant, self.statuses)

    def publish(self) -> None:
        """Send the status now (the run's verdict, at its end)."""
        self.publisher.publish()

    def stats(self) -> PlantStats:
        """The run's figures now.

        Late controls and latency by :meth:`~plant_sim.run_record.RunRecord.progress`, the
        steps since the last call for the achieved period, jitter and u age; the exact
        figures once the run ended.
        """
        plant = self.plant
        loop, run = plant.loop, plant.stepper
        rec, k = loop.record, loop.k
        k0, self._k = self._k, k
        state = plant.status or ("running" if run.running else
                                 "paused" if plant.started else "waiting")
        late, _frac, p99 = rec.progress(k) if k >= 1 else (0, 0.0, math.nan)
        if plant.result is not None:
            late = plant.result["late_controls"]
            p99 = plant.result["latency_ms_p99"]
        hw, restarts, scenario_hash = self._fixed
        walls = rec.pub_wall[k0:k + 1].tolist()  # the steps published since the last call
        age = int(rec.u_age[k0:k].max()) if loop.clock.realtime and k > k0 else 0
        again = run.watchdog.republished if run.watchdog else 0  # lockstep's re-sends
        return PlantStats(
            node=plant.get_name(), hardware_id=hw, timing=plant.timing, state=state,
            step=k, steps=loop.steps, period=loop.h,
            step_walls=[w for w in walls if w == w], late_controls=late,
            controls=k * loop.N, max_late_fraction=loop.max_late_fraction,
            latency_ms_p99=math.nan if p99 is None else p99, u_age_steps_max=age,
            gaps=sum(map(len, rec.gaps.values())) + rec.gaps_unlisted,
            gaps_open=len(rec.in_gap()), overruns=loop.overruns,
            republished=again, J=loop.J, scenario_hash=scenario_hash,
            events=len(plant.events), reason=plant.reason, restarts=restarts)

    def statuses(self) -> list:
        """The plant's one status for its DiagnosticArray."""
        return [plant_status(self.stats())]
