"""What a real transition keeps in a replay buffer, and one ``[K, n]`` batch from K buffers."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase

__all__ = ["REAL_KEYS", "batch_per_seed"]

#: what a real transition keeps in the replay buffer (the model entries are derived)
REAL_KEYS = (
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
    ("next", "truncated"),
)


def batch_per_seed(
    buffers: Sequence, ready: Sequence[bool], n: int, keys: Sequence = REAL_KEYS
) -> TensorDictBase:
    """``[K, n]``: a batch from each ready seed's buffer; a seed that sits the update out gets
    a batch borrowed from a ready one (same shapes; its update is masked out)."""
    lender = buffers[list(ready).index(True)]
    return torch.stack(
        [(b if r else lender).sample(n).select(*keys) for b, r in zip(buffers, ready, strict=True)]
    )
