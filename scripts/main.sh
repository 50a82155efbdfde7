#!/usr/bin/env bash
# The main job: the paper's six-robot run (PyBullet, headless) with video, plots and metrics.
# Extra arguments go to `energetic-swarm run wmr-circle` (e.g. --no-video, --seed 3).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-venv.sh ""
exec .venv/bin/energetic-swarm run wmr-circle --out videos/wmr-circle "$@"
