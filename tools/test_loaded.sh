#!/usr/bin/env bash
# Run the whole suite (bash tools/test.sh "$@") on a loaded host: one core is kept busy by
# a busy loop beside it for the whole run, as another job on a user's machine would.
# Prints the wall time and the suite's exit code at the end, and exits with that code.
#   bash tools/test_loaded.sh            # the whole suite, loaded
#   bash tools/test_loaded.sh -x -k bag  # extra arguments go to pytest, as with test.sh
set -uo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

# the load: a shell spinning without a pause (one core's worth of CPU, no I/O)
bash -c 'while :; do :; done' &
busy=$!
stop_busy() {
  if kill -0 "$busy" 2>/dev/null; then
    kill "$busy" 2>/dev/null
    wait "$busy" 2>/dev/null
  fi
}
trap stop_busy EXIT
trap 'stop_busy; exit 130' INT
trap 'stop_busy; exit 143' TERM
echo "test_loaded: busy loop pid $busy beside the suite"

start=$(date +%s)
bash "$root/tools/test.sh" "$@"
code=$?
wall=$(( $(date +%s) - start ))
stop_busy
printf 'test_loaded: wall time %d min %02d s (%d s), suite exit code %d (one core busy)\n' \
  $((wall / 60)) $((wall % 60)) "$wall" "$code"
exit "$code"
