# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""When the nodes of a live run are ready, from the files they write.

- the recorder rewrites its ready file (``{"matched": [topics]}``) whenever what it has
  subscribed and matched changes;
- the hub of each agent group rewrites its ready file (``_agents_<lo>_<hi>.ready``,
  :meth:`agent_node.agent_hub.AgentHub.matches`) whenever what it matched changes;
- the runner writes the plant's start file (:class:`StartGate`) once the recorder and
  every hub have matched their ends of the plant's topics: the plant sees only its own;
- the plant writes its ready file once, atomically, when every reader it needs is
  subscribed (and its start file is there), just before it publishes step 0:
  ``{"ready": true, "wall_time": <time.time()>, "timing": "lockstep" | "realtime",
  "steps": <int>}`` (its ``ready_file`` parameter).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

from lpv_core.jsondata import write_json_atomic
from lpv_ros.topics import CLOCK, RHO, control_topic, network_topics, parse_topic, state_topic

from .errors import RunError
from .processes import Proc

__all__ = ["read_json", "plant_ready", "wait_recorder", "relative_topic", "StartGate"]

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
                  matched: tuple[str, ...] = (), check: Callable[[], None] | None = None) -> None:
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
    check : callable, optional
        Called every poll; what it raises ends the wait (the runner's stop request, its
        lifecycle manager's failure).
    """
    ready_by = time.perf_counter() + timeout
    while True:
        state = read_json(ready)
        have = set() if state is None else {relative_topic(t) for t in state.get("matched", [])}
        if state is not None and set(matched) <= have:
            return
        if check is not None:
            check()
        if not rec.alive:
            raise RunError(f"the recorder exited with code {rec.popen.returncode} "
                           f"(see {rec.log})")
        if time.perf_counter() > ready_by:
            what = ("subscribe" if state is None else
                    f"match {', '.join(sorted(set(matched) - have)[:4])}")
            raise RunError(f"the recorder did not {what} within {timeout:.0f} s "
                           f"(see {rec.log})")
        time.sleep(POLL_SECONDS)


class StartGate:
    """The plant's start file, written once the other ends of the plant's topics match.

    A DDS match is made on each side of a topic by its own participant, and a big
    participant may take many seconds after the other to work through thousands of
    endpoints: the plant's writer may have matched the recorder's reader of a state topic
    (what the plant's own check sees) while that reader has not matched the writer yet.
    A sample sent then is lost to the reader (volatile: it never asks for it), and the
    reliable writer heartbeats it to that reader every period for ever (at N = 1000, a
    thousand writers heartbeating two processes ten times a second).  So step 0 also
    waits for what the other sides say: the recorder's ready file must list every topic
    of the network as matched, and each hub's (``agent_node.agent_hub.hub_ready_file``)
    every input matched and every follower configured, its control writer matched by the
    plant (and the recorder).  Followers without a hub (one process each, own inputs)
    have no file: the lockstep plant's step 0, sent again until each answers, covers
    them.

    Parameters
    ----------
    start : pathlib.Path
        The plant's start file.
    N : int
        Followers.
    recorder : pathlib.Path or None
        The recorder's ready file (None: no recorder).
    hubs : dict
        ``{ready file: followers}`` of every hub of the run.
    control_readers : int
        Readers of every control besides the plant and the recorder (the live view in
        lockstep: without it a follower's first control could go out before its writer
        had matched the view's reader, one per-step message lost to the view).
    """

    def __init__(self, start: Path, N: int, recorder: Path | None,
                 hubs: dict[Path, int], control_readers: int = 0) -> None:
        self.start, self.recorder, self.hubs = Path(start), recorder, dict(hubs)
        self.topics = set(network_topics(N))
        # of a control: the plant, the recorder and the other expected readers
        self.readers = 1 + (recorder is not None) + int(control_readers)
        self.done = False

    def missing(self) -> list[str]:
        """What the other sides still lack, in words (empty: the plant may start)."""
        out = []
        if self.recorder is not None:
            state = read_json(self.recorder)
            have = set() if state is None else {relative_topic(t)
                                                for t in state.get("matched", [])}
            lack = sorted(self.topics - have, key=_topic_order)
            if lack:
                out.append(f"the recorder has not matched {len(lack)} topics "
                           f"({', '.join(lack[:3])}{', ...' if len(lack) > 3 else ''})")
        for path, n in self.hubs.items():
            m = read_json(path)
            if m is None:
                out.append(f"{path.stem}: no ready file yet")
            elif m.get("configured") != n or m.get("inputs_unmatched") != 0 or \
                    m.get("control_readers_min", -1) < self.readers:
                out.append(f"{path.stem}: {m.get('configured')}/{n} configured, "
                           f"{m.get('inputs_unmatched')} inputs unmatched, control writers "
                           f"matched by {m.get('control_readers_min')} readers at least "
                           f"(of {self.readers})")
        return out

    def poll(self) -> bool:
        """Write the start file if nothing is missing (once); True once it is written."""
        if not self.done and not self.missing():
            write_json_atomic(self.start, {"start": True, "wall_time": time.time()})
            self.done = True
        return self.done


def _topic_order(topic: str) -> tuple:
    """Sort key: rho and clock first, then by agent id (for the first topics a message names)."""
    parsed = parse_topic(topic)
    if parsed is None or parsed[1] is None:
        return (0, 0, topic not in (RHO, CLOCK), topic)
    return (1, parsed[1], parsed[2], topic)
