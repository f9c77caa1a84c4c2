"""Random-access reads of one shard from Python: the contactforge package against Foxglove's
`mcap` package (its seeking reader, then the same numpy decoding), one thread, same indices.
Also shard bytes per example against the raw payload bytes, and the chunk compression.

usage: bench_python_reader.py SHARD_OR_SHARDS_DIR [--kind KIND] [--reads N]
"""
import argparse
import glob
import json
import os
import random
import struct
import time

import numpy as np
from mcap.reader import make_reader

import contactforge

# The record channels (a shard may also carry Foxglove channels drawn from them).
RECORD_TOPICS = ["/objects", "/examples", "/mpm_examples", "/cloth_examples"]
DTYPES = {"F64": "<f8", "F32": "<f4", "U32": "<u4", "U16": "<u2", "U8": "u1"}


def decode(payload):
    (n,) = struct.unpack_from("<Q", payload, 0)
    header = json.loads(payload[8 : 8 + n])
    header.pop("__metadata__", None)
    body = payload[8 + n :]
    return {k: np.frombuffer(body[t["data_offsets"][0] : t["data_offsets"][1]], dtype=DTYPES[t["dtype"]]).reshape(t["shape"]) for k, t in header.items()}


ap = argparse.ArgumentParser()
ap.add_argument("shard", help="a shard, or a shards folder (its first shard holding --kind records is used)")
ap.add_argument("--reads", type=int, default=3000)
ap.add_argument("--kind", default="rigid_example", help="record kind to read (object, rigid_example, mpm_example, cloth_example)")
ap.add_argument("--compare", help="another shards folder (e.g. the same run with other chunk compression): the package's rate there, and the ratio")
args = ap.parse_args()


def first_shard(folder):
    found = [p for p in sorted(glob.glob(os.path.join(folder, "shard-*.mcap"))) if len(contactforge.Dataset([p], kind=args.kind)) > 0]
    if not found:
        raise SystemExit(f"no shard under {folder} has {args.kind} records")
    return found[0]


def package_rate(path, reads):
    """Examples per CPU-second reading `reads` random records of --kind (seed 0) from `path`."""
    d = contactforge.Dataset([path], kind=args.kind)
    r = random.Random(0)
    idx = [r.randrange(len(d)) for _ in range(reads)]
    t = time.process_time()
    for i in idx:
        d[i]
    return reads / (time.process_time() - t)

if os.path.isdir(args.shard):
    args.shard = first_shard(args.shard)

ds = contactforge.Dataset([args.shard], kind=args.kind)
n = len(ds)
if n == 0:
    raise SystemExit(f"{args.shard} has no {args.kind} records")
# The indices package_rate reads, and the same records' MCAP log times (their indexes in the
# shard), for the seeking reader.
rng = random.Random(0)
picks = [rng.randrange(n) for _ in range(args.reads)]
times = [ds.shards[0].log_time(ds.locate(i)[1]) for i in picks]
ours = package_rate(args.shard, args.reads)

with open(args.shard, "rb") as f:
    reader = make_reader(f)
    summary = reader.get_summary()
    payload_bytes = sum(len(m.data) for _, _, m in reader.iter_messages(topics=RECORD_TOPICS))
    records = sum(1 for _ in reader.iter_messages(topics=RECORD_TOPICS))
    t = time.process_time()
    for lt in times:
        for _, _, m in reader.iter_messages(topics=RECORD_TOPICS, start_time=lt, end_time=lt + 1):
            decode(m.data)
    theirs = args.reads / (time.process_time() - t)

size = os.path.getsize(args.shard)
# Chunk compression of the shard (the recipe's shard_compression).
compression = {c.compression for c in summary.chunk_indexes} if summary else set()
compression = "none" if compression <= {""} else "+".join(sorted(compression))
# Targets at training time (uncompressed shards): issue "Training jobs read it their way".
target = {"rigid_example": 20_000, "mpm_example": 15_000}.get(args.kind) if compression == "none" else None
print(f"random access, one thread, {args.reads} reads of {n} {args.kind} records in {args.shard} (chunks: {compression}):")
print(f"  contactforge package: {ours:,.0f} examples per second" + (f" (target >= {target:,})" if target else ""))
print(f"  Foxglove mcap {getattr(__import__('mcap'), '__version__', '')} seeking reader + numpy decode: {theirs:,.0f} examples per second")
print(f"  ratio: {ours / theirs:.1f}x")
if args.compare:
    other = first_shard(args.compare) if os.path.isdir(args.compare) else args.compare
    rate = package_rate(other, args.reads)
    print(f"  the package on {other}: {rate:,.0f} examples per second; this shard reads {ours / rate:.2f}x as fast, {size / os.path.getsize(other):.2f}x the bytes")
print(f"  shard bytes per record {size / records:,.0f} vs raw payload {payload_bytes / records:,.0f} ({size / payload_bytes:.2f}x: {compression} chunks, indexes, hand attachments)")
