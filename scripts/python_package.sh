#!/usr/bin/env bash
# Builds the `contactforge` Python package (shards/python, pyo3 + maturin) as a wheel,
# target/wheels/contactforge-<version>-*.whl, and installs it into .venv. The wheel needs
# nothing else from this repository: `pip install target/wheels/contactforge-*.whl` in any
# Python 3.9+ environment (numpy comes from PyPI). Afterwards:
#   .venv/bin/python -c "import contactforge; print(contactforge.__version__, contactforge.Dataset('runs/demo'))"
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
export VIRTUAL_ENV="$PWD/.venv" PATH="$PWD/.venv/bin:$PATH"
version=$(sed -n 's/^version = "\(.*\)"/\1/p' shards/python/pyproject.toml | head -1)
rm -f target/wheels/contactforge-"$version"-*.whl
(cd shards/python && maturin build --release --quiet --interpreter "$VIRTUAL_ENV/bin/python" --out ../../target/wheels)
wheel=$(ls target/wheels/contactforge-"$version"-*.whl)
.venv/bin/pip install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheel"
echo "built $wheel and installed it into .venv"
