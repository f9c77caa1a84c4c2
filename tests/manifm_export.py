"""Reads a `contactforge export --format manifm` folder the way ManiFM's loaders do, written only
against the fields, shapes and indexing their loaders document (dataset_rigidbody.py,
dataset_mpm.py, dataset_deformable.py), and checks it against the shards it came from
(through the contactforge package).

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
CPPAD = 2048  # ManiFM's padding for contact ids (cloth, and rigid after loading)
K = 4  # ManiFM's max_num_contact_points


def fail(msg):
    failures.append(msg)


def examples_by(kind, key):
    ds = contactforge.Dataset(run_dir, kind=kind)
    return len(ds), {key(ds[i].meta): ds[i] for i in range(len(ds))}


def files(part, pattern):
    paths = sorted(glob.glob(os.path.join(export_dir, part, pattern)))
    # Their loaders open every file of a folder: nothing else may sit there.
    for folder in {os.path.dirname(p) for p in paths}:
        stray = [f for f in os.listdir(folder) if not f.endswith(pattern[-4:])]
        if stray:
            fail(f"{folder}: files their loader would choke on: {stray}")
    return paths


# --- rigid: a list of item dicts per file (RigidBodyDataset) ---
n_rigid, rigid = examples_by("rigid_example", lambda m: (m["object_id"], int(m["scale_index"]), m["hand"], int(m["example_index"])))
objects = {}
obj_ds = contactforge.Dataset(run_dir, kind="object")
for i in range(len(obj_ds)):
    o = obj_ds[i]
    objects[(o.meta["object_id"], int(o.meta["scale_index"]))] = o
total = 0
for path in files("rigid", "*/*.pkl"):
    name = os.path.relpath(path, export_dir)
    items = pickle.load(open(path, "rb"))
    if not isinstance(items, list) or not items:
        fail(f"{name}: not a non-empty list of items")
        continue
    hand_dir = os.path.basename(os.path.dirname(path))
    obj, scale = os.path.basename(path)[:-4].rsplit("_s", 1)
    o = objects[(obj, int(scale))]
    for item in items:
        missing = [k for k in ("hand", "object_path", "scale", "f_coef", "palm_pose", "joint_pos", "contact_point_id", "wrenches", "heatmap", "point_cloud", "point_normal", "point_to_region_id") if k not in item]
        if missing:
            fail(f"{name}: item missing {missing}")
            continue
        pc, pn, reg = item["point_cloud"], item["point_normal"], item["point_to_region_id"]
        p = pc.shape[0]
        if pc.shape != (p, 3) or pn.shape != (p, 3) or reg.shape != (p,) or reg.dtype.kind != "i" or not isinstance(item["f_coef"], float):
            fail(f"{name}: cloud fields or f_coef have the wrong shape or type")
        if not (isinstance(item["hand"], str) and isinstance(item["object_path"], str) and np.asarray(item["scale"]).shape == (1,)):
            fail(f"{name}: hand/object_path/scale have the wrong types")
        # Their loader takes -normal as the inward normal.
        if not np.allclose(-pn, o["normals"]) or not np.array_equal(pc, o["points"]):
            fail(f"{name}: cloud or normals differ from the object record (normals must be outward)")
        for i in range(len(item["palm_pose"])):
            ids = np.asarray(item["contact_point_id"][i], dtype=np.int64)
            heat = np.asarray(item["heatmap"][i])[:, :K]  # their indexing
            wrenches = item["wrenches"][i]
            if np.asarray(item["palm_pose"][i]).shape != (7,) or ids.shape != (K,) or heat.shape != (p, K) or wrenches.shape[1:] != (6,):
                fail(f"{name}: palm pose {i} has fields of the wrong shape")
                continue
            if ids.min() < -1 or ids.max() >= p or ids[0] < 0:
                fail(f"{name}: contact ids outside [-1, {p}) or none at all")
            ex = rigid.get((obj, int(scale), hand_dir, int(item["example_index"])))
            if ex is None:
                fail(f"{name}: example {item['example_index']} is not in the shards")
                continue
            k = len(ex["contact_ids"])
            if not (np.array_equal(heat.max(axis=1), ex["heatmap"]) and np.array_equal(ids[:k], ex["contact_ids"].astype(np.int64)) and (ids[k:] == -1).all()
                    and np.allclose(wrenches[0], ex["target_wrench"], atol=1e-6) and np.allclose(item["palm_pose"][i], ex["palm_pose"], atol=1e-6)
                    and np.allclose(item["joint_pos"][i], ex["joint_pos"], atol=1e-6) and abs(item["f_coef"] - float(ex["friction"])) < 1e-12):
                fail(f"{name}: example {item['example_index']} differs from its shard record")
            # A contact's column holds its own point's heat.
            for j in range(k):
                if heat[ids[j], j] != ex["heatmap"][ids[j]]:
                    fail(f"{name}: heatmap column {j} does not hold contact {j}")
            total += 1
if total != n_rigid or total == 0:
    fail(f"the export holds {total} rigid examples, the shards {n_rigid}")

# --- MPM: a list of one item per push (MPMDataset) ---
n_mpm, mpm = examples_by("mpm_example", lambda m: (m["body_id"], int(m["example_index"])))
mpm_total = 0
for path in files("mpm", "*.pkl"):
    body = os.path.basename(path)[:-4]
    for item in pickle.load(open(path, "rb")):
        init, target = np.asarray(item["init_state"]), np.asarray(item["target_state"])
        p = init.shape[0]
        heat = np.asarray(item["heatmap"])[:, :K]
        shapes_ok = init.shape == (p, 3) and target.shape == (p, 3) and item["init_state_normal"].shape == (p, 3) and np.asarray(item["action"]).shape == (K, 3) and heat.shape == (p, K)
        lists_ok = isinstance(item["num_attached_points"], int) and len(item["attached_point_target"]) == item["num_attached_points"] and all(len(a) > 0 for a in item["attached_point_target"])
        if not shapes_ok or not lists_ok or not all(isinstance(item[k], float) for k in ("E", "nu")):
            fail(f"{path}: an item has fields of the wrong shape or type")
            continue
        ex = mpm.get((body, int(item["example_index"])))
        if ex is None or not (np.array_equal(init, ex["points"]) and np.array_equal(target, ex["target_points"]) and np.array_equal(heat.max(axis=1), ex["heatmap"])
                              and np.allclose(item["action"][0], ex["force"]) and set(item["attached_point_target"][0]) == set(np.flatnonzero(ex["heatmap"] > 0))
                              and np.allclose(-item["init_state_normal"], ex["normals"]) and item["E"] == float(ex["youngs"])):
            fail(f"{path}: example {item['example_index']} differs from its shard record")
        mpm_total += 1
if mpm_total != n_mpm:
    fail(f"the export holds {mpm_total} deformable examples, the shards {n_mpm}")

# --- cloth: npz per garment and fabric (ClothDataset) ---
n_cloth, cloth = examples_by("cloth_example", lambda m: (m["garment_id"], int(m["example_index"])))
cloth_total = 0
for path in files("cloth", "*heatmap.npz"):
    d = dict(np.load(path))
    garment = os.path.basename(path).rsplit("_f", 1)[0]
    init = d["init_state"]
    t, n = init.shape[:2]
    m = d["target_state"].shape[1]
    want = {"init_state": (t, n, 3), "init_state_normal": (t, n, 3), "attached_point": (t, m, K), "attached_point_target": (t, m, 2, 3),
            "target_state": (t, m, n, 3), "all_target_state": (t, m, n, 3), "keypoints": (n,), "heatmap": (t, m, n, K)}
    wrong = [k for k, s in want.items() if d[k].shape != s] + [k for k in ("density", "frictional_coeff", "k_stiff_stretching", "k_stiff_bending") if d[k].shape != ()]
    if wrong:
        fail(f"{path}: {wrong} have the wrong shape")
        continue
    normals = d["init_state_normal"][0]
    if not np.allclose(np.linalg.norm(normals, axis=1), 1, atol=1e-4):
        fail(f"{path}: init_state_normal is not unit length")
    for j in range(m):
        ids = d["attached_point"][0][j].astype(np.int64)
        # Their loader: contact motion rows for the ids that are not padding, from the first two targets.
        valid = ids != CPPAD
        motion = d["attached_point_target"][0][j][ids[:2] != CPPAD] - init[0][ids[valid]]
        contact_motion = np.zeros((K, 3))
        contact_motion[valid] = motion
        ex = cloth.get((garment, int(d["example_index"][j])))
        if ex is None:
            fail(f"{path}: example {d['example_index'][j]} is not in the shards")
            continue
        g = ex["grasp_points"].astype(np.int64)
        if not (np.array_equal(ids[: len(g)], g) and valid.sum() == len(g) and np.allclose(contact_motion[: len(g)], ex["grasp_motion"], atol=1e-5)
                and np.array_equal(init[0], ex["points"]) and np.array_equal(d["all_target_state"][0][j], ex["target_points"])
                and np.array_equal(d["heatmap"][0][j].max(axis=1), ex["heatmap"]) and float(d["frictional_coeff"]) == float(ex["friction"])):
            fail(f"{path}: example {j} differs from its shard record")
        cloth_total += 1
if cloth_total != n_cloth:
    fail(f"the export holds {cloth_total} cloth examples, the shards {n_cloth}")

print(f"ManiFM export: {total} rigid, {mpm_total} deformable and {cloth_total} cloth examples read back with their loaders' fields and indexing")
for line in failures:
    print("FAIL", line)
sys.exit(1 if failures else 0)
