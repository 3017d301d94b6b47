# shellcheck shell=bash
# Sourced by tools/setup.sh and tools/setup_ros.sh: the tools' own output (pip, venv,
# colcon) goes to one log file, the terminal gets one progress line per stage.
#   LPV_SETUP_LOG  the log (default: <repo>/log/setup.log, log/ is ignored by git); the
#                  first script of a set-up truncates it, the ones it calls append.
#   quiet CMD...   runs CMD with its output in the log; on failure prints the command,
#                  the log's path and its last lines to stderr, and exits 1.

setup_log_init() {
  # $1: the repository root; truncates the log unless a calling script made it already
  if [[ -z ${LPV_SETUP_LOG:-} ]]; then
    export LPV_SETUP_LOG="$1/log/setup.log"
    mkdir -p -- "$(dirname -- "$LPV_SETUP_LOG")"
    : >"$LPV_SETUP_LOG"
  fi
}

quiet() {
  if ! "$@" >>"$LPV_SETUP_LOG" 2>&1; then
    {
      printf '[setup] failed: %s\n' "$*"
      printf '[setup] full output in %s; its last lines:\n' "$LPV_SETUP_LOG"
      tail -n 30 -- "$LPV_SETUP_LOG" | sed 's/^/  | /'
    } >&2
    exit 1
  fi
}
