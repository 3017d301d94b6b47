# Copyright 2026 The lpv-tracking authors
# SPDX-License-Identifier: Apache-2.0
"""Docstring check of the package: ruff's pydocstyle rules (numpydoc convention)."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1]
# The numpy convention already drops the rules that contradict numpydoc (D203, D212, D213,
# D413, ...); magic methods and __init__ are documented on their class.
IGNORE = "D105,D107,D401"  # noun-phrase summaries ("The ...") are numpydoc style


def ruff_executable() -> str:
    """Return the ruff beside the running interpreter (the venv), else the one on PATH."""
    beside = Path(sys.executable).parent / "ruff"
    found = str(beside) if beside.is_file() else shutil.which("ruff")
    if found is None:
        pytest.skip("ruff is not installed (pip install ruff)")
    return found


def test_pep257() -> None:
    """Every module, class and public function has a well-formed docstring."""
    cmd = [ruff_executable(), "check", "--no-cache", "--select", "D", "--ignore", IGNORE,
           "--config", "lint.pydocstyle.convention = 'numpy'", "--output-format", "concise",
           str(PACKAGE)]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, f"docstring problems:\n{res.stdout}{res.stderr}"
