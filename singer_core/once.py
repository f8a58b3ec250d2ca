"""A per-process memo whose value is computed once per key even when many threads ask for it at the same moment.

`functools.lru_cache` lets every thread that misses compute the value itself. The factory's stages start together in
a pool of threads (the standard preset with 24 training targets runs 36 centroid stages at once), so each of them
loaded its own MiniLM: 36 threads asking at once cost 13.0 s of CPU and 993 MiB peak RSS with `lru_cache`, against
7.1 s and 518 MiB with one load (2-core box, 2026-12-18; most of the first load is importing transformers). Here the
first caller of a key computes it while later callers of that key wait for its result; other keys are not blocked.
"""

from __future__ import annotations

import functools
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import TypeVar

T = TypeVar("T")


def once_per_key(maxsize: int) -> Callable[[Callable[..., T]], Callable[..., T]]:
    """Decorator: memoise fn on its positional arguments (hashable), keeping the `maxsize` most recently used values.
    A call that raises caches nothing; the next caller of that key tries again."""
    if maxsize < 1:
        raise ValueError(f"once_per_key: maxsize must be >= 1, got {maxsize}")

    def decorate(fn: Callable[..., T]) -> Callable[..., T]:
        guard = threading.Lock()
        values: OrderedDict[Hashable, T] = OrderedDict()
        building: dict[Hashable, threading.Lock] = {}

        def lookup(key: Hashable) -> tuple[bool, T | None]:
            with guard:
                if key in values:
                    values.move_to_end(key)
                    return True, values[key]
            return False, None

        @functools.wraps(fn)
        def wrapper(*args: Hashable) -> T:
            hit, value = lookup(args)
            if hit:
                return value  # type: ignore[return-value]
            with guard:
                lock = building.setdefault(args, threading.Lock())
            with lock:
                hit, value = lookup(args)  # computed by the caller this one waited for
                if hit:
                    return value  # type: ignore[return-value]
                value = fn(*args)  # if it raises, the key's lock stays: later callers queue on it and retry one by one
                with guard:
                    values[args] = value
                    while len(values) > maxsize:
                        values.popitem(last=False)
                    if building.get(args) is lock:
                        del building[args]
            return value

        def cache_clear() -> None:
            with guard:
                values.clear()

        wrapper.cache_clear = cache_clear  # type: ignore[attr-defined]
        return wrapper

    return decorate
