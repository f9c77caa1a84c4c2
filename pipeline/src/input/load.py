"""Mesh loading for contactforge: any format trimesh reads, flattened into one mesh."""
import numpy as np


def load(path, ext, weld=False):
    import trimesh

    try:
        loaded = trimesh.load(path, file_type=ext, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise ValueError(f"cannot parse as {ext}: {type(exc).__name__}: {exc}") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.geometry.values() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise ValueError("file holds no triangle mesh")
        loaded = trimesh.util.concatenate(geoms)
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"file holds a {type(loaded).__name__}, not a triangle mesh")
    # Merge duplicate vertices (STL stores each triangle on its own) only when every coordinate
    # is finite: trimesh's processing would silently drop NaN/inf vertices, and we report them.
    # `weld` also merges vertices split only by texture coordinates or normals (UV seams), which
    # cloth needs: a seam must not cut the garment apart.
    if np.isfinite(loaded.vertices).all():
        if weld:
            loaded.merge_vertices(merge_tex=True, merge_norm=True)
        else:
            loaded.merge_vertices()
    v = np.ascontiguousarray(loaded.vertices, dtype="<f8")
    f = np.ascontiguousarray(loaded.faces, dtype="<u4")
    return v.tobytes(), f.tobytes()
