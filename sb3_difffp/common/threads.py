"""torch's CPU threads pinned for a block of work, and given back after it."""

import contextlib
from collections.abc import Iterator

import torch as th


@contextlib.contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """
    Run the block with ``n`` torch CPU threads, then restore the number there was; ``None`` leaves it alone.

    Pinned because a reduction split over another number of threads rounds differently: a seed gives the same run on
    any machine only with the same count. And on a machine shared with other jobs, torch's default of one thread per
    core makes these small networks several times slower.
    """
    before = th.get_num_threads()
    if n is not None:
        th.set_num_threads(n)
    try:
        yield
    finally:
        th.set_num_threads(before)
