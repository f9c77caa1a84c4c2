"""Writes ManiFM's files (called from pipeline/src/tools/export.rs): pickles holding a list of item
dicts (rigid, MPM) and cloth npz archives.

Fields arrive as plain values, lists, or (dtype, shape, bytes) triples that become numpy
arrays. Fields shared by every item of a file become one array object, which pickle stores
once. Files are written next to their target and renamed into place.
"""
import os
import pickle

import numpy as np

_DTYPES = {"F64": "<f8", "F32": "<f4", "U32": "<u4", "U16": "<u2", "U8": "u1", "I64": "<i8"}


def _convert(name, value, casts):
    if not isinstance(value, tuple):
        return value
    dtype, shape, data = value
    a = np.frombuffer(data, dtype=_DTYPES[dtype]).reshape(shape)
    if name not in casts:
        return a.copy()
    cast, none = casts[name]
    b = a.astype(cast)
    if dtype == "U32":
        # The writer's "none" (u32 max) becomes the reader's marker (-1, or 2048 for cloth).
        b[a == 0xFFFFFFFF] = none
    return b


def _fields(d, casts):
    return {k: _convert(k, v, casts) for k, v in d.items()}


def _atomic(path, write):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        write(f)
    os.replace(tmp, path)


def write_items(path, shared, items, casts):
    """A pickle of [dict(shared, **item) for item in items]."""
    shared = _fields(shared, casts)
    out = [dict(shared, **_fields(item, casts)) for item in items]
    _atomic(path, lambda f: pickle.dump(out, f, protocol=4))


def _upward_normals(points, k=16):
    """Unit normals of a cloth cloud lying roughly flat: the least-variance direction of each
    point's k nearest neighbours, turned to point up (+y)."""
    from scipy.spatial import cKDTree

    _, idx = cKDTree(points).query(points, k=min(k, len(points)))
    local = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", local, local)
    _, vectors = np.linalg.eigh(cov)
    n = vectors[:, :, 0]
    n[n[:, 1] < 0] *= -1
    return n.astype(points.dtype)


def write_cloth_npz(path, fields, casts):
    """One cloth npz; `init_state_normal` is estimated from `init_state` (the shards keep no
    cloth normals)."""
    arrays = _fields(fields, casts)
    arrays["init_state_normal"] = np.stack([_upward_normals(s) for s in arrays["init_state"]])
    _atomic(path, lambda f: np.savez_compressed(f, **arrays))
