# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The Foxglove WebSocket side of the live view: server, channels, clients, slow clients.

:class:`LiveServer` wraps ``foxglove.start_server`` on a context of its own.  A channel
of a ROS topic carries the topic's CDR bytes as they came from DDS (``encoding`` ``cdr``,
``schemaEncoding`` ``ros2msg`` with the message definition of the installed ``.msg``
files); a derived channel carries JSON (``jsonschema``).  Nothing is handed over for a
channel no client subscribes to.

Slow clients.  Each message goes to each subscribed client by itself
(``Channel.log(..., sink_id=client)``), and the view keeps, per client
(:class:`ClientQueue`), the bytes it handed the SDK for it and the bytes the SDK has
written to the client's TCP socket (the kernel's count of bytes acknowledged plus those
still in the socket's send queue, read from the socket itself: ``TCP_INFO`` and
``SIOCOUTQ`` on a duplicate of the server's descriptor).  Their difference is what waits
in the SDK's outbox for that client.  When it exceeds ``queue_bytes`` the client's queue
*closes*: its messages are dropped, and counted, by the view, until the client has taken
half of it; other clients and the run do not notice.  So the SDK's own outbox (which
drops the oldest message of a full one, ``message_backlog_size``, and reports it only in
a log line throttled to one per 30 s for the whole process) is a backstop that a paired
client never reaches; its reports are still counted per client (``sdk_full``).

Which socket is which client: the SDK logs ``Client ADDR subscribed to channel C`` on the
thread that then calls the listener's ``on_subscribe(client, C)``; the view pairs the
two (and falls back to registration order, ``Registered client ADDR``, where the SDK
logs no such line).  A client whose socket is not found (another SDK version, not
Linux) is never closed by the view: its drops are the SDK's, seen only as ``sdk_full``.
Latched topics (``gain_schedule``) are sent again to each client that subscribes, as a
late DDS reader gets them, and never dropped.
"""

from __future__ import annotations

import fcntl
import json
import logging
import math
import os
import re
import socket
import struct
import termios
import threading
import time

import foxglove
from foxglove import Channel, Context, Schema
from foxglove.websocket import ServerListener

__all__ = ["LiveServer", "ClientQueue", "QUEUE_BYTES", "FRAME_BYTES"]

#: Loggers of the SDK (foxglove-sdk 0.30.3): the lossy per-client send, client events.
SEND_LOGGER = "foxglove.websocket.connected_client.send_lossy"
CLIENT_LOGGER = "foxglove.websocket.connected_client"
SERVER_LOGGER = "foxglove.websocket.server"
_FULL = re.compile(r"outbox for client (?P<client>\S+) full")
_SUBSCRIBED = re.compile(r"Client (?P<client>\S+) subscribed to channel (?P<channel>\d+)")
_REGISTERED = re.compile(r"^Registered client (?P<client>\S+)")
_UNREGISTERED = re.compile(r"^Unregistered client (?P<client>\S+)")
#: Bytes a client may have waiting in the view's server before its queue closes.
QUEUE_BYTES = 1 << 20
#: Bytes of a message frame besides the payload: WebSocket header (2 below 126 bytes),
#: opcode, subscription id, log time.
FRAME_BYTES = 2 + 1 + 4 + 8
#: Seconds between two looks for the socket of a client not found yet.
SCAN_SECONDS = 0.5
#: Seconds between two reads of the clients' sockets (a queue opens or closes at most this
#: late: 0.2 s of the paper example's messages is 1 800, far below the SDK's backlog).
READ_SECONDS = 0.2
#: Offset of ``tcpi_bytes_acked`` in Linux's ``struct tcp_info``.
_TCPI_BYTES_ACKED = 120


def _finite(value):
    """``value`` with every non-finite float replaced by None (lists and dicts walked)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def _split_address(address: str) -> tuple[str, int] | None:
    host, _, port = address.rpartition(":")
    try:
        return host.strip("[]"), int(port)
    except ValueError:
        return None


def socket_written(fd: int) -> int | None:
    """Bytes written to TCP socket ``fd`` so far: acknowledged plus still queued; None if not.

    Read on a duplicate of the descriptor (closing it leaves the socket as it is).
    """
    try:
        s = socket.socket(fileno=os.dup(fd))
    except OSError:
        return None
    try:
        info = s.getsockopt(socket.IPPROTO_TCP, socket.TCP_INFO, 256)
        queued = struct.unpack("i", fcntl.ioctl(s.fileno(), termios.TIOCOUTQ, b"\0" * 4))[0]
        return struct.unpack_from("Q", info, _TCPI_BYTES_ACKED)[0] + queued
    except (OSError, struct.error):
        return None
    finally:
        s.close()


def find_socket(port: int, peer: tuple[str, int]) -> tuple[int, str] | None:
    """The descriptor of this process's TCP socket on local ``port`` to ``peer``, and its link."""
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return None
    for name in fds:
        fd = int(name)
        try:
            link = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if not link.startswith("socket:"):
            continue
        try:
            s = socket.socket(fileno=os.dup(fd))
        except OSError:
            continue
        try:
            if s.type != socket.SOCK_STREAM or s.family not in (socket.AF_INET,
                                                                 socket.AF_INET6):
                continue
            local, remote = s.getsockname(), s.getpeername()
            if local[1] == port and remote[1] == peer[1] and \
                    socket.inet_pton(s.family, remote[0]) == _pton(s.family, peer[0]):
                return fd, link
        except OSError:
            continue
        finally:
            s.close()
    return None


def _pton(family: int, host: str) -> bytes | None:
    try:
        return socket.inet_pton(family, host)
    except OSError:
        if family == socket.AF_INET6:  # an IPv4 peer on a dual-stack socket
            try:
                return socket.inet_pton(family, "::ffff:" + host)
            except OSError:
                return None
        return None


class ClientQueue:
    """One client: what the view handed it, what it took, what was dropped.

    Parameters
    ----------
    ident : int
        The SDK's client id (the ``sink_id`` of its messages).
    address : str or None
        ``HOST:PORT`` of the client, once known.
    """

    def __init__(self, ident: int, address: str | None = None) -> None:
        self.id = ident
        self.address = address
        self.connected = True
        self.fd: int | None = None
        self.link: str | None = None
        self.offset: int | None = None  # written minus handed when first read
        self.handed = 0  # bytes handed by the main loop
        self.handed_latched = 0  # bytes re-sent from the listener's thread
        self.queued = 0  # bytes waiting in the server at the last poll
        self.open = True
        self.dropped = 0
        self.dropped_bytes = 0
        self.closed = 0  # times the queue closed
        self.sdk_full = 0  # the SDK's own reports of a full outbox

    def update(self, written: int, limit: int) -> bool:
        """Take the bytes written to the socket so far; open or close; True if it changed."""
        handed = self.handed + self.handed_latched
        if self.offset is None:  # control frames (server info, advertisements) are not ours
            self.offset = max(0, written - handed)
        self.queued = max(0, handed - (written - self.offset))
        if self.open and self.queued > limit:
            self.open = False
            self.closed += 1
            return True
        if not self.open and self.queued <= limit // 2:
            self.open = True
            return True
        return False

    def report(self) -> dict:
        """Return the client's counts (``per_client`` of ``/lpv/live_view``)."""
        return {"id": self.id, "address": self.address, "connected": self.connected,
                "watched": self.fd is not None, "queued_bytes": self.queued,
                "dropped": self.dropped, "dropped_bytes": self.dropped_bytes,
                "closed": self.closed, "sdk_full": self.sdk_full}


class _SdkLog(logging.Handler):
    """The SDK's client events: registrations, subscriptions, full outboxes."""

    def __init__(self, server: LiveServer) -> None:
        super().__init__(level=logging.DEBUG)
        self.server = server

    def emit(self, record: logging.LogRecord) -> None:
        """Take one SDK log record (called from the SDK's threads)."""
        self.server.sdk_record(record.getMessage())
        if record.name == CLIENT_LOGGER and record.levelno >= logging.INFO:
            logging.getLogger().handle(record)  # not propagated (its DEBUG ones): said here


class _Listener(ServerListener):
    """Client subscriptions: counted, and latched channels re-sent to a new subscriber."""

    def __init__(self, server: LiveServer) -> None:
        self.server = server

    def on_subscribe(self, client, channel) -> None:
        self.server.subscribed(client.id, channel.id, +1)

    def on_unsubscribe(self, client, channel) -> None:
        self.server.subscribed(client.id, channel.id, -1)


class LiveServer:
    """A Foxglove WebSocket server with one channel per topic and a queue per client.

    Parameters
    ----------
    host : str
        Address to bind (``127.0.0.1``: this host only; ``0.0.0.0``: every interface).
    port : int
        Port; 0 picks a free one (:attr:`port` says which).
    backlog : int
        The SDK's outbox per client in messages (``message_backlog_size``): the backstop.
    queue_bytes : int
        Bytes a client may have waiting before the view drops its messages.
    name : str
        The server's name, shown by Foxglove.
    """

    def __init__(self, host: str, port: int, backlog: int, queue_bytes: int = QUEUE_BYTES,
                 name: str = "lpv live view") -> None:
        self.lock = threading.Lock()
        self.context = Context()
        self.queue_bytes = int(queue_bytes)
        self.channels: dict[str, Channel] = {}
        self._latched: dict[int, bytes] = {}  # channel id -> its last message
        self._channel_by_id: dict[int, Channel] = {}
        self.subscriptions: dict[tuple[int, int], int] = {}
        self.clients: dict[int, ClientQueue] = {}
        self._registered: list[str] = []  # addresses, in registration order
        self._subscribing: dict[int, tuple[str, int]] = {}  # thread -> (address, channel)
        self._changed = True
        self._scan_next = 0.0
        self._read_next = 0.0
        #: channel id -> the ids of the open clients subscribed to it (rebuilt by poll)
        self.open_routes: dict[int, tuple[int, ...]] = {}
        #: channel id -> (open client queues, closed client queues)
        self.routes: dict[int, tuple[tuple[ClientQueue, ...], tuple[ClientQueue, ...]]] = {}
        self._log = _SdkLog(self)
        for name_, level in ((SEND_LOGGER, logging.INFO), (CLIENT_LOGGER, logging.DEBUG),
                             (SERVER_LOGGER, logging.INFO)):
            lg = logging.getLogger(name_)
            lg.addHandler(self._log)
            lg.setLevel(level)
        # counted here, said once in the node's own log
        logging.getLogger(SEND_LOGGER).propagate = False
        logging.getLogger(CLIENT_LOGGER).propagate = False
        # the SDK's records reach logging (its subscriptions' at DEBUG), the rest at INFO
        foxglove._foxglove.enable_logging(logging.DEBUG)
        logging.getLogger().setLevel(logging.INFO)
        self.server = foxglove.start_server(
            name=name, host=host, port=int(port), context=self.context,
            server_listener=_Listener(self), message_backlog_size=int(backlog))
        self.host, self.port = host, int(self.server.port)

    # ------------------------------------------------------------------ channels
    def ros_channel(self, topic: str, ros_type: str, definition: str,
                    latched: bool = False) -> Channel:
        """Advertise a channel of ROS messages (CDR bytes, ros2msg schema)."""
        ch = Channel(topic, schema=Schema(name=ros_type, encoding="ros2msg",
                                          data=definition.encode()),
                     message_encoding="cdr", context=self.context)
        self._add(topic, ch)
        if latched:
            with self.lock:
                self._latched.setdefault(ch.id(), b"")
        return ch

    def json_channel(self, topic: str, schema: dict) -> Channel:
        """Advertise a channel of JSON messages with a JSON schema."""
        ch = Channel(topic, schema=schema, context=self.context)
        self._add(topic, ch)
        return ch

    def _add(self, topic: str, ch: Channel) -> None:
        self.channels[topic] = ch
        with self.lock:
            self._channel_by_id[ch.id()] = ch

    def log_latched(self, ch: Channel, data: bytes, log_time: int) -> None:
        """Send a latched topic's message (never dropped) and keep it for later clients."""
        with self.lock:  # those subscribed now get it here, later ones on subscribing
            self._latched[ch.id()] = data
            clients = [self.clients[c] for c, channel in self.subscriptions
                       if channel == ch.id() and c in self.clients]
        for c in clients:
            ch.base.log(data, log_time, c.id)
            c.handed += len(data) + FRAME_BYTES

    def send(self, ch: Channel, data: bytes, log_time: int, cid: int | None = None) -> None:
        """Hand one message of ``ch`` (id ``cid``) to every open client subscribed to it."""
        opened, closed = self.routes.get(ch.id() if cid is None else cid, ((), ()))
        size = len(data) + FRAME_BYTES
        for c in opened:
            ch.base.log(data, log_time, c.id)
            c.handed += size
        for c in closed:
            c.dropped += 1
            c.dropped_bytes += size

    # ------------------------------------------------------------------ clients
    def sdk_record(self, text: str) -> None:
        """One log record of the SDK (its threads): client registrations and subscriptions."""
        m = _SUBSCRIBED.search(text)
        if m is not None:
            with self.lock:
                self._subscribing[threading.get_ident()] = (m["client"], int(m["channel"]))
            return
        m = _FULL.search(text)
        if m is not None:
            with self.lock:
                for c in self.clients.values():
                    if c.address == m["client"] and c.connected:
                        c.sdk_full += 1
                        return
                c = ClientQueue(-len(self.clients) - 1, m["client"])  # a client not seen
                c.sdk_full = 1
                self.clients[c.id] = c
            return
        m = _REGISTERED.search(text)
        if m is not None:
            with self.lock:
                self._registered.append(m["client"])
            return
        m = _UNREGISTERED.search(text)
        if m is not None:
            with self.lock:
                for c in self.clients.values():
                    if c.address == m["client"]:
                        c.connected = False
                self._changed = True

    def subscribed(self, client: int, channel: int, delta: int) -> None:
        """Count a client's (un)subscription to a channel (the server's listener thread)."""
        with self.lock:
            c = self.clients.get(client)
            if c is None:
                c = self.clients[client] = ClientQueue(client)
            if c.address is None:
                seen = self._subscribing.pop(threading.get_ident(), None)
                if seen is not None and seen[1] == channel:
                    c.address = seen[0]
                elif 0 < client <= len(self._registered):  # the SDK numbers them in order
                    c.address = self._registered[client - 1]
            key = (client, channel)
            self.subscriptions[key] = self.subscriptions.get(key, 0) + delta
            if self.subscriptions[key] <= 0:
                del self.subscriptions[key]
            self._changed = True
            data = self._latched.get(channel) if delta > 0 else None
            ch = self._channel_by_id.get(channel)
        if data and ch is not None:  # a late subscriber gets the latched message, to it alone
            ch.log(data, sink_id=client)
            c.handed_latched += len(data) + FRAME_BYTES

    def poll(self, read: bool = False) -> None:
        """Read each client's socket, open or close its queue, rebuild the routes.

        Called by the main loop before each drain; the sockets are read every
        :data:`READ_SECONDS`, or now with ``read``.
        """
        with self.lock:
            clients = [c for c in self.clients.values() if c.connected and c.id > 0]
            changed, self._changed = self._changed, False
        now = time.monotonic()
        if (read or now >= self._scan_next) and any(c.fd is None and c.address
                                                    for c in clients):
            self._scan_next = now + SCAN_SECONDS
            for c in clients:
                peer = _split_address(c.address) if c.fd is None and c.address else None
                found = find_socket(self.port, peer) if peer is not None else None
                if found is not None:
                    c.fd, c.link = found
        if now < self._read_next and not read:
            if changed:
                self._route()
            return
        self._read_next = now + READ_SECONDS
        for c in clients:
            if c.fd is None:
                continue
            try:
                same = os.readlink(f"/proc/self/fd/{c.fd}") == c.link
            except OSError:
                same = False
            written = socket_written(c.fd) if same else None
            if written is None:  # the connection is gone
                c.fd = None
                c.connected = c.connected and same
                changed = True
                continue
            changed |= c.update(written, self.queue_bytes)
        if changed:
            self._route()

    def _route(self) -> None:
        with self.lock:
            subs = list(self.subscriptions)
            clients = dict(self.clients)
        routes: dict[int, tuple[list, list]] = {}
        for client, channel in subs:
            c = clients.get(client)
            if c is None or not c.connected:
                continue
            opened, closed = routes.setdefault(channel, ([], []))
            (opened if c.open else closed).append(c)
        self.routes = {ch: (tuple(o), tuple(c)) for ch, (o, c) in routes.items()}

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
            per = [c.report() for c in self.clients.values()]
        slow = [p for p in per if p["dropped"] or p["sdk_full"]]
        return {"clients": len(clients), "clients_seen": sum(1 for p in per if p["id"] > 0),
                "subscriptions": subs, "slow_clients": len(slow),
                "dropped": sum(p["dropped"] for p in per),
                "slow_client_events": sum(p["closed"] + p["sdk_full"] for p in per),
                "per_client": per}

    def url(self, host: str | None = None) -> str:
        """``ws://HOST:PORT`` of the server."""
        return f"ws://{host or self.host}:{self.port}"

    def stop(self) -> None:
        """Stop the server and detach the log handler."""
        self.server.stop()
        for name in (SEND_LOGGER, CLIENT_LOGGER, SERVER_LOGGER):
            logging.getLogger(name).removeHandler(self._log)
