# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Digests and signatures of gain schedules: computed and checked here, and only here.

Two fingerprints travel with a schedule:

``scenario_hash``
    sha256 of the effective configuration that was solved
    (:meth:`lpv_core.scenario.Scenario.content_hash`): which design this is.
``digest``
    sha256 of the schedule's own content as it goes on the wire for one mode
    (:func:`wire_digest`): the header (scenario, hash, dimensions, Gamma, design and
    corner points, mode, certified rate and bound, table error) and, per follower, its
    id, communication in-neighbours, pinning, vartheta, rho grid and gains.  A gain
    changed by hand, a NaN, a changed neighbour list or a missing agent changes it.

``schedule.json`` stores the wire digest of both modes (``digests``), a digest of the
whole file (``file_digest``) and, when synthesized with a key, an HMAC-SHA256 of each
wire digest (``signatures``).  The gain server refuses a file whose digests do not match
its content; agents recompute the digest of every GainSchedule they receive and, when
they hold the key, check its signature, so a gain server without the key cannot change
a gain.  The key is a file of random bytes shared by ``lpv synth``, ``lpv run`` and the
agents (:func:`load_key`); it is never put on the wire.

A digest is taken of the wire form (:func:`lpv_core.wire.schedule_to_wire`), so this
module builds on :mod:`lpv_core.wire`, which knows nothing of digests.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .errors import LPVError
from .jsondata import nan_if_none
from .wire import MODES, schedule_to_wires

__all__ = [
    "HEADER_KEYS", "wire_digest", "file_digest", "sign", "check_signature", "load_key",
    "make_key", "load_or_make_key", "seal_schedule", "verify_schedule_file", "verify_wire",
]

#: Header fields of a GainSchedule covered by the digest, in this order.
HEADER_KEYS = ("scenario", "scenario_hash", "n", "p", "num_followers", "rho_min", "rho_max",
               "design_points", "corner_points", "mode", "rho_dot_max", "performance_bound",
               "table_rel_error")
#: Smallest key accepted (bytes): HMAC-SHA256 keys shorter than this are guessable.
MIN_KEY_BYTES = 16
#: Largest key file read (bytes).
MAX_KEY_BYTES = 4096


def _canon(obj: Any) -> bytes:
    """Canonical JSON bytes: sorted keys, no spaces, NaN spelled NaN (both ends agree)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True).encode()


def wire_digest(fields: Mapping[str, Any]) -> str:
    """sha256 (hex) of one mode of a schedule as it is on the wire.

    Parameters
    ----------
    fields : mapping
        The GainSchedule fields of :func:`lpv_core.wire.schedule_to_wire`, or the same
        fields read back from a received message (arrays as any sequence of floats/ints).

    Returns
    -------
    str
        64 lowercase hex characters.  Floats enter by their IEEE-754 bits (float64,
        little endian) or their shortest repr, so the value is the same on every host.
    """
    h = hashlib.sha256(b"lpv-gain-schedule/1\n")
    header = {}
    for k in HEADER_KEYS:
        v = fields[k]
        if k in ("design_points", "corner_points"):
            v = [float(x) for x in v]
        elif k in ("n", "p", "num_followers"):
            v = int(v)
        elif k in ("scenario", "scenario_hash", "mode"):
            v = str(v)
        else:
            v = nan_if_none(v)
        header[k] = v
    h.update(_canon(header))
    for a in fields["agents"]:
        h.update(_canon({"id": int(a["id"]), "neighbors": [int(j) for j in a["neighbors"]],
                         "pinned": bool(a["pinned"]), "vartheta": float(a["vartheta"])}))
        for key in ("rho_grid", "gains"):
            arr = np.asarray(a[key], dtype="<f8")
            h.update(len(arr).to_bytes(8, "little"))
            h.update(arr.tobytes())
    return h.hexdigest()


def file_digest(raw: Mapping[str, Any]) -> str:
    """sha256 (hex) of a schedule mapping without its ``file_digest``/``signatures``."""
    body = {k: v for k, v in raw.items() if k not in ("file_digest", "signatures")}
    return hashlib.sha256(_canon(body)).hexdigest()


def sign(digest: str, key: bytes) -> str:
    """HMAC-SHA256 (hex) of a digest under a shared key."""
    return hmac.new(key, digest.encode(), hashlib.sha256).hexdigest()


def check_signature(digest: str, signature: str, key: bytes) -> bool:
    """True if ``signature`` is the HMAC of ``digest`` under ``key`` (constant time)."""
    return hmac.compare_digest(sign(digest, key), str(signature))


def load_key(path: str | Path) -> bytes:
    """Read a shared key file (raw bytes, at least 16).

    Raises
    ------
    LPVError
        If the file is missing, empty, too short or too large.
    """
    path = Path(path)
    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):  # /dev/zero, a pipe, a directory: never read
            raise LPVError(f"{path}: the key file is not a regular file (a key is a short "
                           "file of random bytes)")
        if st.st_size > MAX_KEY_BYTES:
            raise LPVError(f"{path}: key file of {st.st_size} bytes is larger than "
                           f"{MAX_KEY_BYTES} (a key is a short file of random bytes)")
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        try:  # at most one byte more than allowed, whatever the file became since
            key = os.read(fd, MAX_KEY_BYTES + 1)
        finally:
            os.close(fd)
    except OSError as exc:
        raise LPVError(f"{path}: cannot read the key file ({exc.strerror})") from None
    if len(key) > MAX_KEY_BYTES:
        raise LPVError(f"{path}: key file larger than {MAX_KEY_BYTES} bytes")
    if len(key) < MIN_KEY_BYTES:
        raise LPVError(f"{path}: key of {len(key)} bytes is shorter than {MIN_KEY_BYTES} "
                       "(make one with `head -c 32 /dev/urandom > FILE`)")
    return key


def make_key(path: str | Path) -> bytes:
    """Write a new random 32-byte key file (mode 0600) and return the key."""
    key = os.urandom(32)
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as fh:
        fh.write(key)
    return key


def load_or_make_key(path: str | Path) -> tuple[bytes, bool]:
    """The key in ``path``, or a new random one written there: ``(key, created)``."""
    if Path(path).exists():
        return load_key(path), False
    return make_key(path), True


def seal_schedule(raw: dict, key: bytes | None = None) -> dict:
    """Add ``digests`` (per mode), ``file_digest`` and, with a key, ``signatures``.

    ``raw`` must be JSON data already (as :func:`lpv_core.report.clean` makes it), so
    the digest of the file read back equals the one computed here.
    """
    out = {k: v for k, v in raw.items() if k not in ("digests", "file_digest", "signatures")}
    digests = {mode: wire_digest(fields) for mode, fields in schedule_to_wires(out).items()}
    out["digests"] = digests
    out["file_digest"] = file_digest(out)
    if key is not None:
        out["signatures"] = {mode: sign(d, key) for mode, d in digests.items()}
    return out


def verify_schedule_file(raw: Mapping[str, Any], source: str, key: bytes | None = None) -> None:
    """Check a schedule mapping read from a file against its own digests.

    Raises
    ------
    LPVError
        One line naming the file and what does not match: no digest at all (a file
        written before digests existed, or stripped), the file digest (any edit), a wire
        digest (an edit of a table), or, with a key, a missing or wrong signature.
    """
    if "file_digest" not in raw or "digests" not in raw:
        raise LPVError(f"{source}: the schedule has no digest (written by an older lpv or "
                       "edited): synthesize it again with `lpv synth`")
    if file_digest(raw) != raw["file_digest"]:
        raise LPVError(f"{source}: content does not match its file_digest "
                       f"{str(raw['file_digest'])[:12]}...: the file was changed after "
                       "`lpv synth` wrote it")
    digests = raw["digests"]
    wires = schedule_to_wires(dict(raw))
    for mode in MODES:
        want = wire_digest(wires[mode])
        if not isinstance(digests, Mapping) or digests.get(mode) != want:
            raise LPVError(f"{source}: the {mode} tables do not match their digest")
    if key is not None:
        sigs = raw.get("signatures")
        if not isinstance(sigs, Mapping):
            raise LPVError(f"{source}: the schedule is not signed, but a key was given")
        for mode in MODES:
            if not check_signature(digests[mode], sigs.get(mode, ""), key):
                raise LPVError(f"{source}: the {mode} signature does not match the key")


def verify_wire(fields: Mapping[str, Any], digest: str, signature: str = "",
                key: bytes | None = None, expected_hash: str = "",
                expected_digest: str = "") -> str:
    """Check a received GainSchedule; return its digest.

    Parameters
    ----------
    fields : mapping
        The message's fields (see :func:`wire_digest`).
    digest, signature : str
        The message's ``digest`` and ``signature``.
    key : bytes, optional
        With a key, the signature must be its HMAC of the digest.
    expected_hash, expected_digest : str
        If set, the message's ``scenario_hash`` / digest must equal them.

    Raises
    ------
    LPVError
        One line saying which check failed.
    """
    got = wire_digest(fields)
    if not digest:
        raise LPVError("schedule carries no digest")
    if not hmac.compare_digest(got, str(digest)):
        raise LPVError(f"schedule digest {str(digest)[:12]}... does not match its content "
                       f"({got[:12]}...)")
    if expected_hash and fields["scenario_hash"] != expected_hash:
        raise LPVError(f"schedule of scenario {fields['scenario']} has hash "
                       f"{str(fields['scenario_hash'])[:12]}..., expected "
                       f"{expected_hash[:12]}...")
    if expected_digest and got != expected_digest:
        raise LPVError(f"schedule digest {got[:12]}... is not the expected "
                       f"{expected_digest[:12]}...")
    if key is not None and not check_signature(got, signature, key):
        raise LPVError("schedule signature does not match this agent's key"
                       if signature else "schedule is not signed, and this agent has a key")
    return got
