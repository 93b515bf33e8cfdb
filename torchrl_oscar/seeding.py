"""NumPy's global RNG, seeded for a block and put back afterwards (numpy only).

pysindy's bagging and rliable's bootstrap draw from ``np.random``'s global state: seeding it
locally makes their results reproducible without disturbing anyone else's random stream.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

__all__ = ["numpy_global_seed"]


@contextmanager
def numpy_global_seed(seed: int) -> Iterator[None]:
    """Seed ``np.random`` with ``seed`` inside the block; restore its state on exit.

    Examples:
        >>> before = np.random.get_state()[1][:3].tolist()
        >>> with numpy_global_seed(0):
        ...     first = np.random.rand()
        >>> with numpy_global_seed(0):
        ...     first == np.random.rand()
        True
        >>> np.random.get_state()[1][:3].tolist() == before
        True
    """
    state = np.random.get_state()
    np.random.seed(int(seed))
    try:
        yield
    finally:
        np.random.set_state(state)
