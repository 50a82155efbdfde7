#!/usr/bin/env bash
# Lint and the whole test suite (slow tests included). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup-venv.sh "rl,test"
.venv/bin/ruff check .
exec .venv/bin/python -m pytest -q "$@"
