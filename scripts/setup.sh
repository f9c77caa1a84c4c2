#!/usr/bin/env bash
# Create the project's Python environment (.venv) with the pinned packages that contactforge
# embeds (trimesh, manifold3d, coacd) and that the tests use (mcap). Safe to rerun.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PY" -m venv .venv
fi
stamp=.venv/.requirements.sha256
want=$(sha256sum requirements.txt | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  .venv/bin/pip install --quiet --disable-pip-version-check -r requirements.txt
  echo "$want" > "$stamp"
fi
echo "python environment ready: .venv ($(.venv/bin/python --version))"
