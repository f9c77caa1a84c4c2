"""Reads a `contactforge export --format manifm` folder the way ManiFM's loader would, written
only against their documented field names and shapes (DESIGN.md §1), and checks it against the
shards it came from (through the contactforge package).

usage: manifm_export.py EXPORT_DIR RUN_DIR
"""
import glob
import os
import pickle
import sys

import numpy as np

import contactforge

export_dir, run_dir = sys.argv[1], sys.argv[2]
failures = []

# name: (dtype kind, shape with N = examples, P = points, D = joints; None = scalar/str)
RIGID = {
    "point_cloud": ("f", ("P", 3)),
    "point_normal": ("f", ("P", 3)),
    "point_to_region_id": ("i", ("P",)),
    "palm_pose": ("f", ("N", 7)),
    "joint_pos": ("f", ("N", "D")),
    "contact_point_id": ("i", ("N", 4)),
    "wrenches": ("f", ("N", 6)),
    "heatmap": ("f", ("N", "P")),
    "f_coef": ("f", ("N",)),
}

shards = contactforge.Dataset(run_dir, kind="rigid_example")
by_key = {}
for i in range(len(shards)):
    ex = shards[i]
    by_key[(ex.meta["object_id"], int(ex.meta["scale_index"]), ex.meta["hand"], int(ex.meta["example_index"]))] = ex

total = 0
for path in sorted(glob.glob(os.path.join(export_dir, "rigid", "*", "*.pkl"))):
    d = pickle.load(open(path, "rb"))
    name = os.path.relpath(path, export_dir)
    missing = [k for k in list(RIGID) + ["scale", "hand", "object_path"] if k not in d]
    if missing:
        failures.append(f"{name}: missing {missing}")
        continue
    n, p, dj = d["palm_pose"].shape[0], d["point_cloud"].shape[0], d["joint_pos"].shape[1]
    sizes = {"N": n, "P": p, "D": dj}
    for k, (kind, shape) in RIGID.items():
        want = tuple(sizes.get(s, s) for s in shape)
        if d[k].shape != want or d[k].dtype.kind != kind:
            failures.append(f"{name}: {k} is {d[k].dtype} {d[k].shape}, expected kind {kind} shape {want}")
    if not isinstance(d["scale"], float) or not isinstance(d["hand"], str) or not isinstance(d["object_path"], str):
        failures.append(f"{name}: scale/hand/object_path have the wrong types")
    ids = d["contact_point_id"]
    if ids.min() < -1 or ids.max() >= p or (ids[:, 0] < 0).any():
        failures.append(f"{name}: contact_point_id outside [-1, {p}) or an example without contacts")
    # ManiFM's loader normalizes the cloud: centre it, divide by the largest |coordinate|.
    pc = d["point_cloud"] - d["point_cloud"].mean(axis=0)
    pc = pc / np.abs(pc).max()
    if not np.isfinite(pc).all() or np.abs(pc).max() > 1 + 1e-6:
        failures.append(f"{name}: the cloud does not normalize")
    # Round trip against the shards.
    hand = os.path.basename(os.path.dirname(path))
    obj, scale = os.path.basename(path)[:-4].rsplit("_s", 1)
    for j in range(n):
        ex = by_key.get((obj, int(scale), hand, j))
        if ex is None:
            failures.append(f"{name}: example {j} is not in the shards")
            continue
        k = len(ex["contact_ids"])
        if not (np.array_equal(d["heatmap"][j], ex["heatmap"]) and np.array_equal(ids[j, :k], ex["contact_ids"].astype(np.int64))
                and (ids[j, k:] == -1).all() and np.allclose(d["wrenches"][j], ex["target_wrench"], atol=1e-6)
                and np.allclose(d["palm_pose"][j], ex["palm_pose"], atol=1e-6)):
            failures.append(f"{name}: example {j} differs from its shard record")
    total += n
if total != len(shards) or total == 0:
    failures.append(f"the export holds {total} rigid examples, the shards {len(shards)}")

mpm = contactforge.Dataset(run_dir, kind="mpm_example")
mpm_total = 0
for path in sorted(glob.glob(os.path.join(export_dir, "mpm", "*.pkl"))):
    d = pickle.load(open(path, "rb"))
    e, p = d["point_cloud"].shape[:2]
    for k, shape in {"target_point_cloud": (e, p, 3), "motion": (e, p, 3), "heatmap": (e, p), "force_map": (e, p, 3), "youngs_modulus": (e,), "poisson_ratio": (e,), "f_coef": (e,)}.items():
        if d[k].shape != shape:
            failures.append(f"{path}: {k} has shape {d[k].shape}, expected {shape}")
    if not np.allclose(d["motion"], d["target_point_cloud"] - d["point_cloud"], atol=1e-6):
        failures.append(f"{path}: motion is not target - cloud")
    mpm_total += e
if mpm_total != len(mpm):
    failures.append(f"the export holds {mpm_total} deformable examples, the shards {len(mpm)}")

print(f"ManiFM export: {total} rigid and {mpm_total} deformable examples read back with their documented fields")
for line in failures:
    print("FAIL", line)
sys.exit(1 if failures else 0)
