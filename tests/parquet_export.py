"""Checks `contactforge export --format parquet` against the shards, read independently.

usage: parquet_export.py <export dir> <run dir>

The shards are decoded with Foxglove's `mcap` reader and a safetensors parser written from
SCHEMA.md (tests/check_shards.py); the export is read with pyarrow and with DuckDB. Through
each, every record must be one row of its kind's dataset, every metadata entry equal, every
tensor equal byte for byte (dtype and shape as the field metadata states), every absent tensor
null.
"""
import json
import os
import sys

import duckdb
import numpy as np
import pyarrow.parquet as pq

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check_shards import read_all  # noqa: E402

NUMPY = {"F64": "<f8", "F32": "<f4", "U32": "<u4", "U16": "<u2", "U8": "u1", "I64": "<i8", "I32": "<i4"}


def main():
    export, run = sys.argv[1], sys.argv[2]
    records = read_all(os.path.join(run, "shards"))
    by_kind = {}
    for shard, _seq, log_time, (meta, tensors) in records:
        by_kind.setdefault(meta["kind"], []).append((shard, log_time, meta, tensors))
    assert sorted(os.listdir(export)) == sorted(by_kind), (os.listdir(export), sorted(by_kind))
    checked = 0
    for kind, recs in by_kind.items():
        table = pq.read_table(os.path.join(export, kind))
        assert table.num_rows == len(recs), (kind, table.num_rows, len(recs))
        schema = table.schema
        rows = {(s, r): i for i, (s, r) in enumerate(zip(table["_shard"].to_pylist(), table["_record"].to_pylist()))}
        columns = {name: table[name] for name in schema.names}
        meta_names = {f.name for f in schema if f.metadata is None or b"contactforge.dtype" not in f.metadata} - {"_shard"}
        tensor_names = {f.name for f in schema if f.metadata and b"contactforge.dtype" in f.metadata} - {"_record"}
        for shard, log_time, meta, tensors in recs:
            # A record's log time is its index in its shard (SCHEMA.md).
            row = rows[(shard, log_time)]
            for name in meta_names:
                assert columns[name][row].as_py() == meta.get(name), (kind, shard, log_time, name)
            assert set(meta) <= meta_names, (kind, set(meta) - meta_names)
            assert set(tensors) <= tensor_names, (kind, set(tensors) - tensor_names)
            for name in tensor_names:
                field = schema.field(name)
                value = columns[name][row]
                if name not in tensors:
                    assert not value.is_valid, (kind, shard, log_time, name, "should be null")
                    continue
                t = tensors[name]
                assert field.metadata[b"contactforge.dtype"].decode() in NUMPY
                want_dtype = np.dtype(NUMPY[field.metadata[b"contactforge.dtype"].decode()])
                assert t.dtype == want_dtype, (name, t.dtype, want_dtype)
                shape = json.loads(field.metadata[b"contactforge.shape"])
                assert len(shape) == t.ndim and all(d is None or d == n for d, n in zip(shape, t.shape)), (name, shape, t.shape)
                if t.ndim == 0:
                    got = np.array(value.as_py(), dtype=want_dtype)
                else:
                    got = np.asarray(value.values.to_numpy(zero_copy_only=False), dtype=want_dtype)
                    varying = [d for d in shape if d is None]
                    if len(varying) > 1:
                        assert columns[name + "__shape"][row].as_py() == list(t.shape)
                assert got.tobytes() == np.ascontiguousarray(t).tobytes(), (kind, shard, log_time, name)
            checked += 1
        # The file metadata carries the shard's.
        for path in sorted(os.listdir(os.path.join(export, kind))):
            m = pq.read_metadata(os.path.join(export, kind, path)).metadata
            assert m[b"contactforge.kind"].decode() == kind
            assert m[b"contactforge.shard"].decode() == path.replace(".parquet", ".mcap")
            assert b"contactforge.shard.recipe_hash" in m and b"contactforge.shard.code_version" in m, sorted(m)

    # DuckDB reads the same rows and values: every column of every row, byte for byte.
    con = duckdb.connect()
    for kind, recs in by_kind.items():
        glob = os.path.join(export, kind, "*.parquet")
        cursor = con.execute(f"SELECT * FROM '{glob}'")
        names = [d[0] for d in cursor.description]
        rows = {(r[names.index("_shard")], r[names.index("_record")]): r for r in cursor.fetchall()}
        schema = pq.read_schema(os.path.join(export, kind, sorted(os.listdir(os.path.join(export, kind)))[0]))
        for shard, log_time, meta, tensors in recs:
            row = rows[(shard, log_time)]
            for name, value in zip(names, row):
                field = schema.field(name)
                if name.startswith("_") or name.endswith("__shape"):
                    continue
                if not (field.metadata and b"contactforge.dtype" in field.metadata):
                    assert value == meta.get(name), (kind, shard, log_time, name)
                elif name not in tensors:
                    assert value is None, (kind, shard, log_time, name)
                else:
                    t = tensors[name]
                    got = np.array(value, dtype=t.dtype)
                    assert got.tobytes() == np.ascontiguousarray(t).tobytes(), ("duckdb", kind, shard, log_time, name)
    rigid = by_kind.get("rigid_example", [])
    if rigid:
        glob = os.path.join(export, "rigid_example", "*.parquet")
        n, mean = con.execute(f"SELECT count(*), avg(friction) FROM '{glob}'").fetchone()
        want = np.mean([float(t["friction"]) for _, _, _, t in rigid])
        assert n == len(rigid) and abs(mean - want) <= 1e-12 * max(1.0, abs(want)), (n, mean, len(rigid), want)
        shard, log_time, _, tensors = rigid[len(rigid) // 2]
        (heat,) = con.execute(f"SELECT heatmap FROM '{glob}' WHERE _shard = ? AND _record = ?", [shard, log_time]).fetchone()
        assert np.array(heat, dtype="<f4").tobytes() == tensors["heatmap"].tobytes()
    for kind, recs in by_kind.items():
        (n,) = con.execute(f"SELECT count(*) FROM '{os.path.join(export, kind, '*.parquet')}'").fetchone()
        assert n == len(recs), (kind, n, len(recs))
    print(f"parquet export: {checked} records in {len(by_kind)} datasets equal the shards byte for byte, through pyarrow and through DuckDB (and DuckDB's count and mean friction)")


if __name__ == "__main__":
    main()
