"""Mesh operations contactforge runs inside its embedded interpreter.

Arrays cross the Rust boundary as little-endian bytes: vertices float64 (n, 3), faces uint32
(m, 3). Every function returns plain tuples of bytes, ints and floats.
"""
import numpy as np


def _arrays(vertex_bytes, face_bytes):
    v = np.frombuffer(vertex_bytes, dtype="<f8").reshape(-1, 3)
    f = np.frombuffer(face_bytes, dtype="<u4").reshape(-1, 3)
    return v, f


def _to_bytes(man):
    mesh = man.to_mesh64()
    v = np.ascontiguousarray(mesh.vert_properties[:, :3], dtype="<f8")
    f = np.ascontiguousarray(mesh.tri_verts, dtype="<u4")
    return v.tobytes(), f.tobytes()


def _manifold(v, f):
    import manifold3d as m3d

    # Fresh writable copies: nanobind refuses the read-only views np.frombuffer returns.
    mesh = m3d.Mesh64(vert_properties=np.array(v, dtype=np.float64, order="C"),
                      tri_verts=np.array(f, dtype=np.uint64, order="C"))
    mesh.merge()
    man = m3d.Manifold(mesh)
    return man, str(man.status())


def _fit_budget(man, face_budget, start_tolerance):
    """Simplify with a doubling tolerance until the face budget holds; returns (man, tol)."""
    if man.num_tri() <= face_budget:
        return man, 0.0
    # Start near the tolerance the overshoot suggests, so a huge mesh is not simplified many times.
    tol = max(start_tolerance, start_tolerance * man.num_tri() / face_budget / 4.0)
    while tol <= 0.05:
        simpler = man.simplify(tol)
        if simpler.num_tri() <= face_budget:
            return simpler, tol
        tol *= 2.0
    raise ValueError(f"cannot simplify {man.num_tri()} faces to the budget of {face_budget}")


def _union_significant(man, min_volume_fraction):
    """Union the connected pieces (resolving overlaps) and drop pieces too small to matter."""
    import manifold3d as m3d

    pieces = man.decompose()
    if len(pieces) > 1:
        united = m3d.Manifold.batch_boolean(pieces, m3d.OpType.Add)
        # Only overlapping pieces need the union; pieces that merely touch keep their exact
        # faces (the union would delete the shared ones and move the surface).
        if abs(united.volume() - sum(p.volume() for p in pieces)) > 1e-9 * max(united.volume(), 1e-300) + 1e-12:
            man = united
            pieces = man.decompose()
    n_in = len(pieces)
    total = sum(p.volume() for p in pieces)
    kept = [p for p in pieces if p.volume() >= min_volume_fraction * total]
    if len(kept) != len(pieces):
        man = m3d.Manifold.batch_boolean(kept, m3d.OpType.Add) if len(kept) > 1 else kept[0]
    return man, n_in, len(kept)


def repair_if_manifold(vertex_bytes, face_bytes, face_budget, min_volume_fraction, tolerance):
    """Keep an input that already is an oriented closed 2-manifold (exact geometry).

    Returns None when manifold3d refuses the mesh, so the caller can rebuild it from a field.
    """
    v, f = _arrays(vertex_bytes, face_bytes)
    man, status = _manifold(v, f)
    if man.is_empty() or status != "Error.NoError":
        # Inside-out input is still manifold: try once with the winding flipped.
        man, status = _manifold(v, f[:, ::-1])
        if man.is_empty() or status != "Error.NoError":
            return None
    if man.volume() <= 0:
        return None
    man, n_in, n_out = _union_significant(man, min_volume_fraction)
    man, tol = _fit_budget(man, face_budget, tolerance)
    vb, fb = _to_bytes(man)
    return vb, fb, n_in, n_out, tol


def finish_level_set(vertex_bytes, face_bytes, face_budget, min_volume_fraction, tolerance):
    """Validate a mesh extracted from a field, merge its pieces and fit the face budget."""
    v, f = _arrays(vertex_bytes, face_bytes)
    man, status = _manifold(v, f)
    if status != "Error.NoError":
        raise ValueError(f"level-set mesh rejected by manifold3d: {status}")
    if man.is_empty():
        raise ValueError("level-set mesh is empty")
    man, n_in, n_out = _union_significant(man, min_volume_fraction)
    man, tol = _fit_budget(man, face_budget, tolerance)
    vb, fb = _to_bytes(man)
    return vb, fb, n_in, n_out, tol
