#!/usr/bin/env bash
# Set up, then run the whole test suite (unit, certificate and CLI tests) and the linter.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/tools/setup.sh"
cd "$root"
.venv/bin/ruff check .
.venv/bin/python -m pytest -q tests "$@"
