"""Writes one pickle of ManiFM's layout (called from pipeline/src/export.rs).

Fields arrive as plain values or (dtype, shape, bytes) triples and become numpy arrays; the file
is written next to its target and renamed into place.
"""
import os
import pickle

import numpy as np

_DTYPES = {"F64": "<f8", "F32": "<f4", "U32": "<u4", "U16": "<u2", "U8": "u1", "I64": "<i8"}


def write(path, fields, casts):
    out = {}
    for name, value in fields.items():
        if isinstance(value, tuple):
            dtype, shape, data = value
            a = np.frombuffer(data, dtype=_DTYPES[dtype]).reshape(shape)
            if name in casts:
                b = a.astype(casts[name])
                if dtype == "U32":
                    # The writer's "none" (u32 max) is ManiFM's -1.
                    b[a == 0xFFFFFFFF] = -1
                out[name] = b
            else:
                out[name] = a.copy()
        else:
            out[name] = value
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "wb") as f:
        pickle.dump(out, f, protocol=4)
    os.replace(tmp, path)
