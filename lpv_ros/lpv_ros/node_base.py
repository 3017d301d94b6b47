# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The skeleton every node of the project builds on.

* :class:`Once`: a warning or error said once per key (a refused message, a conflict),
  however often it recurs; the keys said are kept for the node's summary.
* :func:`write_report`: a report or result file, JSON, written atomically (a reader polling
  it never sees half of it; no link written through).
* :class:`ManagedNode`: a lifecycle node (``rclpy.lifecycle``, as ros2_control's
  controllers and nav2's servers are) whose parameters come from one
  :mod:`lpv_ros.params` table, with the ``autostart`` parameter (true: configure and
  activate at once, so ``ros2 run`` serves as before; false: wait for a lifecycle manager,
  ``lpv run`` or the ``change_state`` service), one-line errors from *configure* (the node
  stays unconfigured and says why in :attr:`error`) and a record of its transitions.

The stop path is :class:`lpv_ros.spin.Stopper` (one for every executable).
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from pathlib import Path

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from lpv_core.errors import LPVError
from lpv_core.jsondata import write_text_atomic
from lpv_ros.params import Param, ParameterError, declare
from lpv_ros.rclpy_private import guard_change_state

__all__ = ["Once", "write_report", "ManagedNode", "AUTOSTART", "managed_table", "one_line"]

#: The parameter every managed node has, last in its table.
AUTOSTART = Param("autostart", True, "configure and activate at start (false: stay "
                  "unconfigured until a lifecycle manager drives the transitions)")


class Once:
    """Log a line once per key (``once(key, text)``); True if it was logged now."""

    def __init__(self, logger) -> None:
        self._logger = logger
        #: every key said so far
        self.said: set = set()

    def __call__(self, key, text: str, level: str = "warning") -> bool:
        """Log ``text`` at ``level`` unless ``key`` was said before."""
        if key in self.said:
            return False
        self.said.add(key)
        # one call site per severity: rclpy refuses a site that logs at two
        if level == "error":
            self._logger.error(text)
        elif level == "info":
            self._logger.info(text)
        else:
            self._logger.warning(text)
        return True

    def __contains__(self, key) -> bool:
        return key in self.said


def write_report(path: str | Path, data: dict) -> None:
    """Write a node's report or result file: indented JSON, atomically."""
    write_text_atomic(path, json.dumps(data, indent=1) + "\n")


def one_line(exc: BaseException) -> str:
    """An exception as one line (an unexpected one names its type)."""
    text = " ".join(str(exc).split())
    if isinstance(exc, (LPVError, OSError)):
        return text
    return f"unexpected {type(exc).__name__}: {text}"


def managed_table(table: Sequence[Param]) -> tuple[Param, ...]:
    """``table`` with :data:`AUTOSTART` last (added if it is not there)."""
    table = tuple(table)
    return table if any(p.name == "autostart" for p in table) else (*table, AUTOSTART)


@guard_change_state  # a wrong transition request is refused, not fatal (rclpy_private)
class ManagedNode(LifecycleNode):
    """A lifecycle node declared from one parameter table.

    A subclass sets :attr:`PARAMETERS` (``autostart`` is added last if absent), does its
    work in :meth:`configure` (raise :class:`lpv_core.errors.LPVError` or ``OSError`` with
    one line to refuse) and calls :meth:`autostart` at the end of its constructor.  Its
    ``on_activate`` / ``on_deactivate`` / ``on_cleanup`` call ``super()``.

    Attributes
    ----------
    params : dict or None
        ``{name: value}`` of the table (None if a value was refused: :attr:`error` says
        why and the node refuses to configure).
    error : str or None
        Why the node is not configured, one line.
    transitions : list of dict
        ``{"transition", "result", "wall_time"}`` of every transition, in order.
    """

    PARAMETERS: Sequence[Param] = ()
    #: How the line of a refused *configure* begins (None: ``<node> not configured``).
    REFUSAL: str | None = None

    def __init__(self, node_name: str, *, enable_communication_interface: bool = True,
                 **kwargs) -> None:
        super().__init__(node_name, enable_communication_interface=enable_communication_interface,
                         **kwargs)
        self.error: str | None = None
        self.transitions: list[dict] = []
        self.once = Once(self.get_logger())
        try:
            self.params: dict | None = declare(self, managed_table(self.PARAMETERS))
        except ParameterError as exc:
            self.params = None
            self.error = str(exc)
            self.get_logger().error(f"{node_name} not started: {self.error}")

    # ------------------------------------------------------------------ hooks
    def configure(self) -> None:
        """Read :attr:`params`, load what the node needs, create its endpoints."""

    def autostart(self) -> bool:
        """Configure and activate now if ``autostart`` is set; True if active."""
        if self.params is None or not self.params["autostart"]:
            return False
        self.trigger_configure()
        if self.error is not None:
            return False
        self.trigger_activate()
        return self.error is None

    def _record(self, transition: str, ok: bool) -> None:
        self.transitions.append({"transition": transition, "result": "ok" if ok else "failed",
                                 "wall_time": time.time()})

    # ------------------------------------------------------------------ lifecycle
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Run :meth:`configure`; a refusal is one logged line and FAILURE."""
        if self.params is None:  # a parameter was refused at start: said then
            self._record("configure", False)
            return TransitionCallbackReturn.FAILURE
        self.error = None
        try:
            self.configure()
        except Exception as exc:  # noqa: BLE001 - a malformed input must stay one line
            self.error = one_line(exc)
            what = self.REFUSAL or f"{self.get_name()} not configured"
            self.get_logger().error(f"{what}: {self.error}")
            self._record("configure", False)
            return TransitionCallbackReturn.FAILURE
        self._record("configure", True)
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Record the transition (a subclass starts its work, then calls this)."""
        self._record("activate", True)
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Record the transition (a subclass stops its work, then calls this)."""
        self._record("deactivate", True)
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Record the transition (a subclass releases what it built first)."""
        self._record("cleanup", True)
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Record the transition."""
        self._record("shutdown", True)
        return TransitionCallbackReturn.SUCCESS
