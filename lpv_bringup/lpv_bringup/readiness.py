# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""When the nodes of a live run are ready, from the files they write.

- the recorder rewrites its ready file (``{"matched": [topics]}``) whenever what it has
  subscribed and matched changes;
- the plant writes its ready file once, atomically, when every reader it needs is
  subscribed, just before it publishes step 0:
  ``{"ready": true, "wall_time": <time.time()>, "timing": "lockstep" | "realtime",
  "steps": <int>}`` (its ``ready_file`` parameter).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from lpv_ros.topics import control_topic, parse_topic, state_topic

from .errors import RunError
from .processes import Proc

__all__ = ["read_json", "plant_ready", "wait_recorder", "relative_topic"]

#: Poll interval of a wait on a ready file [s] (process supervision, not synchronisation).
POLL_SECONDS = 0.05


def read_json(path: Path) -> dict | None:
    """The JSON mapping in ``path``, or None while it is missing or not whole."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def plant_ready(path: Path) -> dict | None:
    """The plant's ready mapping once it has written it (None before).

    Parameters
    ----------
    path : pathlib.Path
        The plant's ``ready_file``.

    Returns
    -------
    dict or None
        ``ready``, ``wall_time``, ``timing``, ``steps``.
    """
    data = read_json(path)
    return data if data is not None and data.get("ready") is True else None


def relative_topic(topic: str) -> str:
    """A network topic without its namespace (``/ns/agent_3/state`` -> ``agent_3/state``)."""
    parsed = parse_topic(topic)
    if parsed is None:
        return topic
    _ns, i, kind = parsed
    return state_topic(i) if kind == "state" else control_topic(i) if kind == "control" else kind


def wait_recorder(rec: Proc, ready: Path, timeout: float,
                  matched: tuple[str, ...] = ()) -> None:
    """Wait until the recorder has subscribed to every topic and matched ``matched``.

    The agents' control writers exist before the plant starts, so the runner waits until
    the recorder has matched every one of them (and the gain schedule): the first controls
    of a run are not lost to a late match.  The plant checks its own writers' readers.

    Parameters
    ----------
    rec : Proc
        The recorder process (its exit ends the wait with an error).
    ready : pathlib.Path
        Its ready file.
    timeout : float
        Seconds to wait at most.
    matched : tuple of str
        Topics (relative names) the recorder must have matched.
    """
    ready_by = time.perf_counter() + timeout
    while True:
        state = read_json(ready)
        have = set() if state is None else {relative_topic(t) for t in state.get("matched", [])}
        if state is not None and set(matched) <= have:
            return
        if not rec.alive:
            raise RunError(f"the recorder exited with code {rec.popen.returncode} "
                           f"(see {rec.log})")
        if time.perf_counter() > ready_by:
            what = ("subscribe" if state is None else
                    f"match {', '.join(sorted(set(matched) - have)[:4])}")
            raise RunError(f"the recorder did not {what} within {timeout:.0f} s "
                           f"(see {rec.log})")
        time.sleep(POLL_SECONDS)
