# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Message types of the network's bags: a rosbags typestore with the installed lpv_msgs.

The bag writer takes message definitions and type hashes from here, the reader decodes
with the definitions stored in the bag and falls back to these.  The ``.msg`` files are
found through the ament index (``ament_index_python``), so the types are exactly the
installed ones.  Nothing here imports rclpy.
"""

from __future__ import annotations

from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from rosbags import typesys
from rosbags.typesys.store import Typestore

from lpv_core.errors import LPVError

__all__ = ["MSG_PACKAGE", "NETWORK_TYPES", "SCENARIO_KEYS", "msg_dir", "add_msg_types",
           "make_typestore", "types_from_definition", "oneline"]

#: ``custom_data`` keys of a run bag's ``metadata.yaml`` (written by the recorder from the
#: gain schedule): the scenario's name, its hash and its effective configuration as
#: canonical JSON (:meth:`lpv_core.scenario.Scenario.to_mapping`), so that a bag is
#: analysed and replayed with no scenario file.
SCENARIO_KEYS = {"name": "lpv.scenario", "hash": "lpv.scenario_hash",
                 "scenario": "lpv.effective_scenario"}

#: The interface package of the network.
MSG_PACKAGE = "lpv_msgs"
#: Topic kind (:func:`lpv_core.topic_names.parse_topic`) -> ROS type of the network's topics.
NETWORK_TYPES = {
    "gain_schedule": "lpv_msgs/msg/GainSchedule",
    "rho": "lpv_msgs/msg/SchedulingParameter",
    "state": "lpv_msgs/msg/AgentState",
    "control": "lpv_msgs/msg/ControlInput",
    "clock": "rosgraph_msgs/msg/Clock",
}


def oneline(exc: BaseException, limit: int = 300) -> str:
    """An exception's text on one line (YAML and parser errors span several).

    Parameters
    ----------
    exc : BaseException
        The exception.
    limit : int, optional
        Longest text returned; longer ones end in ``...``.

    Returns
    -------
    str
        The message with every run of whitespace replaced by one space.
    """
    text = " ".join(str(exc).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def msg_dir(package: str) -> Path | None:
    """The installed ``share/<package>/msg`` folder of an interface package, or None.

    Parameters
    ----------
    package : str
        ROS package name, e.g. ``lpv_msgs``.

    Returns
    -------
    Path or None
        Found with ``ament_index_python`` (the first prefix of ``AMENT_PREFIX_PATH``
        whose index lists the package); None if the package or its ``msg`` folder is not
        installed.
    """
    try:
        share = Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError, OSError):  # OSError: no AMENT_PREFIX_PATH
        return None
    return share / "msg" if (share / "msg").is_dir() else None


def add_msg_types(typestore: Typestore, package: str, directory: str | Path) -> list[str]:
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
    types: dict = {}
    names = []
    for path in sorted(Path(directory).glob("*.msg")):
        name = f"{package}/msg/{path.stem}"
        try:
            types.update(typesys.get_types_from_msg(path.read_text(encoding="utf-8"), name))
        except typesys.TypesysError as exc:
            raise LPVError(f"{path}: {oneline(exc)}") from None
        names.append(name)
    try:
        typestore.register(types)
    except typesys.TypesysError as exc:
        raise LPVError(f"{directory}: {oneline(exc)}") from None
    return names


def make_typestore(packages: tuple[str, ...] = (MSG_PACKAGE,),
                   required: bool = False) -> Typestore:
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


def types_from_definition(msgtype: str, fmt: str, text: str) -> dict:
    """Parse a stored message definition (ros2msg with its dependencies, or IDL).

    Parameters
    ----------
    msgtype : str
        The type the definition is of, e.g. ``lpv_msgs/msg/AgentState``.
    fmt : str
        'msg' (also for MCAP's ``ros2msg``) or 'idl' (``ros2idl``).
    text : str
        The definition as stored in the bag.

    Returns
    -------
    dict
        Type name -> field definitions, for :meth:`Typestore.register`.

    Raises
    ------
    rosbags.typesys.TypesysError
        If the text does not parse.
    """
    if fmt in ("msg", "ros2msg"):
        return typesys.get_types_from_msg(text, msgtype)
    sep = "=" * 80 + "\n"
    types: dict = {}
    if text.startswith(f"{sep}IDL: "):
        for part in text.split(sep)[1:]:
            types.update(typesys.get_types_from_idl(part.split("\n", 1)[1]))
    else:
        types.update(typesys.get_types_from_idl(text))
    return types
