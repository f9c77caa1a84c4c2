"""Mesh loading for contactforge: any format trimesh reads, flattened into one mesh.

A file trimesh cannot read is explained in one sentence from the file itself (bad header,
truncated at byte N, face N naming a vertex that does not exist, not a mesh); the parser's own
exception is only kept as the detail that run.json records next to the reason.
"""
import numpy as np


class LoadFailure(Exception):
    """A file that is not a usable mesh: `reason` for people, `detail` for run.json."""

    def __init__(self, reason, detail=""):
        super().__init__(reason)
        self.reason = reason
        self.detail = detail


def load(path, ext, weld=False):
    import trimesh

    try:
        loaded = trimesh.load(path, file_type=ext, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise LoadFailure(explain(path, ext), f"{type(exc).__name__}: {exc}") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = [g for g in loaded.geometry.values() if isinstance(g, trimesh.Trimesh)]
        if not geoms:
            raise LoadFailure("file holds no triangle mesh")
        loaded = trimesh.util.concatenate(geoms)
    if not isinstance(loaded, trimesh.Trimesh):
        kind = "point cloud" if isinstance(loaded, trimesh.PointCloud) else "non-mesh geometry"
        raise LoadFailure(f"file holds a {kind}, not a triangle mesh")
    if len(loaded.faces) == 0:
        raise LoadFailure(f"file holds no triangles ({explain(path, ext, parsed=True)})")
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


def explain(path, ext, parsed=False):
    """Why a file of this format cannot be read, found by looking at the file."""
    with open(path, "rb") as fh:
        data = fh.read()
    check = {"stl": _stl, "ply": _ply, "obj": _obj, "off": _off, "glb": _glb, "gltf": _gltf}.get(ext)
    why = check(data) if check else None
    if why:
        return why
    if parsed:
        return f"no faces in the {ext.upper()} data"
    return f"not a readable {ext.upper()} file ({len(data)} bytes; the layout matches no {ext.upper()} variant)"


def _text(data):
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def _stl(data):
    if len(data) < 84:
        return f"truncated STL: {len(data)} bytes, shorter than the 84-byte binary header"
    count = int.from_bytes(data[80:84], "little")
    need = 84 + 50 * count
    text = _text(data)
    if data[:5].lower() == b"solid" and text is not None and "facet" in text:
        for number, line in enumerate(text.splitlines(), 1):
            words = line.split()
            if words and words[0] == "vertex":
                try:
                    [float(x) for x in words[1:4]]
                    assert len(words) == 4
                except (ValueError, AssertionError):
                    return f"bad ASCII STL vertex at line {number}: {line.strip()[:60]!r}"
        if "endsolid" not in text:
            return f"truncated ASCII STL: no `endsolid` in its {len(data)} bytes"
        return None
    if count > len(data):
        return f"not an STL file: no `solid` text header, and a binary header announcing {count} triangles, more than {len(data)} bytes can hold"
    if len(data) < need:
        return f"truncated binary STL: its header announces {count} triangles ({need} bytes), the file ends at byte {len(data)}"
    if len(data) > need + 1024:
        return f"not an STL file: the binary header announces {count} triangles ({need} bytes) but the file has {len(data)}"
    return None


def _ply(data):
    if not data.startswith(b"ply"):
        return "bad PLY header: the file does not start with `ply`"
    end = data.find(b"end_header")
    if end < 0:
        return "bad PLY header: no `end_header` line"
    header = data[:end].decode("ascii", "replace").splitlines()
    formats = [line.split() for line in header if line.startswith("format")]
    if not formats or len(formats[0]) < 2 or formats[0][1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
        return "bad PLY header: no `format ascii|binary_little_endian|binary_big_endian 1.0` line"
    elements = {}
    for number, line in enumerate(header, 1):
        words = line.split()
        if words[:1] == ["element"]:
            if len(words) != 3 or not words[2].isdigit():
                return f"bad PLY header at line {number}: {line.strip()!r}"
            elements[words[1]] = int(words[2])
        elif words[:1] == ["property"] and len(words) < 3:
            return f"bad PLY header at line {number}: {line.strip()!r}"
    if "vertex" not in elements:
        return "bad PLY header: no `element vertex` line"
    if formats[0][1] == "ascii":
        body = data[end:].split(b"\n", 1)[1].decode("ascii", "replace").split("\n") if b"\n" in data[end:] else []
        rows = [r for r in body if r.strip()]
        want = elements.get("vertex", 0) + elements.get("face", 0)
        if len(rows) < want:
            return f"truncated PLY: the header announces {want} rows of vertices and faces, the body has {len(rows)}"
        nv = elements["vertex"]
        for k, row in enumerate(rows[nv : nv + elements.get("face", 0)]):
            values = row.split()
            try:
                ids = [int(x) for x in values[1 : 1 + int(values[0])]]
            except (ValueError, IndexError):
                return f"bad PLY face {k}: {row.strip()[:60]!r}"
            if any(i < 0 or i >= nv for i in ids):
                return f"PLY face {k} refers to vertex {max(ids)}, but the file has {nv} vertices"
        return None
    return f"binary PLY body does not match its header ({elements.get('vertex', 0)} vertices, {elements.get('face', 0)} faces; truncated or corrupted)"


def _obj(data):
    text = _text(data)
    if text is None:
        return "not an OBJ file: it is not text"
    vertices = 0
    faces = 0
    for number, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if not words:
            continue
        if words[0] == "v":
            vertices += 1
        elif words[0] == "f":
            faces += 1
            for w in words[1:]:
                head = w.split("/")[0]
                try:
                    i = int(head)
                except ValueError:
                    return f"bad OBJ face at line {number}: {line.strip()[:60]!r}"
                index = i if i > 0 else vertices + 1 + i
                if i == 0 or index < 1 or index > vertices:
                    return f"OBJ face {faces} (line {number}) refers to vertex {i}, but only {vertices} vertices come before it"
    if faces == 0:
        return f"OBJ file with {vertices} vertices and no faces"
    return None


def _off(data):
    text = _text(data)
    if text is None:
        return "not an OFF file: it is not text"
    lines = [line.split("#")[0].split() for line in text.splitlines()]
    lines = [w for w in lines if w]
    if not lines or not lines[0][0].endswith("OFF"):
        return "bad OFF header: the file does not start with `OFF`"
    counts = lines[0][1:] if len(lines[0]) > 1 else (lines[1] if len(lines) > 1 else [])
    try:
        nv, nf = int(counts[0]), int(counts[1])
    except (ValueError, IndexError):
        return "bad OFF header: no vertex and face counts"
    body = lines[1:] if len(lines[0]) > 1 else lines[2:]
    if len(body) < nv + nf:
        return f"truncated OFF: the header announces {nv} vertices and {nf} faces, the body has {len(body)} rows"
    for k, row in enumerate(body[nv : nv + nf]):
        try:
            ids = [int(x) for x in row[1 : 1 + int(row[0])]]
        except (ValueError, IndexError):
            return f"bad OFF face {k}: {' '.join(row)[:60]!r}"
        if any(i < 0 or i >= nv for i in ids):
            return f"OFF face {k} refers to vertex {max(ids)}, but the file has {nv} vertices"
    return None


def _glb(data):
    if len(data) < 12 or data[:4] != b"glTF":
        return "not a GLB file: it does not start with the `glTF` magic"
    length = int.from_bytes(data[8:12], "little")
    if length > len(data):
        return f"truncated GLB: its header announces {length} bytes, the file ends at byte {len(data)}"
    return None


def _gltf(data):
    import json

    try:
        json.loads(data)
    except ValueError as exc:
        return f"not a glTF file: not valid JSON (at character {getattr(exc, 'pos', '?')})"
    return "glTF file whose buffers or meshes cannot be read (missing .bin file or no mesh primitives?)"
