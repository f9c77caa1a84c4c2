#!/usr/bin/env bash
# Create the project's Python environment (.venv) with the pinned packages that contactforge
# embeds (trimesh, manifold3d, coacd) and that the tests use (mcap). Safe to rerun.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
# `scripts/setup.sh` installs requirements.txt; `scripts/setup.sh requirements-test.txt` (what
# scripts/test.sh runs) adds the test-only extras. Each file is installed once per content.
for file in requirements.txt "$@"; do
  stamp=.venv/.$(basename "$file").sha256
  want=$(sha256sum "$file" | cut -d' ' -f1)
  if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
    .venv/bin/pip install --quiet --disable-pip-version-check -r "$file"
    echo "$want" > "$stamp"
  fi
done
echo "python environment ready: .venv ($(.venv/bin/python --version))"
