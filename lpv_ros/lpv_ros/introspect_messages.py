# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Messages as ``ros2 topic echo`` prints them: the type lookup and ros2cli's YAML.

Part of the ``ros2`` stand-in's verbs (:mod:`lpv_ros.introspect`): rosidl_runtime_py's
resolver and YAML where they are installed, the same text from the message's fields
otherwise.  No rclpy here.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

__all__ = ["CliError", "message_class", "message_to_plain", "message_to_yaml",
           "message_to_yaml_list", "plain_value", "is_message"]


class CliError(Exception):
    """Bad input or a ROS error: its message goes to stderr as one line, exit status 1."""


def message_class(type_name: str) -> type:
    """Return the Python class of an interface type named ``pkg/msg/Name`` or ``pkg/Name``.

    Parameters
    ----------
    type_name : str
        The type as the graph names it (``lpv_msgs/msg/SchedulingParameter``) or in
        ros2cli's short form (``lpv_msgs/SchedulingParameter``).

    Returns
    -------
    type
        The generated message class.

    Raises
    ------
    CliError
        If the name is malformed or no such message is installed.
    """
    invalid = CliError(f"The passed message type is invalid: '{type_name}'")
    try:  # ros2cli's resolver where it is installed
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        get_message = None
    if get_message is not None:
        try:
            return get_message(type_name)
        except (AttributeError, ModuleNotFoundError, ValueError):
            raise invalid from None
    parts = type_name.split("/")
    if len(parts) == 2:
        parts.insert(1, "msg")
    if len(parts) != 3 or not all(p.isidentifier() for p in parts):
        raise invalid
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
    except ImportError:
        raise invalid from None
    cls = getattr(module, name, None)
    if not isinstance(cls, type) or not hasattr(cls, "get_fields_and_field_types"):
        raise invalid
    return cls


def is_message(value: Any) -> bool:
    """Tell a generated ROS message from a field value."""
    return hasattr(value, "get_fields_and_field_types") and hasattr(value, "SLOT_TYPES")


def _type_label(value_type: Any) -> str:
    """Return the element type of an array field as ros2cli's ``--no-arr`` names it."""
    from rosidl_parser import definition as d

    if isinstance(value_type, d.BasicType):
        return value_type.typename
    if isinstance(value_type, d.AbstractWString):
        return "wstring"
    if isinstance(value_type, d.AbstractString):
        return "string"
    if isinstance(value_type, d.NamespacedType):
        return "/".join(value_type.namespaced_name())
    if isinstance(value_type, d.NamedType):
        return value_type.name
    return "unknown"


def _array_summary(value: Any, slot_type: Any) -> str:
    """``<array type: T[n]>`` / ``<sequence type: T, length: n>`` (ros2cli's ``--no-arr``)."""
    try:
        from rosidl_parser import definition as d
    except ImportError:  # no field types at hand: the length alone
        return f"<sequence length: {len(value)}>"
    label = _type_label(slot_type.value_type)
    if isinstance(slot_type, d.Array):
        return f"<array type: {label}[{slot_type.size}]>"
    if isinstance(slot_type, d.BoundedSequence):
        return f"<sequence type: {label}[{slot_type.maximum_size}], length: {len(value)}>"
    return f"<sequence type: {label}, length: {len(value)}>"


def plain_value(value: Any, slot_type: Any, limit: int | None, no_arr: bool, no_str: bool) -> Any:
    """One field value as plain Python data (dict, list, str, int, float, bool)."""
    import array

    import numpy

    if is_message(value):
        return message_to_plain(value, truncate_length=limit, no_arr=no_arr, no_str=no_str)
    if isinstance(value, bytes):  # byte fields print as characters, like ros2cli
        cut = limit is not None and len(value) > limit
        text = "".join(chr(c) for c in (value[:limit] if cut else value))
        return text + "..." if cut else text
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        return value[:limit] + "..." if limit is not None and len(value) > limit else value
    if isinstance(value, list | tuple | array.array | numpy.ndarray):
        if no_arr and slot_type is not None:
            return _array_summary(value, slot_type)
        cut = limit is not None and len(value) > limit
        items = [plain_value(v, None, limit, no_arr, no_str)
                 for v in (value[:limit] if cut else value)]
        return items + ["..."] if cut else items
    if isinstance(value, numpy.generic):  # an element of a numpy array
        return value.item()
    return value


def message_to_plain(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                     no_str: bool = False) -> dict:
    """Return a message as a dict of plain values, its fields in the ``.msg`` file's order.

    Parameters
    ----------
    msg : message
        A generated ROS message.
    truncate_length : int, optional
        Strings, bytes and arrays longer than this are cut there and end in ``'...'``.
    no_arr, no_str : bool
        Replace array and string fields by a summary (ros2cli's ``--no-arr``/``--no-str``).

    Returns
    -------
    dict
        Field name to value; nested messages are dicts, arrays lists.
    """
    return {name: plain_value(getattr(msg, name), slot, truncate_length, no_arr, no_str)
            for name, slot in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES)}


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """Return a message as ``ros2 topic echo`` prints it (without the ``---`` line).

    rosidl_runtime_py's ``message_to_yaml`` (what ros2cli calls) where it is installed,
    else the same YAML from :func:`message_to_plain`: block style, fields in order, nested
    messages indented, arrays one ``- item`` a line, no line wrapping.

    Parameters
    ----------
    msg : message
        A generated ROS message.
    truncate_length : int, optional
        As in :func:`message_to_plain`.
    no_arr, no_str : bool
        As in :func:`message_to_plain`.
    flow_style : bool
        YAML flow style for collections (ros2cli's ``--flow-style``).

    Returns
    -------
    str
        The YAML text, ending in a newline.
    """
    try:
        from rosidl_runtime_py.convert import message_to_yaml as ros_yaml
    except ImportError:
        ros_yaml = None
    if ros_yaml is not None:
        return ros_yaml(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str,
                        flow_style=flow_style)
    import yaml

    data = message_to_plain(msg, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)
    return yaml.dump(data, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style, sort_keys=False)



def message_to_yaml_list(items: list, flow_style: bool = False) -> str:
    """Return a list of plain values as YAML (an array field selected with ``--field``)."""
    import yaml

    return yaml.dump(items, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style, sort_keys=False)
