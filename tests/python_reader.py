"""Checks of the contactforge Python package, run by the end-to-end tests.

1. Every record read through `contactforge` equals the Rust reader's (`contactforge inspect
   --json`: metadata, dtype, shape, sha256 of every tensor) and Foxglove's `mcap` package
   decoding the same message with numpy alone.
2. `Dataset.batch` equals the records stacked one by one.
3. The epoch order covers every example exactly once over 2 ranks x 2 workers, is balanced,
   repeats for the same (seed, epoch) and changes with the epoch.
4. The package imports without torch.
5. The Foxglove channels (recipe `foxglove = true`) draw every example as its record says.

usage: python_reader.py RUN_DIR RUST_DUMP
"""
import hashlib
import importlib.util
import json
import os
import sys

import numpy as np
from mcap.reader import make_reader

import contactforge
from contactforge.sampling import slot_indices

run_dir, dump = sys.argv[1], sys.argv[2]
failures = []
assert "torch" not in sys.modules, "importing contactforge imported torch"

spec = importlib.util.spec_from_file_location("check_shards", os.path.join(os.path.dirname(__file__), "check_shards.py"))
check_shards = importlib.util.module_from_spec(spec)
spec.loader.exec_module(check_shards)

rust = {}
for line in open(dump):
    d = json.loads(line)
    rust[(d["shard"], d["index"])] = d

ds = contactforge.Dataset(run_dir)
seen = 0
for s, path in enumerate(ds.paths):
    name = os.path.basename(path)
    with open(path, "rb") as f:
        messages = [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages(topics=list(check_shards.SCHEMAS), log_time_order=True)]
    for r, (log_time, payload) in enumerate(messages):
        i = ds.shard_starts[s] + r
        ex = ds[i]
        d = rust.get((name, r))
        if d is None or d["meta"] != ex.meta or d["log_time"] != log_time or ds.shards[s].log_time(r) != log_time:
            failures.append(f"{name}#{r}: metadata or index differs from the Rust reader")
            continue
        if set(d["tensors"]) != set(ex):
            failures.append(f"{name}#{r}: tensor names differ from the Rust reader")
        for k, a in ex.items():
            t = d["tensors"].get(k, {})
            if t.get("shape") != list(a.shape) or t.get("sha256") != hashlib.sha256(a.tobytes()).hexdigest():
                failures.append(f"{name}#{r}: tensor {k} differs from the Rust reader")
        meta, tensors = check_shards.decode(payload)
        if meta != ex.meta or set(tensors) != set(ex) or any(tensors[k].dtype != ex[k].dtype or not np.array_equal(tensors[k], ex[k]) for k in ex):
            failures.append(f"{name}#{r}: differs from Foxglove's mcap reader")
        seen += 1
if seen != len(ds) or seen != len(rust):
    failures.append(f"read {seen} records, the Dataset has {len(ds)}, the Rust dump {len(rust)}")

for kind in ["object", "rigid_example", "mpm_example"]:
    sub = contactforge.Dataset(run_dir, kind=kind)
    if len(sub) == 0:
        failures.append(f"no {kind} records")
        continue
    picks = [len(sub) - 1, 0, len(sub) // 2]
    names = [k for k, v in sub[0].items() if all(sub[i][k].shape == v.shape for i in picks)]
    batch = sub.batch(picks, names=names)
    for k in names:
        if not np.array_equal(batch[k], np.stack([sub[i][k] for i in picks])):
            failures.append(f"{kind}: batch of {k} differs from the records stacked")
    if any(sub[i].kind != kind for i in picks):
        failures.append(f"{kind}: the kind filter let another kind through")

rigid = contactforge.Dataset(run_dir, kind="rigid_example")
lengths = rigid.shard_lengths()
for epoch in range(3):
    parts = [slot_indices(lengths, 7, epoch, rank, 2, worker, 2) for rank in range(2) for worker in range(2)]
    flat = [i for p in parts for i in p]
    if sorted(flat) != list(range(len(rigid))):
        failures.append(f"epoch {epoch}: 2 ranks x 2 workers do not see every example exactly once")
    if max(map(len, parts)) - min(map(len, parts)) > 1:
        failures.append(f"epoch {epoch}: unbalanced slots {[len(p) for p in parts]}")
    if parts != [slot_indices(lengths, 7, epoch, rank, 2, worker, 2) for rank in range(2) for worker in range(2)]:
        failures.append(f"epoch {epoch}: the order is not deterministic")
if slot_indices(lengths, 7, 0, 0, 2, 0, 2) == slot_indices(lengths, 7, 1, 0, 2, 0, 2):
    failures.append("the order does not change between epochs")

# 5. Foxglove channels (the recipe sets `foxglove = true`): each example is drawn at its index
# in seconds; the cloud's contact field is its heatmap, its arrows start at the contact points
# and point along the forces.
import base64  # noqa: E402

drawn = 0
for s, path in enumerate(ds.paths):
    with open(path, "rb") as f:
        fox = {}
        for schema, channel, m in make_reader(f).iter_messages(topics=["/foxglove/cloud", "/foxglove/forces", "/foxglove/target", "/foxglove/hand"]):
            if channel.message_encoding != "json" or schema.encoding != "jsonschema" or not schema.name.startswith("foxglove."):
                failures.append(f"{path}: {channel.topic} is not a JSON channel with a Foxglove schema")
            fox[(channel.topic, m.log_time)] = json.loads(m.data)
    for r in range(ds.shard_lengths()[s]):
        ex = ds[ds.shard_starts[s] + r]
        if ex.kind == "object":
            continue
        t = r * 1_000_000_000
        cloud, forces = fox.get(("/foxglove/cloud", t)), fox.get(("/foxglove/forces", t))
        if cloud is None or forces is None or ("/foxglove/target", t) not in fox:
            failures.append(f"{path}#{r}: {ex.kind} has no Foxglove cloud, target or forces at {r} s")
            continue
        names = [fl["name"] for fl in cloud["fields"]]
        data = np.frombuffer(base64.b64decode(cloud["data"]), dtype="<f4").reshape(-1, cloud["point_stride"] // 4)
        if names != ["x", "y", "z", "contact"] or not np.array_equal(data[:, 3], ex["heatmap"]):
            failures.append(f"{path}#{r}: the Foxglove contact field is not the heatmap")
        arrows = forces["entities"][0]["arrows"]
        if ex.kind == "rigid_example":
            starts, vectors = ex["contact_points"], ex["forces"]
            if ("/foxglove/hand", t) not in fox:
                failures.append(f"{path}#{r}: no Foxglove hand points")
        elif ex.kind == "cloth_example":
            starts, vectors = ex["points"][ex["grasp_points"]], ex["grasp_motion"]
        else:
            starts, vectors = None, ex["force"][None, :]
        if len(arrows) != len(vectors):
            failures.append(f"{path}#{r}: {len(arrows)} Foxglove arrows for {len(vectors)} forces")
            continue
        for k, a in enumerate(arrows):
            q = a["pose"]["orientation"]
            x, y, z, w = q["x"], q["y"], q["z"], q["w"]
            along = np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
            v = np.asarray(vectors[k], dtype=np.float64)
            p = a["pose"]["position"]
            if not np.allclose(along, v / np.linalg.norm(v), atol=1e-6) or (starts is not None and not np.allclose([p["x"], p["y"], p["z"]], starts[k], atol=1e-5)):
                failures.append(f"{path}#{r}: Foxglove arrow {k} does not start at its point along its force")
        drawn += 1
if drawn == 0:
    failures.append("no example is drawn on the Foxglove channels")

print(f"python package: {drawn} examples drawn on Foxglove channels agree with their records")
print(f"python package: {seen} records agree with the Rust reader and Foxglove's mcap; batches and epoch orders checked")
for line in failures:
    print("FAIL", line)
sys.exit(1 if failures else 0)
