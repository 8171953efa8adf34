#!/usr/bin/env bash
# The README's screenshots of recordings as the Rerun viewer shows them (headless Chromium):
#   bash scripts/readme_screenshots.sh [RIG_QUARC_FOLDER]
# writes scripts/report/recording.png (the default run) and, given a rig's QUARC folder,
# scripts/report/compare_recording.png (compare against the twin in scripts/rig/fitted.toml).
# RRD_SCREENSHOT names the renderer (default: ../shared/tools/rrd_screenshot.sh beside the clone);
# VENV_PY a Python with rerun-sdk (default .venv/bin/python).
set -euo pipefail
cd "$(dirname "$0")/.."
shot=${RRD_SCREENSHOT:-../shared/tools/rrd_screenshot.sh}
export VENV_PY=${VENV_PY:-$PWD/.venv/bin/python}
[ -x "$shot" ] || [ -f "$shot" ] || { echo "readme_screenshots: no renderer at $shot (set RRD_SCREENSHOT)" >&2; exit 2; }
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
.venv/bin/hover-twin run --rrd "$tmp/run.rrd" > /dev/null
bash "$shot" "$tmp/run.rrd" scripts/report/recording.png
if [ $# -ge 1 ]; then
  .venv/bin/hover-twin compare "$1" --config scripts/rig/fitted.toml --from 5 --rrd "$tmp/compare.rrd" > /dev/null
  bash "$shot" "$tmp/compare.rrd" scripts/report/compare_recording.png
fi
