# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The managed node of an ``agent_group`` process: its transitions drive every follower.

A follower on its own (``agent_node``) is a managed node itself
(:class:`agent_node.agent_node.AgentNode`, node ``agent_<i>``).  The followers of an
``agent_group --ids lo-hi`` process are not: rclpy's lifecycle state machine gives every
managed node a ``transition_event`` writer, even without its services (rcl_lifecycle
creates it whatever ``enable_communication_interface`` says), a thousand DDS writers at
N = 1000 that every acknowledgement a participant receives is matched against.  So the
process has one managed node, the hidden ``_agents_<lo>_<hi>``
(:func:`lpv_ros.topics.hub_node_name`), a :class:`FollowerManager`; each follower of the
process (:class:`agent_node.agent_group.GroupedFollower`) enlists with it
(:meth:`FollowerManager.enlist`) and goes through the manager's transitions:

* *configure*: every follower is configured (its parameters checked, its key loaded, its
  schedule subscription made; it answers once it holds a checked schedule); one that
  refuses leaves the manager unconfigured, naming it, the others cleaned up again;
* *activate*: every follower answers steps (the newest step whose inputs came while
  inactive is answered now); *deactivate*: no follower publishes a control;
* *cleanup* / *shutdown*: every follower releases its endpoints and its schedule.

A follower that enlists later is brought to the manager's state at once.  With
``--shared-inputs`` the manager is the followers' :class:`agent_node.agent_hub.AgentHub`,
which holds their inputs too; without it a plain :class:`FollowerManager`, a node with
its lifecycle services only (it reads nothing, so the plant's readiness, which counts
readers by node name, never sees it).
"""

from __future__ import annotations

from rclpy.lifecycle import LifecycleState, TransitionCallbackReturn

from lpv_core.errors import LPVError
from lpv_ros.node_base import AUTOSTART, ManagedNode, one_line

__all__ = ["FollowerManager"]

_SUCCESS = TransitionCallbackReturn.SUCCESS


class FollowerManager(ManagedNode):
    """The lifecycle of an agent process's followers, on one hidden node (see the module).

    Parameters
    ----------
    node_name : str
        ``_agents_<lo>_<hi>``.
    start_now : bool
        Call :meth:`autostart` at the end of the constructor (a subclass that builds
        more passes False and calls it itself).
    **kwargs
        Passed to :class:`rclpy.lifecycle.LifecycleNode` (``context``, ``namespace``...).

    Attributes
    ----------
    followers : list
        Every follower enlisted, in order.
    state : str
        ``unconfigured``, ``inactive``, ``active`` or ``finalized``.
    """

    PARAMETERS = (AUTOSTART,)

    def __init__(self, node_name: str, start_now: bool = True, **kwargs) -> None:
        # no parameter services and no /rosout writer: its lifecycle services are its API
        kwargs.setdefault("start_parameter_services", False)
        kwargs.setdefault("enable_rosout", False)
        super().__init__(node_name, **kwargs)
        self.followers: list = []
        self.state = "unconfigured"
        if start_now:
            self.autostart()

    def enlist(self, follower) -> None:
        """Drive ``follower`` from now on; configure (and activate) it now if this node is.

        A follower that refuses is left unconfigured with its :attr:`error` set and logged.
        """
        self.followers.append(follower)
        if self.state not in ("inactive", "active"):
            return
        try:
            follower.follower_configure()
        except Exception as exc:  # noqa: BLE001 - one line, as ManagedNode says it
            follower.fail(f"{follower.get_name()} not configured: {one_line(exc)}")
            return
        if self.state == "active":
            follower.follower_activate()

    # ------------------------------------------------------------ what a hub adds
    def activate_inputs(self) -> None:
        """Start answering from inputs the manager holds (a hub's), after its followers."""

    def deactivate_inputs(self) -> None:
        """Stop answering from inputs the manager holds, before its followers stop."""

    def release(self) -> None:
        """Release what the manager holds for its followers (after their cleanup)."""

    def wake_sources(self) -> list:
        """Return the :class:`lpv_ros.spin.WakeSource` of inputs the manager holds (none)."""
        return []

    # ------------------------------------------------------------ transitions
    def configure(self) -> None:
        """Configure every follower; the first refusal cleans the others up and is raised."""
        done = []
        for follower in self.followers:
            try:
                follower.follower_configure()
            except Exception as exc:  # noqa: BLE001 - refused in one line below
                follower.error = one_line(exc)  # the manager's refusal says it, naming it
                for other in done:
                    other.follower_cleanup()
                self.release()
                raise LPVError(f"{follower.get_name()}: {follower.error}") from None
            done.append(follower)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Configure the followers (:meth:`configure`); inactive if all did."""
        result = super().on_configure(state)
        if result == _SUCCESS:
            self.state = "inactive"
        return result

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Every follower answers steps (a step stored while inactive first)."""
        for follower in self.followers:
            follower.follower_activate()
        self.activate_inputs()
        self.state = "active"
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """No follower publishes a control from now on."""
        self.deactivate_inputs()
        for follower in self.followers:
            follower.follower_deactivate()
        self.state = "inactive"
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Every follower releases its endpoints and schedule; so does the manager."""
        self._release_all()
        self.state = "unconfigured"
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """As cleanup, from any state."""
        self._release_all()
        self.state = "finalized"
        return super().on_shutdown(state)

    def _release_all(self) -> None:
        self.deactivate_inputs()
        for follower in self.followers:
            follower.follower_cleanup()
        self.release()
