#!/usr/bin/env bash
# The gates that keep the code base in shape (run by .ci/run before the tests): formatting, lints, types.
# Usage: bash scripts/lint.sh        (the line width, 120, is in rustfmt.toml and pyproject.toml)
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${VIRTUAL_ENV:-}" ] && [ -x .venv/bin/python ]; then
  # shellcheck disable=SC1091
  . .venv/bin/activate
fi
echo "== cargo fmt --check =="
cargo fmt --all -- --check
echo "== cargo clippy -D warnings =="
cargo clippy --release --locked --workspace --all-targets -- -D warnings
echo "== ruff check / ruff format --check =="
ruff check python tests benchmarks
ruff format --check python tests benchmarks
echo "== mypy (python/dexwarp_rs) =="
mypy
