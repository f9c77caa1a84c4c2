"""Independent checks of contactforge shards, run by the end-to-end tests.

Reads every record with Foxglove's `mcap` package and decodes the safetensors payloads with
numpy only (no contactforge code), then asserts geometric properties with trimesh and
manifold3d. Exits non-zero with one line per failed property.

usage: check_shards.py SHARD_DIR [--rust-dump FILE] [--source-manifest manifest.json]
       [--pieces] [--normals]
"""
import argparse
import glob
import hashlib
import json
import os
import struct
import sys

import numpy as np
from mcap.reader import make_reader

DTYPES = {"F64": "<f8", "F32": "<f4", "U32": "<u4", "U16": "<u2", "U8": "u1", "I64": "<i8", "I32": "<i4"}


def decode(payload):
    (n,) = struct.unpack_from("<Q", payload, 0)
    header = json.loads(payload[8 : 8 + n])
    body = payload[8 + n :]
    meta = header.pop("__metadata__", {})
    tensors = {}
    for name, t in header.items():
        a, b = t["data_offsets"]
        tensors[name] = np.frombuffer(body[a:b], dtype=DTYPES[t["dtype"]]).reshape(t["shape"])
    return meta, tensors


def read_all(shard_dir):
    out = []
    for path in sorted(glob.glob(os.path.join(shard_dir, "shard-*.mcap"))):
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            meta_records = list(reader.iter_metadata())
            assert any(m.name == "contactforge.shard" for m in meta_records), f"{path}: no shard metadata"
            for schema, channel, message in reader.iter_messages():
                assert channel.topic == "/objects" and channel.message_encoding == "safetensors"
                assert schema.name == "contactforge.ObjectRecord.v1"
                out.append((os.path.basename(path), message.sequence, message.log_time, decode(message.data)))
            assert summary is not None and summary.statistics.message_count == sum(1 for r in out if r[0] == os.path.basename(path))
    return out


def winding_numbers(v, f, q, chunk=256):
    """Generalized winding number of points q w.r.t. the closed mesh (v, f)."""
    tri = v[f]
    total = np.zeros(len(q))
    for s in range(0, len(q), chunk):
        p = q[s : s + chunk, None, None, :]
        r = tri[None, :, :, :] - p
        ln = np.linalg.norm(r, axis=-1)
        a, b, c = r[..., 0, :], r[..., 1, :], r[..., 2, :]
        la, lb, lc = ln[..., 0], ln[..., 1], ln[..., 2]
        num = np.einsum("...i,...i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("...i,...i", a, b) * lc + np.einsum("...i,...i", b, c) * la + np.einsum("...i,...i", c, a) * lb
        total[s : s + chunk] = (2 * np.arctan2(num, den)).sum(axis=1) / (4 * np.pi)
    return total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("shards")
    ap.add_argument("--rust-dump", help="JSON lines from `contactforge inspect --json` for every record")
    ap.add_argument("--source-manifest", help="manifest.json describing the source meshes")
    ap.add_argument("--pieces", action="store_true", help="check convex pieces")
    ap.add_argument("--normals", action="store_true", help="check that normals point inward")
    args = ap.parse_args()

    import manifold3d as m3d
    import trimesh

    failures = []
    records = read_all(args.shards)
    if not records:
        failures.append("no records found")
    sources = {}
    if args.source_manifest:
        base = os.path.dirname(args.source_manifest)
        for m in json.load(open(args.source_manifest)):
            sources[os.path.normpath(os.path.join(base, m["file"]))] = m

    rust = {}
    if args.rust_dump:
        for line in open(args.rust_dump):
            d = json.loads(line)
            rust[(d["shard"], d["index"])] = d

    checked_meshes = set()
    worst_inside = 1.0
    largest = {}
    for _, _, _, (meta, t) in records:
        largest[meta["object_id"]] = max(largest.get(meta["object_id"], 0.0), float(t["scale_m"]))
    hausdorff_max = 0.0
    for shard, seq, log_time, (meta, t) in records:
        rid = f"{shard}#{seq} {meta['object_id']}@{meta['scale_index']}"
        # Agreement with the Rust reader: same metadata and identical tensor bytes.
        if rust:
            d = rust.get((shard, seq))
            if d is None:
                failures.append(f"{rid}: missing from the Rust dump")
            else:
                if d["meta"] != meta or d["global_index"] != log_time:
                    failures.append(f"{rid}: metadata differs between Rust and Python readers")
                for name, arr in t.items():
                    if d["tensors"][name]["sha256"] != hashlib.sha256(arr.tobytes()).hexdigest():
                        failures.append(f"{rid}: tensor {name} differs between readers")
        v = t["mesh_vertices"].astype(np.float64)
        f = t["mesh_faces"].astype(np.int64)
        pts = t["points"].astype(np.float64)
        nrm = t["normals"].astype(np.float64)
        scale = float(t["scale_m"])
        if meta["mesh_hash"] not in checked_meshes:
            checked_meshes.add(meta["mesh_hash"])
            mesh = trimesh.Trimesh(v, f, process=False)
            if not (mesh.is_watertight and mesh.is_winding_consistent):
                failures.append(f"{rid}: mesh not watertight/winding-consistent per trimesh")
            if mesh.volume <= 0:
                failures.append(f"{rid}: mesh is inside out (volume {mesh.volume})")
            man = m3d.Manifold(m3d.Mesh(vert_properties=np.array(v, dtype=np.float32), tri_verts=np.array(f, dtype=np.uint32)))
            if str(man.status()) != "Error.NoError" or man.is_empty():
                failures.append(f"{rid}: manifold3d refuses the mesh: {man.status()}")
            if len(f) > 20000:
                failures.append(f"{rid}: {len(f)} faces exceed the 20k budget")
            src = sources.get(os.path.normpath(meta["source"]))
            if src and src["watertight"] and src["winding"]:
                # Compare with the input mapped into the record's frame.
                inp = trimesh.load(meta["source"], force="mesh")
                c, k, com = t["norm_center"], float(t["norm_factor"]), t["com_unit"]
                iv = ((inp.vertices - c) * k - com) * scale
                inp = trimesh.Trimesh(iv, inp.faces)
                diag = np.linalg.norm(inp.bounds[1] - inp.bounds[0])
                np.random.seed(1)
                a = mesh.sample(3000)
                b = inp.sample(3000)
                d1 = np.abs(trimesh.proximity.closest_point(inp, a)[1]).max()
                d2 = np.abs(trimesh.proximity.closest_point(mesh, b)[1]).max()
                h = max(d1, d2) / diag
                hausdorff_max = max(hausdorff_max, h)
                if h > 0.01:
                    failures.append(f"{rid}: Hausdorff {h:.4f} of the diagonal > 1%")
                vol_err = abs(mesh.volume - abs(inp.volume)) / abs(inp.volume)
                if vol_err > 0.03:
                    failures.append(f"{rid}: volume differs by {vol_err:.3%} > 3%")
        # Mass properties agree with trimesh.
        if abs(float(t["volume_m3"]) - trimesh.Trimesh(v, f, process=False).volume) > 1e-3 * float(t["volume_m3"]):
            failures.append(f"{rid}: volume_m3 disagrees with the mesh")
        if len(pts) != 2048 or np.abs(np.linalg.norm(nrm, axis=1) - 1).max() > 1e-4:
            failures.append(f"{rid}: expected 2048 points with unit normals")
        if args.normals and scale == largest[meta["object_id"]]:
            # At the object's largest size: thin walls (shells rebuilt from open inputs) cannot
            # hold a 1 mm step at 5 cm, so the step is checked where the object is biggest.
            w = winding_numbers(v, f, pts + 1e-3 * nrm)
            inside = (w > 0.5).mean()
            worst_inside = min(worst_inside, inside)
            if inside < 0.99:
                failures.append(f"{rid}: only {inside:.2%} of points moved 1 mm along their normal are inside")
        if args.pieces:
            starts_v, starts_f = t["piece_vertex_start"], t["piece_face_start"]
            pv, pf = t["piece_vertices"].astype(np.float64), t["piece_faces"].astype(np.int64)
            n_pieces = len(starts_v) - 1
            if n_pieces < 1:
                failures.append(f"{rid}: no convex pieces")
                continue
            worst = np.full(len(pts), np.inf)
            for i in range(n_pieces):
                pvi = pv[starts_v[i] : starts_v[i + 1]]
                pfi = pf[starts_f[i] : starts_f[i + 1]]
                piece = trimesh.Trimesh(pvi, pfi, process=True)
                if not piece.is_convex:
                    failures.append(f"{rid}: piece {i} is not convex")
                # Signed distance to the piece as a polytope: max over face planes.
                hull = piece.convex_hull
                n = hull.face_normals
                off = np.einsum("ij,ij->i", n, hull.triangles[:, 0, :])
                sd = (pts @ n.T - off).max(axis=1)
                worst = np.minimum(worst, sd)
            tol = 0.03 * scale
            if worst.max() > tol:
                failures.append(f"{rid}: a surface point lies {worst.max() / scale:.3%} of the size outside every piece")
    print(f"checked {len(records)} records, {len(checked_meshes)} meshes; worst Hausdorff {hausdorff_max:.4%} of the diagonal; "
          f"worst inward-normal fraction {worst_inside:.2%}")
    for line in failures:
        print("FAIL", line)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
