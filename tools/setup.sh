#!/usr/bin/env bash
# One-time (idempotent) set-up: a project venv at .venv with the pinned core dependencies
# and lpv_core installed in editable mode. A second run only checks a stamp and returns.
# Quiet: one line per stage here, pip's and colcon's output in log/setup.log (its path and
# last lines are printed if a stage fails), the outcome last.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="$root/.venv"
py="${PYTHON:-python3}"
# shellcheck source=tools/setup_log.sh
source "$root/tools/setup_log.sh"
setup_log_init "$root"

if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating venv .venv"
  quiet "$py" -m venv "$venv"
fi
stamp="$venv/.lpv-core-stamp"
# the compiled kernels (lpv_core/_kernels.pyx) are built by this install: a change rebuilds
want="$(cat "$root/requirements/core.txt" "$root/lpv_core/setup.py" "$root/lpv_core/pyproject.toml" \
  "$root/lpv_core/lpv_core/_kernels.pyx" | sha256sum | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[setup] installing the pinned core dependencies and lpv_core (editable)"
  quiet "$venv/bin/python" -m pip install -q --disable-pip-version-check \
    -r "$root/requirements/core.txt"
  quiet "$venv/bin/python" -m pip install -q --disable-pip-version-check --no-deps \
    -e "$root/lpv_core"
  echo "$want" > "$stamp"
else
  echo "[setup] core venv up to date"
fi

# ROS 2 Jazzy from the PyPI wheels into the same venv, the include-path fix, and the
# colcon build of ros_ws (lpv_msgs, lpv_core, gain_server, agent_node, plant_sim,
# lpv_bringup). Idempotent: pip is skipped when its stamp matches, colcon rebuilds little.
if [ "${LPV_SKIP_ROS:-0}" != "1" ]; then
  bash "$root/tools/setup_ros.sh" "$venv"
fi
echo "[setup] ready (tools' output in $LPV_SETUP_LOG)"
