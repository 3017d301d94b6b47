# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""What the nodes say on ``/diagnostics``: a status per node from a snapshot of its stats.

No rclpy here.  A node gathers its figures into a :class:`PlantStats` or
:class:`AgentStats` once a second; :func:`plant_status` and :func:`agent_status` turn
them into a :class:`Status` (level, name, message, hardware id, key/value strings), the
content of one ``diagnostic_msgs/DiagnosticStatus``.  The levels follow the thresholds
that decide run.json's status: a run status of the plant (:data:`RUN_LEVEL`), too many
late controls (:func:`lpv_core.settings.late_over_limit`, the plant's own test for a
``degraded`` realtime run) and integrity events (which make a run ``degraded`` in
:func:`lpv_bringup.run_report.judge`).  docs/diagnostics.md lists names, levels and keys.

:func:`encode_array` writes a ``DiagnosticArray`` of statuses straight to its CDR bytes
(what ``publish_raw`` sends): an agent process of a thousand followers publishes a
thousand statuses a second, and building them as rclpy message objects costs about
0.3 s (measured), long enough to make a realtime step late.  :func:`to_message` builds
the message object (tests, tools); both give the same bytes (``tests/test_diagnostics.py``).
"""

from __future__ import annotations

import math
import os
import socket
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache

from lpv_core.settings import SimulationSettings, late_over_limit

__all__ = ["OK", "WARN", "ERROR", "STALE", "LEVEL_NAMES", "PERIOD_SECONDS", "RESTARTS_ENV",
           "RUN_LEVEL", "AGENT_MAX_LATE_FRACTION", "Status", "PlantStats", "AgentStats",
           "plant_status", "agent_status", "hardware_id", "restarts_known", "encode_array",
           "to_message", "message_class"]

#: ``DiagnosticStatus.level`` values (a byte in the message).
OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = ("OK", "WARN", "ERROR", "STALE")
#: Seconds between two publications of a process's DiagnosticArray.
PERIOD_SECONDS = 1.0
#: The environment variable in which ``lpv run`` tells a restarted process its restarts.
RESTARTS_ENV = "LPV_RESTARTS"
#: The plant's level once its run has ended, by the run status (docs/run-report.md).
RUN_LEVEL = {"done": OK, "degraded": WARN, "interrupted": WARN, "diverged": ERROR,
             "timeout": ERROR, "failed": ERROR}
#: An agent does not load the scenario: its late steps are judged by the default limit.
AGENT_MAX_LATE_FRACTION = SimulationSettings.max_late_fraction
_NA = "n/a"


@dataclass(frozen=True)
class Status:
    """The content of one ``DiagnosticStatus``: level, name, message, hardware id, values."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]

    def value(self, key: str) -> str:
        """Return the value of ``key`` (KeyError if the status has none)."""
        for k, v in self.values:
            if k == key:
                return v
        raise KeyError(key)


@dataclass
class PlantStats:
    """What the plant knows of its run at one moment (``PlantSim.diagnostics_stats``).

    ``state`` is 'waiting' (for the network), 'running', or the run's status once it
    ended; ``step_walls`` the wall times [s] at which the steps of the last second went
    out (their spacing is the achieved period); ``controls`` the controls due so far
    (steps x N); ``u_age_steps_max`` the oldest u the plant held in the last second.
    """

    node: str
    hardware_id: str
    timing: str
    state: str
    step: int
    steps: int
    period: float
    step_walls: Sequence[float]
    late_controls: int
    controls: int
    max_late_fraction: float
    latency_ms_p99: float
    u_age_steps_max: int
    gaps: int
    gaps_open: int
    overruns: int
    republished: int
    J: float
    scenario_hash: str
    events: int
    reason: str | None = None
    restarts: int | None = None


@dataclass(slots=True)
class AgentStats:
    """What follower i knows of itself at one moment (``AgentNode.diagnostics_stats``).

    ``period`` is the achieved period [s] over the last second (steps answered per wall
    second; NaN: none answered), ``skipped`` the steps it never answered (a newer one was
    complete first: its late controls), ``newest_step`` the newest step of rho its inputs
    hold (-1: none).
    """

    node: str
    hardware_id: str
    configured: bool
    error: str | None
    digest: str
    bound: float
    mode: str
    proof_checked: bool
    last_step: int
    controls_published: int
    period: float
    skipped: int
    newest_step: int
    stale_inputs: int
    bad_steps: int
    conflicts: int
    schedules_refused: int
    resent: int
    events: int
    restarts: int | None = None
    max_late_fraction: float = AGENT_MAX_LATE_FRACTION


def hardware_id() -> str:
    """``<host> pid <pid>``: the process a status comes from (a restart shows a new pid)."""
    return f"{socket.gethostname()} pid {os.getpid()}"


def restarts_known() -> int | None:
    """Return the process's restarts as ``lpv run`` told it (:data:`RESTARTS_ENV`), else None."""
    text = os.environ.get(RESTARTS_ENV, "")
    return int(text) if text.isdigit() else None


def _num(x: float, fmt: str = ".6g") -> str:
    return format(x, fmt) if x is not None and math.isfinite(x) else _NA


def _ms(x: float) -> str:
    return _num(1e3 * x, ".4g") if x is not None and math.isfinite(x) else _NA


def _period_and_jitter(walls: Sequence[float]) -> tuple[float, float]:
    """Mean and standard deviation [s] of the spacing of ``walls`` (NaN if fewer than 2)."""
    n = len(walls)
    if n < 2:
        return math.nan, math.nan
    d = [b - a for a, b in zip(walls[:-1], walls[1:])]
    mean = (walls[-1] - walls[0]) / (n - 1)
    return mean, math.sqrt(sum((x - mean) ** 2 for x in d) / len(d))


def plant_status(s: PlantStats) -> Status:
    """The status ``<node>: loop`` of the plant.

    ERROR for a run that ended diverged, timed out or failed; WARN for a degraded or
    interrupted one, for more late controls than ``simulation.max_late_fraction`` so far
    (realtime, as the plant's verdict) and for integrity events; OK otherwise.
    """
    level = RUN_LEVEL.get(s.state, OK)
    why = []
    late = s.timing == "realtime" and late_over_limit(s.late_controls, s.controls,
                                                     s.max_late_fraction)
    frac = s.late_controls / max(1, s.controls)
    if late:
        why.append(f"{100 * frac:.3g} % of controls late > max_late_fraction "
                   f"{100 * s.max_late_fraction:g} %")
    if s.events:
        why.append(f"{s.events} integrity events")
    if why:
        level = max(level, WARN)
    if s.state == "waiting":
        head = f"waiting for the network: {s.reason}" if s.reason else "waiting for the network"
    elif s.state == "running":
        head = f"running: step {s.step}/{s.steps}"
    else:
        head = f"{s.state}: {s.reason}" if s.reason else s.state
    period, jitter = _period_and_jitter(s.step_walls)
    values = (
        ("state", s.state), ("timing", s.timing),
        ("step", str(s.step)), ("steps", str(s.steps)),
        ("period_ms", _ms(s.period)),
        ("achieved_period_ms", _ms(period)), ("jitter_ms", _ms(jitter)),
        ("late_controls", str(s.late_controls)), ("late_fraction", _num(frac)),
        ("max_late_fraction", _num(s.max_late_fraction)),
        ("latency_ms_p99", _num(s.latency_ms_p99, ".4g")),
        ("u_age_steps_max", str(s.u_age_steps_max)),
        ("gaps", str(s.gaps)), ("gaps_open", str(s.gaps_open)),
        ("overruns", str(s.overruns)), ("republished_steps", str(s.republished)),
        ("J", _num(s.J, ".10g")), ("scenario_hash", s.scenario_hash),
        ("integrity_events", str(s.events)),
        ("restarts", _NA if s.restarts is None else str(s.restarts)),
    )
    return Status(level, f"{s.node}: loop", "; ".join([head, *why]), s.hardware_id, values)


def agent_status(s: AgentStats) -> Status:
    """The status ``<node>: controller`` of a follower.

    ERROR while it cannot control (bad parameters, a refused first schedule: ``error``);
    WARN for integrity events, refused schedules, or more of its steps unanswered than
    :data:`AGENT_MAX_LATE_FRACTION`; OK otherwise (also while waiting for the schedule).
    """
    answered = s.last_step + 1
    frac = s.skipped / max(1, answered)
    why = []
    if s.error is not None:
        level, head = ERROR, f"not controlling: {s.error}"
    elif not s.configured:
        level, head = OK, "waiting for the gain schedule"
    else:
        level, head = OK, f"controlling: step {s.last_step}"
    if late_over_limit(s.skipped, answered, s.max_late_fraction):
        why.append(f"{s.skipped} steps unanswered ({100 * frac:.3g} % > "
                   f"{100 * s.max_late_fraction:g} %)")
    if s.events:
        why.append(f"{s.events} integrity events")
    if s.schedules_refused:
        why.append(f"{s.schedules_refused} schedules refused")
    if why:
        level = max(level, WARN)
    age = s.newest_step - s.last_step if s.newest_step >= 0 and s.last_step >= 0 else 0
    values = (
        ("state", "error" if s.error is not None else "controlling" if s.configured
         else "waiting"),
        ("schedule_digest", s.digest or _NA), ("bound", _num(s.bound, ".10g")),
        ("mode", s.mode or _NA), ("proof_checked", "true" if s.proof_checked else "false"),
        ("last_step", str(s.last_step)), ("controls_published", str(s.controls_published)),
        ("achieved_period_ms", _ms(s.period)),
        ("late_steps", str(s.skipped)), ("late_fraction", _num(frac)),
        ("max_late_fraction", _num(s.max_late_fraction)),
        ("u_age_steps", str(age)), ("gaps", str(s.stale_inputs)),
        ("bad_steps", str(s.bad_steps)), ("conflicts", str(s.conflicts)),
        ("schedules_refused", str(s.schedules_refused)), ("resent", str(s.resent)),
        ("integrity_events", str(s.events)),
        ("restarts", _NA if s.restarts is None else str(s.restarts)),
    )
    return Status(level, f"{s.node}: controller", "; ".join([head, *why]), s.hardware_id,
                  values)


# ---------------------------------------------------------------------- CDR
# XCDR1 little endian (what Fast DDS writes for ROS 2), aligned after the 4-byte header:
# DiagnosticArray = Header (stamp: i4 sec, u4 nanosec; string frame_id), then a sequence
# (u4 count) of DiagnosticStatus = octet level, string name, message, hardware_id, and a
# sequence of KeyValue = string key, value.  A string is u4 length (with its NUL), the
# bytes, NUL; a u4 is aligned to 4.  Every string starts aligned (after a u4 or a padded
# string), so each is one cached chunk "u4 + bytes + NUL + padding".  Only the level
# octet breaks the alignment: it takes the first padding byte of the string before it
# (after a u4 or an unpadded string, three padding bytes follow it).
_HEADER = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I").pack
_STAMP = struct.Struct("<iI").pack
_PADS = (b"", b"\x00", b"\x00\x00", b"\x00\x00\x00")
_LEVELS = tuple(bytes([v]) for v in range(256))


@lru_cache(maxsize=8192)
def _chunk(text: str) -> tuple[bytes, int]:
    """A string's CDR bytes from an aligned offset, padded to the next one; the padding."""
    b = text.encode()
    n = len(b) + 1
    pad = -n % 4
    return _U32(n) + b + b"\x00" + _PADS[pad], pad


@lru_cache(maxsize=8192)
def _pair(pair: tuple[str, str]) -> tuple[bytes, int]:
    """A KeyValue's CDR bytes from an aligned offset, padded; the padding (most repeat)."""
    key, _ = _chunk(pair[0])
    value, pad = _chunk(pair[1])
    return key + value, pad


def encode_array(statuses: Iterable[Status], stamp_ns: int, frame_id: str = "") -> bytes:
    """The CDR bytes of a ``DiagnosticArray`` of ``statuses`` stamped ``stamp_ns`` (ns).

    The same bytes as ``rclpy.serialization.serialize_message(to_message(...))``.
    """
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    head, pad = _chunk(frame_id)
    statuses = list(statuses)
    parts = [_HEADER, _STAMP(sec, nsec), head, _U32(len(statuses))]
    pad = 0  # after the count: aligned
    for s in statuses:
        if pad:  # the level octet takes the first padding byte of what came before
            parts[-1] = parts[-1][:-pad]
            parts.append(_LEVELS[s.level] + _PADS[pad - 1])
        else:
            parts.append(_LEVELS[s.level] + _PADS[3])
        for text in (s.name, s.message, s.hardware_id):
            chunk, pad = _chunk(text)
            parts.append(chunk)
        parts.append(_U32(len(s.values)))
        pad = 0
        for pair in s.values:
            chunk, pad = _pair(pair)
            parts.append(chunk)
    if pad:  # the message ends after its last NUL
        parts[-1] = parts[-1][:-pad]
    return b"".join(parts)


def message_class() -> type | None:
    """``diagnostic_msgs.msg.DiagnosticArray``, or None if the package is not installed."""
    try:
        from diagnostic_msgs.msg import DiagnosticArray
    except ImportError:
        return None
    return DiagnosticArray


def to_message(statuses: Iterable[Status], stamp_ns: int, frame_id: str = ""):
    """The ``diagnostic_msgs/DiagnosticArray`` message of ``statuses`` (needs the package)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    msg = DiagnosticArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    msg.header.frame_id = frame_id
    msg.status = [DiagnosticStatus(level=_LEVELS[s.level], name=s.name, message=s.message,
                                   hardware_id=s.hardware_id,
                                   values=[KeyValue(key=k, value=v) for k, v in s.values])
                  for s in statuses]
    return msg
