# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""The bag recorder: the network's topics into a rosbag2 directory (MCAP), without rosbag2.

Run it as ``ros2 run lpv_recorder record --ros-args -p output:=DIR [-p ...]`` or ``lpv
record DIR`` (``lpv run`` starts it by default).  It subscribes with ``raw=True``, so the
CDR bytes rclpy receives go to the bag untouched (nothing is deserialized), with the QoS
of :mod:`lpv_ros.topics` (``SCHEDULE_QOS`` for the latched ``gain_schedule``, so a
recorder started late still gets it; ``RECORD_QOS`` for the per-step topics), and writes
them with :class:`~lpv_bag.bag_writer.BagWriter`: a rosbag2 directory (Jazzy's
``metadata.yaml`` version 9 and MCAP files) whose message definitions and type hashes
come from the installed ``.msg`` files (:func:`lpv_bag.bag_types.make_typestore`).
The QoS profiles the publishers offer (``get_publishers_info_by_topic``) are stored per
topic, so ``gain_schedule`` replays latched.  The node is named ``recorder``
(:data:`lpv_ros.topics.RECORDER_NODE`): the plant waits for that reader on every topic.

ROS parameters (:data:`PARAMETERS`: typed, ranged and read-only, read once at start; a
wrong type or a value out of range is one line and exit status 2):

``output`` (string, ``''``)
    Bag directory to create; ``''``: ``rosbag2_<YYYY_MM_DD-HH_MM_SS>`` in the working
    directory (as ``ros2 bag record``).  It must not exist yet.
``topics`` (string array, unset)
    Topics to record (relative names resolve in the node's namespace).  Unset (``['']``,
    as the installed parameter file has it): the network's topics
    (:func:`lpv_ros.topics.network_topics`) and ``/diagnostics``.
``num_followers`` (int, -1)
    N for the default topics.  -1: learn it from the gain schedule and from the topics
    that appear in the graph (subscribing as they are discovered).
``chunk_size`` (int, 262144)
    Bytes after which the current MCAP chunk is written out.
``flush_period`` (double, 0.2)
    Seconds after which a non-empty chunk is written out and flushed anyway, so a killed
    recorder loses at most this much.
``max_bagfile_duration`` (double, 60.0)
    Seconds of messages per MCAP file (``<bag>_0.mcap``, ``<bag>_1.mcap``, ...; rosbag2's
    splitting): the MCAP writer holds the index of every chunk of its open file in
    memory, so without splitting a recorder grows by ~40 kB/s at 200 Hz.  0: one file.
``drain_time`` (double, 0.3)
    On SIGINT/SIGTERM, keep taking messages until none came for this long (at most
    ``drain_max``) before closing, so nothing published before the signal is lost.
``drain_max`` (double, 10.0)
    Upper bound of the drain [s] (a recorder that fell behind works off its queue).  A
    second signal closes at once.
``ready_file`` (string, ``''``)
    Written once the subscriptions exist (JSON: ``bag``, subscribed ``topics``,
    ``matched``: those whose subscription has matched a publisher, ``pending``: named
    topics whose type is not known yet) and rewritten whenever that changes; ``lpv run``
    waits for it before starting the plant, a test waits for ``matched``.
``counts_file`` (string, ``''``)
    Written when the bag is finalized: JSON ``{"received": {topic: count}, "written":
    {topic: count}}`` with topic names relative to the node's namespace (``rho``,
    ``agent_3/state``), every subscribed topic listed; ``''``: none.
``executor`` (string, ``waitset``)
    Accepted as every node's (:data:`lpv_ros.topics.EXECUTORS`); the recorder takes
    every topic itself in either case, its executor only serves the parameter services
    (every :data:`lpv_ros.spin.COLD_SECONDS`).

Cost per message: the recorder wakes every :data:`DRAIN_SECONDS` (no wake per message),
takes every queued message of every topic and appends its channel, DDS receive time
and CDR bytes to the open chunk (:meth:`BagRecorder.drain`: three list appends); the
chunk's records and indexes are built once per chunk
(:class:`~lpv_bag.mcap_file.McapFile`).  The subscriptions and their bag channels are
:class:`~lpv_recorder.recorded.RecordedTopics`; the main loop is
:mod:`lpv_recorder.run_loop`.

Shutdown: SIGINT or SIGTERM drains and finalizes the bag (MCAP summary and
``metadata.yaml``).  A bag cut by SIGKILL has no ``metadata.yaml``; every complete chunk
is recovered with ``lpv analyze --repair BAG`` (:func:`lpv_bag.bag_repair.repair_bag`).
"""

from __future__ import annotations

import gc
import sys
import time
from datetime import datetime
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from lpv_bag.bag_types import make_typestore
from lpv_bag.bag_writer import CHUNK_SIZE, BagWriter
from lpv_core.errors import LPVError
from lpv_ros import spin
from lpv_ros.drain import DrainedInputs
from lpv_ros.matches import MatchReporter
from lpv_ros.node_base import Once, write_report
from lpv_ros.node_help import help_requested
from lpv_ros.params import Param, declare, help_text
from lpv_ros.topics import (
    CLOCK,
    DIAGNOSTICS,
    DIAGNOSTICS_TYPE,
    GAIN_SCHEDULE,
    RECORDER_NODE,
    RHO,
    hand_run_profile,
    network_topics,
)

from .recorded import RecordedTopics, scenario_metadata
from .run_loop import cold_server, drain_until_quiet, finish, record_until_stopped

__all__ = ["BagRecorder", "PARAMETERS", "DRAIN_SECONDS", "scenario_metadata", "main"]

_GRAPH_POLL_SECONDS = 0.1
#: Seconds between two drains of every topic: 20 ms holds 4 steps at 200 Hz (20 at 1 kHz),
#: far below the RECORD_QOS depth of 1000 per topic.  Each drain costs, besides its
#: messages, one wake-up and one empty take per topic: 20 ms instead of 10 ms halves
#: that (measured with bench/bench_recorder.py: main-thread CPU per step at the floor's).
DRAIN_SECONDS = 0.02

#: The recorder's ROS parameters (read-only): declared, printed by --help and installed as
#: config/record.yaml from this one table.  ``topics`` [''] is unset.
PARAMETERS = (
    Param("output", "", "bag directory to create ('': rosbag2_<time>)"),
    Param("topics", [""], "topics to record (unset: the network's topics)"),
    Param("num_followers", -1, "N for the default topics (-1: discover)", low=-1),
    Param("chunk_size", CHUNK_SIZE, "bytes per MCAP chunk", low=1),
    Param("flush_period", 0.2, "seconds between chunk flushes", low=0.0, low_open=True),
    Param("max_bagfile_duration", 60.0, "seconds per MCAP file (a new file after; 0: one "
                                        "file)", low=0.0),
    Param("drain_time", 0.3, "quiet time before closing [s]", low=0.0),
    Param("drain_max", 10.0, "longest drain on shutdown [s]", low=0.0),
    Param("ready_file", "", "file written once subscribed"),
    Param("counts_file", "", "JSON of received and written counts, at the end"),
    Param("executor", spin.DEFAULT_EXECUTOR,
          "accepted as every node's: the recorder drains its topics in any case",
          choices=spin.EXECUTORS),
)
#: What a user adds after the installed parameter file.
CONFIG_EXAMPLE = "-p output:=run.bag -p topics:=[/rho,/clock]"


class BagRecorder(Node):
    """Subscribe raw to the network's topics and write every message to an MCAP rosbag2 bag.

    See the module docstring for the parameters.  The bag's topic is created at its first
    message, with the QoS profiles its publishers offer at that time.

    Parameters
    ----------
    node_name : str, optional
        Name of the node (default ``recorder``, which the plant waits for).
    **kwargs
        Passed to :class:`rclpy.node.Node` (``context``, ``parameter_overrides``, ...).

    Raises
    ------
    LPVError
        A parameter of the wrong type or out of range
        (:class:`lpv_ros.params.ParameterError`), the output exists or lpv_msgs is not
        installed.
    """

    def __init__(self, node_name: str = RECORDER_NODE, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        p = declare(self, PARAMETERS)
        self.num_followers = p["num_followers"]
        self.flush_period, self.drain_time, self.drain_max = (
            p["flush_period"], p["drain_time"], p["drain_max"])
        self.ready_file, self.counts_file = p["ready_file"], p["counts_file"]
        self.executor_kind = p["executor"]
        self.path = Path(p["output"] or datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
        self.explicit = [t for t in p["topics"] if t] or None
        self.typestore = make_typestore(required=True)
        # every topic is taken in batches (lpv_ros.drain)
        self._inputs = DrainedInputs(self)
        #: messages taken so far (every topic)
        self.messages = 0
        self.once = Once(self.get_logger())
        self._schedule_seen = b""  # the last gain schedule read (its scenario is in custom_data)
        self._last_flush = time.monotonic()
        self._last_poll = -1.0
        self._ready_state = None
        self._matched: set[str] = set()  # topics whose reader has matched a writer
        self.writer = BagWriter(self.path, chunk_size=p["chunk_size"],
                                split_seconds=p["max_bagfile_duration"],
                                custom_data={"recorder": "lpv_recorder/record"})
        self.recorded = RecordedTopics(self, self._inputs, self.writer, self.typestore, self.once,
                                     discover=self.explicit is None and self.num_followers < 0)
        self._take = self._taker()
        self._reporter = MatchReporter(self)  # its readers' matches, for a hand-run plant
        self._subscribe_initial()
        self.get_logger().info(f"recording {len(self.recorded.subs)} topics to {self.path}"
                               + (" (discovering agent topics)" if self.discover else ""))

    @property
    def discover(self) -> bool:
        """Whether the agent topics are still being discovered (N not known yet)."""
        return self.recorded.discover

    def _subscribe_initial(self) -> None:
        """Subscribe to the named (or the network's) topics and to what the graph knows."""
        if self.explicit is not None:
            wanted = self.explicit
        elif self.num_followers >= 0:
            wanted = network_topics(self.num_followers)
        else:
            wanted = [GAIN_SCHEDULE, RHO, CLOCK]
        for name in wanted:
            self.recorded.want(name)
        if self.explicit is None:  # every node process's 1 Hz DiagnosticArray, beside them
            self.recorded.subscribe(self.resolve_topic_name(DIAGNOSTICS), DIAGNOSTICS_TYPE)
        self._poll_graph()

    def _poll_graph(self) -> None:
        self._last_poll = time.monotonic()
        self.recorded.poll_graph()

    def _read_schedule(self, data: bytes) -> None:
        """Read a gain schedule, the only message ever deserialized.

        Its scenario goes into the bag's metadata, and N from it while discovering.
        """
        from rclpy.serialization import deserialize_message

        from lpv_msgs.msg import GainSchedule

        if data == self._schedule_seen:  # latched: the same message again
            return
        self._schedule_seen = data
        try:
            msg = deserialize_message(data, GainSchedule)
        except Exception as exc:  # a foreign schedule: keep discovering from the graph
            self.get_logger().warning(f"gain_schedule does not decode ({exc})")
            return
        self.writer.custom_data.update(scenario_metadata(msg))
        if self.discover:
            self.num_followers = int(msg.num_followers)
            self.recorded.learn_followers(self.num_followers)
            self.get_logger().info(f"gain schedule: N = {self.num_followers}; recording all "
                                   "agent topics")

    # ------------------------------------------------------------------ writing
    def _taker(self):
        """The drain's handler: a message's channel, receive time and bytes into the chunk."""
        channels, times, data = self.writer.message_buffers()
        add_channel, add_time, add_data = channels.append, times.append, data.append

        def take(channel: int, cdr: bytes, received_ns: int) -> None:
            add_channel(channel)
            add_time(received_ns)
            add_data(cdr)

        return take

    def destroy_node(self) -> None:
        """Destroy the recorder and its drained inputs."""
        self._inputs.destroy()
        super().destroy_node()

    def drain(self) -> int:
        """Write every message queued on every topic, stamped by DDS at receipt.

        Returns
        -------
        int
            Messages taken.
        """
        if self.writer.closed:
            n = self._inputs.drain(self.recorded.count_late)
        else:
            n = self._inputs.drain(self._take)
            if n:
                channels, _times, data = self.writer.message_buffers()
                topics = self.recorded
                if topics.unseen:  # a topic's first messages: its channel before the chunk
                    topics.add_topics(channels[-n:])
                if topics.schedules:
                    for i in range(len(channels) - n, len(channels)):
                        if channels[i] in topics.schedules:
                            self._read_schedule(data[i])
                self.writer.commit()
        self.messages += n
        return n

    def flush(self) -> None:
        """Write the open chunk (if it holds a message) and flush the file."""
        self._last_flush = time.monotonic()
        self.writer.flush()

    def housekeeping(self) -> None:
        """Periodic work of the main loop: flush chunks, poll the graph, signal readiness."""
        self.drain()
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self.flush()
        if now - self._last_poll >= _GRAPH_POLL_SECONDS:
            self._poll_graph()
            self._report_matched()

    def _report_matched(self) -> None:
        """Say what the readers matched: on ``_matched`` and in the ready file (if set).

        Matched: a topic whose reader has matched a writer (this reader's own side of the
        match, a DDS count: no graph search) at some poll; a topic once matched is not
        counted again (at N = 1000, 2005 counts ten times a second were a tenth of a core).
        A plant started by hand waits for this report before step 0
        (:mod:`lpv_ros.matches`); ``lpv run`` waits for the ready file.
        """
        seen = self._matched
        before = len(seen)
        new = [t for t, sub in self.recorded.subs.items()
               if t not in seen and sub.get_publisher_count() > 0]
        seen.update(new)
        if new and not self.writer.closed:
            self.recorded.prepare(new)  # their bag topics now, not at their first messages
        if len(seen) != before or self._reporter.last is None:
            self._reporter.report(reading=(self.recorded.relative(t) for t in seen))
        if self.ready_file:
            self._write_ready()

    def _write_ready(self) -> None:
        """(Re)write the ready file: bag, topics subscribed, matched and still pending."""
        matched = sorted(self._matched)
        state = (sorted(self.recorded.subs), matched, sorted(self.recorded.pending))
        if state == self._ready_state:
            return
        self._ready_state = state
        write_report(self.ready_file, {"bag": str(self.path), "topics": state[0],
                                       "matched": matched, "pending": state[2]})

    def counts(self) -> dict:
        """Messages received and written per topic (relative names).

        Returns
        -------
        dict
            ``{"received": {topic: count}, "written": {topic: count}}``
            (:meth:`RecordedTopics.counts`).
        """
        return self.recorded.counts()

    def close(self) -> dict:
        """Finalize the bag (MCAP summary, metadata.yaml) and write the counts file.

        Returns
        -------
        dict
            Messages written per topic (absolute names).
        """
        written = self.writer.close()
        if self.counts_file:
            write_report(self.counts_file, self.counts())
        return written


def main(args: list[str] | None = None) -> int:
    """Record until SIGINT/SIGTERM, then drain, finalize the bag and exit 0 (2: bad input)."""
    argv = sys.argv[1:] if args is None else args
    if help_requested(argv):
        print(help_text("ros2 run lpv_recorder record", PARAMETERS,
                        "Records the network's topics into a rosbag2 bag (MCAP)."))
        return 0
    # SIGINT/SIGTERM only counted: the first asks for a drained stop, the second for an
    # at-once one (a signal that came while the executable was starting counts too)
    stop = spin.Stopper().install()
    hand_run_profile()  # the run's Fast DDS profile, unless one is named
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    status = 0
    try:
        try:
            node = BagRecorder()
        except LPVError as exc:
            print(f"record: error: {exc}", file=sys.stderr)
            return 2
        # every topic is taken by the drain, every DRAIN_SECONDS; the executor (parameter
        # services) is served every COLD_SECONDS
        executor = spin.make_executor(node.executor_kind)
        executor.add_node(node)
        serve_cold = cold_server(executor)
        gc.collect()
        gc.freeze()  # what setup made is never scanned again by the collector
        record_until_stopped(node, stop, serve_cold, DRAIN_SECONDS)
        drain_until_quiet(node, stop, serve_cold)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # still finalize what was recorded
        print(f"record: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        status = 1
    finally:
        finish(node, executor, stop)
    return status


if __name__ == "__main__":
    sys.exit(main())
