# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Bags of live runs: read, repair and reconstruct a recorded run in pure Python (rosbags).

A run bag is a rosbag2 directory (``metadata.yaml`` and MCAP or sqlite3 storage) holding
the topics of the live network: ``gain_schedule`` (lpv_msgs/GainSchedule), ``rho``
(SchedulingParameter), ``agent_<i>/state`` for i = 0..N (AgentState), ``agent_<i>/control``
for i = 1..N (ControlInput) and ``clock``.  Topics are found by name (in any one
namespace) and type, and messages are decoded with the definitions stored in the bag, so a
bag of ``lpv_bringup``'s recorder and one of ``ros2 bag record`` read the same way.  Types
without a stored definition come from the rosbags Jazzy store and from the ``.msg`` files
of the installed lpv_msgs package (found through the ament index).

* :func:`make_typestore`: the Jazzy typestore with lpv_msgs (and other packages) added.
* :func:`read_bag`: the recorded run as arrays (:class:`BagRun`).
* :func:`reconstruct`: the run as a :class:`~lpv_core.simulate.SimResult` and its cost J,
  recomputed step by step with the plant's own integrator (:meth:`CoupledPlant.step`) from
  the recorded x_k and u_k, which gives the live J of a lockstep run to rounding.
* :func:`scan_mcap` and :func:`repair_bag`: a bag cut short (recorder killed, no
  ``metadata.yaml``, MCAP without summary) is rebuilt from every complete chunk.

Nothing here imports rclpy.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import struct
import tempfile
from binascii import crc32
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import LPVError

__all__ = ["MSG_PACKAGE", "LPV_TYPES", "BagRun", "McapScan", "msg_dir", "make_typestore",
           "add_msg_types", "classify_topic", "read_bag", "reconstruct", "run_summary",
           "scan_mcap", "repair_bag"]

#: The interface package of the network.
MSG_PACKAGE = "lpv_msgs"
#: role -> ROS type of the network's topics.
LPV_TYPES = {
    "gain_schedule": "lpv_msgs/msg/GainSchedule",
    "rho": "lpv_msgs/msg/SchedulingParameter",
    "state": "lpv_msgs/msg/AgentState",
    "control": "lpv_msgs/msg/ControlInput",
    "clock": "rosgraph_msgs/msg/Clock",
}
MCAP_MAGIC = b"\x89MCAP0\r\n"
_AGENT_TOPIC = re.compile(r"(?P<ns>.*)/agent_(?P<id>\d+)/(?P<kind>state|control)")
_PLAIN_TOPIC = re.compile(r"(?P<ns>.*)/(?P<kind>rho|gain_schedule|clock)")
_REPAIR_HINT = "repair it with `lpv analyze --repair {path}`"


def _oneline(exc: BaseException, limit: int = 300) -> str:
    """An exception's text on one line (YAML and parser errors span several)."""
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _rosbags():
    """Import rosbags' reader, writer and typesys, or fail with one line."""
    try:
        from rosbags import rosbag2, typesys
    except ImportError:
        raise LPVError("reading bags needs the rosbags package (pip install rosbags==0.11.9, "
                       "pinned in requirements/ros-jazzy.txt)") from None
    return rosbag2, typesys


# ---------------------------------------------------------------------------------------
# types
# ---------------------------------------------------------------------------------------
def msg_dir(package: str) -> Path | None:
    """The installed ``share/<package>/msg`` folder of an interface package, or None.

    Parameters
    ----------
    package : str
        ROS package name, e.g. ``lpv_msgs``.

    Returns
    -------
    Path or None
        Found with ``ament_index_python`` when it is installed, else by the same rule on
        ``AMENT_PREFIX_PATH`` (the first prefix whose ament index lists the package).
    """
    share = None
    try:
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_share_directory,
        )
    except ImportError:
        for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
            marker = Path(prefix, "share", "ament_index", "resource_index", "packages", package)
            if prefix and marker.is_file():
                share = Path(prefix, "share", package)
                break
    else:
        try:
            share = Path(get_package_share_directory(package))
        except (PackageNotFoundError, ValueError):
            share = None
    if share is None or not (share / "msg").is_dir():
        return None
    return share / "msg"


def add_msg_types(typestore, package: str, directory: str | Path) -> list[str]:
    """Register every ``.msg`` file of ``directory`` as ``<package>/msg/<stem>``.

    Parameters
    ----------
    typestore : rosbags.typesys.store.Typestore
        Store to extend (in place).
    package : str
        Package the messages belong to.
    directory : str or Path
        Folder with the ``.msg`` files.

    Returns
    -------
    list of str
        The type names registered.

    Raises
    ------
    LPVError
        If a file does not parse or conflicts with a type already in the store.
    """
    _, typesys = _rosbags()
    types: dict = {}
    names = []
    for path in sorted(Path(directory).glob("*.msg")):
        name = f"{package}/msg/{path.stem}"
        try:
            types.update(typesys.get_types_from_msg(path.read_text(encoding="utf-8"), name))
        except typesys.TypesysError as exc:
            raise LPVError(f"{path}: {_oneline(exc)}") from None
        names.append(name)
    try:
        typestore.register(types)
    except typesys.TypesysError as exc:
        raise LPVError(f"{directory}: {_oneline(exc)}") from None
    return names


def make_typestore(packages: tuple[str, ...] = (MSG_PACKAGE,), required: bool = False):
    """The rosbags Jazzy typestore plus the installed ``.msg`` files of ``packages``.

    Parameters
    ----------
    packages : tuple of str, optional
        Interface packages to add (default: lpv_msgs).
    required : bool, optional
        Raise if a package is not installed (default: skip it).

    Returns
    -------
    rosbags.typesys.store.Typestore
        A new store (rosbags' ``Stores.ROS2_JAZZY`` with the packages registered).

    Raises
    ------
    LPVError
        If ``required`` and a package's ``msg`` folder is not found.
    """
    _, typesys = _rosbags()
    store = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    for pkg in packages:
        d = msg_dir(pkg)
        if d is None:
            if required:
                raise LPVError(f"the message package {pkg} is not installed (no share/{pkg}/msg "
                               "on AMENT_PREFIX_PATH): build the workspace and `source "
                               "tools/ros_env.sh`")
            continue
        add_msg_types(store, pkg, d)
    return store


def _types_from_definition(msgtype: str, fmt: str, text: str) -> dict:
    """Parse a stored message definition (ros2msg, possibly with dependencies, or IDL)."""
    _, typesys = _rosbags()
    if fmt == "msg":
        return typesys.get_types_from_msg(text, msgtype)
    sep = "=" * 80 + "\n"
    types: dict = {}
    if text.startswith(f"{sep}IDL: "):
        for part in text.split(sep)[1:]:
            types.update(typesys.get_types_from_idl(part.split("\n", 1)[1]))
    else:
        types.update(typesys.get_types_from_idl(text))
    return types


def _bag_typestore(connections, path: Path, warnings: list) -> tuple:
    """A typestore for the connections, and the types it cannot decode.

    The bag's own definitions come first, then the Jazzy store and the installed lpv_msgs.
    """
    _, typesys = _rosbags()
    stored: dict = {}
    undefined = set()
    for c in connections:
        fmt = c.msgdef.format.name.lower()
        if fmt in ("msg", "idl") and c.msgdef.data.strip():
            try:
                stored.update(_types_from_definition(c.msgtype, fmt, c.msgdef.data))
            except (typesys.TypesysError, IndexError, ValueError) as exc:
                warnings.append(f"{c.topic}: stored definition of {c.msgtype} does not "
                                f"parse ({_oneline(exc)}); using the installed one")
                undefined.add(c.msgtype)
        else:
            undefined.add(c.msgtype)
    if undefined - set(stored):
        store = make_typestore()
        try:
            store.register(dict(stored))
        except typesys.TypesysError as exc:
            raise LPVError(f"{path}: {_oneline(exc)}") from None
    else:
        store = typesys.get_typestore(typesys.Stores.EMPTY)
        store.register(stored)
    missing = {c.msgtype for c in connections if c.msgtype not in store.fielddefs}
    for c in connections:
        if c.msgtype in missing or not c.digest:
            continue
        have = store.hash_rihs01(c.msgtype)
        if have != c.digest:
            msg = (f"{path}: topic {c.topic}: type {c.msgtype} hash {c.digest} differs from "
                   f"the definition used ({have})")
            if c.msgtype in stored:
                warnings.append(msg)
            else:
                raise LPVError(msg + ": the installed package does not match the bag")
    return store, missing


# ---------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------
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
    m = _AGENT_TOPIC.fullmatch(name)
    if m:
        return m["ns"], m["kind"], int(m["id"])
    m = _PLAIN_TOPIC.fullmatch(name)
    if m:
        return m["ns"], m["kind"], None
    return None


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


def _qos_dump(profiles) -> list[dict]:
    out = []
    for q in profiles:
        out.append({"history": q.history.name.lower(), "depth": int(q.depth),
                    "reliability": q.reliability.name.lower(),
                    "durability": q.durability.name.lower()})
    return out


def _open_reader(path: Path):
    """Open a rosbag2 directory with rosbags, mapping every failure to one line."""
    rosbag2, _ = _rosbags()
    if not path.exists():
        raise LPVError(f"{path}: no such file or directory")
    if not path.is_dir():
        raise LPVError(f"{path}: not a bag (a rosbag2 bag is a directory with metadata.yaml)")
    if not (path / "metadata.yaml").is_file():
        if any(path.glob("*.mcap")):
            raise LPVError(f"{path}: bag was not finalized (no metadata.yaml: the recorder was "
                           f"killed?); " + _REPAIR_HINT.format(path=path))
        raise LPVError(f"{path}: not a bag (no metadata.yaml)")
    reader = rosbag2.Reader(path)
    try:
        reader.open()
    except rosbag2.ReaderError as exc:
        text = _oneline(exc)
        if "magic" in text.lower() or "truncated" in text.lower() or "footer" in text.lower():
            raise LPVError(f"{path}: storage file is incomplete ({text}); "
                           + _REPAIR_HINT.format(path=path)) from None
        raise LPVError(f"{path}: not a readable bag: {text}") from None
    except Exception as exc:  # a malformed metadata.yaml surfaces as many error types
        raise LPVError(f"{path}: not a readable bag: {type(exc).__name__}: "
                       f"{_oneline(exc)}") from None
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
        raise LPVError(f"{path}: no agent_<i>/state topics of type {LPV_TYPES['state']} "
                       "in the bag")
    if len(spaces) > 1:
        raise LPVError(f"{path}: topics of several networks ({', '.join(s or '/' for s in spaces)}"
                       "): choose one with --namespace")
    return spaces[0]


def _warn_once(warnings: list, text: str) -> None:
    if text not in warnings:
        warnings.append(text)


def _time_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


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
    reader = _open_reader(path)
    try:
        conns = list(reader.connections)
        messages: dict[str, int] = {}
        qos: dict[str, list] = {}
        for c in conns:
            messages[c.topic] = messages.get(c.topic, 0) + int(c.msgcount)
            profiles = getattr(c.ext, "offered_qos_profiles", None) or []
            if profiles and c.topic not in qos:
                qos[c.topic] = _qos_dump(profiles)
        found: dict = {}
        for c in conns:
            cl = classify_topic(c.topic)
            if cl is None:
                continue
            want = LPV_TYPES[cl[1]]
            if c.msgtype != want:
                warnings.append(f"{c.topic} has type {c.msgtype}, expected {want}: ignored")
                continue
            found.setdefault(cl, []).append(c)
        ns = _pick_namespace(found, namespace, path)
        chosen = {}
        root_clock = (ns, "clock", None) not in found
        for (cns, role, i), cs in found.items():
            if cns == ns or (role == "clock" and cns == "" and root_clock):
                chosen.update({c.id: (role, i) for c in cs})
        use = [c for c in conns if c.id in chosen]
        store, missing = _bag_typestore(use, path, warnings)
        if missing:
            raise LPVError(f"{path}: cannot decode type(s) {', '.join(sorted(missing))}: the bag "
                           "stores no definition and the package is not installed")
        states: dict[int, dict[int, np.ndarray]] = {}
        stamps: dict[int, int] = {}
        controls: dict[int, dict[int, np.ndarray]] = {}
        rho: dict[int, tuple[float, float]] = {}
        schedule = None
        t_first = t_last = None
        for c, t, raw in reader.messages(connections=use):
            t_first = t if t_first is None else min(t_first, t)
            t_last = t if t_last is None else max(t_last, t)
            role, i = chosen[c.id]
            if role == "clock":
                continue
            try:
                msg = store.deserialize_cdr(raw, c.msgtype)
            except Exception as exc:  # rosbags raises several types on a bad payload
                raise LPVError(f"{path}: topic {c.topic}: message does not decode as "
                               f"{c.msgtype} ({type(exc).__name__}: {_oneline(exc)})") from None
            if role == "state":
                if int(msg.id) != i:
                    _warn_once(warnings, f"{c.topic}: messages with another agent's id "
                                         f"({msg.id}) ignored")
                    continue
                k = int(msg.step)
                row = states.setdefault(k, {})
                if i not in row:
                    row[i] = np.asarray(msg.x, dtype=float).copy()
                    stamps.setdefault(k, _time_ns(msg.stamp))
            elif role == "control":
                if int(msg.id) != i:
                    _warn_once(warnings, f"{c.topic}: messages with another agent's id "
                                         f"({msg.id}) ignored")
                    continue
                controls.setdefault(int(msg.step), {}).setdefault(
                    i, np.asarray(msg.u, dtype=float).copy())
            elif role == "rho":
                rho.setdefault(int(msg.step), (float(msg.rho), float(msg.rho_dot)))
            elif role == "gain_schedule":
                schedule = {k: getattr(msg, k) for k in (
                    "scenario", "scenario_hash", "n", "p", "num_followers", "rho_min", "rho_max",
                    "mode", "rho_dot_max", "performance_bound", "table_rel_error")}
                schedule["design_points"] = [float(v) for v in msg.design_points]
                schedule["corner_points"] = [float(v) for v in msg.corner_points]
                schedule["agents"] = [{"id": int(a.id), "neighbors": [int(j) for j in a.neighbors],
                                       "pinned": bool(a.pinned)} for a in msg.agents]
                for k in ("n", "p", "num_followers"):
                    schedule[k] = int(schedule[k])
                for k in ("rho_min", "rho_max", "rho_dot_max", "performance_bound",
                          "table_rel_error"):
                    schedule[k] = float(schedule[k])
    finally:
        reader.close()
    storage = "sqlite3" if any(path.glob("*.db3")) else "mcap"
    ids_seen = {i for row in states.values() for i in row}
    if not ids_seen:
        raise LPVError(f"{path}: the agent_<i>/state topics hold no messages")
    if schedule is not None:
        N = schedule["num_followers"]
    else:
        N = max(ids_seen)
    want_ids = set(range(N + 1))
    full = sorted(k for k, row in states.items() if want_ids <= set(row))
    partial = sorted(k for k, row in states.items() if not want_ids <= set(row))
    if not full:
        raise LPVError(f"{path}: no step has the states of all {N + 1} agents (0..{N})")
    dims = {v.size for k in full for v in states[k].values()}
    if len(dims) != 1:
        raise LPVError(f"{path}: states of different lengths {sorted(dims)}")
    n = dims.pop()
    if schedule is not None and schedule["n"] != n:
        raise LPVError(f"{path}: states have {n} components but the schedule says n = "
                       f"{schedule['n']}")
    X = np.array([[states[k][i] for i in range(N + 1)] for k in full])
    p = schedule["p"] if schedule is not None else None
    U: dict[int, np.ndarray] = {}
    follower_ids = set(range(1, N + 1))
    for k, row in controls.items():
        if not follower_ids <= set(row):
            continue
        sizes = {row[i].size for i in follower_ids}
        if p is None:
            p = sizes.pop() if len(sizes) == 1 else None
        if p is None or sizes != {p}:
            raise LPVError(f"{path}: step {k}: controls of lengths {sorted(sizes)}")
        Uk = np.zeros((N + 1, p))
        for i in follower_ids:
            Uk[i] = row[i]
        U[k] = Uk
    if p is None:
        p = 1
        warnings.append("no step has the controls of every follower")
    agent_u = {i: {k: row[i] for k, row in controls.items() if i in row and row[i].size == p}
               for i in follower_ids}
    duration = (t_last - t_first) * 1e-9 if t_first is not None else 0.0
    return BagRun(path, storage, ns, messages, qos, duration, schedule, N, n, p,
                  np.array(full, dtype=np.int64), np.array([stamps[k] for k in full],
                                                           dtype=np.int64),
                  X, U, rho, partial, warnings, agent_u)


# ---------------------------------------------------------------------------------------
# reconstruction
# ---------------------------------------------------------------------------------------
def _period(run: BagRun, period: float | None, nominal: float) -> float:
    """The period from the state stamps (whole ns); the scenario's h when they agree."""
    if period:
        return float(period)
    k, s = run.state_steps, run.stamps
    if k.size >= 2:
        dk = np.diff(k)
        ds = np.diff(s)
        per = ds[dk > 0] / dk[dk > 0]
        if per.size and np.median(per) > 0:
            h = round(float(np.median(per))) / 1e9
            return float(nominal) if abs(h - nominal) < 1e-9 else h
    raise LPVError(f"{run.path}: cannot tell the control period from fewer than two steps: "
                   "pass --period")


def reconstruct(run: BagRun, scenario=None, uncertainty: str | None = None,
                seed: int | None = None, period: float | None = None):
    """The recorded run as a SimResult, with J recomputed by the plant's integrator.

    For every step k with the states x_k and every follower's u_k recorded, the step cost
    is ``CoupledPlant(sc).step(t_k, X_k, U_k, h)[1]`` (e'Qe integrated with the state by
    RK4, plus u'Ru h), summed in step order as the plant node does: in lockstep this is
    the live J to rounding.  The same step also predicts x_{k+1}, compared with the
    recorded one (``state_residual_max``).

    Parameters
    ----------
    run : BagRun
        From :func:`read_bag`.
    scenario : Scenario or str or Path, optional
        The scenario (object, built-in name or YAML path); default: the gain schedule's
        scenario name.  Its content hash must match the schedule's.
    uncertainty : str, optional
        Delta(t) model the plant was run with when it overrode the scenario's
        ('nominal', 'constant' or 'random'), as the plant's ``uncertainty`` parameter.
    seed : int, optional
        Seed of the random model (with ``uncertainty``).
    period : float, optional
        Control period h [s]; default: from consecutive state stamps.

    Returns
    -------
    result : SimResult
        ``kind`` 'bag'; t = k h on the recorded steps, X, U (held over steps without
        controls; the last row repeats the previous one), dX from the plant model, J.
    info : dict
        ``J``, ``J_steps`` (steps summed), ``complete`` (every step 0..K-1 has all states
        and every follower's input of that step), ``missing_steps`` (without all states),
        ``held_steps`` (some input held from an earlier step, as a realtime plant does:
        J is then approximate), ``first_step``, ``last_step``, ``period``,
        ``state_residual_max``, ``rho_residual_max``, ``stamp_residual_ns``, ``scenario``
        and ``scenario_hash``.

    Raises
    ------
    LPVError
        If no scenario is known, the scenario does not load, its hash differs from the
        schedule's, or the dimensions differ from the bag's.
    """
    from .model import CoupledPlant, DeltaSchedule
    from .scenario import Scenario, load_scenario
    from .simulate import SimResult

    sched = run.schedule
    if scenario is None:
        if sched is None:
            raise LPVError(f"{run.path}: the bag has no gain_schedule message: name the "
                           "scenario with --scenario")
        try:
            sc = load_scenario(sched["scenario"])
        except LPVError as exc:
            raise LPVError(f"{run.path}: the schedule's scenario {sched['scenario']!r} does "
                           f"not load ({exc}): pass its YAML file with --scenario") from None
    else:
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if sched is not None and sc.content_hash() != sched["scenario_hash"]:
        raise LPVError(f"{run.path}: scenario {sc.name} (hash {sc.content_hash()[:12]}) is not "
                       f"the one the run's schedule was made for (hash "
                       f"{sched['scenario_hash'][:12]}, scenario {sched['scenario']!r})")
    if (sc.N, sc.n) != (run.N, run.n) or (run.controls and sc.p != run.p):
        raise LPVError(f"{run.path}: bag has N = {run.N}, n = {run.n}, p = {run.p}; scenario "
                       f"{sc.name} has N = {sc.N}, n = {sc.n}, p = {sc.p}")
    h = _period(run, period, sc.simulation["period"])
    delta = (DeltaSchedule(sc, model=uncertainty, seed=seed) if uncertainty
             else DeltaSchedule(sc))
    plant = CoupledPlant(sc, delta)
    steps = [int(k) for k in run.state_steps]
    index = {k: j for j, k in enumerate(steps)}
    J = 0.0
    summed = []
    resid = 0.0
    # the last step the plant published (a state of it may have been lost: partial step)
    last = max([steps[-1], *run.partial_steps])
    U_of = _held_inputs(run, sc.p, steps[0], last)
    held_steps = 0
    for k in range(steps[0], last):
        if k not in index:
            continue
        Uk, exact = U_of[k]
        held_steps += not exact
        X1, dJ = plant.step(k * h, run.X[index[k]], Uk, h)
        J += dJ
        summed.append(k)
        if k + 1 in index:
            scale = max(1.0, float(np.abs(run.X[index[k + 1]]).max()))
            resid = max(resid, float(np.abs(X1 - run.X[index[k + 1]]).max()) / scale)
    missing = sorted(set(range(0, last)) - set(summed))
    t = np.array(steps, dtype=float) * h
    U = np.array([U_of[k][0] for k in steps])
    dX = np.array([plant.rhs(tk, Xk, Uk) for tk, Xk, Uk in zip(t, run.X, U)])
    rho_res = max((abs(r - float(sc.rho.value(k * h))) for k, (r, _rd) in run.rho.items()),
                  default=None)
    stamp_res = int(np.abs(run.stamps - np.round(run.state_steps * h * 1e9)).max())
    mode = sched["mode"] if sched is not None else "unknown"
    res = SimResult("bag", mode, t, run.X, U, dX, float(J), h, sc.simulation["headway"])
    info = {
        "J": float(J), "J_steps": len(summed),
        "complete": not missing and steps[0] == 0 and not held_steps,
        "held_steps": held_steps,
        "missing_steps": _ranges(missing), "first_step": steps[0], "last_step": last,
        "period": h, "sim_duration": (last - steps[0]) * h,
        "state_residual_max": resid, "rho_residual_max": rho_res,
        "stamp_residual_ns": stamp_res, "scenario": sc.name,
        "scenario_hash": sc.content_hash(), "uncertainty": delta.u["model"],
    }
    return res, info


def _held_inputs(run: BagRun, p: int, first: int, last: int) -> dict:
    """Step k -> (U_k, exact) for k in [first, last], as the plant holds them.

    A step with every follower's u of that step is exact (lockstep); otherwise each u_i is
    the newest one recorded for a step <= k (zero before the first), as the realtime
    plant applies its latest input, which is then an approximation of what it used.
    """
    N = run.N
    cur = np.zeros((N + 1, p))
    for i, byk in run.agent_controls.items():
        before = [k for k in byk if k < first]
        if before:
            cur[i] = byk[max(before)]
    out = {}
    for k in range(first, last + 1):
        if k in run.controls:
            cur = run.controls[k].copy()
            out[k] = (run.controls[k], True)
            continue
        for i, byk in run.agent_controls.items():
            if k in byk:
                cur[i] = byk[k]
        out[k] = (cur.copy(), False)
    return out


def _ranges(ks: list[int]) -> list:
    """Compress sorted ints into [a, b] ranges (single values stay ints)."""
    out: list = []
    for k in ks:
        if out and isinstance(out[-1], list) and out[-1][1] == k - 1:
            out[-1][1] = k
        elif out and isinstance(out[-1], int) and out[-1] == k - 1:
            out[-1] = [out[-1], k]
        else:
            out.append(k)
    return out


def run_summary(run: BagRun, res, info: dict) -> dict:
    """The scalar figures of one recorded run (the per-run part of ``analysis.json``).

    Parameters
    ----------
    run : BagRun
        The bag's content.
    res : SimResult
        From :func:`reconstruct`.
    info : dict
        From :func:`reconstruct`.

    Returns
    -------
    dict
        ``bag``, ``mode``, ``J``, ``rel_distance_min``/``max``, ``max_abs_u``,
        ``control_jumps`` (follower id -> largest |u_i(t_{k+1}) - u_i(t_k)| over recorded
        consecutive steps), ``messages``, ``duration``, ``qos``, the reconstruction
        ``info`` and, when a ``run.json`` of ``lpv run`` sits beside the bag, ``J_live``
        and ``J_live_rel_diff``.
    """
    rd = res.rel_distance
    ks = sorted(run.controls)
    jumps = {}
    for i in range(1, run.N + 1):
        best = 0.0
        for a, b in zip(ks[:-1], ks[1:]):
            if b == a + 1:
                best = max(best, float(np.abs(run.controls[b][i] - run.controls[a][i]).max()))
        jumps[str(i)] = best
    max_u = max((float(np.abs(u[1:]).max()) for u in run.controls.values()), default=0.0)
    out = {
        "bag": str(run.path), "storage": run.storage, "namespace": run.namespace or "/",
        "mode": res.mode, "J": res.J,
        "rel_distance_min": float(rd.min()), "rel_distance_max": float(rd.max()),
        "max_abs_u": max_u, "control_jumps": jumps,
        "messages": dict(sorted(run.messages.items())), "duration": run.duration,
        "qos": run.qos, "steps": info["last_step"] - info["first_step"],
        "final_error_norm": float(np.linalg.norm(res.errors[-1])),
        "schedule": None if run.schedule is None else {
            k: v for k, v in run.schedule.items() if k != "agents"},
        **{k: v for k, v in info.items() if k != "J"},
        "partial_steps": _ranges(run.partial_steps), "warnings": list(run.warnings),
    }
    live = run.path.parent / "run.json"
    if live.is_file():
        try:
            rj = json.loads(live.read_text())
            if str(rj.get("bag", "")) and Path(rj["bag"]).name == run.path.name and \
                    rj.get("J_live") is not None:
                out["J_live"] = float(rj["J_live"])
                out["J_live_rel_diff"] = abs(res.J - out["J_live"]) / max(abs(out["J_live"]),
                                                                         1e-300)
        except (ValueError, OSError, TypeError):
            pass
    if info["state_residual_max"] > 1e-9:
        out["warnings"].append(
            f"recorded states differ from the plant model by up to "
            f"{info['state_residual_max']:.3g} (relative): another Delta(t) model "
            "(--uncertainty/--seed) or realtime timing? J is then not the live J")
    if info["missing_steps"] or info["first_step"]:
        out["warnings"].append("the bag misses steps (see missing_steps): J covers only the "
                               "recorded ones")
    if info["held_steps"]:
        out["warnings"].append(f"{info['held_steps']} steps lack some follower's input of that "
                               "step (realtime timing or lost messages): the newest earlier "
                               "input was held, so J approximates the live J")
    return out


# ---------------------------------------------------------------------------------------
# MCAP scan and repair
# ---------------------------------------------------------------------------------------
@dataclass
class McapScan:
    """What :func:`scan_mcap` recovered from one MCAP file.

    Attributes
    ----------
    schemas : dict
        Schema id -> (name, encoding, data).
    channels : dict
        Channel id -> (schema id, topic, message encoding, metadata dict).
    messages : list
        (log time [ns], channel id, payload bytes) of every message in a complete chunk
        (or outside chunks), in file order.
    chunks : int
        Complete chunks read.
    finalized : bool
        The file ends with a footer (it was closed properly).
    dropped_bytes : int
        Bytes after the last complete record (a chunk cut by the kill).
    """

    schemas: dict = field(default_factory=dict)
    channels: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    chunks: int = 0
    finalized: bool = False
    dropped_bytes: int = 0


class _Buf:
    """Little-endian cursor over one record's bytes."""

    def __init__(self, data: bytes | memoryview) -> None:
        self.d = memoryview(data)
        self.i = 0

    def u16(self) -> int:
        (v,) = struct.unpack_from("<H", self.d, self.i)
        self.i += 2
        return v

    def u32(self) -> int:
        (v,) = struct.unpack_from("<I", self.d, self.i)
        self.i += 4
        return v

    def u64(self) -> int:
        (v,) = struct.unpack_from("<Q", self.d, self.i)
        self.i += 8
        return v

    def raw(self, size: int) -> bytes:
        if self.i + size > len(self.d):
            raise ValueError("record field runs past its record")
        v = bytes(self.d[self.i:self.i + size])
        self.i += size
        return v

    def string(self) -> str:
        return self.raw(self.u32()).decode("utf-8")

    def rest(self) -> bytes:
        v = bytes(self.d[self.i:])
        self.i = len(self.d)
        return v


def _records(data: memoryview, pos: int):
    """Yield (opcode, body) of the complete records from ``pos``; then the end offset."""
    end = len(data)
    while pos + 9 <= end:
        op = data[pos]
        (size,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + size > end:
            break
        yield op, data[pos + 9:pos + 9 + size]
        pos += 9 + size
    yield None, pos


def _decompress(data: bytes, compression: str, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd  # Python 3.14
        except ImportError:
            from backports import zstd
        return zstd.decompress(data)
    if compression == "lz4":
        from lz4.frame import decompress

        return decompress(data)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _take(scan: McapScan, op: int, body) -> None:
    """Keep a schema, channel or message record."""
    b = _Buf(body)
    if op == 0x03:
        sid = b.u16()
        scan.schemas[sid] = (b.string(), b.string(), b.raw(b.u32()).decode("utf-8"))
    elif op == 0x04:
        cid, sid = b.u16(), b.u16()
        topic, enc = b.string(), b.string()
        meta = _Buf(b.raw(b.u32()))
        md = {}
        while meta.i < len(meta.d):
            key = meta.string()
            md[key] = meta.string()
        scan.channels[cid] = (sid, topic, enc, md)
    elif op == 0x05:
        cid = b.u16()
        b.u32()  # sequence
        log_time = b.u64()
        b.u64()  # publish time
        scan.messages.append((log_time, cid, b.rest()))


def scan_mcap(path: str | Path) -> McapScan:
    """Read every complete record of an MCAP file, also one cut short by a kill.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.

    Returns
    -------
    McapScan
        Schemas, channels and the messages of every complete chunk; a chunk whose bytes
        are cut, whose checksum fails or that does not decompress ends the scan.

    Raises
    ------
    LPVError
        If the file does not start with the MCAP magic.
    """
    data = memoryview(Path(path).read_bytes())
    if bytes(data[:8]) != MCAP_MAGIC:
        raise LPVError(f"{path}: not an MCAP file")
    scan = McapScan()
    pos = 8
    for op, body in _records(data, 8):
        if op is None:
            pos = body
            break
        if op == 0x02:
            scan.finalized = True
            pos = len(data)
            break
        if op == 0x06:
            try:
                b = _Buf(body)
                b.u64()
                b.u64()
                usize, crc = b.u64(), b.u32()
                compression = b.string()
                inner = _decompress(b.raw(b.u64()), compression, usize)
                if len(inner) != usize or (crc and crc32(inner) != crc):
                    raise ValueError("chunk checksum or size mismatch")
                kept = []
                sub = McapScan()
                for iop, ibody in _records(memoryview(inner), 0):
                    if iop is None:
                        if ibody != len(inner):
                            raise ValueError("chunk records cut short")
                        break
                    kept.append((iop, ibody))
                for iop, ibody in kept:
                    _take(sub, iop, ibody)
            except (ValueError, struct.error, UnicodeDecodeError, OSError):
                pos = len(data) - len(body) - 9
                break
            scan.schemas.update(sub.schemas)
            scan.channels.update(sub.channels)
            scan.messages.extend(sub.messages)
            scan.chunks += 1
        elif op in (0x03, 0x04, 0x05):
            try:
                _take(scan, op, body)
            except (ValueError, struct.error, UnicodeDecodeError):
                break
    scan.dropped_bytes = 0 if scan.finalized else max(0, len(data) - pos)
    return scan


def _rihs01(name: str, encoding: str, text: str) -> str:
    """The RIHS01 hash of a type from its stored definition."""
    _, typesys = _rosbags()
    store = typesys.get_typestore(typesys.Stores.EMPTY)
    fmt = "idl" if encoding in ("ros2idl", "omgidl") else "msg"
    store.register(_types_from_definition(name, fmt, text))
    return store.hash_rihs01(name)


def repair_bag(path: str | Path, backup: bool = True) -> dict:
    """Rebuild a bag that was not finalized (no ``metadata.yaml``, MCAP without summary).

    Every message of every complete chunk of the bag's MCAP file(s) is written to a new,
    finalized MCAP file (with the offered QoS profiles and type hashes of the channels)
    and a fresh ``metadata.yaml``; the cut file is kept as ``<name>.truncated`` (or
    deleted with ``backup=False``).  A bag that already reads is left alone.

    Parameters
    ----------
    path : str or Path
        The bag directory.
    backup : bool, optional
        Keep the original storage file(s) beside the repaired one (default True).

    Returns
    -------
    dict
        ``repaired`` (False when nothing had to be done), ``messages`` recovered,
        ``per_topic`` counts, ``chunks`` read, ``dropped_bytes`` (the cut tail) and
        ``backup`` (the kept files).

    Raises
    ------
    LPVError
        If ``path`` is not a directory with MCAP storage, or no type definition can be
        recovered.
    """
    rosbag2, typesys = _rosbags()
    path = Path(path)
    if not path.is_dir():
        raise LPVError(f"{path}: not a bag directory")
    files = sorted(path.glob("*.mcap"))
    if not files:
        if any(path.glob("*.db3")):
            raise LPVError(f"{path}: only MCAP bags can be repaired here (sqlite3 bag: use "
                           "`ros2 bag reindex` of a ROS 2 install)")
        raise LPVError(f"{path}: no .mcap file to repair")
    if (path / "metadata.yaml").is_file():
        try:
            _open_reader(path).close()
            return {"repaired": False, "bag": str(path), "messages": None}
        except LPVError:
            pass
    scans = [scan_mcap(f) for f in files]
    schemas, channels, msgs = {}, {}, []
    for j, s in enumerate(scans):  # ids are per file: make them unique across files
        for sid, v in s.schemas.items():
            schemas[(j, sid)] = v
        for cid, (sid, topic, enc, md) in s.channels.items():
            channels[(j, cid)] = ((j, sid), topic, enc, md)
        msgs.extend((t, (j, cid), d) for t, cid, d in s.messages)
    msgs.sort(key=lambda m: m[0])
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.repair-", dir=path.parent))
    new = tmp / path.name
    per_topic: dict[str, int] = {}
    try:
        with rosbag2.Writer(new, version=9,
                            storage_plugin=rosbag2.StoragePlugin.MCAP) as writer:
            conns = {}
            for key, (sid, topic, enc, md) in sorted(channels.items()):
                if sid not in schemas:
                    continue
                name, sencoding, text = schemas[sid]
                digest = md.get("topic_type_hash") or ""
                if not digest:
                    try:
                        digest = _rihs01(name, sencoding, text)
                    except (typesys.TypesysError, IndexError, ValueError) as exc:
                        raise LPVError(f"{path}: topic {topic}: stored definition of {name} "
                                       f"does not parse ({_oneline(exc)})") from None
                qos = []
                if md.get("offered_qos_profiles"):
                    from rosbags.rosbag2.metadata import parse_qos

                    try:
                        qos = parse_qos(md["offered_qos_profiles"])
                    except (rosbag2.ReaderError, KeyError, TypeError):
                        qos = []
                conns[key] = writer.add_connection(topic, name, msgdef=text, rihs01=digest,
                                                   serialization_format=enc or "cdr",
                                                   offered_qos_profiles=qos)
                per_topic.setdefault(topic, 0)
            count = 0
            for t, key, d in msgs:
                if key in conns:
                    writer.write(conns[key], t, d)
                    per_topic[conns[key].topic] += 1
                    count += 1
        kept = []
        for f in files:
            if backup:
                dst = f.with_name(f.name + ".truncated")
                f.replace(dst)
                kept.append(str(dst))
            else:
                f.unlink()
        for f in new.iterdir():
            if f.name != "metadata.yaml":
                f.replace(path / f.name)
        (new / "metadata.yaml").replace(path / "metadata.yaml")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return {"repaired": True, "bag": str(path), "messages": count, "per_topic": per_topic,
            "chunks": sum(s.chunks for s in scans),
            "dropped_bytes": sum(s.dropped_bytes for s in scans), "backup": kept}
