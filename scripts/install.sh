#!/usr/bin/env bash
# Install dexwarp and everything it needs into ./.venv (created if no virtualenv is active).
# Usage: bash scripts/install.sh
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${VIRTUAL_ENV:-}" ]; then
  [ -x .venv/bin/python ] || python3 -m venv .venv
  # shellcheck disable=SC1091
  . .venv/bin/activate
fi
python -m pip install --quiet --upgrade pip
# Editable install through the maturin backend: builds the Rust extension in release (pyproject.toml).
# Everything (all extras and the dev tools), at the exact versions of constraints.txt.
python -m pip install -e ".[dev]" -c constraints.txt
python -c "import dexwarp_rs; print('dexwarp', dexwarp_rs.__version__, 'installed in', __import__('sys').prefix)"
