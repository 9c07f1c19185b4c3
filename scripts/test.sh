#!/usr/bin/env bash
# Run every test: the Rust core (cargo test) and the Python package (pytest).
# Usage: bash scripts/test.sh [extra pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${VIRTUAL_ENV:-}" ] && [ -x .venv/bin/python ]; then
  # shellcheck disable=SC1091
  . .venv/bin/activate
fi
export DEXWARP_DATA="${DEXWARP_DATA:-$(cd .. && pwd)/shared/data}"
echo "== cargo test (warp-core, release) =="
cargo test --release --locked
echo "== pytest =="
python -m pytest "$@"
