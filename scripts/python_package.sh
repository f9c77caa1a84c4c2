#!/usr/bin/env bash
# Builds the `contactforge` Python package (shards/python, pyo3 + maturin) and installs it into
# .venv. Afterwards: .venv/bin/python -c "import contactforge; print(contactforge.Dataset('runs/demo'))"
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export VIRTUAL_ENV="$PWD/.venv" PATH="$PWD/.venv/bin:$PATH"
(cd shards/python && maturin develop --release --quiet)
