# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Follower agent i: the protocol u_i = -K_i(rho){sum_j (x_j - x_i) + g_i (x_0 - x_i)}.

``ros2 run agent_node agent_node --ros-args -p agent_id:=i`` runs follower i on its own:
node ``agent_<i>``, a managed (lifecycle) node (:class:`AgentNode`) whose parameters are
:data:`PARAMETERS`.  With ``autostart`` (the default) it configures and activates itself
at once; with ``-p autostart:=false`` it waits for ``/agent_<i>/change_state``
(``lpv run``'s lifecycle manager, or ``ros2 lifecycle set``).  The follower itself
(schedule, inputs, control, report) is :class:`agent_node.follower.Follower`; the
process loop :mod:`agent_node.process`.
"""

from __future__ import annotations

import argparse
import sys

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn

from agent_node.follower import PARAMETERS, UNSET_ID, Follower
from agent_node.process import (
    ACK_SECONDS,
    AGENT_COLD_SECONDS,
    executor_nodes,
    process_diagnostics,
    run_agents,
)
from lpv_ros import spin
from lpv_ros.node_base import ManagedNode
from lpv_ros.node_help import help_requested
from lpv_ros.params import help_text
from lpv_ros.topics import agent_node_name

__all__ = ["AgentNode", "PARAMETERS", "CONFIG_EXAMPLE", "UNSET_ID", "default_node_name",
           "run_agents", "executor_nodes", "process_diagnostics", "ACK_SECONDS",
           "AGENT_COLD_SECONDS", "main"]

#: What a user adds after the installed ``config/agent_node.yaml``.
CONFIG_EXAMPLE = "-p agent_id:=3"
#: What ``--help`` says the node does.
HELP = ("Follower i: u_i = -K_i(rho){sum_j (x_j - x_i) + g_i (x_0 - x_i)} (eq. controller); "
        "a managed node (autostart:=false: configure and activate it through "
        "/agent_<i>/change_state).")


class AgentNode(Follower, ManagedNode):
    """Follower i on its own: a managed node with its lifecycle services (see the module).

    The node first subscribes only to ``gain_schedule`` (at *configure*).  From its entry
    in the schedule (accepted by :func:`agent_node.schedule.accept_schedule`) it learns its
    communication in-neighbours S^c_i, g_i and its gain table K_i(rho); only then does it
    subscribe to ``agent_<i>/state``, ``agent_<j>/state`` for j in S^c_i, ``agent_0/state``
    if g_i = 1, and ``rho``, and advertise ``agent_<i>/control``.  Active, it answers the
    newest step whose rho and states have all arrived with u_i(t_k), the step number and
    its own state's stamp; a step older than the newest complete one is never answered.
    Inactive, it publishes nothing; activated again, it answers the step that is pending.

    ROS parameters (read-only after start): :data:`PARAMETERS` (``--help`` lists them).
    ``agent_id`` left at 0 is refused at start (:data:`UNSET_ID`), as is a value of the
    wrong type or out of range (one line, :attr:`error`); a key file that cannot be read
    refuses *configure*.

    Parameters
    ----------
    node_name : str
        Name of the node (``agent_<i>`` keeps node names unique in a network).
    **kwargs
        Passed to :class:`rclpy.lifecycle.LifecycleNode` (``context``,
        ``parameter_overrides``, ...).

    Notes
    -----
    Bad inputs of a step (a state of the wrong length or with NaN/inf, rho outside the
    schedule's Gamma) are logged, throttled, and that step gets no control.  A second,
    different value for a step already received is refused and counted
    (:attr:`conflicts`); more than one publisher on an input topic is logged once and
    listed in :attr:`events`.
    """

    PARAMETERS = PARAMETERS

    def __init__(self, node_name: str = "agent_node", **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._init_follower(None)
        self.autostart()

    def configure(self) -> None:
        """Load the key and subscribe to ``gain_schedule`` (:meth:`follower_configure`)."""
        self.follower_configure()

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Answer steps (the one pending first)."""
        self.follower_activate()
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Publish no control until activated again."""
        self.follower_deactivate()
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the endpoints and the schedule."""
        self.follower_cleanup()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Release the endpoints and the schedule (from any state)."""
        self.follower_cleanup()
        return super().on_shutdown(state)


def _ros_args(argv: list[str]) -> list[str]:
    """Return the arguments inside the ``--ros-args`` ... ``--`` sections of ``argv``."""
    out, inside = [], False
    for arg in argv:
        if arg == "--ros-args":
            inside = True
        elif arg == "--" and inside:
            inside = False
        elif inside:
            out.append(arg)
    return out


def default_node_name(argv: list[str]) -> str:
    """Return ``agent_<i>`` if ``argv`` sets ``-p agent_id:=<i>``, else ``agent_node``.

    Keeps node names unique when agents are started by hand; a ``-r __node:=<name>``
    remap on the command line still takes precedence.
    """
    ap = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    ap.add_argument("-p", "--param", action="append", default=[])
    params, _rest = ap.parse_known_args(_ros_args(argv))
    name = "agent_node"
    for item in params.param:
        key, sep, value = item.partition(":=")
        if sep and key == "agent_id" and value.isdigit():
            name = agent_node_name(int(value))
    return name


def main(args: list[str] | None = None) -> int:
    """Run one follower until SIGINT/SIGTERM; exit status 1 if it cannot start."""
    argv = sys.argv if args is None else args
    if help_requested(argv[1:]):
        print(help_text("ros2 run agent_node agent_node", PARAMETERS, HELP))
        return 0
    stopper = spin.init(args)
    node = AgentNode(default_node_name(argv))
    if node.error is not None:  # a parameter refused, or (autostart) configure refused
        spin.shutdown(None, [node])
        return 1
    run_agents([node], stopper, node.executor_kind)
    return 0


if __name__ == "__main__":
    sys.exit(main())
