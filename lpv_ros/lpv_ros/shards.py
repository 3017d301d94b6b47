# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""A node's endpoints spread over several DDS participants of one process: a step linear in N.

Fast DDS 2.14 addresses a DATA or HEARTBEAT submessage to no reader in particular
(ENTITYID_UNKNOWN) when its writer has matched readers of different entity ids
(``RTPSMessageGroup``'s ``get_entity_id``): every state has the hub's reader and the
recorder's, every control the plant's and the recorder's.  The receiving participant
offers such a message to every reader it has (``MessageReceiver::findAllReaders``, each
visit taking the reader's mutex), so a participant with R readers that receives M such
messages a step does M x R visits: at N = 1000 the recorder 2001 x 2005, the hub
1001 x 1003 and the plant 1000 x 1000 a step, in its receive thread.

The second limit is the writer's: a participant's shared-memory segment holds at most
512 buffers at once (Fast DDS 2.14: segment size over a 1 KiB mean; rmw_fastrtps's
``LOCALHOST`` discovery range, this project's default, always adds a default segment), and
every sample sent keeps one until each reader's receive thread has processed it.  The
plant writes a step's N + 1 states at once and the hub a step's N controls: beyond 512 the
writer drops the samples it cannot place (``SharedMemTransport::send``: a failed
allocation is a silent discard), for every reader, recovered only at the next heartbeat:
the stalls of N = 1000 (bench/RESULTS.md).

So a node's endpoints beyond :data:`SHARD_ENDPOINTS` of one kind go to further
participants of its own process (:class:`Shards`, one per owner node: an rclpy
:class:`Context` each, with a hidden node of the owner's name and namespace, so the ROS
graph still shows the owner as their reader or writer): reader (or writer, or follower
node of a hub) number i lives in participant i // SHARD_ENDPOINTS.  M x R becomes
M x SHARD_ENDPOINTS and a burst per segment at most SHARD_ENDPOINTS samples.  The rcl
wait sets of :mod:`lpv_ros.spin` take subscriptions of any context.  Below the threshold
nothing changes (one participant, as every run of up to 255 followers).  Decisions: the
threshold is a constant, not a parameter: 256 is half a segment, and every participant
costs discovery at start-up (each endpoint is announced to each participant) and counts
against rmw_fastrtps's ``LOCALHOST`` range of 32 participants per host (its initial
peers), which N = 1000 (18 participants) keeps well inside.
"""

from __future__ import annotations

import os

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

__all__ = ["SHARD_ENDPOINTS", "SHARD_ENV", "Shards", "shards_of"]

#: The environment variable that overrides :data:`SHARD_ENDPOINTS` (tests, experiments:
#: a run of a few followers then uses several participants per node).
SHARD_ENV = "LPV_SHARD_ENDPOINTS"
#: Endpoints of one kind per DDS participant of a node (see the module docstring).
SHARD_ENDPOINTS = max(1, int(os.environ.get(SHARD_ENV) or 256))


class Shards:
    """The participants that host a node's endpoints, :data:`SHARD_ENDPOINTS` each.

    One per owner node (:func:`shards_of`); destroyed when the owner's context shuts down.

    Parameters
    ----------
    owner : rclpy.node.Node
        The node whose endpoints these are; its own participant hosts the first ones.
    per : int, optional
        Endpoints of one kind per participant (default :data:`SHARD_ENDPOINTS`).
    """

    def __init__(self, owner: Node, per: int | None = None) -> None:
        self.owner = owner
        self.per = max(1, int(SHARD_ENDPOINTS if per is None else per))
        self._nodes: list[Node | None] = []
        self._contexts: list[Context] = []

    @property
    def participants(self) -> int:
        """Return how many participants host the owner's endpoints (its own included)."""
        return 1 + len(self._contexts)

    def context_for(self, index: int) -> Context:
        """Return the context of endpoint (or follower node) number ``index`` (from 0)."""
        shard = int(index) // self.per
        if shard == 0:
            return self.owner.context
        while len(self._contexts) < shard:
            self._add()
        return self._contexts[shard - 1]

    def node_for(self, index: int) -> Node:
        """Return the node on which endpoint number ``index`` (from 0) is created."""
        shard = int(index) // self.per
        if shard == 0:
            return self.owner
        ctx = self.context_for(index)
        if self._nodes[shard - 1] is None:
            self._nodes[shard - 1] = Node(
                self.owner.get_name(), namespace=self.owner.get_namespace(), context=ctx,
                use_global_arguments=False, enable_rosout=False,
                start_parameter_services=False)
        return self._nodes[shard - 1]

    def topic_for(self, node: Node, topic: str) -> str:
        """Return ``topic`` as ``node`` must name it: the owner's resolved name in a shard.

        A shard's context has none of the owner's command-line remaps, so a shard reads
        and writes the topic the owner would.
        """
        return topic if node is self.owner else self.owner.resolve_topic_name(topic)

    def _add(self) -> None:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=self.owner.context.get_domain_id(),
                   signal_handler_options=SignalHandlerOptions.NO)
        self._contexts.append(ctx)
        self._nodes.append(None)
        if len(self._contexts) == 1:  # the owner's context ending ends the shards too
            self.owner.context.on_shutdown(self.destroy)

    def destroy(self) -> None:
        """Destroy the hidden nodes and shut the added contexts down (idempotent)."""
        nodes, contexts = self._nodes, self._contexts
        self._nodes, self._contexts = [], []
        for node in nodes:
            if node is not None:
                node.destroy_node()
        for ctx in contexts:
            ctx.try_shutdown()


def shards_of(owner: Node) -> Shards:
    """Return the :class:`Shards` of ``owner`` (made at the first call, kept on it)."""
    found = getattr(owner, "_lpv_shards", None)
    if found is None:
        found = owner._lpv_shards = Shards(owner)
    return found
