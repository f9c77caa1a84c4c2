#!/usr/bin/env bash
# The test command: install the pinned Python packages, then run every Rust test (unit tests
# and the end-to-end tests in tests/, which also call tests/check_shards.py).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh requirements-test.txt   # + torch, for the PyTorch wrapper test
scripts/python_package.sh   # the Python reader package, which the end-to-end tests use
export PYO3_PYTHON="$PWD/.venv/bin/python"
# Style is mechanical: formatting and lints first (they fail in seconds, the tests in minutes).
if [ $# -eq 0 ]; then
  cargo fmt --all -- --check
  cargo clippy --all-targets -- -D warnings
fi
cargo test --release "$@"
# The stages crate's examples (built by `cargo test`) must run and check what they print.
if [ $# -eq 0 ]; then
  for example in label_box push_rope drop_sheet; do
    target/release/examples/$example
  done
fi
# The f64 build of the MLS-MPM simulator must keep passing its physical tests too.
if [ $# -eq 0 ]; then
  # Selected from the whole workspace, so dependencies keep the features of the build above
  # and only the stages crate is rebuilt (with `-p`, cargo re-resolves them and rebuilds parry).
  cargo test --release --workspace --features contactforge-stages/mpm-f64 --test mpm --test mpm_labels
fi
