# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Lifecycle service calls that survive a lost answer.

A ROS 2 service is two topics.  Fast DDS's server sends its answer only once its
response writer has matched the client's response reader, and gives up after the
writer's ``max_blocking_time`` (100 ms): rclpy then warns "failed to send response
(timeout): client will not receive response" and the client waits for ever (ros2/ros2
issue 1253).  ``wait_for_service`` cannot rule this out: it sees the client's side of the
match, not the server's.  On a loaded host the first call to a node just started is
the one that loses its answer.

So a call here is sent again every ``resend`` seconds until it is answered:

- ``get_state`` (and any request without effect) simply again;
- ``change_state`` is not sent twice (a second *configure* would be refused, or run
  twice): while it has no answer after :data:`CHANGE_RESEND_SECONDS`, the node's state
  is asked (as above) and the transition counts as done when the node is in the
  transition's goal state.  A node whose transition failed *and* whose answer was lost
  stays in its start state: the caller's deadline ends that, naming the state the node
  is in.

A request still unanswered when its client goes costs the node: its answer to a reader
that is gone blocks it for the same 100 ms (measured: a ``get_state`` asked while a hub
was configuring, answered in the run after the manager had exited, made 20 steps in a
row late at 200 Hz).  So the state is asked only after :data:`CHANGE_RESEND_SECONDS`
(a transition takes that long only at a thousand followers, an answer is lost rarely),
and a caller waits for what it asked (:meth:`StateChange.pending`) before it goes.

Used by ``ros2 lifecycle`` (:mod:`lpv_ros.lifecycle_cli`), the run's lifecycle
manager and the tests.
"""

from __future__ import annotations

import time

__all__ = ["GOAL_STATES", "RESEND_SECONDS", "CHANGE_RESEND_SECONDS", "Resent", "StateChange",
           "LifecycleClient"]

#: Seconds a request without effect waits for its answer before it is sent again.
RESEND_SECONDS = 1.0
#: Seconds a ``change_state`` waits for its answer before the node's state is asked.
CHANGE_RESEND_SECONDS = 5.0

#: lifecycle_msgs Transition id -> the label of its goal state.
GOAL_STATES = {1: "inactive", 2: "unconfigured", 3: "active", 4: "inactive",
               5: "finalized", 6: "finalized", 7: "finalized"}


class Resent:
    """A request without effect, sent again every ``resend`` seconds until answered.

    Parameters
    ----------
    client : rclpy.client.Client
        The service's client.
    request
        Its request (the same object each time).
    resend : float, optional
        Seconds between two sends (default :data:`RESEND_SECONDS`).
    """

    def __init__(self, client, request, resend: float | None = None) -> None:
        self.client, self.request = client, request
        self.resend = RESEND_SECONDS if resend is None else resend
        self.sent = 0
        self._futures: list = []
        self._next = 0.0
        self.poll()

    def poll(self):
        """The answer once one is in (None until then); sends again when it is due."""
        for future in self._futures:
            if future.done() and future.result() is not None:
                self._forget()
                return future.result()
        now = time.monotonic()
        if now >= self._next:
            self._futures.append(self.client.call_async(self.request))
            self.sent += 1
            self._next = now + self.resend
        return None

    def pending(self) -> bool:
        """True while a request sent has no answer (its node would answer into the void)."""
        return any(not f.done() for f in self._futures)

    def _forget(self) -> None:
        for future in self._futures:
            if not future.done():
                self.client.remove_pending_request(future)
        self._futures = []


class StateChange:
    """One ``change_state`` request: its answer, or the node found in the goal state.

    Parameters
    ----------
    change, get : rclpy.client.Client
        The node's ``change_state`` and ``get_state`` clients.
    transition_id : int
        The lifecycle_msgs Transition id.
    resend : float, optional
        Seconds without an answer before the state is asked, and between two asks
        (default :data:`CHANGE_RESEND_SECONDS`).
    """

    def __init__(self, change, get, transition_id: int, resend: float | None = None) -> None:
        from lifecycle_msgs.srv import ChangeState, GetState

        request = ChangeState.Request()
        request.transition.id = transition_id
        self.goal = GOAL_STATES.get(transition_id)
        self._get, self._get_request = get, GetState.Request()
        self.resend = CHANGE_RESEND_SECONDS if resend is None else resend
        self._future = change.call_async(request)
        self._since = time.monotonic()
        self._ask: Resent | None = None
        #: The node's state as last answered (None before an answer), for the error line.
        self.state: str | None = None
        #: True if the transition counted as done from the node's state (its answer lost).
        self.inferred = False

    def pending(self) -> bool:
        """True while the state asked has no answer (wait for it before going).

        The transition's own answer is not waited for: once the node has answered the
        state, an answer to the transition not in yet was lost.
        """
        return self._ask is not None and self._ask.pending()

    def poll(self) -> bool | None:
        """True or False once the transition's result is known, None until then."""
        if self._future.done():
            result = self._future.result()
            return None if result is None else bool(result.success)
        if self._ask is None:
            if time.monotonic() - self._since < self.resend:
                return None
            self._ask = Resent(self._get, self._get_request)
        answer = self._ask.poll()
        if answer is None:
            return None
        self.state = answer.current_state.label
        if self.state == self.goal:
            self.inferred = True
            return True
        self._ask, self._since = None, time.monotonic()  # not there yet: ask again later
        return None


class LifecycleClient:
    """The ``get_state`` and ``change_state`` services of one lifecycle node.

    Parameters
    ----------
    node : rclpy.node.Node
        The node that calls.
    name : str
        The lifecycle node's full name (``/ns/name``).
    suffix : str
        The run's suffix of the ``change_state`` service's name
        (``lpv_bringup.deployment.lifecycle_remap``); ``get_state`` keeps its name, so
        ``ros2 lifecycle get`` finds it.
    """

    def __init__(self, node, name: str, suffix: str = "") -> None:
        from lifecycle_msgs.srv import ChangeState, GetState

        self.node, self.name = node, name
        self.change = node.create_client(ChangeState, f"{name}/change_state{suffix}")
        self.get = node.create_client(GetState, f"{name}/get_state")

    def ready(self) -> bool:
        """True once both services are there."""
        return self.change.service_is_ready() and self.get.service_is_ready()

    def state(self, resend: float | None = None) -> Resent:
        """A ``get_state`` call (its answer's ``current_state.label`` is the state)."""
        from lifecycle_msgs.srv import GetState

        return Resent(self.get, GetState.Request(), resend)

    def transition(self, transition_id: int, resend: float | None = None) -> StateChange:
        """A ``change_state`` call of ``transition_id``."""
        return StateChange(self.change, self.get, transition_id, resend)

    def destroy(self) -> None:
        """Destroy both clients."""
        self.node.destroy_client(self.change)
        self.node.destroy_client(self.get)
