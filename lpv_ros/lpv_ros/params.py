# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""One parameter table per node: declared with ranges, checked in one line, printed twice.

A node lists its ROS parameters once, as :class:`Param` rows.  The same rows

* declare the parameters (:func:`declare`): typed by the default, with a
  ``ParameterDescriptor`` that carries the description, the read-only flag, the range
  (``ros2 param describe`` shows it) and the allowed words;
* check the values the node was started with: a wrong type, a value out of range or not
  among the choices is one :class:`ParameterError` line naming the parameter, the value
  and what is allowed (never rclpy's traceback);
* print ``--help`` (:func:`help_text`) and the installed ``config/<node>.yaml``
  (:func:`yaml_text`, which the tests compare with the file).

Decision: the range is inclusive, as ``FloatingPointRange`` is; a bound that must be
excluded (``timeout > 0``) is written as ``low=0, low_open=True``: the descriptor then
carries ``[0, high]`` and :meth:`Param.check` refuses 0 itself.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import yaml

from lpv_core.errors import LPVError

__all__ = ["Param", "ParameterError", "declare", "help_text", "yaml_text", "check_values",
           "module_yaml"]

_INT_MAX = 2**63 - 1
#: rclpy's type names as --help names them
_RCL_TYPES = {"BOOL": "bool", "INTEGER": "int", "DOUBLE": "float", "STRING": "str",
              "STRING_ARRAY": "string array"}


class ParameterError(LPVError):
    """A ROS parameter the node was given is of the wrong type, out of range or unknown."""


@dataclass(frozen=True)
class Param:
    """One ROS parameter: its name, typed default, one-line description and constraints.

    Parameters
    ----------
    name, default, description
        As declared; the default's type is the parameter's (a list: string array).
    choices : tuple of str
        The words a string parameter may take (empty: any string).
    low, high : float or int, optional
        Inclusive bounds of a number (None: unbounded on that side).
    low_open : bool
        ``low`` itself is refused (``> low`` rather than ``>= low``).
    read_only : bool
        Set at start only (every parameter of this project so far).
    unset_ok : object
        A value that means "unset" and passes whatever the range says (e.g. 0 for "the
        scenario's"); None: no such value.
    """

    name: str
    default: bool | int | float | str | list
    description: str
    choices: tuple[str, ...] = ()
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    read_only: bool = True
    unset_ok: object = field(default=None)

    @property
    def kind(self) -> str:
        """The type's name as ``--help`` shows it."""
        if isinstance(self.default, (list, tuple)):
            return "string array"
        return type(self.default).__name__

    def allowed(self) -> str:
        """What the parameter accepts, in words ('' if anything of its type)."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.low is None and self.high is None:
            return ""
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        return f"in {'(' if self.low_open else '['}{lo}, {hi}]"

    def check(self, value) -> str | None:
        """Why ``value`` is refused (one line), or None."""
        if self.unset_ok is not None and value == self.unset_ok:
            return None
        if self.choices and value not in self.choices:
            return f"parameter {self.name} = {value!r} is not {self.allowed()}"
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            bad = (isinstance(value, float) and math.isnan(value)
                   or self.low is not None and (value < self.low
                                                or self.low_open and value == self.low)
                   or self.high is not None and value > self.high)
            if bad:
                return f"parameter {self.name} = {value!r} must be {self.allowed()}"
        return None

    def descriptor(self):
        """The ``rcl_interfaces/ParameterDescriptor`` to declare it with."""
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        text = self.description
        if self.allowed():
            text += f" ({self.allowed()})"
        d = ParameterDescriptor(description=text, read_only=self.read_only)
        if self.choices:
            d.additional_constraints = self.allowed()
        number = isinstance(self.default, (int, float)) and not isinstance(self.default, bool)
        if number and (self.low is not None or self.high is not None) and self.unset_ok is None:
            if isinstance(self.default, float):
                d.floating_point_range = [FloatingPointRange(
                    from_value=-math.inf if self.low is None else float(self.low),
                    to_value=math.inf if self.high is None else float(self.high), step=0.0)]
            else:
                d.integer_range = [IntegerRange(
                    from_value=-_INT_MAX if self.low is None else int(self.low),
                    to_value=_INT_MAX if self.high is None else int(self.high), step=0)]
        return d


def check_values(table: Sequence[Param], values: dict) -> None:
    """Raise :class:`ParameterError` for the first value the table refuses."""
    for p in table:
        reason = p.check(values[p.name])
        if reason:
            raise ParameterError(reason)


def declare(node, table: Sequence[Param]) -> dict:
    """Declare every parameter of ``table`` on ``node`` and return ``{name: value}``.

    Raises
    ------
    ParameterError
        One line: a value of the wrong type, out of range or not among the choices.
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    values = {}
    for p in table:
        try:
            values[p.name] = node.declare_parameter(p.name, p.default, p.descriptor()).value
        except InvalidParameterTypeException as exc:
            got = str(exc).split("of type '", 1)[-1].split("'", 1)[0]
            raise ParameterError(f"parameter {p.name} must be of type {p.kind}, not "
                                 f"{_RCL_TYPES.get(got, got.lower())} "
                                 f"(e.g. -p {p.name}:={_example(p)})") from None
        except InvalidParameterValueException as exc:
            text = str(exc.args[0]) if exc.args else ""
            value = text.split("value (", 1)[-1].split(") for parameter", 1)[0]
            shown = f" = {value}" if "value (" in text else ""
            raise ParameterError(f"parameter {p.name}{shown} must be {p.allowed()}") from None
    check_values(table, values)
    return values


def _example(p: Param) -> str:
    if p.unset_ok is not None and p.default == p.unset_ok and p.low is not None:
        return f"{p.low:g}"  # a value that sets it, not the one meaning unset
    if isinstance(p.default, bool):
        return "true"
    if isinstance(p.default, float):
        return f"{float(p.default):.1f}"
    if isinstance(p.default, (list, tuple)):
        return "['a','b']"
    return repr(p.default) if isinstance(p.default, str) else str(p.default)


def help_text(command: str, table: Iterable[Param], text: str = "") -> str:
    """The ``--help`` text: usage, what the node does, one line per parameter."""
    lines = [f"usage: {command} [--ros-args -p NAME:=VALUE ... | --params-file FILE]"]
    if text:
        lines += ["", text]
    lines += ["", "parameters:"]
    for p in table:
        shown = "unset" if p.kind == "string array" else f"default {p.default!r}"
        extra = f"; {p.allowed()}" if p.allowed() else ""
        lines.append(f"  {p.name} ({p.kind}, {shown}{extra}): {p.description}")
    return "\n".join(lines)


def _yaml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):  # a string array: each item quoted
        return "[" + ", ".join(json.dumps(str(v)) for v in (value or [""])) + "]"
    if isinstance(value, str):  # plain where YAML reads it back as this string
        try:
            plain = bool(value) and yaml.safe_load(value) == value
        except yaml.YAMLError:  # e.g. '*', an alias to YAML
            plain = False
        return value if plain else json.dumps(value)
    return str(value)


def yaml_text(package: str, executable: str, table: Iterable[Param],
              example: str = "") -> str:
    """The installed parameter file: every parameter with its default, under ``/**``."""
    lines = [f"# Parameters of {executable} (every one, with its default; "
             f"`ros2 run {package} {executable} --help`).",
             f"# ros2 run {package} {executable} --ros-args --params-file "
             f"<prefix>/share/{package}/config/{executable}.yaml"]
    if example:
        lines.append(f"# Add what differs after the file, e.g. `{example}`.")
    lines += ["/**:", "  ros__parameters:"]
    lines += [f"    {p.name}: {_yaml_value(p.default)}" for p in table]
    return "\n".join(lines) + "\n"


def module_yaml(package: str, executable: str, module) -> str:
    """The installed ``config/<executable>.yaml`` of a node module.

    :func:`yaml_text` of the module's ``PARAMETERS``, with its ``CONFIG_EXAMPLE`` (the
    line a user adds after the file, if it has one).
    """
    return yaml_text(package, executable, module.PARAMETERS,
                     getattr(module, "CONFIG_EXAMPLE", ""))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m lpv_ros.params PACKAGE EXECUTABLE MODULE``: print the node's YAML file.

    Regenerates a node's parameter file from its table, e.g. ``python -m lpv_ros.params
    lpv_recorder record lpv_recorder.recorder > lpv_recorder/config/record.yaml``.
    """
    import importlib
    import sys

    from lpv_ros import params  # this module by its name (run as __main__, it is a copy)

    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 3:
        print("usage: python -m lpv_ros.params PACKAGE EXECUTABLE MODULE "
              "(> PACKAGE/config/EXECUTABLE.yaml)", file=sys.stderr)
        return 2
    try:
        module = importlib.import_module(args[2])
    except ImportError as exc:
        print(f"lpv_ros.params: cannot import {args[2]}: {exc}", file=sys.stderr)
        return 1
    table = getattr(module, "PARAMETERS", ())
    if not table or not all(isinstance(p, params.Param) for p in table):
        print(f"lpv_ros.params: {args[2]}.PARAMETERS is not a table of Param rows",
              file=sys.stderr)
        return 1
    sys.stdout.write(params.module_yaml(args[0], args[1], module))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
