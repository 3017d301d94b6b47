# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Reading run bags with rosbags: the network's topics of a rosbag2 directory as arrays.

A run bag is a rosbag2 directory (``metadata.yaml`` and MCAP or sqlite3 storage) holding
the topics of the live network (:func:`lpv_ros.topics.network_topics`): ``gain_schedule``,
``rho``, ``clock``, ``agent_<i>/state`` for i = 0..N and ``agent_<i>/control`` for
i = 1..N.  Topics are found by name (in any one namespace,
:func:`lpv_core.topic_names.parse_topic`) and type, and messages are decoded with the
definitions stored in the bag, so a bag of ``lpv_recorder``'s recorder and one of ``ros2 bag
record`` read the same way; types without a stored definition come from
:func:`lpv_bag.bag_types.make_typestore` (the decoding is :mod:`lpv_bag.bag_decode`).
Nothing here imports rclpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags import rosbag2

from lpv_core.errors import LPVError
from lpv_core.topic_names import parse_topic

from .bag_decode import bag_typestore, control_arrays, decode_messages, state_arrays
from .bag_types import NETWORK_TYPES, oneline

__all__ = ["BagRun", "classify_topic", "open_reader", "read_bag", "REPAIR_HINT"]

#: How to repair an unfinalized bag (``{path}`` is the bag).
REPAIR_HINT = "repair it with `lpv analyze --repair {path}`"


def classify_topic(topic: str) -> tuple[str, str, int | None] | None:
    """The namespace, role and agent id of a network topic, or None for any other topic.

    Parameters
    ----------
    topic : str
        Topic name as stored in the bag (absolute, e.g. ``/ns/agent_3/state``).

    Returns
    -------
    tuple or None
        ``(namespace, role, id)`` with ``namespace`` '' for the root, ``role`` one of
        'state', 'control', 'rho', 'gain_schedule', 'clock' and ``id`` the agent index
        (None for the plain topics).
    """
    name = "/" + topic.lstrip("/")
    parsed = parse_topic(name)
    if parsed is None:
        return None
    ns, i, kind = parsed
    if ns and not (ns.startswith("/") and name.startswith(ns + "/")):
        return None  # e.g. ``/xagent_1/state``: not a topic of the network
    return ns, kind, i


@dataclass
class BagRun:
    """One recorded run: what :func:`read_bag` found in a bag.

    Attributes
    ----------
    path : Path
        The bag directory.
    storage : str
        'mcap' or 'sqlite3'.
    namespace : str
        Namespace of the network's topics ('' for the root).
    messages : dict
        Message count per topic (every topic of the bag).
    qos : dict
        Offered QoS profiles per topic, as stored in the metadata.
    duration : float
        Time from the first to the last message of the bag [s] (receive time).
    schedule : dict or None
        Fields of the (last) GainSchedule except the gain tables, or None.
    N, n, p : int
        Followers and the state and input dimensions.
    state_steps : ndarray
        Sorted step indices k with the state of every agent 0..N, shape (S,).
    stamps : ndarray
        Sim-time stamps [ns] of those states, shape (S,).
    X : ndarray
        The states of those steps, shape (S, N+1, n).
    controls : dict
        Step k -> (N+1, p) inputs (row 0 zero) for the steps with every follower's u.
    rho : dict
        Step k -> (rho, rho_dot).
    partial_steps : list of int
        Steps that have some but not all states.
    agent_controls : dict
        Follower id -> {step k: u_i}, every input recorded (also of incomplete steps).
    warnings : list of str
        Anything odd found while reading.
    schedule_wire : dict or None
        The last gain schedule's every field (:func:`lpv_core.wire.fields_from_message`,
        plain Python data: the tables and ``proof``), to check it against its proof.
    custom_data : dict
        The bag's ``metadata.yaml`` ``custom_data`` (the recorder stores the scenario the
        run's schedule carries there: :data:`SCENARIO_KEYS`).
    """

    path: Path
    storage: str
    namespace: str
    messages: dict
    qos: dict
    duration: float
    schedule: dict | None
    N: int
    n: int
    p: int
    state_steps: np.ndarray
    stamps: np.ndarray
    X: np.ndarray
    controls: dict
    rho: dict
    partial_steps: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    agent_controls: dict = field(default_factory=dict)
    schedule_wire: dict | None = None
    custom_data: dict = field(default_factory=dict)


def _qos_dump(profiles) -> list[dict]:
    """Offered QoS profiles as plain dicts of the policies that matter for replay."""
    out = []
    for q in profiles:
        out.append({"history": q.history.name.lower(), "depth": int(q.depth),
                    "reliability": q.reliability.name.lower(),
                    "durability": q.durability.name.lower()})
    return out


def open_reader(path: Path) -> rosbag2.Reader:
    """Open a rosbag2 directory with rosbags.

    Parameters
    ----------
    path : Path
        The bag directory.

    Returns
    -------
    rosbags.rosbag2.Reader
        The open reader (close it).

    Raises
    ------
    LPVError
        One line for every failure: no such path, not a bag, not finalized (with the
        repair command), storage incomplete, metadata that does not parse.
    """
    if not path.exists():
        raise LPVError(f"{path}: no such file or directory")
    if not path.is_dir():
        raise LPVError(f"{path}: not a bag (a rosbag2 bag is a directory with metadata.yaml)")
    if not (path / "metadata.yaml").is_file():
        if any(path.glob("*.mcap")):
            raise LPVError(f"{path}: bag was not finalized (no metadata.yaml: the recorder was "
                           f"killed?); " + REPAIR_HINT.format(path=path))
        raise LPVError(f"{path}: not a bag (no metadata.yaml)")
    reader = rosbag2.Reader(path)
    try:
        reader.open()
    except rosbag2.ReaderError as exc:
        text = oneline(exc)
        if "magic" in text.lower() or "truncated" in text.lower() or "footer" in text.lower():
            raise LPVError(f"{path}: storage file is incomplete ({text}); "
                           + REPAIR_HINT.format(path=path)) from None
        raise LPVError(f"{path}: not a readable bag: {text}") from None
    except Exception as exc:  # a malformed metadata.yaml surfaces as many error types
        raise LPVError(f"{path}: not a readable bag: {type(exc).__name__}: "
                       f"{oneline(exc)}") from None
    return reader


def _pick_namespace(found: dict, namespace: str | None, path: Path) -> str:
    spaces = sorted({ns for (ns, role, _i) in found if role == "state"})
    if namespace is not None:
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        if ns not in spaces:
            raise LPVError(f"{path}: no agent_<i>/state topics in namespace {namespace!r} "
                           f"(found: {', '.join(s or '/' for s in spaces) or 'none'})")
        return ns
    if not spaces:
        raise LPVError(f"{path}: no agent_<i>/state topics of type {NETWORK_TYPES['state']} "
                       "in the bag")
    if len(spaces) > 1:
        raise LPVError(f"{path}: topics of several networks ({', '.join(s or '/' for s in spaces)}"
                       "): choose one with --namespace")
    return spaces[0]


def read_bag(path: str | Path, namespace: str | None = None) -> BagRun:
    """Read the network's topics of a bag into arrays.

    Parameters
    ----------
    path : str or Path
        rosbag2 directory (MCAP or sqlite3 storage).
    namespace : str, optional
        Namespace of the network when the bag holds several.

    Returns
    -------
    BagRun
        States grouped by step (only steps with every agent's state), the controls of the
        steps with every follower's input, rho per step and the last gain schedule.

    Raises
    ------
    LPVError
        One line: not a bag, an unfinalized bag (with the repair command), no state topics,
        types that cannot be decoded, or inconsistent dimensions.
    """
    path = Path(path)
    warnings: list[str] = []
    reader = open_reader(path)
    try:
        messages, qos, ns, decoded = _read_network(reader, namespace, path, warnings)
    finally:
        reader.close()
    states, stamps, controls, rho, (schedule, wire), t_first, t_last = decoded
    storage = "sqlite3" if any(path.glob("*.db3")) else "mcap"
    N, n, full, partial, X = state_arrays(states, schedule, path)
    p, U = control_arrays(controls, N, schedule["p"] if schedule is not None else None,
                           path, warnings)
    agent_u = {i: {k: row[i] for k, row in controls.items() if i in row and row[i].size == p}
               for i in range(1, N + 1)}
    duration = (t_last - t_first) * 1e-9 if t_first is not None else 0.0
    return BagRun(path, storage, ns, messages, qos, duration, schedule, N, n, p,
                  np.array(full, dtype=np.int64), np.array([stamps[k] for k in full],
                                                           dtype=np.int64),
                  X, U, rho, partial, warnings, agent_u, wire, _custom_data(path))


def _custom_data(path: Path) -> dict:
    """``custom_data`` of the bag's metadata.yaml (string pairs; empty if it has none)."""
    import yaml

    try:
        info = yaml.safe_load((path / "metadata.yaml").read_text()) or {}
        custom = info["rosbag2_bagfile_information"].get("custom_data") or {}
    except (OSError, yaml.YAMLError, KeyError, TypeError, AttributeError):
        return {}  # the reader opened it: a file without custom data, not an error here
    return {str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {}


def _read_network(reader, namespace: str | None, path: Path, warnings: list[str]) -> tuple:
    """Counts and QoS per topic, the network's namespace and its decoded messages."""
    conns = list(reader.connections)
    messages, qos = _topic_inventory(conns)
    found = _network_connections(conns, warnings)
    ns = _pick_namespace(found, namespace, path)
    chosen = _chosen_connections(found, ns)
    use = [c for c in conns if c.id in chosen]
    store, missing = bag_typestore(use, path, warnings)
    if missing:
        raise LPVError(f"{path}: cannot decode type(s) {', '.join(sorted(missing))}: the bag "
                       "stores no definition and the package is not installed")
    decoded = decode_messages(reader, use, chosen, store, path, warnings)
    return messages, qos, ns, decoded


def _topic_inventory(conns: list) -> tuple[dict[str, int], dict[str, list]]:
    """Message count and offered QoS profiles of every topic of the bag."""
    messages: dict[str, int] = {}
    qos: dict[str, list] = {}
    for c in conns:
        messages[c.topic] = messages.get(c.topic, 0) + int(c.msgcount)
        profiles = getattr(c.ext, "offered_qos_profiles", None) or []
        if profiles and c.topic not in qos:
            qos[c.topic] = _qos_dump(profiles)
    return messages, qos


def _network_connections(conns: list, warnings: list[str]) -> dict:
    """The connections of network topics of the expected type, by (namespace, role, id)."""
    found: dict = {}
    for c in conns:
        cl = classify_topic(c.topic)
        if cl is None:
            continue
        want = NETWORK_TYPES[cl[1]]
        if c.msgtype != want:
            warnings.append(f"{c.topic} has type {c.msgtype}, expected {want}: ignored")
            continue
        found.setdefault(cl, []).append(c)
    return found


def _chosen_connections(found: dict, ns: str) -> dict:
    """Connection id -> (role, id) of the namespace's topics (and the root clock if needed)."""
    chosen = {}
    root_clock = (ns, "clock", None) not in found
    for (cns, role, i), cs in found.items():
        if cns == ns or (role == "clock" and cns == "" and root_clock):
            chosen.update({c.id: (role, i) for c in cs})
    return chosen
