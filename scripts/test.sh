#!/usr/bin/env bash
# The test command: install the pinned Python packages, then run every Rust test (unit tests
# and the end-to-end tests in tests/, which also call tests/check_shards.py).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export PYO3_PYTHON="$PWD/.venv/bin/python"
cargo test --release "$@"
