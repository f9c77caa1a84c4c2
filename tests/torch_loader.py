"""The PyTorch wrappers with real DataLoader worker processes: over 2 DDP ranks (given
explicitly, as torch.distributed would) x 2 workers, ShardIterableDataset yields every rigid
example exactly once per epoch, in an order that changes with the epoch and repeats for the same
(seed, epoch), with tensors equal to the records; ShardDataset serves the same records.

usage: torch_loader.py RUN_DIR
"""
import sys

import numpy as np
import torch
import torch.utils.data

import contactforge
from contactforge.torch import ShardDataset, ShardIterableDataset

run_dir = sys.argv[1]
plain = contactforge.Dataset(run_dir, kind="rigid_example")
n = len(plain)
failures = []


def epoch_order(epoch):
    seen = []
    for rank in range(2):
        ds = ShardIterableDataset(run_dir, kind="rigid_example", seed=3, rank=rank, world_size=2)
        ds.set_epoch(epoch)
        for item in torch.utils.data.DataLoader(ds, batch_size=None, num_workers=2):
            i = int(item["index"])
            if not torch.equal(item["heatmap"], torch.from_numpy(np.array(plain[i]["heatmap"]))):
                failures.append(f"epoch {epoch}: item {i} differs from its record")
            seen.append(i)
    return seen


orders = [epoch_order(e) for e in range(2)]
for e, seen in enumerate(orders):
    if sorted(seen) != list(range(n)):
        failures.append(f"epoch {e}: 2 ranks x 2 workers saw {len(seen)} items, {len(set(seen))} distinct, of {n}")
if orders[0] == orders[1]:
    failures.append("the order does not change between epochs")
if epoch_order(1) != orders[1]:
    failures.append("the same (seed, epoch) gave another order")
mapped = ShardDataset(run_dir, kind="rigid_example")
if len(mapped) != n or any(not torch.equal(mapped[i]["wrench"], torch.from_numpy(np.array(plain[i]["wrench"]))) for i in range(n)):
    failures.append("ShardDataset disagrees with the records")

print(f"torch {torch.__version__}: {n} rigid examples, each seen once per epoch over 2 ranks x 2 DataLoader workers")
for line in failures:
    print("FAIL", line)
sys.exit(1 if failures else 0)
