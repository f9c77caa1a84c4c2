#!/usr/bin/env bash
# Benchmarks: object stages (remesh, CoACD, end to end), rigid labels (examples per
# CPU-second per hand, IK against PyBullet), refinement, MLS-MPM against Taichi, cloth, and plan's estimate against a run. Installs the comparison packages into .venv.
# usage: scripts/bench.sh [objects|labels|refine|mpm|cloth|plan|python|all]   (default: all; needs ../shared/assets)
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
.venv/bin/pip install --quiet --disable-pip-version-check -r requirements-bench.txt
export PYO3_PYTHON="$PWD/.venv/bin/python"
cargo build --release
what=${1:-all}
assets=../shared/assets
if [ "$what" = objects ] || [ "$what" = all ]; then
  ./target/release/contactforge bench "$assets/meshes" --coacd-objects 6
fi
if [ "$what" = labels ] || [ "$what" = all ]; then
  ./target/release/contactforge bench-labels "$assets/meshes" \
    --hand manifests/hands/leap_hand.toml --hand manifests/hands/panda_gripper.toml \
    --hand manifests/hands/kinova_3f.toml --hand manifests/hands/forge_hand.toml
fi
if [ "$what" = refine ] || [ "$what" = all ]; then
  ./target/release/contactforge bench-refine "$assets/meshes" --objects 24 --articulated 6 --examples 8 \
    --hand manifests/hands/leap_hand.toml --hand manifests/hands/panda_gripper.toml \
    --hand manifests/hands/kinova_3f.toml --hand manifests/hands/forge_hand.toml
fi
if [ "$what" = mpm ] || [ "$what" = all ]; then
  ./target/release/contactforge bench-mpm
fi
if [ "$what" = cloth ] || [ "$what" = all ]; then
  ./target/release/contactforge bench-cloth --garments "$assets/garments" \
    --label-garments tshirt.obj,dress.obj,skirt.obj,hat.obj,sock.obj
fi
if [ "$what" = plan ] || [ "$what" = all ]; then
  scripts/plan_slice.sh
fi
if [ "$what" = python ] || [ "$what" = all ]; then
  scripts/python_package.sh
  [ -d runs/demo/shards ] || ./target/release/contactforge run manifests/demo.toml
  # The same demo with uncompressed chunks (shard_compression = "none"), for training reads.
  raw=$(mktemp manifests/.demo-raw-XXXX.toml)
  sed 's/^shard_compression = "lz4"/shard_compression = "none"/' manifests/demo.toml > "$raw"
  [ -d runs/demo-raw/shards ] || ./target/release/contactforge run "$raw" --out runs/demo-raw > /dev/null
  rm -f "$raw"
  for kind in rigid_example mpm_example cloth_example; do
    .venv/bin/python scripts/bench_python_reader.py runs/demo/shards --kind "$kind"
    .venv/bin/python scripts/bench_python_reader.py runs/demo-raw/shards --kind "$kind" --compare runs/demo/shards
  done
fi
