"""Independent re-check of rigid labels against a hand's exact collision geometry, from the hand
attachment a shard carries (its config and URDF text and mesh files) and nothing of contactforge:
our own URDF parsing and forward kinematics (numpy), python-fcl for link-against-link overlap,
trimesh for the object's inside test and distances, closed-form depths inside primitives.

A mesh collision element is judged link against link as its convex hull (trimesh's), and
against the object on the mesh itself when it is closed (else its hull): the convention
SCHEMA.md states for the generator. A hull contains the mesh, so it is never more lenient.
"""
import io
import tomllib
import xml.etree.ElementTree as ET

import fcl
import numpy as np

TOL = 1e-3  # deepest overlap a label may have, hand-object and link-link (m)
IDLE_TOL = 1e-4  # an idle finger touches nothing (sampling slack only)
SPACING = 8e-4  # surface sample spacing for the two-way penetration (m)


def rpy_matrix(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def transform(xyz, rpy):
    t = np.eye(4)
    t[:3, :3] = rpy_matrix(*rpy)
    t[:3, 3] = xyz
    return t


def axis_angle(axis, angle):
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def floats(text, default):
    return np.array([float(x) for x in text.split()]) if text else np.array(default, dtype=float)


def quat_matrix(qx, qy, qz, qw):
    return np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
            [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
            [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )


def closed_and_oriented(faces):
    """Every directed edge appears once and its reverse once: a closed, consistently wound surface
    (the same rule the generator applies to a mesh element, on the same merged vertices)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    keys = e[:, 0].astype(np.int64) * (int(faces.max()) + 1) + e[:, 1]
    rev = e[:, 1].astype(np.int64) * (int(faces.max()) + 1) + e[:, 0]
    uniq, counts = np.unique(keys, return_counts=True)
    return len(faces) > 0 and (counts == 1).all() and np.isin(rev, uniq).all()


class Element:
    """One collision element: kind, parameters, frame in its link; fcl geometry; trimesh surface."""

    def __init__(self, link, origin, kind, params, trimesh):
        self.link, self.origin, self.kind, self.params = link, origin, kind, params
        self._trimesh = trimesh
        if kind == "box":
            self.geom = fcl.Box(*params)
            surf = trimesh.creation.box(extents=params)
        elif kind == "sphere":
            self.geom = fcl.Sphere(params[0])
            surf = trimesh.creation.icosphere(subdivisions=4, radius=params[0])
        elif kind == "cylinder":
            self.geom = fcl.Cylinder(params[0], params[1])
            surf = trimesh.creation.cylinder(radius=params[0], height=params[1], sections=96)
        elif kind == "capsule":
            self.geom = fcl.Capsule(params[0], params[1])
            surf = trimesh.creation.capsule(radius=params[0], height=params[1], count=[48, 48])
        else:  # mesh: params is the (scaled) trimesh
            mesh = params
            hull = mesh.convex_hull
            faces = np.hstack([np.full((len(hull.faces), 1), 3), hull.faces]).reshape(-1)
            self.geom = fcl.Convex(np.asarray(hull.vertices, dtype=float), len(hull.faces), faces)
            self.normals = np.asarray(hull.face_normals)
            self.offsets = np.einsum("ij,ij->i", self.normals, hull.triangles[:, 0, :])
            # Inside tests on the mesh itself when it is closed and consistently wound, else on
            # its hull (never more lenient than the mesh).
            self.closed = mesh if closed_and_oriented(mesh.faces) else None
            surf = mesh
        n = min(20000, max(200, int(surf.area / SPACING**2)))
        pts, _ = trimesh.sample.sample_surface(surf, n, seed=1)
        # Vertices too: a box's corners and a hull's vertices are where it digs in first.
        self.surface = np.vstack([pts, surf.vertices])
        self.shape_mesh = surf
        self.radius = float(np.linalg.norm(surf.vertices, axis=1).max())

    def depth(self, p):
        """Depth of element-frame points inside the solid (0 outside)."""
        if self.kind == "box":
            h = np.asarray(self.params) / 2
            d = (h - np.abs(p)).min(axis=1)
        elif self.kind == "sphere":
            d = self.params[0] - np.linalg.norm(p, axis=1)
        elif self.kind == "cylinder":
            r, l = self.params
            d = np.minimum(r - np.linalg.norm(p[:, :2], axis=1), l / 2 - np.abs(p[:, 2]))
        elif self.kind == "capsule":
            r, l = self.params
            z = np.clip(p[:, 2], -l / 2, l / 2)
            d = r - np.linalg.norm(p - np.stack([np.zeros_like(z), np.zeros_like(z), z], axis=1), axis=1)
        else:
            d = (self.offsets[None, :] - p @ self.normals.T).min(axis=1)
            if self.closed is not None:
                inside_hull = d > 0
                d = np.zeros(len(p))
                if inside_hull.any():
                    q = p[inside_hull]
                    w = winding_numbers(self.closed.vertices, self.closed.faces, q) > 0.5
                    dist = np.zeros(len(q))
                    if w.any():
                        dist[w] = np.abs(self._trimesh.proximity.closest_point(self.closed, q[w])[1])
                    d[inside_hull] = dist
        return np.maximum(d, 0.0)


class Hand:
    def __init__(self, meta, tensors, trimesh):
        self.name = meta["name"]
        config = tomllib.loads(meta["config_text"])
        root = ET.fromstring(meta["urdf_text"])
        self.joint_names = [j for j in meta["joint_names"].split(",") if j]
        self.palm = meta["palm_link"]
        self.tips = [t for t in meta["fingertip_links"].split(",") if t]
        self.allowed = set()
        for entry in filter(None, meta["allowed_collisions"].split(";")):
            a, b, _ = entry.split(" ")
            self.allowed.add(frozenset((a, b)))
        files = {name[len("mesh_file:"):]: bytes(t.tobytes()) for name, t in tensors.items() if name.startswith("mesh_file:")}
        self.joints = []
        children = set()
        for j in root.findall("joint"):
            o = j.find("origin")
            origin = transform(floats(o.get("xyz") if o is not None else None, [0, 0, 0]), floats(o.get("rpy") if o is not None else None, [0, 0, 0]))
            ax = j.find("axis")
            mimic = j.find("mimic")
            self.joints.append(
                {
                    "name": j.get("name"),
                    "type": j.get("type"),
                    "parent": j.find("parent").get("link"),
                    "child": j.find("child").get("link"),
                    "origin": origin,
                    "axis": floats(ax.get("xyz") if ax is not None else None, [1, 0, 0]),
                    "mimic": (mimic.get("joint"), float(mimic.get("multiplier", 1)), float(mimic.get("offset", 0))) if mimic is not None else None,
                }
            )
            children.add(j.find("child").get("link"))
        for c in config.get("couplings", []):
            for j in self.joints:
                if j["name"] == c["joint"]:
                    j["mimic"] = (c["follows"], c.get("multiplier", 1.0), c.get("offset", 0.0))
        links = [l.get("name") for l in root.findall("link")]
        self.root = next(l for l in links if l not in children)
        self.elements = []
        for l in root.findall("link"):
            for c in l.findall("collision"):
                o = c.find("origin")
                origin = transform(floats(o.get("xyz") if o is not None else None, [0, 0, 0]), floats(o.get("rpy") if o is not None else None, [0, 0, 0]))
                g = c.find("geometry")[0]
                if g.tag == "box":
                    el = Element(l.get("name"), origin, "box", list(floats(g.get("size"), [])), trimesh)
                elif g.tag == "sphere":
                    el = Element(l.get("name"), origin, "sphere", [float(g.get("radius"))], trimesh)
                elif g.tag in ("cylinder", "capsule"):
                    el = Element(l.get("name"), origin, g.tag, [float(g.get("radius")), float(g.get("length"))], trimesh)
                else:
                    fname = g.get("filename")
                    ext = fname.rsplit(".", 1)[-1].lower()
                    m = trimesh.load(io.BytesIO(files[fname]), file_type=ext, force="mesh", process=False)
                    m.merge_vertices()
                    s = floats(g.get("scale"), [1, 1, 1])
                    m = trimesh.Trimesh(np.asarray(m.vertices) * s, m.faces, process=False)
                    el = Element(l.get("name"), origin, "mesh", m, trimesh)
                self.elements.append(el)

    def link_poses(self, q, palm_pose):
        """Object-frame pose of every link for joint values q (in joint_names order)."""
        value = dict(zip(self.joint_names, q))

        def angle(j):
            if j["mimic"]:
                leader, mult, off = j["mimic"]
                return mult * value[leader] + off
            return value.get(j["name"], 0.0)

        poses = {self.root: np.eye(4)}
        pending = list(self.joints)
        while pending:
            rest = []
            for j in pending:
                if j["parent"] not in poses:
                    rest.append(j)
                    continue
                motion = np.eye(4)
                if j["type"] in ("revolute", "continuous"):
                    motion[:3, :3] = axis_angle(j["axis"], angle(j))
                elif j["type"] == "prismatic":
                    motion[:3, 3] = j["axis"] / np.linalg.norm(j["axis"]) * angle(j)
                poses[j["child"]] = poses[j["parent"]] @ j["origin"] @ motion
            assert len(rest) < len(pending), "URDF is not a tree"
            pending = rest
        palm = np.eye(4)
        palm[:3, :3] = quat_matrix(*palm_pose[3:7])
        palm[:3, 3] = palm_pose[:3]
        to_palm = np.linalg.inv(poses[self.palm])
        return {l: palm @ to_palm @ t for l, t in poses.items()}

    def moving_links_of_tip(self, tip):
        """Links on the chain from the palm to a fingertip link, the palm's fixed links excluded."""
        parent = {j["child"]: j for j in self.joints}
        chain, link = [], tip
        while link in parent:
            chain.append(link)
            link = parent[link]["parent"]
        return chain

    def check(self, rid, q, palm_pose, contact_tips, obj_mesh, obj_surface, trimesh, failures, stats):
        poses = self.link_poses(q, palm_pose)
        world = [poses[e.link] @ e.origin for e in self.elements]
        # Link against link: every pair outside the allowed-collision matrix.
        objs = [fcl.CollisionObject(e.geom, fcl.Transform(w[:3, :3], w[:3, 3])) for e, w in zip(self.elements, world)]
        worst_self = 0.0
        for i in range(len(self.elements)):
            for k in range(i + 1, len(self.elements)):
                a, b = self.elements[i].link, self.elements[k].link
                if a == b or frozenset((a, b)) in self.allowed:
                    continue
                req, res = fcl.CollisionRequest(num_max_contacts=16, enable_contact=True), fcl.CollisionResult()
                if fcl.collide(objs[i], objs[k], req, res):
                    d = max(c.penetration_depth for c in res.contacts)
                    worst_self = max(worst_self, d)
                    if d > TOL:
                        failures.append(f"{rid}: links {a} and {b} overlap by {d * 1e3:.2f} mm (not allowed by the hand's matrix)")
        stats["self"] = max(stats.get("self", 0.0), worst_self)
        # Hand against object, both ways, per element.
        lo, hi = obj_mesh.bounds
        idle_links = set()
        for t, tip in enumerate(self.tips):
            if t not in contact_tips:
                idle_links.update(self.moving_links_of_tip(tip))
        for t in contact_tips:
            idle_links.difference_update(self.moving_links_of_tip(self.tips[t]))
        worst = 0.0
        for e, w in zip(self.elements, world):
            centre = w[:3, 3]
            if (centre < lo - e.radius).any() or (centre > hi + e.radius).any():
                continue
            # Hand surface into the object.
            pts = e.surface @ w[:3, :3].T + w[:3, 3]
            near = pts[np.all((pts >= lo) & (pts <= hi), axis=1)]
            limit = IDLE_TOL if e.link in idle_links else TOL
            d_in = obj_surface.depth_inside(obj_mesh, near, limit, trimesh) if len(near) else 0.0
            # Object surface into the element.
            close = obj_surface.near(centre, e.radius)
            d_out = float(e.depth((close - w[:3, 3]) @ w[:3, :3]).max()) if len(close) else 0.0
            d = max(d_in, d_out)
            worst = max(worst, d)
            if d > limit:
                what = "idle finger link" if e.link in idle_links else "link"
                failures.append(f"{rid}: {what} {e.link} is {d * 1e3:.2f} mm into the object (hand into object {d_in * 1e3:.2f}, object into hand {d_out * 1e3:.2f})")
        stats["object"] = max(stats.get("object", 0.0), worst)


def winding_numbers(v, f, q, chunk=256):
    """Generalized winding number of points q w.r.t. the closed mesh (v, f) (Barill et al.):
    robust where ray casting is not, e.g. between two shells that touch."""
    tri = v[f]
    total = np.zeros(len(q))
    step = max(1, int(chunk * 2000 / max(len(f), 1)))
    for s in range(0, len(q), step):
        p = q[s : s + step, None, None, :]
        r = tri[None, :, :, :] - p
        ln = np.linalg.norm(r, axis=-1)
        a, b, c = r[..., 0, :], r[..., 1, :], r[..., 2, :]
        la, lb, lc = ln[..., 0], ln[..., 1], ln[..., 2]
        num = np.einsum("...i,...i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("...i,...i", a, b) * lc + np.einsum("...i,...i", b, c) * la + np.einsum("...i,...i", c, a) * lb
        total[s : s + step] = (2 * np.arctan2(num, den)).sum(axis=1) / (4 * np.pi)
    return total


class ObjectSurface:
    """The object's vertices and a dense sample of its surface (about SPACING apart), with a
    k-d tree for the points near a link."""

    def __init__(self, mesh, trimesh):
        from scipy.spatial import cKDTree

        n = min(200000, max(2000, int(mesh.area / SPACING**2)))
        pts, faces = trimesh.sample.sample_surface(mesh, n, seed=2)
        self.points = np.vstack([pts, mesh.vertices])
        self.normals = np.vstack([mesh.face_normals[faces], mesh.vertex_normals])
        self.tree = cKDTree(self.points)

    def near(self, centre, radius):
        return self.points[self.tree.query_ball_point(centre, radius)]

    def depth_inside(self, mesh, pts, limit, trimesh):
        """The deepest of `pts` inside the object, as far as it matters: a point within `limit` of
        a surface sample is at most that deep, so only the others are tested (winding number
        for inside, exact distance for depth). Returns 0 when none is deeper than `limit`."""
        ds, nearest = self.tree.query(pts)
        keep = ds > limit
        far, nearest = pts[keep], nearest[keep]
        if not len(far):
            return 0.0
        # Suspects: behind the nearest sample's outward normal, or inside by trimesh's ray test.
        # Only they get the (robust, slower) winding number.
        behind = np.einsum("ij,ij->i", far - self.points[nearest], self.normals[nearest]) < 0
        suspects = far[behind | mesh.contains(far)]
        if not len(suspects):
            return 0.0
        inside = suspects[winding_numbers(mesh.vertices, mesh.faces, suspects) > 0.5]
        if not len(inside):
            return 0.0
        return float(np.abs(trimesh.proximity.closest_point(mesh, inside)[1]).max())
