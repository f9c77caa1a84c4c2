"""Writes one Parquet file of the Parquet export (called from pipeline/src/tools/parquet.rs).

Columns arrive as ("meta", strings) or ("tensor", dtype, shape, bytes, valid, lengths, shapes):
the little-endian elements of every row, whether each row has the tensor, and for
variable-length columns the elements per row (and each row's shape when the lengths alone do
not tell it). Nothing here decides the layout; parquet.rs does.
"""
import json
import os

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

_DTYPES = {
    "F64": "<f8", "F32": "<f4", "F16": "<f2", "U64": "<u8", "U32": "<u4", "U16": "<u2", "U8": "u1",
    "I64": "<i8", "I32": "<i4", "I16": "<i2", "I8": "i1", "BOOL": "?",
}


def _column(spec):
    name, what = spec[0], spec[1]
    if what == "meta":
        return pa.field(name, pa.string()), pa.array(spec[2], type=pa.string())
    _, _, dtype, shape_json, data, valid, lengths, shapes = spec
    shape = json.loads(shape_json)
    values = pa.array(np.frombuffer(data, dtype=_DTYPES[dtype]))
    mask = pa.array([not v for v in valid], type=pa.bool_())
    meta = {"contactforge.dtype": dtype, "contactforge.shape": shape_json}
    out = []
    if not shape:
        array = pa.array(values.to_numpy(zero_copy_only=False), mask=mask.to_numpy(zero_copy_only=False))
    elif lengths is None:
        size = int(np.prod(shape))
        array = pa.FixedSizeListArray.from_arrays(values, size, mask=mask)
    else:
        offsets = pa.array(np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]).astype(np.int32))
        array = pa.ListArray.from_arrays(offsets, values, mask=mask)
    out.append((pa.field(name, array.type, metadata=meta), array))
    if shapes is not None:
        # Rows whose shape varies on more than one axis also say their shape.
        rows = [s if v else None for s, v in zip(shapes, valid)]
        out.append((pa.field(name + "__shape", pa.list_(pa.int64())), pa.array(rows, type=pa.list_(pa.int64()))))
    return out


def write_table(path, specs, file_meta, row_group_rows):
    fields, arrays = [], []
    for spec in specs:
        got = _column(spec)
        for f, a in (got if isinstance(got, list) else [got]):
            fields.append(f)
            arrays.append(a)
    schema = pa.schema(fields, metadata={k.encode(): v.encode() for k, v in sorted(file_meta.items())})
    table = pa.Table.from_arrays(arrays, schema=schema)
    with open(path, "wb") as f:
        pq.write_table(table, f, row_group_size=row_group_rows, compression="zstd", store_schema=True)
        f.flush()
        os.fsync(f.fileno())


def recorded_source(path):
    try:
        meta = pq.read_metadata(path).metadata or {}
    except Exception:
        return None
    value = meta.get(b"contactforge.source")
    return value.decode() if value is not None else None
