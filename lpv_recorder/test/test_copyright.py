# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Every Python file of the package starts with the project's copyright and license lines."""

from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]
HEADER = ["# Copyright 2026 The lpv-tracking authors", "# SPDX-License-Identifier: Apache-2.0"]
SKIP = {"build", "install", "log", "__pycache__"}


def header_problems(root: Path) -> list[str]:
    """List the files below ``root`` whose first lines (after a shebang) lack :data:`HEADER`."""
    problems = []
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if SKIP.intersection(rel.parts[:-1]) or any(p.endswith(".egg-info") for p in rel.parts):
            continue
        lines = path.read_text(encoding="utf-8").splitlines()
        if lines and lines[0].startswith("#!"):
            lines = lines[1:]
        if lines[: len(HEADER)] != HEADER:
            problems.append(f"{rel}: first lines are {lines[:2]!r}, expected {HEADER!r}")
    return problems


def test_copyright() -> None:
    """The header is on every file (the test lists the files without it)."""
    problems = header_problems(PACKAGE)
    assert not problems, "missing copyright/license header:\n" + "\n".join(problems)
