# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
r"""The run's ROS_DOMAIN_ID: the user's choice, else a private domain nobody on this host uses.

How a free domain is told (decision): by the ports of the RTPS participants, not by a
discovery probe.  Every participant of domain d on this host binds its unicast locators
at the RTPS well-known ports (DDSI-RTPS 9.6.1.1, Fast DDS's defaults PB = 7400,
DG = 250, PG = 2, d1 = 10, d3 = 11):

    metatraffic unicast  PB + DG d + d1 + PG p      user unicast  PB + DG d + d3 + PG p

for its participant id p = 0, 1, ... (the first free pair), without sharing them
(``SO_REUSEADDR`` is for the multicast port PB + DG d + d0 only, and localhost discovery,
the run's default, opens none).  So a UDP port of that range that this process cannot
bind is held by a live participant of domain d: one ``bind`` per port, about 240 per
domain, a millisecond, and no participant of our own that others would discover.  A
discovery probe (an rclpy context listening for participants) needs 0.5-1 s per domain
to be believable, joins the domain it tests, and sees no more on this host: the ports
are exact for every local participant, whatever its vendor or discovery range.
What they do not see: a participant on another machine (``ROS_AUTOMATIC_DISCOVERY_RANGE``
SUBNET): the plant reports a foreign publisher on the run's topics then
(docs/faults.md).

Two runners that pick at the same instant would both find a domain free before either
has a participant: the picker also holds an abstract Unix socket named after the domain
(``\0lpv-tracking-domain-<d>``; nothing on disk, released when the process ends) and
skips a domain whose name another runner holds.
"""

from __future__ import annotations

import errno
import random
import socket
from collections.abc import Callable, Iterable

from lpv_core.argtypes import ROS_DOMAIN_IDS

from .errors import RunError

__all__ = ["PRIVATE_DOMAINS", "domain_ports", "domain_in_use", "pick_free_domain",
           "run_domain"]

#: Domains a private run picks from (ROS 2's advice for Linux: their ports, 7650-32899,
#: stay below the ephemeral range 32768-60999 but for the top of domain 101).
PRIVATE_DOMAINS = range(1, 102)
#: RTPS port parameters (Fast DDS defaults, the RTPS specification's).
PB, DG, PG, D1, D3 = 7400, 250, 2, 10, 11
#: Participant ids per domain whose ports are checked: all that fit in the domain's 250.
MAX_PARTICIPANTS = (DG - D3) // PG + 1
#: The reservations this process holds (domain -> socket); kept until the process ends.
_HELD: dict[int, socket.socket] = {}


def domain_ports(domain: int) -> list[int]:
    """The UDP ports every participant id's unicast locators use on ``domain``."""
    base = PB + DG * domain
    return [base + d + PG * p for p in range(MAX_PARTICIPANTS) for d in (D1, D3)]


def _port_taken(port: int) -> bool:
    """True if a UDP socket of this host is bound to ``port`` (this one cannot be)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("0.0.0.0", port))
    except OSError as exc:
        return exc.errno in (errno.EADDRINUSE, errno.EACCES)
    finally:
        s.close()
    return False


def domain_in_use(domain: int) -> bool:
    """True if a participant on this host uses ``domain`` (one of its ports is bound)."""
    return any(_port_taken(port) for port in domain_ports(domain))


def _reserve(domain: int) -> socket.socket | None:
    """Hold the abstract socket of ``domain`` (None: another process holds it)."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    try:
        s.bind(f"\0lpv-tracking-domain-{domain}")
    except OSError:
        s.close()
        return None
    return s


def pick_free_domain(candidates: Iterable[int] = PRIVATE_DOMAINS,
                     in_use: Callable[[int], bool] = domain_in_use) -> tuple[int, list[int]]:
    """A domain of ``candidates`` that no participant of this host uses, reserved.

    The candidates are tried in random order (two runners rarely try the same one
    first); each at most once, so the search is bounded (a millisecond a domain).

    Parameters
    ----------
    candidates : iterable of int
        The domains to choose from.
    in_use : callable
        Whether a domain has a participant (:func:`domain_in_use`).

    Returns
    -------
    tuple
        (the domain, the domains skipped because they were in use or reserved).

    Raises
    ------
    RunError
        If every candidate is in use.
    """
    order = list(candidates)
    random.SystemRandom().shuffle(order)
    skipped = []
    for domain in order:
        if domain in _HELD or in_use(domain):
            skipped.append(domain)
            continue
        held = _reserve(domain)
        if held is None:  # another runner picked it and has not started its nodes yet
            skipped.append(domain)
            continue
        for old in list(_HELD):  # this process's earlier run is over: free its domain
            _HELD.pop(old).close()
        _HELD[domain] = held
        return domain, skipped
    lo, hi = min(order, default=0), max(order, default=0)
    raise RunError(f"no free ROS domain {lo}-{hi} on this host (each has a participant): "
                   "pass --domain-id or export ROS_DOMAIN_ID")


def run_domain(domain_id: int | None, environ: dict) -> tuple[int, str]:
    """The run's ROS_DOMAIN_ID and where it comes from (the run's first line says both).

    ``--domain-id`` first, then an exported ``ROS_DOMAIN_ID`` (as a ROS 2 user sets it once
    per shell, so that ``ros2`` tools there see the run), else a private domain 1-101 that
    no participant on this host uses (:func:`pick_free_domain`): two runs side by side do
    not meet.  The first two are taken as given; a foreign network on them is reported by
    the plant (docs/faults.md).

    Parameters
    ----------
    domain_id : int or None
        ``--domain-id``.
    environ : dict
        The environment (its ``ROS_DOMAIN_ID``).

    Returns
    -------
    tuple
        (domain, where it comes from, in words).

    Raises
    ------
    RunError
        If the exported ROS_DOMAIN_ID is not a domain id 0-232, or no private domain is free.
    """
    if domain_id is not None:
        return domain_id, "--domain-id"
    text = environ.get("ROS_DOMAIN_ID", "").strip()
    if text:
        lo, hi = ROS_DOMAIN_IDS
        if not (text.isdigit() and lo <= int(text) <= hi):
            raise RunError(f"ROS_DOMAIN_ID={text!r} is not a domain id {lo}-{hi}: export "
                           "another, unset it (a free private domain) or pass --domain-id")
        return int(text), "ROS_DOMAIN_ID"
    domain, skipped = pick_free_domain()
    busy = (f", skipped {len(skipped)} in use: {', '.join(map(str, sorted(skipped)[:8]))}"
            f"{', ...' if len(skipped) > 8 else ''}" if skipped else "")
    return domain, (f"random free domain: no participant on this host uses its ports{busy}; "
                    "export ROS_DOMAIN_ID or pass --domain-id to choose")
