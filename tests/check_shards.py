"""Independent checks of contactforge shards, run by the end-to-end tests.

Reads every record with Foxglove's `mcap` package and decodes the safetensors payloads with
numpy only (no contactforge code), then asserts geometric properties with trimesh and
manifold3d. Exits non-zero with one line per failed property.

usage: check_shards.py SHARD_DIR [--rust-dump FILE] [--source-manifest manifest.json]
       [--pieces] [--normals] [--examples] [--hands a,b,c]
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

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import hand_check  # noqa: E402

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


SCHEMAS = {
    "/objects": ("contactforge.ObjectRecord.v1", "object"),
    "/examples": ("contactforge.RigidExample.v1", "rigid_example"),
    "/mpm_examples": ("contactforge.MpmExample.v1", "mpm_example"),
    "/cloth_examples": ("contactforge.ClothExample.v1", "cloth_example"),
}


def read_all(shard_dir, hands=None):
    """All records of all shards in order; `hands` collects the hand attachments by name."""
    out = []
    for path in sorted(glob.glob(os.path.join(shard_dir, "shard-*.mcap"))):
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            meta_records = list(reader.iter_metadata())
            assert any(m.name == "contactforge.shard" for m in meta_records), f"{path}: no shard metadata"
            # Only the record channels: optional Foxglove channels are drawn from them.
            for schema, channel, message in reader.iter_messages(topics=list(SCHEMAS), log_time_order=True):
                assert channel.message_encoding == "safetensors"
                assert schema.name == SCHEMAS[channel.topic][0], (channel.topic, schema.name)
                rec = decode(message.data)
                assert rec[0]["kind"] == SCHEMAS[channel.topic][1]
                out.append((os.path.basename(path), message.sequence, message.log_time, rec))
            records = sum(1 for r in out if r[0] == os.path.basename(path))
            assert summary is not None and sum(n for c, n in summary.statistics.channel_message_counts.items() if summary.channels[c].topic in SCHEMAS) == records
            if hands is not None:
                for a in reader.iter_attachments():
                    if a.name.startswith("hands/"):
                        hands[a.name[len("hands/"):]] = decode(a.data)
    for name in sorted({r[0] for r in out}):
        times = [r[2] for r in out if r[0] == name]
        assert times == list(range(len(times))), f"{name}: log times must run 0..n-1 in each shard"
    return out


def rotation(v):
    """Rotation matrix of the rotation vector v (Rodrigues)."""
    th = np.linalg.norm(v)
    if th < 1e-300:
        return np.eye(3)
    k = v / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * K + (1 - np.cos(th)) * K @ K


def check_joint(rid, t, obj, w, cloud, ids, failures):
    """Articulated objects: contacts on the moving part, the joint-space projection of the
    wrench, the displacement it causes, and a motion of the part's points only."""
    kind = obj["_meta"]["joint_kind"]
    a = obj["joint_axis"] / np.linalg.norm(obj["joint_axis"])
    o = obj["joint_origin"]
    part = obj["part_ids"].astype(bool)
    dt = float(t["dt"])
    if not part[ids].all():
        failures.append(f"{rid}: a contact is not on the moving part")
    pj = np.concatenate([np.cross(o, a), a]) if kind == "revolute" else np.concatenate([a, np.zeros(3)])
    if np.abs(pj - t["joint_projection"]).max() > 1e-12:
        failures.append(f"{rid}: joint_projection is not P^J of the object's joint")
    effort = float(pj @ w)
    if abs(effort - float(t["joint_effort"])) > 1e-9:
        failures.append(f"{rid}: joint_effort is not P^J . wrench")
    m = float(obj["part_mass_kg"])
    if kind == "revolute":
        r = obj["part_com"] - o
        about = obj["part_inertia"] + m * (r @ r * np.eye(3) - np.outer(r, r))
        inertia = float(a @ about @ a)
    else:
        inertia = m
    if abs(inertia - float(obj["joint_inertia"])) > 1e-9 * inertia:
        failures.append(f"{rid}: the object's joint_inertia disagrees with its part's mass properties")
    dq = effort * dt * dt / (2 * inertia)
    if abs(dq - float(t["joint_displacement"])) > 1e-9 * max(1e-6, abs(dq)):
        failures.append(f"{rid}: joint_displacement does not follow from the effort")
    if kind == "revolute":
        R = rotation(a * dq)
        moved = (cloud - o) @ R.T + o
    else:
        moved = cloud + a * dq
    motion = np.where(part[:, None], moved - cloud, 0.0)
    err = np.abs(motion - t["target_motion"]).max()
    if err > 1e-6 + 1e-4 * np.abs(motion).max():
        failures.append(f"{rid}: target_motion is not the joint's motion of the part ({err:.2e})")


def check_example(rid, meta, t, obj, hand, failures, trimesh, depth_cache):
    """Re-check one rigid example from its stored fields only."""
    cp, cn, tp, fo = t["contact_points"], t["contact_normals"], t["fingertip_points"], t["forces"]
    ids = t["contact_ids"].astype(np.int64)
    mu, dt = float(t["friction"]), float(t["dt"])
    if len(ids) == 0:
        failures.append(f"{rid}: no contacts")
        return
    gap = np.linalg.norm(tp - cp, axis=1).max()
    if gap > 5e-3:
        failures.append(f"{rid}: a fingertip is {gap * 1e3:.2f} mm from its contact point (> 5 mm)")
    cloud = obj["points"].astype(np.float64)
    if np.abs(cloud[ids] - cp).max() > 1e-6 or np.abs(obj["normals"][ids] - cn).max() > 1e-6:
        failures.append(f"{rid}: contact points/normals are not the cloud's points {ids.tolist()}")
    mesh = depth_cache["mesh"]
    # On the surface: 0.05 mm inward along the normal is inside, 0.05 mm outward is outside
    # (winding numbers; closest-point queries are unreliable on sliver triangles).
    step = 5e-5 * cn
    w = winding_numbers(mesh.vertices, mesh.faces, np.concatenate([cp + step, cp - step]))
    k = len(cp)
    if not ((w[:k] > 0.5).all() and (w[k:] < 0.5).all()):
        failures.append(f"{rid}: a contact point is not within 0.05 mm of the surface")
    # Penetration of the stored hand samples inside the bounding box (winding numbers decide
    # inside: trimesh's ray test errs between two touching shells, as on the drawers; depths
    # under 0.1 mm are not resolved).
    hp = t["hand_points"].astype(np.float64)
    lo, hi = mesh.bounds
    near = hp[np.all((hp >= lo - 1e-3) & (hp <= hi + 1e-3), axis=1)]
    depth = 0.0
    if len(near):
        depth = depth_cache["surface"].depth_inside(mesh, near, 1e-4, trimesh)
    depth_cache["worst"] = max(depth_cache["worst"], depth)
    if depth > 1e-3:
        failures.append(f"{rid}: the hand is {depth * 1e3:.2f} mm inside the object (> 1 mm)")
    # Friction cones.
    fn = np.einsum("ij,ij->i", fo, cn)
    ft = np.linalg.norm(fo - fn[:, None] * cn, axis=1)
    if (fn < 0).any() or (ft > mu * fn * (1 + 1e-9) + 1e-12).any():
        failures.append(f"{rid}: a force leaves its friction cone (mu {mu})")
    # Wrench = sum of G_i f_i about the centre of mass (the origin).
    w = np.concatenate([fo.sum(axis=0), np.cross(cp, fo).sum(axis=0)])
    if np.abs(w - t["wrench"]).max() > 1e-9:
        failures.append(f"{rid}: wrench differs from sum G_i f_i by {np.abs(w - t['wrench']).max():.2e}")
    nw = np.linalg.norm(w)
    if abs(np.linalg.norm(t["target_wrench"]) - 1) > 1e-9 or np.abs(t["target_wrench"] - w / nw).max() > 1e-9:
        failures.append(f"{rid}: target_wrench is not wrench / |wrench|")
    if "joint_axis" in obj:
        check_joint(rid, t, obj, w, cloud, ids, failures)
    else:
        # Motion from the wrench (eq. 4 inverted) with the object's mass and inertia.
        m, inertia = float(obj["mass_kg"]), obj["inertia"]
        dx = w[:3] * dt * dt / (2 * m)
        dth = np.linalg.solve(inertia, w[3:]) * dt * dt / 2
        if np.abs(dx - t["translation"]).max() > 1e-9 * max(1.0, np.abs(dx).max()) or np.abs(dth - t["rotation"]).max() > 1e-6 * max(1e-3, np.abs(dth).max()):
            failures.append(f"{rid}: stored motion does not follow from the wrench")
        motion = cloud @ rotation(dth).T + dx - cloud
        err = np.abs(motion - t["target_motion"]).max()
        if err > 1e-6 + 1e-4 * np.abs(motion).max():
            failures.append(f"{rid}: target_motion differs from the wrench's motion by {err:.2e}")
    if int(t["force_closure"]) == 1:
        # The stored forces certify force closure: strictly inside the cones, normal parts summing
        # to 1, zero net wrench, and a grasp map of rank 6.
        cf = t["closure_forces"]
        cfn = np.einsum("ij,ij->i", cf, cn)
        cft = np.linalg.norm(cf - cfn[:, None] * cn, axis=1)
        G = np.zeros((6, 3 * len(cp)))
        for i, p in enumerate(cp):
            G[:3, 3 * i : 3 * i + 3] = np.eye(3)
            G[3:, 3 * i : 3 * i + 3] = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
        net = G @ cf.reshape(-1)
        if not ((mu * cfn - cft > 0).all() and abs(cfn.sum() - 1) < 1e-6 and np.abs(net).max() < 1e-6 and np.linalg.matrix_rank(G) == 6):
            failures.append(f"{rid}: closure_forces do not certify force closure")
        depth_cache["closure"] = depth_cache.get("closure", 0) + 1
    hm = t["heatmap"]
    if len(hm) != len(cloud) or np.abs(hm[ids] - 1).max() > 1e-6 or hm.min() < 0 or hm.max() > 1 + 1e-6:
        failures.append(f"{rid}: heatmap is not in [0, 1] with 1 at the contacts")
    mask = t["region_mask"]
    held = set(obj["region_ids"][ids].tolist())
    if not (mask.all() or all(bool(mask[i]) == (obj["region_ids"][i] in held) for i in range(len(mask)))):
        failures.append(f"{rid}: region mask is neither all ones nor the contacts' regions")
    if hand is not None:
        _, ht = hand
        q = t["joint_pos"]
        if len(q) != len(ht["lower"]) or (q < ht["lower"] - 1e-12).any() or (q > ht["upper"] + 1e-12).any():
            failures.append(f"{rid}: joint_pos outside the hand's limits")
    else:
        failures.append(f"{rid}: hand {meta['hand']} has no attachment in the shards")


def check_mpm(rid, meta, t, failures):
    """A deformable example: shapes, motion = target - cloud, the heatmap is the pushed cluster,
    the force map spreads the force over it, the push leans into the surface, the cloud stays
    above the ground and the step respects the CFL limit of the material."""
    pts, tgt, nrm = t["points"], t["target_points"], t["normals"]
    n = len(pts)
    if pts.shape != (n, 3) or tgt.shape != (n, 3) or t["heatmap"].shape != (n,) or t["force_map"].shape != (n, 3):
        failures.append(f"{rid}: inconsistent shapes")
        return
    if not np.array_equal(t["target_motion"], tgt - pts):
        failures.append(f"{rid}: target_motion is not target_points - points")
    hot = t["heatmap"] > 0
    if not np.all(np.isin(t["heatmap"], [0.0, 1.0])) or not np.array_equal(hot, t["cluster_ids"] == t["pushed_cluster"]) or not hot.any():
        failures.append(f"{rid}: heatmap is not the pushed cluster")
    force = t["force"]
    spread = t["force_map"].astype(np.float64).sum(axis=0)
    if np.abs(spread - force).max() > 1e-4 * np.abs(force).sum() or np.abs(t["force_map"][~hot]).max(initial=0) > 0:
        failures.append(f"{rid}: force map does not spread the force over the pushed cluster")
    if np.dot(nrm[hot].mean(axis=0), force) <= 0:
        failures.append(f"{rid}: the push points out of the surface")
    if np.abs(np.linalg.norm(nrm, axis=1) - 1).max() > 1e-4:
        failures.append(f"{rid}: normals are not unit length")
    dx = 1.0 / float(t["grid"])
    low = min(pts[:, 1].min(), tgt[:, 1].min())
    if low < float(t["ground"]) - 0.5 * dx:
        failures.append(f"{rid}: a point sank to {low:.4f}, below the ground {float(t['ground']):.4f}")
    E, nu, rho = float(t["youngs"]), float(t["poisson"]), float(t["density"])
    mu, lam = E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))
    if not (E > 0 and 0 <= nu < 0.5 and float(t["dt"]) <= dx / np.sqrt((lam + 2 * mu) / rho) * (1 + 1e-9)):
        failures.append(f"{rid}: material or time step out of range (E {E}, nu {nu}, dt {float(t['dt'])})")
    if int(meta["steps"]) <= 0 or int(t["pushed_particles"]) <= 0:
        failures.append(f"{rid}: no simulation steps or no pushed particles")


def check_cloth(rid, meta, t, failures):
    """A cloth example: shapes, motion = target - cloud, the heatmap is 1 at each grasp point and
    falls off from it, the motion map carries each grasp's motion there, the cloth never goes
    below the ground, the fabric lies in DiffCloth's ranges, and the start lies flat."""
    pts, tgt = t["points"], t["target_points"]
    n, k = len(pts), len(t["grasp_points"])
    if pts.shape != (n, 3) or tgt.shape != (n, 3) or t["heatmap"].shape != (n,) or t["motion_map"].shape != (n, 3) \
            or t["grasp_motion"].shape != (k, 3) or t["grasp_vertices"].shape != (k,) or k == 0:
        failures.append(f"{rid}: inconsistent shapes")
        return
    if not np.array_equal(t["target_motion"], tgt - pts):
        failures.append(f"{rid}: target_motion is not target_points - points")
    heat = t["heatmap"]
    for g, m in zip(t["grasp_points"], t["grasp_motion"]):
        if abs(heat[g] - 1.0) > 1e-6 or np.abs(t["motion_map"][g] - m).max() > 1e-4:
            failures.append(f"{rid}: grasp point {g} is not hot or does not carry its grasp's motion")
    if heat.min() < 0 or heat.max() > 1 + 1e-6:
        failures.append(f"{rid}: heatmap outside [0, 1]")
    near = np.linalg.norm(pts[:, None, :] - pts[t["grasp_points"]][None, :, :], axis=2).min(axis=1)
    order = np.argsort(near)
    if np.any(np.diff(heat[order]) > 1e-6):
        failures.append(f"{rid}: heatmap does not fall off with the distance to the nearest grasp")
    margin = 0.5 * float(t["thickness"])
    if min(pts[:, 1].min(), tgt[:, 1].min()) < -1e-6:
        failures.append(f"{rid}: the cloth went below the ground")
    if pts[:, 1].max() > 0.1 * float(t["garment_size"]):
        failures.append(f"{rid}: the start is not lying flat (highest point {pts[:, 1].max():.3f} du)")
    d, s, b, mu = (float(t[x]) for x in ("density", "stretch", "bend", "friction"))
    if not (0 < d and 0 < s and 0 <= b and 0 <= mu):
        failures.append(f"{rid}: fabric out of range (density {d}, stretch {s}, bend {b}, friction {mu})")
    if meta.get("motion") not in ("drag", "fold") or int(meta["steps"]) <= 0 or margin <= 0:
        failures.append(f"{rid}: bad motion kind, step count or thickness")


winding_numbers = hand_check.winding_numbers


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("shards")
    ap.add_argument("--rust-dump", help="JSON lines from `contactforge inspect --json` for every record")
    ap.add_argument("--source-manifest", help="manifest.json describing the source meshes")
    ap.add_argument("--pieces", action="store_true", help="check convex pieces")
    ap.add_argument("--normals", action="store_true", help="check that normals point inward")
    ap.add_argument("--examples", action="store_true", help="re-check every rigid example")
    ap.add_argument("--hands", help="comma-separated hands that must each have examples")
    ap.add_argument("--max-geometry-failures", type=float, default=0.0, help="share of examples allowed to fail the exact hand-geometry check (default 0)")
    ap.add_argument("--articulated", action="store_true", help="require examples on articulated objects")
    ap.add_argument("--mpm", action="store_true", help="require and re-check deformable (MLS-MPM) examples")
    ap.add_argument("--cloth", action="store_true", help="require and re-check cloth examples")
    args = ap.parse_args()

    import manifold3d as m3d
    import trimesh
    from scipy.spatial import cKDTree

    failures = []
    hands = {}
    records = read_all(args.shards, hands)
    examples = [r for r in records if r[3][0]["kind"] == "rigid_example"]
    mpm = [r for r in records if r[3][0]["kind"] == "mpm_example"]
    cloth = [r for r in records if r[3][0]["kind"] == "cloth_example"]
    records = [r for r in records if r[3][0]["kind"] == "object"]
    # A recipe may make only deformable bodies or garments: then there are no object records.
    if not (records or mpm or cloth):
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
    worst_gap = 0.0
    thin_records = 0
    hausdorff_max = 0.0
    for shard, seq, log_time, (meta, t) in records:
        rid = f"{shard}#{seq} {meta['object_id']}@{meta['scale_index']}"
        # Agreement with the Rust reader: same metadata and identical tensor bytes.
        if rust:
            d = rust.get((shard, seq))
            if d is None:
                failures.append(f"{rid}: missing from the Rust dump")
            else:
                if d["meta"] != meta or d["log_time"] != log_time:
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
        if args.normals:
            # Every point not marked in thin_points, at every size (the schema vouches for the
            # step only there; marked points lie on walls or fins too thin for it).
            thin = t.get("thin_points")
            if thin is None:
                vouched = np.ones(len(pts), dtype=bool)
            elif thin.shape != (len(pts),) or not np.isin(thin, [0, 1]).all() or not thin.any():
                failures.append(f"{rid}: thin_points must be 0/1 per point with at least one 1 when present")
                vouched = np.ones(len(pts), dtype=bool)
            else:
                vouched = thin == 0
                thin_records += 1
            w = winding_numbers(v, f, pts[vouched] + 1e-3 * nrm[vouched]) if vouched.any() else np.ones(1)
            inside = (w > 0.5).mean()
            worst_inside = min(worst_inside, inside)
            if inside < 1.0:
                failures.append(f"{rid}: only {inside:.2%} of unmarked points moved 1 mm along their normal are inside")
            # The cloud covers the surface (thin walls and fins included): no part of it farther
            # than 5 % of the size from a point (our own area-weighted samples of the record's
            # mesh, a k-d tree of scipy). A surface too large for N points at 5 % is allowed
            # twice the radius N discs of its area would need: what greedy farthest points
            # guarantee against the best possible N-centre covering.
            surface = trimesh.Trimesh(v, f, process=False)
            probes, _ = trimesh.sample.sample_surface(surface, 20000, seed=1)
            gap = cKDTree(pts).query(probes)[0].max() / scale
            allowed = max(0.05, 2 * np.sqrt(surface.area / scale**2 / (np.pi * len(pts))))
            worst_gap = max(worst_gap, gap)
            if gap > allowed:
                failures.append(f"{rid}: part of the surface lies {gap:.2%} of the size from the nearest cloud point (> {allowed:.2%})")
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
    objects = {(m["object_id"], m["scale_index"]): {**t, "_meta": m} for _, _, _, (m, t) in records}
    per_hand = {}
    articulated_examples = 0
    depth = {"worst": 0.0}
    meshes = {}
    hand_models, surfaces, geometry_stats = {}, {}, {}
    geometry_failures, geometry_failed_examples = [], 0
    for shard, seq, log_time, (meta, t) in examples:
        rid = f"{shard}#{seq} {meta['object_id']}@{meta['scale_index']} {meta['hand']}#{meta['example_index']}"
        per_hand[meta["hand"]] = per_hand.get(meta["hand"], 0) + 1
        if rust:
            d = rust.get((shard, seq))
            if d is None or d["meta"] != meta or d["log_time"] != log_time or any(
                d["tensors"][n]["sha256"] != hashlib.sha256(a.tobytes()).hexdigest() for n, a in t.items()
            ):
                failures.append(f"{rid}: Rust and Python readers disagree")
        obj = objects.get((meta["object_id"], meta["scale_index"]))
        if obj is None:
            failures.append(f"{rid}: no object record for it")
            continue
        if args.examples:
            key = (meta["object_id"], meta["scale_index"])
            if key not in meshes:
                meshes[key] = trimesh.Trimesh(obj["mesh_vertices"].astype(np.float64), obj["mesh_faces"].astype(np.int64), process=False)
            depth["mesh"] = meshes[key]
            if key not in surfaces:
                surfaces[key] = hand_check.ObjectSurface(meshes[key], trimesh)
            depth["surface"] = surfaces[key]
            check_example(rid, meta, t, obj, hands.get(meta["hand"]), failures, trimesh, depth)
            # The hand's exact geometry, from its attachment alone (tests/hand_check.py).
            if meta["hand"] in hands and "urdf_text" in hands[meta["hand"]][0]:
                if meta["hand"] not in hand_models:
                    hand_models[meta["hand"]] = hand_check.Hand(*hands[meta["hand"]], trimesh)
                tips = set(int(i) for i in t["fingertip_ids"])
                found = []
                hand_models[meta["hand"]].check(rid, t["joint_pos"], t["palm_pose"], tips, meshes[key], surfaces[key], trimesh, found, geometry_stats)
                geometry_failures.extend(found)
                geometry_failed_examples += bool(found)
            elif meta["hand"] in hands:
                failures.append(f"{rid}: hand attachment {meta['hand']} carries no URDF (not self-describing)")
            if "joint_axis" in obj:
                articulated_examples += 1
    def agrees_with_rust(rid, shard, seq, log_time, meta, t):
        d = rust.get((shard, seq))
        if d is None or d["meta"] != meta or d["log_time"] != log_time or any(
            d["tensors"][n]["sha256"] != hashlib.sha256(a.tobytes()).hexdigest() for n, a in t.items()
        ):
            failures.append(f"{rid}: Rust and Python readers disagree")

    for shard, seq, log_time, (meta, t) in mpm:
        rid = f"{shard}#{seq} {meta['body_id']}#{meta['example_index']}"
        if rust:
            agrees_with_rust(rid, shard, seq, log_time, meta, t)
        check_mpm(rid, meta, t, failures)
    for shard, seq, log_time, (meta, t) in cloth:
        rid = f"{shard}#{seq} {meta['garment_id']}#{meta['example_index']}"
        if rust:
            agrees_with_rust(rid, shard, seq, log_time, meta, t)
        check_cloth(rid, meta, t, failures)
    if args.cloth:
        if not cloth:
            failures.append("no cloth examples")
        else:
            print(f"checked {len(cloth)} cloth examples from {len({m['garment_id'] for *_, (m, _) in cloth})} garments")
    if args.mpm:
        if not mpm:
            failures.append("no deformable examples")
        else:
            print(f"checked {len(mpm)} deformable examples from {len({m['body_id'] for *_, (m, _) in mpm})} bodies")
    if args.hands:
        for h in args.hands.split(","):
            if per_hand.get(h, 0) == 0:
                failures.append(f"hand {h} produced no examples")
    if args.articulated and articulated_examples == 0:
        failures.append("no examples on articulated objects")
    if examples:
        print(f"checked {len(examples)} examples {per_hand} ({articulated_examples} on articulated objects, {depth.get('closure', 0)} force closure); deepest hand sample {depth['worst'] * 1e3:.3f} mm inside")
        share = geometry_failed_examples / len(examples)
        if geometry_failures and share <= args.max_geometry_failures:
            for line in geometry_failures:
                print("TOLERATED", line)
        else:
            failures.extend(geometry_failures)
        if geometry_stats:
            print(f"exact hand geometry: {len(examples) - geometry_failed_examples} of {len(examples)} examples pass ({100 * (1 - share):.1f} %; allowed to fail: {100 * args.max_geometry_failures:.1f} %)")
            print(f"exact hand geometry (python-fcl, trimesh): deepest hand-object overlap {geometry_stats.get('object', 0) * 1e3:.3f} mm, deepest link-link overlap outside the matrix {geometry_stats.get('self', 0) * 1e3:.3f} mm")
    print(f"checked {len(records)} records, {len(checked_meshes)} meshes; worst Hausdorff {hausdorff_max:.4%} of the diagonal; "
          f"worst inward-normal fraction {worst_inside:.2%}" +
          (f"; widest surface gap between cloud points {worst_gap:.2%} of the size; {thin_records} records mark points too thin for the step" if args.normals else ""))
    for line in failures:
        print("FAIL", line)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
