#!/usr/bin/env bash
# The test command: install the pinned Python packages, then run every Rust test (unit tests
# and the end-to-end tests in tests/, which also call tests/check_shards.py).
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh            # what the build embeds and the Python package needs
# The test-only extras (torch brings ~3 GB of CUDA wheels) download while cargo compiles; the
# tests wait for them below.
scripts/setup.sh requirements-test.txt > .venv/test-extras.log 2>&1 &
extras=$!
scripts/python_package.sh   # the Python reader package, which the end-to-end tests use
export PYO3_PYTHON="$PWD/.venv/bin/python"
# Style is mechanical: formatting and lints first (they fail in seconds, the tests in minutes).
# Clippy runs in the release profile, so its build scripts and proc macros serve the tests too.
if [ $# -eq 0 ]; then
  cargo fmt --all -- --check
  cargo clippy --release --all-targets -- -D warnings
fi
cargo test --release --no-run "$@"
if ! wait "$extras"; then
  cat .venv/test-extras.log
  echo "installing requirements-test.txt failed" >&2
  exit 1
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
