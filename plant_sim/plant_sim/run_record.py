# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""What a plant run records per step, in plain numpy: arrivals, latency, misses, u age, gaps.

No ROS here: the plant node feeds it and reads its summary, and the tests drive it alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lpv_core._kernels import close_row, flush_row
from lpv_core.jsondata import json_number
from lpv_core.stats import RunningQuantiles

__all__ = ["GapEvent", "RunRecord", "MAX_STEP_RECORDS", "MAX_GAP_RECORDS"]

#: Steps with late controls listed one by one in the summary (the first ones); the rest
#: are counted per agent and per window only, so a long degraded run stays small.
MAX_STEP_RECORDS = 20000
#: Gaps listed per follower (the first ones; later ones are counted in ``gaps_unlisted``),
#: so a follower that flaps for hours cannot grow the plant's memory.
MAX_GAP_RECORDS = 1000


@dataclass(frozen=True)
class GapEvent:
    """A follower's gap without a fresh control opened (``opened``) or closed at ``step``."""

    agent: int
    opened: bool
    step: int
    first: int  # the gap's first step

    def words(self, gap_steps: int, on_missing: str) -> str:
        """The log line of the event (``on_missing``: the plant's ``on_missing_control``)."""
        if not self.opened:
            return (f"agent_{self.agent} rejoined at step {self.step} after "
                    f"{self.step - self.first} steps")
        what = "holding its last u" if on_missing == "hold" else "applying u = 0"
        return (f"agent_{self.agent}: no fresh control for {gap_steps} steps (since step "
                f"{self.first}): {what}")


class RunRecord:
    """Per-step records of a run of ``steps`` steps with ``N`` followers, set at start-up.

    Every array spans the whole horizon and is written once at construction (``np.full``
    touches every page), so the record does not grow while the run goes on.

    Attributes
    ----------
    arrived : (steps, N) bool
        u_i of step k arrived while step k was open (in time).
    latency_ms : (steps, N) float
        Sensing-to-actuation latency: arrival of u_i of step k minus the wall time the
        states of step k went out (NaN: none arrived).
    missed : (steps, N) bool
        u_i of step k was late (realtime) or never came (a lockstep timeout).
    u_age : (steps, N) int
        Realtime: age in steps of the u applied to follower i at step k.
    """

    def __init__(self, steps: int, N: int, h: float, gap_steps: int) -> None:
        self.steps, self.N, self.h, self.gap_steps = steps, N, h, gap_steps
        self.arrived = np.full((steps, N), False)
        self.latency_ms = np.full((steps, N), np.nan)
        self.missed = np.full((steps, N), False)
        self.u_age = np.full((steps, N), 0, dtype=np.int32)
        self.pub_wall = np.full(steps + 1, np.nan)
        self.gaps: dict[int, list[list[int]]] = {}
        self.gaps_unlisted = 0
        self._gap_open: dict[int, list[int]] = {}
        self._in_gap = np.zeros(N + 1, dtype=bool)
        self._open: set[int] = set()  # followers in a gap now
        self._progress_k = 0
        self._progress_late = 0
        self._progress_latency = RunningQuantiles()
        # the open step's row, written to the arrays once (flush)
        self._row_k = -1
        self._row_wall = math.nan
        self._lat_row = np.full(N, np.nan)
        self._arr_row = np.zeros(N, dtype=bool)
        # the compiled close (lpv_core._kernels.close_row) writes the bool arrays as bytes
        self._arr_u8, self._in_gap_u8 = self._arr_row.view(np.uint8), self._in_gap.view(np.uint8)
        self._arrived_u8, self._missed_u8 = self.arrived.view(np.uint8), self.missed.view(np.uint8)
        self._sort = np.empty(N)
        self._median: tuple[int, float] = (-1, 0.0)  # (step, median delay [s]) of the last close

    # ---------------------------------------------------------------- per step
    def published(self, k: int, wall: float) -> None:
        """Step k's first message went out at wall time ``wall`` (system clock, seconds).

        It opens the step (:meth:`open`).
        """
        if k < self.pub_wall.size:
            self.pub_wall[k] = wall
        if k < self.steps:
            self.open(k, wall)

    def reopen(self, k: int, wall: float) -> None:
        """Step k, open, counts again from wall time ``wall`` (the run resumed after a pause).

        Its controls taken so far keep their latencies; those that come from now on are
        measured from ``wall``, so the pause is no one's latency.
        """
        if k < self.pub_wall.size:
            self.pub_wall[k] = wall
        if k == self._row_k:
            self._row_wall = wall

    def open(self, k: int, wall: float | None = None) -> None:
        """Step k is open: its in-time controls go to a row of its own until :meth:`flush`.

        ``wall``: the wall time it went out (else ``pub_wall[k]``).  The row is empty:
        :meth:`flush` and :meth:`close` leave it so.
        """
        self.flush()
        self._row_k = k
        self._row_wall = float(self.pub_wall[k]) if wall is None else wall

    @property
    def open_step(self) -> int:
        """The step whose row is open (-1: none)."""
        return self._row_k

    def open_row(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The open row as a plain batch writes it: latencies [ms], arrivals (uint8), wall [s]."""
        return self._lat_row, self._arr_u8, self._row_wall

    def flush(self) -> None:
        """Write the open step's row into the arrays (idempotent)."""
        k = self._row_k
        if k >= 0:  # compiled: the row to the arrays, emptied for the next step
            flush_row(k, self._lat_row, self._arr_u8, self.latency_ms, self._arrived_u8)
            self._row_k = -1

    def control(self, step: int, i: int, arrival: float, in_time: bool) -> None:
        """u_i of ``step`` arrived at wall time ``arrival``; ``in_time``: its step was open."""
        if in_time and step == self._row_k:
            self._lat_row[i - 1] = (arrival - self._row_wall) * 1e3
            self._arr_row[i - 1] = True
        else:  # a late control of a closed step
            self.latency_ms[step, i - 1] = (arrival - self.pub_wall[step]) * 1e3
            self.arrived[step, i - 1] = in_time

    def all_in(self, k: int) -> bool:
        """Whether every follower's u of step k has arrived in time."""
        return bool(self._arr_row.all() if k == self._row_k else self.arrived[k].all())

    def median_delay(self, k: int) -> float:
        """Median arrival delay [s] of step k's in-time controls (0 when none arrived)."""
        if k == self._median[0]:  # closed just now: :meth:`close` took it
            return self._median[1]
        if k == self._row_k:
            lat = self._lat_row[self._arr_row].tolist()
        else:
            lat = self.latency_ms[k][self.arrived[k]].tolist()
        if not lat:
            return 0.0
        lat.sort()
        m = len(lat) // 2
        mid = lat[m] if len(lat) % 2 else 0.5 * (lat[m - 1] + lat[m])
        return mid * 1e-3

    def close(self, k: int, latest_step: np.ndarray) -> list[GapEvent]:
        """Realtime: step k is over; what has not arrived is late; ages and gaps.

        ``latest_step[i]`` is the newest step of u_i received (-1: none), i = 0..N.  Step
        k's row goes to the arrays, its misses are what has not arrived, the age in steps
        of each follower's u at step k is recorded (:attr:`u_age`) and the median delay
        kept (:meth:`median_delay`), in one compiled call (``lpv_core._kernels.close_row``).
        A follower without a fresh u for ``gap_steps`` steps opens a gap; a fresh u closes
        it.  Returns the gaps opened and closed at this step, for the node to log.
        """
        if k != self._row_k:  # not open (a test): its row is in the arrays already
            self.flush()
            self._lat_row[:] = self.latency_ms[k]
            self._arr_row[:] = self.arrived[k]
        self._row_k = -1  # close_row writes the row to the arrays and empties it
        median, changed = close_row(k, self._lat_row, self._arr_u8, self.latency_ms,
                                    self._arrived_u8, self._missed_u8, latest_step,
                                    self.u_age, self._in_gap_u8, self.gap_steps, self._sort)
        self._median = (k, median * 1e-3)
        return self._gap_events(k, changed) if changed or self._open else []

    def time_out(self, k: int, missing: list[int]) -> None:
        """Lockstep: the controls of ``missing`` never came for step k."""
        self.flush()
        self.missed[k, [i - 1 for i in missing]] = True

    def _gap_events(self, k: int, changed: list[int]) -> list[GapEvent]:
        """Open or close the gaps of the followers ``changed`` at step k; the open ones go on."""
        events = []
        for i in changed:
            if not self._in_gap[i]:
                first = max(k - self.gap_steps + 1, 0)
                gap = self._gap_open[i] = [first, k]
                listed = self.gaps.setdefault(i, [])
                if len(listed) < MAX_GAP_RECORDS:
                    listed.append(gap)
                else:
                    self.gaps_unlisted += 1
                events.append(GapEvent(i, True, k, first))
                self._open.add(i)
            else:
                events.append(GapEvent(i, False, k, self._gap_open[i][0]))
                self._open.discard(i)
            self._in_gap[i] = not self._in_gap[i]
        for i in self._open:
            self._gap_open[i][1] = k
        return events

    def in_gap(self) -> list[int]:
        """Followers in a gap now."""
        return sorted(self._open)

    def progress(self, k: int) -> tuple[int, float, float]:
        """Late controls, their fraction and the latency p99 [ms] over steps [0, k).

        O(steps since the last call): those are added to running counts (a log-bin
        histogram, :class:`lpv_core.stats.RunningQuantiles`, p99 within 0.6 %), so a call
        costs the same at minute ten of a soak as at second one.
        """
        self.flush()
        k = max(k, 1)
        k0 = self._progress_k
        self._progress_late += int(self.missed[k0:k].sum())
        self._progress_latency.add(self.latency_ms[k0:k])
        self._progress_k = k
        late = self._progress_late
        return late, late / (k * self.N), self._progress_latency.quantile(0.99)

    # ---------------------------------------------------------------- the end
    def windows(self, steps_done: int, seconds: float = 60.0) -> list[dict]:
        """Late controls and latency percentiles per window of ``seconds`` (a soak's minutes)."""
        w = max(1, int(round(seconds / self.h)))
        out = []
        for a in range(0, steps_done, w):
            b = min(steps_done, a + w)
            lat = self.latency_ms[a:b]
            lat = lat[np.isfinite(lat)]
            late = int(self.missed[a:b].sum())
            p50, p99 = np.percentile(lat, [50, 99]) if lat.size else (math.nan, math.nan)
            out.append({"t0": a * self.h, "t1": b * self.h, "late_controls": late,
                        "late_fraction": late / max(1, (b - a) * self.N),
                        "latency_ms_p50": json_number(p50),
                        "latency_ms_p99": json_number(p99)})
        return out

    def summary(self, steps_done: int, realtime: bool) -> dict:
        """Return the record's part of the plant's result (:func:`plant_sim.result.summary`)."""
        self.flush()
        lat = self.latency_ms[np.isfinite(self.latency_ms)]
        p50, p99, pmax = (np.percentile(lat, [50, 99, 100]) if lat.size
                          else (math.nan, math.nan, math.nan))
        per_agent = self.missed.sum(axis=0)
        late = int(per_agent.sum())
        # the step being closed (or waited for, on a timeout) is step steps_done
        late_steps = np.nonzero(self.missed[:steps_done + 1].any(axis=1))[0]
        return {
            "late_controls": late,
            "late_fraction": late / max(1, steps_done * self.N),
            "missed_steps": late,
            "missed_per_agent": {str(i + 1): int(c) for i, c in enumerate(per_agent)},
            "missed_by_step": {str(k): [int(i) + 1 for i in np.nonzero(self.missed[k])[0]]
                               for k in late_steps[:MAX_STEP_RECORDS]},
            # steps with a late control beyond the first MAX_STEP_RECORDS are counted in
            # missed_per_agent and windows, not listed
            "missed_by_step_truncated": bool(late_steps.size > MAX_STEP_RECORDS),
            "gaps": {str(i): g for i, g in sorted(self.gaps.items())},
            "gaps_unlisted": self.gaps_unlisted,
            "u_age_steps_max": {str(i + 1): int(a) for i, a in
                                enumerate(self.u_age[:steps_done].max(axis=0))}
            if steps_done and realtime else {},
            "windows": self.windows(steps_done),
            "controls_received": int(lat.size),
            "latency_ms_p50": json_number(p50),
            "latency_ms_p99": json_number(p99),
            "latency_ms_max": json_number(pmax),
        }
