#!/usr/bin/env bash
# Create (or reuse) .venv and install swarm_env with the extras named in $1 (e.g. "rl,test").
# Safe to repeat: it reinstalls only when pyproject.toml, this script or the extras change.
set -euo pipefail
cd "$(dirname "$0")/.."
extras="${1:-}"
python="${PYTHON:-python3}"
"$python" -c 'import sys; sys.exit(sys.version_info < (3, 10))' || {
  echo "swarm_env needs Python >= 3.10 (found $("$python" --version 2>&1)); set PYTHON=..." >&2
  exit 1
}
[ -x .venv/bin/python ] || "$python" -m venv .venv
stamp=.venv/.swarm_env-installed
want="$(cat pyproject.toml scripts/setup-venv.sh | sha256sum | cut -d' ' -f1) [$extras]"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  pip=(.venv/bin/python -m pip install --quiet --disable-pip-version-check)
  if [[ ",$extras," == *",rl,"* ]]; then
    # The CPU build of torch first, from PyTorch's CPU index (PyPI's Linux wheel is the
    # multi-GB CUDA build, which stable-baselines3's plain `torch` requirement would
    # otherwise pull; no retries, so a machine that cannot reach it falls back on the
    # indexes pip is configured with at once). 2.13.0 satisfies the rl extra's range.
    .venv/bin/python -c 'import torch' 2>/dev/null ||
      "${pip[@]}" --retries 0 --timeout 10 --index-url https://download.pytorch.org/whl/cpu \
        "torch==2.13.0"
  fi
  if [ -n "$extras" ]; then "${pip[@]}" -e ".[$extras]"; else "${pip[@]}" -e .; fi
  echo "$want" > "$stamp"
fi
