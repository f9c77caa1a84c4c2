"""PyTorch datasets over contactforge shards (this module imports torch; the rest of the
package does not).

    from contactforge.torch import ShardIterableDataset
    ds = ShardIterableDataset("runs/demo", kind="rigid_example", seed=0)
    for epoch in range(10):
        ds.set_epoch(epoch)
        for example in torch.utils.data.DataLoader(ds, batch_size=None, num_workers=2): ...

Each (DDP rank, DataLoader worker) reads its own part of `contactforge.sampling.slot_indices`,
so every example is seen exactly once per epoch. An item is a dict of tensors (the record's)
plus `index`, the record's position in the `Dataset`.
"""
import numpy as np
import torch
import torch.utils.data

from . import Dataset
from .sampling import slot_indices


def _tensors(example, index):
    # Arrays from the reader are read-only views; torch wants writable memory.
    out = {k: torch.from_numpy(np.array(v)) for k, v in example.items()}
    out["index"] = index
    return out


class ShardDataset(torch.utils.data.Dataset):
    """Map-style: item i is the i-th record (of `kind`); use with any sampler."""

    def __init__(self, source, kind="rigid_example"):
        self.data = Dataset(source, kind=kind)

    def __len__(self):
        return len(self.data)

    def __getitem__(self, i):
        return _tensors(self.data[i], i)


class ShardIterableDataset(torch.utils.data.IterableDataset):
    """Iterable: a deterministic shuffle per (seed, epoch), split over DDP ranks and workers."""

    def __init__(self, source, kind="rigid_example", seed=0, rank=None, world_size=None):
        self.data = Dataset(source, kind=kind)
        self.seed, self.epoch = seed, 0
        dist = torch.distributed
        ready = dist.is_available() and dist.is_initialized()
        self.rank = rank if rank is not None else (dist.get_rank() if ready else 0)
        self.world_size = world_size if world_size is not None else (dist.get_world_size() if ready else 1)

    def set_epoch(self, epoch):
        self.epoch = epoch

    def indices(self):
        info = torch.utils.data.get_worker_info()
        worker, workers = (info.id, info.num_workers) if info else (0, 1)
        return slot_indices(self.data.shard_lengths(), self.seed, self.epoch, self.rank, self.world_size, worker, workers)

    def __iter__(self):
        for i in self.indices():
            yield _tensors(self.data[i], i)
