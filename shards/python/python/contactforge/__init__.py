"""Read contactforge shards from Python.

    import contactforge
    ds = contactforge.Dataset("runs/demo/shards", kind="rigid_example")
    len(ds); ex = ds[3]; ex["heatmap"]            # numpy arrays, ex.meta for the text fields
    batch = ds.batch([0, 5, 9], names=["heatmap", "force_map"])   # stacked arrays

Records are read from memory-mapped MCAP shards by the Rust reader (`contactforge._native`);
decoding runs without the GIL and each tensor reaches numpy without a copy. PyTorch datasets
live in `contactforge.torch` (torch is imported only there); the epoch order they use is in
`contactforge.sampling`.
"""
import glob
import os

import numpy as np

from ._native import SCHEMA_VERSION, Shard, __version__

__all__ = ["Dataset", "Example", "Shard", "open_shards", "SCHEMA_VERSION", "__version__"]

_DTYPES = {"F64": "<f8", "F32": "<f4", "U32": "<u4", "U16": "<u2", "U8": "u1", "I64": "<i8", "I32": "<i4"}
_SIZES = {"F64": 8, "F32": 4, "U32": 4, "U16": 2, "U8": 1, "I64": 8, "I32": 4}
_NUMPY_DTYPES = {k: np.dtype(v) for k, v in _DTYPES.items()}


def _array(dtype, shape, data):
    # Read-only view on the bytes object: no copy.
    return np.frombuffer(data, dtype=_DTYPES[dtype]).reshape(shape)


class Example(dict):
    """A record's tensors by name (numpy arrays); `meta` holds its text fields (kind, ids, seed)."""

    def __init__(self, meta, tensors):
        super().__init__(tensors)
        self.meta = meta

    @property
    def kind(self):
        return self.meta.get("kind")


def open_shards(source):
    """Shard paths from a run directory, a shards directory, a glob, or a list of files, sorted."""
    if isinstance(source, (list, tuple)):
        paths = [os.fspath(p) for p in source]
    else:
        source = os.fspath(source)
        if os.path.isdir(os.path.join(source, "shards")):
            source = os.path.join(source, "shards")
        paths = glob.glob(os.path.join(source, "shard-*.mcap")) if os.path.isdir(source) else glob.glob(source)
    paths = sorted(paths)
    if not paths:
        raise FileNotFoundError(f"no shards found at {source!r}")
    return paths


class Dataset:
    """Random access over the records of several shards, optionally of one kind only
    (`object`, `rigid_example`, `mpm_example`). Index i is the i-th such record in shard order,
    which is the run's global order."""

    def __init__(self, source, kind=None):
        self.paths = open_shards(source)
        self.shards = [Shard(p) for p in self.paths]
        self.kind = kind
        # (shard, record) of every selected record, and where each shard's run starts.
        self._where = []
        self.shard_starts = []
        for s, shard in enumerate(self.shards):
            self.shard_starts.append(len(self._where))
            self._where.extend((s, r) for r, k in enumerate(shard.kinds()) if kind is None or k == kind)
        self.shard_starts.append(len(self._where))

    def __len__(self):
        return len(self._where)

    def shard_lengths(self):
        """Selected records per shard, in shard order (what the samplers split)."""
        return [b - a for a, b in zip(self.shard_starts, self.shard_starts[1:])]

    def locate(self, i):
        """(shard index, record index within that shard) of item i."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"index {i} out of range for {len(self)} records")
        return self._where[i]

    def __getitem__(self, i):
        s, r = self.locate(i)
        meta, chunk, layout = self.shards[s].record(r)
        # Every tensor is a read-only view into the one chunk buffer (np.ndarray over a buffer
        # costs half of np.frombuffer + reshape, which matters at thousands of reads a second).
        ndarray, dtypes = np.ndarray, _NUMPY_DTYPES
        return Example(meta, {name: ndarray(shape, dtypes[dtype], chunk, begin) for name, dtype, shape, begin, _ in layout})

    def batch(self, indices, names=None):
        """Stacked arrays {name: array[len(indices), ...]} for records of one kind and size."""
        indices = list(indices)
        if not indices:
            raise ValueError("an empty batch")
        groups = {}
        for pos, i in enumerate(indices):
            s, r = self.locate(i)
            groups.setdefault(s, []).append((pos, r))
        parts = {}
        for s, members in groups.items():
            stacked = self.shards[s].stack([r for _, r in members], names)
            parts[s] = ([p for p, _ in members], {k: _array(*v) for k, v in stacked.items()})
        if len(parts) == 1:
            (positions, arrays), = parts.values()
            if positions == sorted(positions):
                return arrays
        keys = next(iter(parts.values()))[1].keys()
        out = {}
        for k in keys:
            first = next(iter(parts.values()))[1][k]
            full = np.empty((len(indices),) + first.shape[1:], dtype=first.dtype)
            for positions, arrays in parts.values():
                full[positions] = arrays[k]
            out[k] = full
        return out
