# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Whether follower i takes a received gain schedule: a pure function, no ROS.

:func:`accept_schedule` checks a ``GainSchedule`` message (any object with its fields)
against the agent's parameters (:class:`AcceptanceParams`) and the schedule it holds,
and returns this agent's part of it (:class:`AgentTable`), None for the same schedule
again, or raises :class:`~lpv_core.errors.LPVError` naming the refusal.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

from lpv_core.errors import LPVError
from lpv_core.gains import GainTable
from lpv_core.integrity import verify_wire
from lpv_core.wire import agent_from_wire, fields_from_message

__all__ = ["AcceptanceParams", "AgentTable", "ShapeChanged", "accept_schedule"]


class ShapeChanged(LPVError):
    """A valid schedule that changes the agent's neighbours, pinning, dimensions or design."""


@dataclass(frozen=True)
class AcceptanceParams:
    """What an agent requires of a schedule (its ROS parameters, the key loaded).

    Attributes
    ----------
    agent_id : int
        Follower id i.
    mode : str
        Schedule mode to accept ('' accepts any).
    expected_hash, expected_digest : str
        If set, the scenario hash / digest the schedule must carry.
    key : bytes or None
        If set, only schedules signed with it are accepted.
    allow_unproven : bool
        Accept a schedule that carries no proof (its gains unchecked, said in the
        agent's report); a proof that is there and fails is refused whatever this says.
    """

    agent_id: int
    mode: str = ""
    expected_hash: str = ""
    expected_digest: str = ""
    key: bytes | None = None
    allow_unproven: bool = False


@dataclass(frozen=True, eq=False)
class AgentTable:
    """The part of an accepted schedule for one agent (compared by identity: it holds arrays)."""

    digest: str
    scenario: str
    scenario_hash: str
    mode: str
    n: int
    p: int
    neighbors: list[int]
    pinned: bool
    table: GainTable
    rho_range: tuple[float, float]
    proof_checked: bool = False
    bound: float = math.nan  # the certified performance bound (Theorem 2); NaN: none

    def same_shape(self, other: AgentTable) -> bool:
        """Whether ``other`` keeps the neighbours, pinning and dimensions of this one."""
        return ((self.neighbors, self.pinned, self.n, self.p)
                == (other.neighbors, other.pinned, other.n, other.p))


#: Proof checks of this process by (digest, sha256 of the proof text): the result's
#: error text, or '' for a proof that holds.  The followers of a process share one check.
_PROVED: dict[tuple[str, str], str] = {}


def _proved(fields: dict, digest: str, params: AcceptanceParams) -> bool:
    """Check the schedule's gains against the proof it carries; False if it carries none.

    Raises
    ------
    LPVError
        The proof fails, or there is none and ``params.allow_unproven`` is not set.
    """
    from lpv_core.proof import ProofUnavailable, verify_wire_proof

    text = fields.get("proof", "")
    key = (digest, hashlib.sha256(text.encode()).hexdigest())
    if key not in _PROVED:
        try:
            verify_wire_proof(fields, text, f"schedule of scenario {fields['scenario']}")
        except ProofUnavailable as exc:
            _PROVED[key] = f"{exc} (set allow_unproven_gains:=true to act on unchecked gains)"
        except LPVError as exc:
            _PROVED[key] = str(exc)
        else:
            _PROVED[key] = ""
    reason = _PROVED[key]
    if not reason:
        return True
    if not text and params.allow_unproven:
        return False
    raise LPVError(reason)


#: The last message this process verified, its requirements and (fields, digest): the
#: followers of a hub get the same message object, so the whole schedule (its size grows
#: with N) is converted and its digest and signature checked once, not once per follower.
_LAST_VERIFIED: list = [None, None, None]


def _checked_fields(msg, params: AcceptanceParams) -> tuple[dict, str]:
    """The message's fields and digest, verified (once per message object and key)."""
    need = (params.key, params.expected_hash, params.expected_digest)
    if _LAST_VERIFIED[0] is msg and _LAST_VERIFIED[1] == need:
        return _LAST_VERIFIED[2]
    fields = fields_from_message(msg)
    digest = verify_wire(fields, msg.digest, msg.signature,
                         key=params.key, expected_hash=params.expected_hash,
                         expected_digest=params.expected_digest)
    _LAST_VERIFIED[:] = [msg, need, (fields, digest)]  # holds msg: its id is not reused
    return fields, digest


def _verified(msg, params: AcceptanceParams) -> AgentTable:
    """Check digest, signature, hash, mode, the proof and this agent's entry; decode it."""
    i = params.agent_id
    fields, digest = _checked_fields(msg, params)
    if params.mode and msg.mode != params.mode:
        raise LPVError(f"schedule mode is {msg.mode!r}, this agent is set to mode "
                       f"{params.mode!r}")
    entry = next((a for a in msg.agents if a.id == i), None)
    if entry is None:
        raise LPVError(f"agent_id {i} not in schedule for scenario {msg.scenario} "
                       f"(followers 1..{msg.num_followers})")
    if not msg.rho_min <= msg.rho_max:
        raise LPVError(f"schedule has an empty rho range [{msg.rho_min}, {msg.rho_max}]")
    try:
        nb, pinned, table = agent_from_wire(i, entry.neighbors, entry.pinned, entry.rho_grid,
                                            entry.gains, msg.n, msg.p, msg.num_followers)
    except LPVError as exc:
        raise LPVError(f"schedule for scenario {msg.scenario}: {exc}") from None
    proof_checked = _proved(fields, digest, params)  # last: the cheap checks refuse first
    return AgentTable(digest=digest, scenario=msg.scenario, scenario_hash=msg.scenario_hash,
                      mode=msg.mode, n=int(msg.n), p=int(msg.p), neighbors=nb,
                      pinned=pinned, table=table, rho_range=(msg.rho_min, msg.rho_max),
                      proof_checked=proof_checked,
                      bound=float(fields.get("performance_bound", math.nan)))


def accept_schedule(msg, params: AcceptanceParams,
                    current: AgentTable | None = None) -> AgentTable | None:
    """Return the table to use from this schedule on, or None if it is ``current`` again.

    Parameters
    ----------
    msg : GainSchedule
        The received message (attribute access only: a test double serves as well).
    params : AcceptanceParams
        The agent's requirements.
    current : AgentTable, optional
        The schedule the agent holds, if any.

    Returns
    -------
    AgentTable or None
        None if ``msg`` has the digest of ``current`` (a restarted gain server).

    Raises
    ------
    ShapeChanged
        A valid schedule that changes the neighbours, pinning or dimensions of
        ``current``, or its scenario hash (the agent must be restarted to follow it).
    LPVError
        Bad digest or signature, hash, digest or mode mismatch, unknown agent id, or a
        malformed entry.
    """
    new = _verified(msg, params)
    if current is None:
        return new
    if new.digest == current.digest:
        return None
    if not current.same_shape(new):
        raise ShapeChanged("it changes this agent's neighbours, pinning or dimensions "
                           "(restart the agent to follow it)")
    if new.scenario_hash != current.scenario_hash:
        # decision: a schedule of another design is never taken mid-run, proved or not
        raise ShapeChanged(f"a schedule of another design (scenario {new.scenario}, hash "
                           f"{new.scenario_hash[:12]}) while holding hash "
                           f"{current.scenario_hash[:12]} (restart the agent to follow it)")
    return new
