# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Topic names, node names and QoS of the live network, as plain data (no rclpy).

Every node, the bag recorder, the bag reader and the process runner take their names
and QoS from here, so a topic is spelled once.  Names are relative: a node may run in a
namespace.  :mod:`lpv_ros.qos` turns a :class:`QosSpec` into an rclpy profile.
"""

from __future__ import annotations

import hashlib
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

from lpv_core.jsondata import write_text_atomic
from lpv_core.topic_names import (  # spelled once, below the bag reader too
    CLOCK,
    GAIN_SCHEDULE,
    RHO,
    control_topic,
    parse_topic,
    state_topic,
)

__all__ = [
    "QosSpec", "SCHEDULE_QOS", "DATA_QOS", "DATA_WRITER_QOS", "RECORD_QOS", "CLOCK_QOS",
    "GAIN_SCHEDULE", "RHO", "CLOCK", "state_topic", "control_topic", "parse_topic",
    "publication_rank",
    "PLANT_NODE", "GAIN_SERVER_NODE", "RECORDER_NODE", "agent_node_name", "network_topics",
    "hub_node_name", "readers_by_agent", "HEARTBEAT_SECONDS", "NACK_SUPPRESSION_SECONDS",
    "HEARTBEAT_FOLLOWERS", "HEARTBEAT_MAX_SECONDS", "heartbeat_seconds", "writer_profile",
    "fastdds_profile", "PROFILES_ENV", "use_fastdds_profile", "hand_run_profile",
    "socket_buffer_bytes",
    "EXECUTORS", "DEFAULT_EXECUTOR", "DIAGNOSTICS", "DIAGNOSTICS_QOS", "DIAGNOSTICS_TYPE",
    "MATCHED", "MATCHED_QOS",
]

#: Executor names accepted by every node's ``executor`` parameter and ``--executor``
#: (:mod:`lpv_ros.spin`): ``waitset`` (per-step inputs in one rcl wait set, the rest on
#: a SingleThreadedExecutor serviced beside it), ``single`` (everything on the
#: SingleThreadedExecutor, a callback per message: the baseline).
EXECUTORS = ("waitset", "single")
#: The default.
DEFAULT_EXECUTOR = "waitset"


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data: keep-last ``depth``, reliability and durability."""

    depth: int
    reliable: bool = True
    transient_local: bool = False


#: ``gain_schedule`` on both ends: latched (reliable, transient_local, depth 1), so an
#: agent that joins late (or restarts) still gets the one schedule.
SCHEDULE_QOS = QosSpec(depth=1, reliable=True, transient_local=True)
#: The per-step topics (rho, states, controls) between plant and agents: reliable,
#: volatile; 10 steps of history cover a reader that is a few periods behind.
DATA_QOS = QosSpec(depth=10, reliable=True, transient_local=False)
#: Their writers (plant: rho and states; agents: controls): the same, with 100 steps of
#: history.  A reliable keep-last writer can resend only what its history still holds;
#: a reader whose shared-memory queue overflowed while it was starved of CPU (the
#: recorder, 62 topics) asks again later, and with 10 steps it was seen to lose a few
#: controls and the final step of a lockstep run (`bag_missing`).  Readers keep depth
#: 10, so a lagging agent does not work off a longer backlog.
DATA_WRITER_QOS = QosSpec(depth=100, reliable=True, transient_local=False)
#: The recorder's subscriptions to the per-step topics: the same, but deep enough for
#: the recorder's own latency (it writes to disk) at 1 kHz for a second.
RECORD_QOS = QosSpec(depth=1000, reliable=True, transient_local=False)
#: ``clock``: reliable, volatile; depth 100 as the other writers (only the recorder reads).
CLOCK_QOS = QosSpec(depth=100, reliable=True, transient_local=False)

#: ``/diagnostics`` (absolute, as diagnostic_updater and ros2_control publish it): every
#: node process's DiagnosticArray at 1 Hz (:mod:`lpv_ros.diagnostics`); reliable, volatile,
#: depth 10 as diagnostic_updater's.  Not a topic of the network: no readiness waits for it.
DIAGNOSTICS_QOS = QosSpec(depth=10, reliable=True, transient_local=False)

DIAGNOSTICS = "/diagnostics"

#: ``_matched`` (hidden): what the recorder's readers and each agent process's control
#: writers have matched, their own side of each match (:mod:`lpv_ros.matches`), for a
#: plant started by hand.  Latched as the schedule: a plant that starts later gets the
#: newest report of every node (its reader keeps one sample per reporting node:
#: :class:`lpv_ros.matches.MatchBoard`).  Not a topic of the network: nothing records it.
MATCHED = "_matched"
MATCHED_QOS = SCHEDULE_QOS
DIAGNOSTICS_TYPE = "diagnostic_msgs/msg/DiagnosticArray"

#: Node names the runner gives the processes (and the nodes take by default).
PLANT_NODE = "plant_sim"
GAIN_SERVER_NODE = "gain_server"
RECORDER_NODE = "recorder"

def publication_rank(key: int | str) -> int:
    """Position of an input in the plant's publication of a step: rho, then x_0 .. x_N.

    Every step the plant publishes ``clock``, ``rho``, then ``agent_0/state``,
    ``agent_1/state``, ..., ``agent_N/state`` (``key``: :data:`RHO` or a state's agent
    id).  A reader of several of them is woken by the one of highest rank and takes the
    others, already queued, in the same wake (:class:`lpv_ros.drain.StepInputs`): in a
    chain each follower can answer while the plant still publishes the states after its
    own.
    """
    return 0 if key == RHO else 1 + int(key)


def agent_node_name(i: int) -> str:
    """``agent_<i>``: the node name of follower i."""
    return f"agent_{int(i)}"


_HUB_NODE = re.compile(r"_agents_(?P<lo>\d+)_(?P<hi>\d+)")


def hub_node_name(lo: int, hi: int) -> str:
    """``_agents_<lo>_<hi>``: the node that reads the inputs of followers lo..hi at once.

    Hidden (a leading underscore: ``ros2 node list`` shows one node per follower); it
    stands for agents lo..hi as the reader of what it subscribes.
    """
    return f"_agents_{int(lo)}_{int(hi)}"


def readers_by_agent(node_name: str) -> list[str]:
    """Return the node names a reader stands for: a hub's agents lo..hi, else itself."""
    m = _HUB_NODE.fullmatch(node_name)
    if m is not None:
        return [agent_node_name(i) for i in range(int(m["lo"]), int(m["hi"]) + 1)]
    return [node_name]


def publisher_nodes(infos) -> list[str]:
    """Return the distinct nodes (``namespace/name``) among a topic's publishers, sorted.

    A node restarted after a crash comes back under its name while its old writer stays
    in the graph until the dead participant's lease expires: one node, not a second
    publisher (decision: ``multiple_publishers`` is reported for two *nodes*; a second
    value for a step is refused by the step buffer whoever sends it).
    """
    return sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos})


def network_topics(num_followers: int) -> list[str]:
    """List every topic of a network of N followers (the recorder records these)."""
    out = [GAIN_SCHEDULE, RHO, CLOCK]
    out += [state_topic(i) for i in range(num_followers + 1)]
    out += [control_topic(i) for i in range(1, num_followers + 1)]
    return out


#: Heartbeat period of every reliable writer of a run [s] (Fast DDS default: 3 s).  A
#: reader that matched its writer after a sample went out (a restarted agent, the latched
#: schedule of a late joiner, the first step of a large network) gets it at the writer's
#: next heartbeat: 0.1 s instead of 3 s.
HEARTBEAT_SECONDS = 0.1

#: NACK suppression of every reliable writer of a run [s] (Fast DDS default: 0).  Fast DDS
#: 2.14 restarts a reader's suppression timer at every sample it sends to that reader; at 0
#: the timer fires at once, so each publication woke the writer's event thread once per
#: matched reader (measured: 1002 event-thread wake-ups for 400 samples to one reader, 28
#: at 50 ms; publication CPU 42-64 -> 23-28 us).  A timer still running is not
#: restarted, so at 20 ms a writer's event thread wakes at most ~50 times a second per
#: reader whatever the rate (one wake per 4-7 samples at 150-300 steps/s).  The cost: a
#: NACK for a sample sent less than 20 ms before is ignored, and the sample goes again on
#: the next NACK (the next sample's heartbeat), so a lost sample comes back within about
#: 30 ms instead of 10 ms: under the agents' stale threshold (STALE_STEPS = 10 steps at 5 ms),
#: which 50 ms was not (reliable readers deliver in order: a lost sample holds back the
#: ones after it until it is repaired).
NACK_SUPPRESSION_SECONDS = 0.02

#: Followers up to which a run's writers heartbeat every :data:`HEARTBEAT_SECONDS`;
#: beyond, the period grows with N (:func:`heartbeat_seconds`).
HEARTBEAT_FOLLOWERS = 100
#: The longest heartbeat period of a run's writers [s].
HEARTBEAT_MAX_SECONDS = 1.0


def heartbeat_seconds(followers: int = 0) -> float:
    """The heartbeat period of a run's writers for N = ``followers`` [s].

    A reliable writer heartbeats every period while a matched reader has not
    acknowledged a sample, and a reader acknowledges only when heartbeated: about one
    heartbeat per sample and reader at a step rate above 1 / period.  Fast DDS 2.14 sends
    a writer's heartbeat to all its readers at once, addressed to no reader in
    particular when there are two (the hub and the recorder; the plant and the
    recorder), and the receiving participant offers it to every reader it has (measured
    at N = 1000 with perf: StatefulReader::acceptMsgFrom under
    MessageReceiver::proc_Submsg_Heartbeat, half the CPU of every receive thread).  So
    a step cost N writers' heartbeats times N readers each: O(N^2).  A longer period
    lets one heartbeat cover the samples of several steps: HEARTBEAT_SECONDS up to
    :data:`HEARTBEAT_FOLLOWERS` followers, then in proportion to N, at most
    :data:`HEARTBEAT_MAX_SECONDS` (the most a lost sample waits to be sent again).
    """
    scale = max(1.0, followers / HEARTBEAT_FOLLOWERS)
    return min(HEARTBEAT_MAX_SECONDS, HEARTBEAT_SECONDS * scale)


def _duration(tag: str, seconds: float) -> str:
    sec = int(seconds)
    nsec = int(round((seconds - sec) * 1e9))
    return f"<{tag}><sec>{sec}</sec><nanosec>{nsec}</nanosec></{tag}>"


def writer_profile(heartbeat: float = HEARTBEAT_SECONDS) -> str:
    """The writer profile (Fast DDS XML) of every node of a run: heartbeat, NACK suppression."""
    return f"""  <data_writer profile_name="lpv_writers" is_default_profile="true">
    <times>
      {_duration("heartbeatPeriod", heartbeat)}
      {_duration("nackSupressionDuration", NACK_SUPPRESSION_SECONDS)}
    </times>
  </data_writer>
"""


#: The writer profile of a run of up to HEARTBEAT_FOLLOWERS followers.
WRITER_PROFILE = writer_profile()
#: Participant announcements every 0.5 s (Fast DDS default: 3 s), lease 5 s (default 20 s):
#: a restarted process is found (and finds the latched schedule) within about a second.
PARTICIPANT_PROFILE = """  <participant profile_name="lpv_participants" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>5</sec><nanosec>0</nanosec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>500000000</nanosec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
"""


#: Shared-memory buffers per state of a step a participant's segment holds (see
#: :func:`socket_buffer_bytes`).
SHM_BUFFERS_PER_STATE = 4
#: Fast DDS 2.14's mean buffer size of a segment: a segment of S bytes allows at most
#: S / 1 KiB buffers at once (``SharedMemTransport::init``: default segment 512 KiB over
#: the default port queue of 512).
SHM_MEAN_BUFFER_BYTES = 1024
#: Fast DDS's default segment (512 KiB: at most 512 buffers in flight per participant).
SHM_DEFAULT_SEGMENT_BYTES = 512 * 1024


def socket_buffer_bytes(followers: int = 0) -> int:
    """The socket buffer size of every participant of a run of N = ``followers`` [bytes].

    0 (Fast DDS's defaults) up to N = 127.  The plant writes a step's N + 1 states at
    once; every sample takes one buffer of the writing participant's shared-memory
    segment until each reader's receive thread has processed it, and a segment of S
    bytes holds at most S / :data:`SHM_MEAN_BUFFER_BYTES` buffers: the default 512 KiB
    holds 512, so at N = 1000 a step's states did not fit and the writer dropped the
    samples it could not place, for every reader (a silent discard in Fast DDS 2.14,
    recovered at the next heartbeat: measured, bench/RESULTS.md).  Fast DDS sizes the
    builtin shared-memory segment as twice the larger socket buffer
    (``create_shm_transport``), so the profile sets the socket buffers to half of a
    segment of :data:`SHM_BUFFERS_PER_STATE` buffers per state of a step, and keeps
    the builtin transports (``FASTDDS_BUILTIN_TRANSPORTS`` of ``--hosts`` still
    applies; its UDP sockets get the same buffers, as far as the OS allows).
    """
    segment = SHM_BUFFERS_PER_STATE * SHM_MEAN_BUFFER_BYTES * (int(followers) + 1)
    return segment // 2 if segment > SHM_DEFAULT_SEGMENT_BYTES else 0


def _with_socket_buffers(participant: str, size: int) -> str:
    if size <= 0:
        return participant
    tags = (f"      <sendSocketBufferSize>{size}</sendSocketBufferSize>\n"
            f"      <listenSocketBufferSize>{size}</listenSocketBufferSize>\n")
    return participant.replace("    <rtps>\n", "    <rtps>\n" + tags, 1)


def fastdds_profile(participant: str = PARTICIPANT_PROFILE, followers: int = 0) -> str:
    """Return a Fast DDS XML profiles file: the run's writer and participant profiles.

    ``followers``: N of the run, for its writers' heartbeat period (:func:`heartbeat_seconds`)
    and its participants' socket buffers and shared-memory segment
    (:func:`socket_buffer_bytes`).
    """
    participant = _with_socket_buffers(participant, socket_buffer_bytes(followers))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<!-- written by lpv run: writer times and discovery periods of lpv_ros -->\n'
            '<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">\n'
            f"{participant}{writer_profile(heartbeat_seconds(followers))}</profiles>\n")


#: The environment variable through which Fast DDS reads its XML profiles file.
PROFILES_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"


def use_fastdds_profile(env: dict, path, followers: int = 0) -> bool:
    """Write :func:`fastdds_profile` to ``path`` and point ``env`` at it; True if done.

    Nothing is done if ``env`` names a profiles file already: a user's own profile wins
    (as with ``lpv run``, the benchmarks that start node processes use this).
    ``followers``: N of the run (the writers' heartbeat period).
    """
    if PROFILES_ENV in env:
        return False
    path = Path(path)
    # never through a link in the run's folder
    write_text_atomic(path, fastdds_profile(followers=followers))
    env[PROFILES_ENV] = str(path.resolve())
    return True


def hand_run_profile(env: dict | None = None) -> Path | None:
    """Give a node started by hand (``ros2 run``) the profile ``lpv run`` gives its nodes.

    Without it a hand-run network ran on Fast DDS's defaults: a reliable writer
    heartbeats every 3 s, and a sample the shared-memory transport dropped (a reader's
    port full for a moment) came back only then, by which time the writer's 100-sample
    history had overwritten it: the README's hand-run recorder lost steps 316-392 of
    2400 on a loaded host (2026-12-25).  Called by every node's ``main`` before
    ``rclpy.init``; nothing is done if ``env`` (default ``os.environ``) names a profiles
    file already (``lpv run``'s, or the user's own).  The file is :func:`fastdds_profile`
    for up to :data:`HEARTBEAT_FOLLOWERS` followers, in the temporary folder, named by
    its content, written atomically (nodes starting at once write the same bytes).

    Returns
    -------
    pathlib.Path or None
        The profile now named in ``env``, or None when one was named already.
    """
    env = os.environ if env is None else env
    if PROFILES_ENV in env:
        return None
    digest = hashlib.sha256(fastdds_profile().encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / f"lpv_fastdds_{os.getuid()}_{digest}.xml"
    use_fastdds_profile(env, path)
    return Path(env[PROFILES_ENV])
