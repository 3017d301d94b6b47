# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Numbers in JSON, one convention: NaN and infinities are written as null, read back as NaN.

Strict JSON has no NaN: every file the project writes (schedule.json, report.json,
run.json, analysis.json) goes through :func:`clean`, and every reader of an optional
number that became ``null`` turns it back into NaN with :func:`nan_if_none`.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["clean", "finite_or_none", "json_number", "nan_if_none", "write_json_atomic"]


def json_number(v: Any) -> float | None:
    """A float for JSON: None, NaN and infinities become None (null)."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def nan_if_none(v: Any) -> float:
    """The float of a JSON number, NaN for null (the inverse of :func:`json_number`)."""
    return float("nan") if v is None else float(v)


def finite_or_none(v: Any) -> float | None:
    """``v`` as a float if it is a finite number, else None (missing, NaN, inf, not a number).

    What a printed line or a report sentence may carry: a schedule read back holds NaN
    where schedule.json has null (no bound, no rate limit, :func:`nan_if_none`).
    """
    if v is None or isinstance(v, bool):
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def clean(obj: Any) -> Any:
    """JSON-safe copy: numpy to Python, NaN/inf to None (:func:`json_number`), tuples to lists."""
    if isinstance(obj, dict):
        return {str(k): clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return json_number(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_text_atomic(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename, never a link.

    The temporary file beside it (named by this process) is created exclusively and
    without following a symbolic link (``O_EXCL | O_NOFOLLOW``), and the rename replaces
    ``path`` itself: a link planted at either name is never written through, and a reader
    polling ``path`` never sees half a file.  The parent folder is created if needed.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW
    try:
        fd = os.open(tmp, flags, 0o644)
    except FileExistsError:  # left by a process of the same pid: it is ours to replace
        tmp.unlink()
        fd = os.open(tmp, flags, 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.replace(tmp, path)


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` so that a reader polling it never sees half of it.

    :func:`write_text_atomic`: no symbolic link is written through.
    """
    write_text_atomic(path, json.dumps(data) + "\n")


def links_in(folder: str | Path, depth: int = 2) -> list[Path]:
    """Return the symbolic links among ``folder``'s entries, ``depth`` levels down.

    ``lpv synth`` and ``lpv run`` refuse an output folder holding one (decision: the
    folder itself may be a link, to another disk; nothing inside it, so that no file
    outside it is ever written through a link planted there).
    """
    folder, found = Path(folder), []
    if depth < 1 or not folder.is_dir():
        return found
    for entry in sorted(folder.iterdir()):
        if entry.is_symlink():
            found.append(entry)
        elif entry.is_dir():
            found.extend(links_in(entry, depth - 1))
    return found
