"""torch's CPU thread count, set for one block of work and given back afterwards, consistently across threads.

torch's CPU thread count is process-wide (`torch.get_num_threads()` in one Python thread reports what another
set, and MKL's count is global), yet the factory runs stages side by side in threads (Prefect's task pool, a Dask
worker's threads). A block that set its count and restored the previous one on exit would change the count under
a block still running in another thread: a training stage then switched from 1 thread to 2 mid-run, and its
losses changed in the 5th digit with the load (tests/flows/test_faults.py saw it). So blocks coordinate:

- blocks asking for the same count run side by side; the count is set when the first starts and the previous
  one restored when the last ends;
- a block asking for another count waits until the running ones have ended, so every block runs all of its
  work with the count it asked for (its results do not depend on what else runs);
- inside a block, a nested block in the same thread keeps the outer count (it cannot wait for itself).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import torch

_COND = threading.Condition()
_state = {"count": None, "holders": 0, "saved": None}  # the count the running blocks share, how many, the one before
_local = threading.local()


@contextmanager
def torch_threads(n: int | None) -> Iterator[None]:
    """Run the block with n torch CPU threads (None or 0: leave the count alone), then restore it; see the module
    docstring for blocks in several threads at once."""
    if not n:
        yield
        return
    if getattr(_local, "depth", 0):  # nested in this thread's block: the outer count stands
        _local.depth += 1
        try:
            yield
        finally:
            _local.depth -= 1
        return
    with _COND:
        _COND.wait_for(lambda: _state["holders"] == 0 or _state["count"] == n)
        if _state["holders"] == 0:
            _state["saved"], _state["count"] = torch.get_num_threads(), n
            torch.set_num_threads(n)
        _state["holders"] += 1
    _local.depth = 1
    try:
        yield
    finally:
        _local.depth = 0
        with _COND:
            _state["holders"] -= 1
            if _state["holders"] == 0:
                torch.set_num_threads(_state["saved"])
                _state["count"] = None
                _COND.notify_all()
