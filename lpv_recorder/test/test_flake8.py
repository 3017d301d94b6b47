# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""flake8-style check of the package: ruff, 99 columns (ament_flake8's line length)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1]


def ruff_executable() -> str:
    """Return the ruff beside the running interpreter (the venv), else the one on PATH."""
    beside = Path(sys.executable).parent / "ruff"
    found = str(beside) if beside.is_file() else shutil.which("ruff")
    if found is None:
        pytest.skip("ruff is not installed (pip install ruff)")
    return found


def test_flake8() -> None:
    """No pycodestyle/pyflakes (and the repository's extra) findings in the package."""
    cmd = [ruff_executable(), "check", "--no-cache", "--line-length", "99",
           "--extend-select", "E,W,F,C4", "--output-format", "concise", str(PACKAGE)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, f"ruff found problems:\n{res.stdout}{res.stderr}"
