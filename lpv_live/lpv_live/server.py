# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The Foxglove WebSocket side of the live view: server, channels, clients, slow clients.

:class:`LiveServer` wraps ``foxglove.start_server`` on a context of its own.  A channel
of a ROS topic carries the topic's CDR bytes as they came from DDS (``encoding`` ``cdr``,
``schemaEncoding`` ``ros2msg`` with the message definition of the installed ``.msg``
files); a derived channel carries JSON (``jsonschema``).  Nothing is encoded for a
channel no client subscribes to (:meth:`LiveServer.has_sinks`).

Slow clients: ``Channel.log`` never blocks; the SDK keeps an outbox of
``message_backlog_size`` messages per client and drops the oldest data message of a full
one.  foxglove-sdk 0.30.3 does not say how many it dropped: it logs ``outbox for client
ADDR full`` (once per client), which :class:`SlowClients` counts from the SDK's log
records.  Latched topics (``gain_schedule``) are sent again to each client that
subscribes, as a late DDS reader gets them.
"""

from __future__ import annotations

import json
import logging
import math
import re
import threading

import foxglove
from foxglove import Channel, Context, Schema
from foxglove.websocket import ServerListener

__all__ = ["LiveServer", "SlowClients"]

#: Logger of the SDK's lossy per-client send (foxglove-sdk 0.30.3).
SEND_LOGGER = "foxglove.websocket.connected_client.send_lossy"
_FULL = re.compile(r"outbox for client (?P<client>\S+) full")


def _finite(value):
    """``value`` with every non-finite float replaced by None (lists and dicts walked)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


class SlowClients(logging.Handler):
    """Count the SDK's reports of a client whose outbox filled (messages dropped)."""

    def __init__(self) -> None:
        super().__init__(level=logging.INFO)
        self.lock = threading.Lock()
        self.clients: set[str] = set()
        self.events = 0

    def emit(self, record: logging.LogRecord) -> None:
        """Take one SDK log record (called from the SDK's threads)."""
        m = _FULL.search(record.getMessage())
        if m is not None:
            with self.lock:
                self.events += 1
                self.clients.add(m["client"])


class _Listener(ServerListener):
    """Client subscriptions: counted, and latched channels re-sent to a new subscriber."""

    def __init__(self, server: LiveServer) -> None:
        self.server = server

    def on_subscribe(self, client, channel) -> None:
        self.server.subscribed(client.id, channel.id, +1)

    def on_unsubscribe(self, client, channel) -> None:
        self.server.subscribed(client.id, channel.id, -1)


class LiveServer:
    """A Foxglove WebSocket server with one channel per topic.

    Parameters
    ----------
    host : str
        Address to bind (``127.0.0.1``: this host only; ``0.0.0.0``: every interface).
    port : int
        Port; 0 picks a free one (:attr:`port` says which).
    backlog : int
        Messages kept per client before the oldest is dropped (``message_backlog_size``).
    name : str
        The server's name, shown by Foxglove.
    """

    def __init__(self, host: str, port: int, backlog: int, name: str = "lpv live view") -> None:
        self.lock = threading.Lock()
        self.context = Context()
        self.channels: dict[str, Channel] = {}
        self._latched: dict[int, bytes] = {}  # channel id -> its last message
        self._latched_ids: set[int] = set()
        self.subscriptions: dict[tuple[int, int], int] = {}
        self.clients_seen: set[int] = set()
        self.slow = SlowClients()
        sdk_log = logging.getLogger(SEND_LOGGER)
        sdk_log.addHandler(self.slow)
        sdk_log.setLevel(logging.INFO)
        sdk_log.propagate = False  # counted here, said once in the node's own log
        foxglove._foxglove.enable_logging(logging.INFO)  # the SDK's records reach logging
        self.server = foxglove.start_server(
            name=name, host=host, port=int(port), context=self.context,
            server_listener=_Listener(self), message_backlog_size=int(backlog))
        self.host, self.port = host, int(self.server.port)

    def ros_channel(self, topic: str, ros_type: str, definition: str,
                    latched: bool = False) -> Channel:
        """Advertise a channel of ROS messages (CDR bytes, ros2msg schema)."""
        ch = Channel(topic, schema=Schema(name=ros_type, encoding="ros2msg",
                                          data=definition.encode()),
                     message_encoding="cdr", context=self.context)
        self.channels[topic] = ch
        if latched:
            self._latched_ids.add(ch.id())
        return ch

    def json_channel(self, topic: str, schema: dict) -> Channel:
        """Advertise a channel of JSON messages with a JSON schema."""
        ch = Channel(topic, schema=schema, context=self.context)
        self.channels[topic] = ch
        return ch

    def log_latched(self, ch: Channel, data: bytes, log_time: int) -> None:
        """Send a latched topic's message and keep it for clients that subscribe later."""
        with self.lock:
            self._latched[ch.id()] = data
        ch.log(data, log_time=log_time)

    def subscribed(self, client: int, channel: int, delta: int) -> None:
        """Count a client's (un)subscription to a channel (the server's listener thread)."""
        with self.lock:
            self.clients_seen.add(client)
            key = (client, channel)
            self.subscriptions[key] = self.subscriptions.get(key, 0) + delta
            if self.subscriptions[key] <= 0:
                del self.subscriptions[key]
            data = self._latched.get(channel) if delta > 0 else None
        if data is not None:  # a late subscriber gets the latched message, to it alone
            for ch in self.channels.values():
                if ch.id() == channel:
                    ch.log(data, sink_id=client)

    @staticmethod
    def json_bytes(message: dict) -> bytes:
        """Encode a derived message as its channel's JSON bytes (NaN and inf as null)."""
        try:
            return json.dumps(message, allow_nan=False).encode()
        except ValueError:  # a diverging run: JSON has no inf or NaN
            return json.dumps(_finite(message), allow_nan=False).encode()

    def state(self) -> dict:
        """Return the clients, subscriptions and slow clients so far."""
        with self.lock:
            clients = {c for c, _ in self.subscriptions}
            subs = len(self.subscriptions)
        with self.slow.lock:
            slow, events = len(self.slow.clients), self.slow.events
        return {"clients": len(clients), "clients_seen": len(self.clients_seen),
                "subscriptions": subs, "slow_clients": slow, "slow_client_events": events}

    def url(self, host: str | None = None) -> str:
        """``ws://HOST:PORT`` of the server."""
        return f"ws://{host or self.host}:{self.port}"

    def stop(self) -> None:
        """Stop the server and detach the log handler."""
        self.server.stop()
        logging.getLogger(SEND_LOGGER).removeHandler(self.slow)
