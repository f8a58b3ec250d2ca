"""torch's CPU thread count, set for one block of work and given back afterwards.

torch's CPU wheels parallelise with OpenMP, whose thread count belongs to the calling thread: a stage run in
one of Prefect's pool threads must restore it, or the next stage that thread runs (evaluation, say) keeps it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with n torch CPU threads in this thread (None: leave the count alone), then restore it."""
    if not n:
        yield
        return
    saved = torch.get_num_threads()  # first: it also initialises this thread's count (a thread that only called
    torch.set_num_threads(n)         # set_num_threads takes the process-wide value at its first parallel region)
    try:
        yield
    finally:
        torch.set_num_threads(saved)
