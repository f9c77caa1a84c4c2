#!/usr/bin/env bash
# From a fresh clone: install the pinned Python packages, build, and run the built-in demo.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export PYO3_PYTHON="$PWD/.venv/bin/python"
cargo build --release
./target/release/contactforge run manifests/demo.toml "$@"
./target/release/contactforge status runs/demo
