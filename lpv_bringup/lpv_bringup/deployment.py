# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""How the followers of a live run are spread over processes (``--agents-per-process``).

Every follower is its own node with only its neighbour subscriptions, whether it has a
process of its own (``agent_node``, as ``ros2 run agent_node agent_node`` starts it) or
shares one with others (``agent_group``: the same nodes on one executor, with one hub
subscription per topic), as ROS 2 composition puts several nodes in one process.

The default, ``auto``, fits the host (:func:`followers_per_process`): one process per
follower only where the cores the run may use (``os.sched_getaffinity``) leave one core
for each follower besides the plant and the recorder; otherwise the followers share as
many processes as there are cores beyond those two.  The floor benchmark
(bench/bench_floor.py: the same processes, topics and QoS doing no work) justifies it: on
2 cores at 200 Hz, one process per follower costs 1.1-2.0 cores for a network that does
nothing and misses its deadlines, while all 20 followers in one process cost 0.44-0.8
core.  Every DDS participant costs discovery and wake-ups whether it computes or not;
below one core per process, processes only add that cost.  docs/deployment.md has the
options.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from lpv_ros.topics import agent_node_name, hub_node_name

from . import netns
from .errors import RunError
from .processes import ProcessGroup, find_executable, remap_args

__all__ = ["AUTO", "MAX_AGENT_PROCESSES", "RESERVED_CORES", "usable_cores", "hub_ready_files",
           "followers_per_process", "start_agents", "managed_agent_nodes", "lifecycle_remap"]

#: ``--agents-per-process auto``: chosen from the host's cores.
AUTO = "auto"
#: Cores the rule leaves to the plant and the recorder (the gain server is idle once its
#: schedule is latched).
RESERVED_CORES = 2
#: Agent processes at most: with localhost discovery Fast DDS finds about 30 participants
#: per host (52 were measured not to match: bench/RESULTS.md).
MAX_AGENT_PROCESSES = 20


def usable_cores() -> int:
    """The cores this process (and the nodes it starts, which inherit it) may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no affinity on this platform
        return max(1, os.cpu_count() or 1)


def followers_per_process(N: int, requested: int | str = AUTO, hosts: int = 0,
                          cores: int | None = None) -> int:
    """How many followers share an agent process.

    The rule of ``auto`` (and of 0 without hosts): ``P = min(N, max(1, cores - 2))``
    agent processes, ``ceil(N / P)`` followers each, i.e. one process per follower only
    if ``cores >= N + 2`` (the plant and the recorder keep a core each), all followers in
    one process on 2 cores; never more than :data:`MAX_AGENT_PROCESSES` processes.

    Parameters
    ----------
    N : int
        Number of followers.
    requested : int or 'auto'
        ``--agents-per-process``: an explicit count (> 0) is kept as it is.
    hosts : int, optional
        ``--hosts K``: with hosts, ``auto`` and 0 mean one process per follower host (0).
    cores : int, optional
        The cores to fit (default :func:`usable_cores`).

    Returns
    -------
    int
        Followers per process (0: one process per follower host).
    """
    if requested not in (AUTO, 0):
        if not isinstance(requested, int) or requested < 0:
            raise RunError(f"--agents-per-process {requested!r}: expected auto or an "
                           "integer >= 0")
        return requested
    if hosts:
        return 0
    cores = usable_cores() if cores is None else cores
    processes = min(N, max(1, cores - RESERVED_CORES), MAX_AGENT_PROCESSES)
    return max(1, math.ceil(N / max(1, processes)))


def hub_ready_files(N: int, hosts: int, per_process: int, shared_inputs: bool,
                    reports: Path) -> dict[Path, int]:
    """``{ready file: followers}`` of the hub of every agent group :func:`start_agents` starts.

    A group has a hub (``agent_group --shared-inputs``) unless its followers have their
    own inputs or one process each; its hub writes ``<reports>/_agents_<lo>_<hi>.ready``
    (agent_node.agent_hub.hub_ready_file).
    """
    if not shared_inputs:
        return {}
    return {reports.resolve() / f"{hub_node_name(lo, hi)}.ready": hi - lo + 1
            for _host, lo, hi in netns.agent_groups(N, hosts, per_process)
            if not (lo == hi and per_process <= 1)}


def ros_section(params: list[str], remaps: dict) -> list[str]:
    """A ``--ros-args`` section of ``params`` and ``remaps`` (nothing if both are empty)."""
    words = [*params, *remap_args(remaps)]
    return ["--ros-args", *words] if words else []


def lifecycle_remap(node: str, suffix: str) -> dict[str, str]:
    """The remapping that gives ``node``'s ``change_state`` service the run's own name.

    Two networks on one domain have nodes of the same names: a request to
    ``/plant_sim/change_state`` would reach both, and the first answer (maybe the other's)
    would be taken.  ``lpv run`` renames the service of each of its managed nodes
    ``change_state<suffix>`` (a suffix of its own) and its manager calls that name.
    """
    if not suffix:
        return {}
    return {f"/{node}/change_state": f"/{node}/change_state{suffix}"}


def managed_agent_nodes(N: int, hosts: int, per_process: int) -> list[str]:
    """The managed node of every agent process :func:`start_agents` starts.

    A follower alone in its process is its own managed node ``agent_<i>``; the followers of
    an ``agent_group`` process are driven by its hidden node ``_agents_<lo>_<hi>``
    (:func:`lpv_ros.topics.hub_node_name`), which alone has the lifecycle services.
    """
    return [_managed_name(lo, hi, per_process)
            for _host, lo, hi in netns.agent_groups(N, hosts, per_process)]


def _managed_name(lo: int, hi: int, per_process: int) -> str:
    """The managed node of the agent process of followers lo..hi."""
    return agent_node_name(lo) if lo == hi and per_process <= 1 else hub_node_name(lo, hi)


def start_agents(group: ProcessGroup, N: int, hosts: int, per_process: int, gains: str,
                 executor: str, integrity: dict, reports: Path,
                 shared_inputs: bool = False, autostart: bool = True,
                 service_suffix: str = "") -> None:
    """Start one ``agent_node`` per follower, or ``agent_group`` processes of ``per_process``.

    Parameters
    ----------
    group : ProcessGroup
        The run's processes.
    N, hosts, per_process : int
        Followers, namespaced hosts (0: none) and followers per process.
    gains : str
        The gain mode (the nodes' ``mode`` parameter).
    executor : str
        Every node's executor.
    integrity : dict
        ``expected_hash``, ``expected_digest``, ``key_file`` ('' without a key) and,
        optionally, ``allow_unproven_gains`` (True only for ``--allow-unproven-gains``).
    reports : pathlib.Path
        Folder of the agents' end-of-run reports.
    shared_inputs : bool, optional
        Grouped followers share one hub subscription per topic.
    autostart : bool, optional
        False: the processes wait unconfigured for the lifecycle manager
        (:func:`managed_agent_nodes` names their managed nodes).
    service_suffix : str, optional
        The run's name for their ``change_state`` services (:func:`lifecycle_remap`).
    """
    unproven = bool(integrity.get("allow_unproven_gains"))
    params = {k: v for k, v in integrity.items() if k != "allow_unproven_gains"}
    if unproven:
        params["allow_unproven_gains"] = True
    for host, lo, hi in netns.agent_groups(N, hosts, per_process):
        remaps = lifecycle_remap(_managed_name(lo, hi, per_process), service_suffix)
        if lo == hi and per_process <= 1:  # one process per follower
            group.start(f"agent_{lo}", "agent", "agent_node", {
                "agent_id": lo, "mode": gains, "executor": executor,
                "report_file": str((reports / f"agent_{lo}.json").resolve()),
                **params, **({} if autostart else {"autostart": False})}, host=host or 0,
                remaps=remaps)
            continue
        cmd = [str(find_executable("agent_node", "agent_group")), "--ids", f"{lo}-{hi}",
               "--mode", gains, "--executor", executor,
               "--expected-hash", integrity["expected_hash"],
               "--expected-digest", integrity["expected_digest"],
               *(["--key-file", integrity["key_file"]] if integrity["key_file"] else []),
               *(["--allow-unproven-gains"] if unproven else []),
               "--report-dir", str(reports.resolve()),
               *(["--shared-inputs"] if shared_inputs else []),
               *ros_section([] if autostart else ["-p", "autostart:=false"], remaps)]
        group.start(f"agents_{lo}-{hi}", "agent", "agent_node", {}, host=host or 0, cmd=cmd)
