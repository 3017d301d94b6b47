#!/usr/bin/env bash
# Set up (venv, ROS 2 wheels, workspace), then run the linter and the whole test suite:
# core unit and certificate tests, CLI tests, in-process node tests, multi-process tests.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/tools/setup.sh"
cd "$root"
# shellcheck disable=SC1091
source tools/ros_env.sh
ruff check .
# tests/ plus the ament-style linter tests in every package's test/ folder
pkg_tests=()
for pkg in lpv_core lpv_bag lpv_analysis lpv_ros lpv_recorder gain_server agent_node plant_sim \
  lpv_bringup lpv_live; do
  [ -d "$pkg/test" ] && pkg_tests+=("$pkg/test")
done
# bounded: a hung test fails the run in 40 minutes instead of holding CI (faulthandler
# dumps every thread's stack after 10 minutes without a finished test)
timeout --signal=INT 2400 python -m pytest -q -o faulthandler_timeout=600 tests \
  "${pkg_tests[@]}" "$@"
