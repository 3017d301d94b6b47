# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The per-step inputs of the followers of a process: one subscription per topic.

An :class:`AgentInputs` subscribes once to every input topic its attached followers need
(rho and the states x_j), takes each message once (:class:`lpv_ros.drain.StepInputs`:
one wake a step, by the last input the plant publishes), decodes it once
(:mod:`lpv_ros.cdr`) into one :class:`agent_node.step_buffer.StepBuffer`, and when the
inputs at hand are stored lets every follower whose step is due answer it
(:meth:`agent_node.follower_control.ControlWriter.serve`). A follower on its own has one
on its own node; the followers of an :class:`agent_node.agent_hub.AgentHub` share the
hub's. When every follower answers the same step (the usual case) their controls are
computed together (:class:`lpv_core.model.ConsensusBatch`, bit for bit the per-follower
protocol) and each follower publishes its own
(:meth:`~agent_node.follower_control.ControlWriter.publish_encoded`).

Inactive (:attr:`AgentInputs.active` False: its followers' managed node is configured but
not active) the inputs are still taken and stored, but no step is answered and no control
sent again: at activation :meth:`AgentInputs.drained` answers the newest step complete
by then (in lockstep, the one the plant waits for).
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.logging import LoggingSeverity
from rclpy.node import Node

from agent_node.plain_step import PlainStep
from agent_node.step_buffer import Reader, StepBuffer
from lpv_core.model import ConsensusBatch
from lpv_msgs.msg import AgentState, SchedulingParameter
from lpv_ros.cdr import CdrError, StateDecoder, decode_rho
from lpv_ros.cdr_block import ControlBlockEncoder
from lpv_ros.drain import StepInputs
from lpv_ros.qos import profile
from lpv_ros.topics import DATA_QOS, RHO, publisher_nodes, state_topic

__all__ = ["AgentInputs", "InputEvents", "BATCH_MIN"]

#: Followers reading one :class:`AgentInputs` from which their controls are computed
#: together: below it the per-follower protocol in Python floats is cheaper than numpy.
BATCH_MIN = 4


def _topic(key) -> str:
    return RHO if key == RHO else state_topic(key)


class InputEvents:
    """What the buffer reports besides values, told to every follower it concerns.

    The :class:`agent_node.step_buffer.BufferListener` of :class:`AgentInputs`, and its
    look for extra publishers on the input topics: each report goes to the followers
    (the readers' ``owner``) that read the input in question.
    """

    buffer: StepBuffer
    node: Node
    _subs: dict
    active: bool

    def _bad(self, key, exc: CdrError) -> None:
        for r in self.buffer.readers_of(key):
            r.owner.bad_input(_topic(key), exc)

    def conflict(self, key, step: int) -> None:
        """Count a refused second value at every follower reading ``key``."""
        for r in self.buffer.readers_of(key):
            r.owner.conflict(_topic(key), step)

    def stale_step(self, key, step: int) -> None:
        """Count an input too old to hold at every follower reading ``key``."""
        for r in self.buffer.readers_of(key):
            r.owner.stale += 1

    def new_run(self, last_step: int) -> None:
        """Tell every follower that the plant started a new run."""
        for r in self.buffer.readers:
            r.owner.log(LoggingSeverity.INFO, f"step 0 after step {last_step}: a new run")

    def repeated(self, reader: Reader, step: int) -> None:
        """Answer ``reader``'s last step again: the plant sent that step again (if active)."""
        if self.active:
            reader.owner.answer_again(step)

    def stale_input(self, key, lag: int, seen: int, step: int) -> None:
        """Report a lagging state to every follower reading it."""
        for r in self.buffer.readers_of(key):
            r.owner.stale_input(_topic(key), lag, seen, step)

    def fresh_again(self, key, step: int) -> None:
        """Report a stale state's return to every follower reading it."""
        for r in self.buffer.readers_of(key):
            r.owner.log(LoggingSeverity.INFO, f"{_topic(key)} is fresh again at step {step}")

    def check_publishers(self) -> None:
        """Report more than one publisher on an input topic to every follower reading it."""
        for key, sub in self._subs.items():
            if sub.get_publisher_count() < 2:
                continue
            names = publisher_nodes(self.node.get_publishers_info_by_topic(sub.topic_name))
            if len(names) > 1:  # a restarted node's old writer is the same node
                for r in self.buffer.readers_of(key):
                    r.owner.event("multiple_publishers", sub.topic_name,
                                  f"{len(names)} publishers ({', '.join(names)}): a second "
                                  "value for a step is refused")


class AgentInputs(InputEvents):
    """The inputs of the followers attached to it, on one node (see the module).

    Parameters
    ----------
    node : rclpy.node.Node
        Owner of the subscriptions (the agent's own node, or the hub's).
    waitset : bool
        Inputs taken in the wait loop (the ``waitset`` executor), else a callback each.
    active : bool
        Answer steps from the start (else from :meth:`activate`).
    """

    def __init__(self, node: Node, waitset: bool = True, active: bool = False) -> None:
        self.node = node
        #: False: store the inputs, answer nothing (the followers' node is not active)
        self.active = active
        self.buffer = StepBuffer(self, rho_key=RHO)
        self.steps = StepInputs(node, self, waitset)
        self._subs: dict[object, object] = {}  # input key -> subscription
        self._decoder: StateDecoder | None = None
        self._batch: ConsensusBatch | None = None
        self._block: ControlBlockEncoder | None = None  # the batch's controls, encoded together
        self._publish_each: list = []  # each batch follower's publish_encoded, in its order
        self._plain: PlainStep | None = None
        self._plain_due = None  # the plain step stored at this wake, to answer
        #: wakes whose inputs were one plain step (answered without the general path)
        self.plain_steps = 0
        self._batch_known = False  # False: build them again before the next step

    def attach(self, agent, n: int) -> Reader:
        """Feed follower ``agent`` (configured: neighbours, pinning, rho range) from now on."""
        reader = self.buffer.add_reader(agent.agent_id, agent.neighbors, agent.pinned,
                                        agent.rho_range)
        reader.owner = agent
        qos = profile(DATA_QOS)
        if self._decoder is None:
            self._decoder = StateDecoder(n)
        if RHO not in self._subs:
            self._subs[RHO] = self.steps.subscribe(SchedulingParameter, RHO, qos, RHO)
        for j in self.buffer.state_keys(reader):
            if j not in self._subs:
                self._subs[j] = self.steps.subscribe(AgentState, state_topic(j), qos, j)
        self._batch_known = False
        return reader

    def tables_changed(self) -> None:
        """Compute the batch again: a follower's gain table changed (a new schedule)."""
        self._batch_known = False

    def activate(self) -> None:
        """Answer steps from now on, first the newest one complete now (stored while inactive)."""
        self.active = True
        if not self._batch_known:  # now, not in the first step
            self._build_batch()
            self._warm()
        self.drained()

    def _warm(self) -> None:
        """Compute and encode one batch of controls on zeros, discarded.

        So step 0 pays no first call (measured at N = 50 in real time: the first steps'
        controls came late).
        """
        batch = self._batch
        if batch is None:
            return
        U = batch.controls(0.0, np.zeros((batch.rows, batch.n)))
        zeros = np.zeros(batch.size, dtype=np.int64)
        self._block.encode(0, 0, 0, U, zeros, zeros)
        self._block.serve(batch, 0.0, np.zeros((batch.rows, batch.n)), 0, 0, 0,
                          np.zeros(batch.rows, dtype=np.int32),
                          np.zeros(batch.rows, dtype=np.uint32))

    def deactivate(self) -> None:
        """Answer no step and send no control again until :meth:`activate`."""
        self.active = False

    def _build_batch(self) -> None:
        """Compute the followers' controls together, if there are enough on one grid.

        Also the plain step's decoder (:class:`agent_node.plain_step.PlainStep`) for the
        inputs as subscribed now (waitset only: it reads a wake's whole batch), decoding
        into arrays where the controls are computed together.
        """
        self._batch_known, self._batch, self._block, self._plain = True, None, None, None
        readers = self.buffer.readers
        tables = [r.owner.table for r in readers]
        if not readers or any(t is None for t in tables):
            return
        if len(readers) >= BATCH_MIN:
            try:  # the state columns are 1.. (column 0 is rho): rows of row[1:]
                self._batch = ConsensusBatch(
                    tables, [r.own - 1 for r in readers],
                    [[c - 1 for c in r.neighbors] for r in readers],
                    [None if r.leader is None else r.leader - 1 for r in readers])
            except ValueError:  # not one grid: each follower on its own
                self._batch = None
        if self._batch is not None:
            self._block = ControlBlockEncoder([r.agent_id for r in readers], self._batch.p)
            self._publish_each = [r.owner.publish_encoded for r in readers]  # in ids' order
        if self.steps.waitset:
            self._plain = PlainStep(self.buffer, self.steps.inputs.order(), self._decoder.n,
                                    vector=self._batch is not None)

    @property
    def subscriptions(self) -> list:
        """Return the subscriptions of every input."""
        return list(self._subs.values())

    def wake_sources(self) -> list:
        """Return the :class:`lpv_ros.spin.WakeSource` of these inputs (waitset), if any."""
        return [self.steps] if self.steps.waitset and self._subs else []

    def destroy(self) -> None:
        """Destroy every input subscription."""
        self.steps.destroy()
        self._subs.clear()

    # ------------------------------------------------------------ lpv_ros.drain.StepHandler
    def inputs(self, batch: list[tuple[object, bytes]]) -> None:
        """Store the inputs of one wake: as one plain step if it is one, else one by one.

        Inactive, always one by one: a plain step is marked answered as it is stored.
        """
        if not self._batch_known:
            self._build_batch()
        plain = self._plain
        if plain is not None and self.active:
            self._plain_due = plain.store(batch)
            if self._plain_due is not None:
                self.plain_steps += 1
                return
        if self.buffer.newest(RHO) > 0:
            batch = self._new_run_first(batch)
        for key, data in batch:
            self.input(key, data)

    @staticmethod
    def _new_run_first(batch: list[tuple[object, bytes]]) -> list[tuple[object, bytes]]:
        """Move rho of step 0 (a new run) before the states taken with it.

        The take order puts rho last (a state is judged stale against the newest rho); a
        new run is told by rho (:mod:`agent_node.step_buffer`), and the states of the new
        step 0 in the same wake must come after it, not be taken for late copies.
        """
        first = []
        for key, data in batch:
            if key == RHO:
                try:
                    if decode_rho(data)[0] == 0:
                        first.append((key, data))
                except CdrError:
                    pass
        if not first:
            return batch
        return first + [e for e in batch if e not in first]

    def input(self, key, data: bytes) -> int | None:
        """Decode and store one input (CDR bytes); return its step (None: bad bytes)."""
        if key == RHO:
            try:
                step, rho, _rho_dot, _sec, _nsec = decode_rho(data)
            except CdrError as exc:
                return self._bad(key, exc)
            self.buffer.put_rho(step, rho)
        else:
            try:
                step, ident, sec, nsec, x = self._decoder.decode(data)
            except CdrError as exc:
                return self._bad(key, exc)
            self.buffer.put_state(key, step, ident, sec, nsec, x)
        return step

    def drained(self) -> None:
        """Let every follower answer the step now due to it (together, if they can)."""
        if not self.active:
            return
        plain = self._plain_due
        if plain is not None:
            self._plain_due = None
            self._answer_plain(plain)
            return
        due = self.buffer.due()
        if not due:
            return
        if not self._batch_known:
            self._build_batch()
        batch = self._batch
        if batch is not None and len(due) == batch.size:
            step, row = due[0][1], due[0][2]
            if all(d[1] == step and d[4] is None for d in due):
                U = batch.controls(row[0], np.array(row[1:], dtype=float))
                self._publish_together(step, U, [d[3][0] for d in due], [d[3][1] for d in due])
                return
        for reader, step, values, stamp, bad in due:
            reader.owner.serve(step, values, stamp, bad)

    def _answer_plain(self, plain) -> None:
        """Every follower answers the plain step (all at once with the batch, if any)."""
        if self._batch is not None:  # controls and messages in one compiled call
            sec, nsec = divmod(time.time_ns(), 1_000_000_000)
            for publish, data in zip(self._publish_each, self._block.serve(
                    self._batch, plain.rho, plain.X, plain.step, sec, nsec, plain.sec,
                    plain.nsec)):
                publish(data)
            return
        xs, stamps = plain.values()
        row = [plain.rho, *xs]
        for reader in self.buffer.readers:
            reader.owner.serve(plain.step, row, stamps[reader.own - 1], None)

    def _publish_together(self, step: int, U: np.ndarray, state_sec, state_nsec) -> None:
        """Every follower publishes its row of ``U`` (the batch's), encoded together."""
        sec, nsec = divmod(time.time_ns(), 1_000_000_000)
        for publish, data in zip(self._publish_each, self._block.encode(
                step, sec, nsec, U, state_sec, state_nsec)):
            publish(data)

    def expects(self, step: int) -> bool:
        """Whether a follower that has not answered ``step`` needs an input still coming."""
        return self.buffer.expects(step)

    def newest(self, key) -> int:
        """Return the newest step of input ``key`` stored (-1: none)."""
        return self.buffer.newest(key)
