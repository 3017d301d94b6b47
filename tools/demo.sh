#!/usr/bin/env bash
# The main job: set up, then reproduce the paper's example (Section 4) with lpv_core:
# synthesis report + gain schedule, reference simulation + the paper's figures.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bash "$root/tools/setup.sh"
out="${1:-$root/out/paper_example}"
"$root/.venv/bin/lpv" synth paper_example --out "$out"
"$root/.venv/bin/lpv" simulate paper_example --out "$out"
echo "[demo] report: $out/report.md, figures: $out/*.png"
