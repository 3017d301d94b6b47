# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The files of one live run under its output folder, and clearing the previous run's."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from .errors import RunError

__all__ = ["RunFiles", "BAG_SUFFIXES"]

#: What a bag folder may hold (anything else: not a bag, never removed).
BAG_SUFFIXES = (".yaml", ".mcap", ".db3", ".truncated")


@dataclass(frozen=True)
class RunFiles:
    """Where a run writes, from its output folder ``out``."""

    out: Path

    @property
    def logs(self) -> Path:
        """The processes' logs and the nodes' small files."""
        return self.out / "logs"

    @property
    def bag(self) -> Path:
        """The recorded bag (rosbag2, MCAP)."""
        return self.out / "bag"

    @property
    def recorder_ready(self) -> Path:
        """The recorder's ready file (what it has subscribed and matched)."""
        return self.logs / "recorder.ready"

    @property
    def recorder_counts(self) -> Path:
        """The recorder's received and written messages per topic."""
        return self.logs / "recorder_counts.json"

    @property
    def plant_ready(self) -> Path:
        """The plant's ready file: written when the network is ready, before step 0."""
        return self.logs / "plant.ready"

    @property
    def plant_start(self) -> Path:
        """The plant's start file: written once the other ends of its topics have matched."""
        return self.logs / "plant.start"

    @property
    def lifecycle(self) -> Path:
        """The lifecycle manager's record of every transition (run.json's ``lifecycle``)."""
        return self.logs / "lifecycle.json"

    @property
    def agent_reports(self) -> Path:
        """The agents' end-of-run reports (``agent_<i>.json``)."""
        return self.logs / "agents"

    @property
    def plant_result(self) -> Path:
        """The plant's result."""
        return self.out / "plant_result.json"

    @property
    def run_json(self) -> Path:
        """The run report."""
        return self.out / "run.json"

    def fresh(self, record: bool) -> RunFiles:
        """Create the folders and remove the previous run's files; return self.

        Parameters
        ----------
        record : bool
            The run records a bag: the previous bag is removed too (a ``bag`` folder that
            is not a bag is refused, never removed).
        """
        self.logs.mkdir(parents=True, exist_ok=True)
        if self.agent_reports.exists():
            shutil.rmtree(self.agent_reports)
        if record and self.bag.exists():  # replaced, like run.json
            if not self.bag.is_dir() or any(f.is_dir() or f.suffix not in BAG_SUFFIXES
                                            for f in self.bag.iterdir()):
                raise RunError(f"{self.bag} exists and is not a bag: move it away")
            shutil.rmtree(self.bag)
        for f in (self.recorder_ready, self.recorder_counts, self.plant_result,
                  self.plant_ready, self.plant_start, self.lifecycle):
            f.unlink(missing_ok=True)
        return self
