#!/usr/bin/env bash
# Run every test: the Rust core (cargo test) and the Python package (pytest).
# Usage: bash scripts/test.sh [extra pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${VIRTUAL_ENV:-}" ] && [ -x .venv/bin/python ]; then
  # shellcheck disable=SC1091
  . .venv/bin/activate
fi
# The reference data is optional: $DEXWARP_DATA when set, else ../shared/data when that folder exists (both
# cargo's and dexwarp's default); tests that need it skip without it, or fail under DEXWARP_REQUIRE_DATA=1.
# Not exported here: a default pointing at a missing folder would be an error for every test.
if [ -n "${DEXWARP_DATA:-}" ]; then
  echo "reference data: \$DEXWARP_DATA = $DEXWARP_DATA"
elif [ -d ../shared/data ]; then
  echo "reference data: ../shared/data"
else
  echo "reference data: none (set DEXWARP_DATA to run the tests that need it)"
fi
echo "== cargo test (warp-core, release) =="
cargo test --release --locked
echo "== pytest =="
python -m pytest "$@"
