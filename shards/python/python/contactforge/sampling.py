"""Epoch orders for distributed training: every record exactly once per epoch over all
(rank, worker) slots, shard-local (a slot reads few shards), balanced (slot sizes differ by at
most one), different every epoch, and the same on every machine for a (seed, epoch).

The shuffle is our own (splitmix64 + Fisher-Yates), so the order does not change with numpy
or Python versions.
"""

_MASK = (1 << 64) - 1


def _splitmix64(state):
    state = (state + 0x9E3779B97F4A7C15) & _MASK
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _MASK
    return state, z ^ (z >> 31)


def _shuffle(items, seed):
    state = seed & _MASK
    for i in range(len(items) - 1, 0, -1):
        state, r = _splitmix64(state)
        j = r % (i + 1)
        items[i], items[j] = items[j], items[i]
    return items


def epoch_order(shard_lengths, seed, epoch):
    """All record indices (global, shard-major numbering) for one epoch: shards in a shuffled
    order, each shard's records shuffled within it."""
    starts = [0]
    for n in shard_lengths:
        starts.append(starts[-1] + n)
    base = (seed * 1_000_003 + epoch) & _MASK
    order = []
    for s in _shuffle(list(range(len(shard_lengths))), base):
        order.extend(_shuffle(list(range(starts[s], starts[s + 1])), base ^ ((s + 1) * 0x5851F42D4C957F2D)))
    return order


def slot_indices(shard_lengths, seed, epoch, rank=0, world_size=1, worker=0, num_workers=1):
    """The records one DataLoader worker of one rank reads in an epoch: the epoch order cut
    into world_size * num_workers contiguous, nearly equal parts (rank-major)."""
    if not (0 <= rank < world_size and 0 <= worker < num_workers):
        raise ValueError(f"rank {rank}/{world_size}, worker {worker}/{num_workers} out of range")
    order = epoch_order(shard_lengths, seed, epoch)
    slots = world_size * num_workers
    slot = rank * num_workers + worker
    n = len(order)
    lo, hi = slot * n // slots, (slot + 1) * n // slots
    return order[lo:hi]
