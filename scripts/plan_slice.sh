#!/usr/bin/env bash
# Is `plan` honest? A small slice of manifests/manifm-200k.toml — 4 shared meshes, one
# deformable body and one rope with 10 pushes each, one shared garment with 4 drags and folds;
# every other setting is the 200K recipe's — is planned (`contactforge plan`, which times its
# proxies) and then run on this machine; the script prints the measured CPU next to the
# estimate and their ratio (issue 19 asks for it within 25 %).
# usage: scripts/plan_slice.sh   (needs ../shared/assets and a release build)
set -euo pipefail
cd "$(dirname "$0")/.."
assets=$(cd ../shared/assets && pwd)
dir=runs/plan-slice
rm -rf "$dir"
mkdir -p "$dir"
python3 - "$assets" "$PWD" > "$dir/slice.toml" <<'PY'
import re, sys
assets, root = sys.argv[1], sys.argv[2]
text = open(f"{root}/manifests/manifm-200k.toml").read()
def section(name, body):
    """Replaces keys inside one [section] (up to the next header)."""
    global text
    start = text.index(f"\n[{name}]\n")
    end = text.find("\n[", start + 1)
    end = len(text) if end < 0 else end
    part = text[start:end]
    for key, value in body.items():
        part, n = re.subn(rf"\n{key} = [^\n]*", f"\n{key} = {value}", part)
        assert n == 1, (name, key)
    text = text[:start] + part + text[end:]
meshes = [f"{assets}/meshes/robosuite_{m}.obj" for m in ("bottle", "can", "lemon", "milk")]
text = text.replace('glob = "../data/objects/**/*.obj"', "files = [" + ", ".join(f'"{m}"' for m in meshes) + "]")
text = re.sub(r'"hands/', f'"{root}/manifests/hands/', text)
text = text.replace('output = "runs/manifm-200k"', f'output = "{root}/runs/plan-slice/run"')
section("mpm", {"objects": 1, "ropes": 1})
section("mpm.params", {"examples": 10, "materials": 1})
section("cloth", {"glob": f'"{assets}/garments/tshirt.obj"', "per_outline": 0})
section("cloth.params", {"examples": 4, "materials": 1})
print(text)
PY
./target/release/contactforge plan "$dir/slice.toml" | tee "$dir/plan.txt"
estimate=$(sed -n 's/.* (\([0-9.]*\) CPU-s in all).*/\1/p' "$dir/plan.txt")
TIMEFORMAT='%3U %3S'
{ time ./target/release/contactforge run "$dir/slice.toml" > "$dir/run.txt" 2>&1 ; } 2> "$dir/time.txt"
measured=$(awk '{print $1 + $2}' "$dir/time.txt")
python3 - "$estimate" "$measured" <<'PY'
import sys
estimate, measured = map(float, sys.argv[1:])
print(f"\nplan slice: estimated {estimate:.0f} CPU-s, measured {measured:.0f} CPU-s (user + system, CoACD workers included); measured / estimate = {measured / estimate:.2f} (target 0.75-1.25)")
PY
