"""The string -> embedding cache both text encoders share (MiniLM, CLIP's text tower): the same query and label
texts are encoded over and over (every centroid, every evaluation split), so each is embedded once."""

from __future__ import annotations

import threading
from collections.abc import Callable

import numpy as np

from singer_core.errors import SingerError

_EMBED_LOCK = threading.Lock()


def encode_cached(owner: str, texts: list[str], cache: dict[str, np.ndarray], embed: Callable[[str], np.ndarray],
                  dim: int) -> np.ndarray:
    """texts: T strings -> [T, dim] float32 unit rows; `embed(text)` -> a [dim] unit row for a string not in `cache`.

    owner names the encoder in the error for a non-list or non-string input."""
    if isinstance(texts, str):
        raise SingerError(f"{owner}.encode takes a list of strings, got the single string {texts!r}")
    texts = list(texts)
    for t in texts:
        if not isinstance(t, str):
            raise SingerError(f"{owner}.encode: every text must be a str, got {type(t).__name__} {t!r}")
    missing = [t for t in dict.fromkeys(texts) if t not in cache]
    if missing:
        # One torch thread, whatever the calling thread's count: the count changes the float32 embedding in the 7th
        # digit (1 vs 2 threads here), so an embedding, and every stage key downstream of it, would otherwise depend
        # on the machine's cores and on the stage thread's history; and one thread is 3-4x less CPU than two on a
        # loaded 2-core box (16 vs 51-63 ms a string), where dozens of centroid stages encode at once. One lock:
        # every stage thread shares one encoder, and a fast tokenizer is not safe to share.
        from singer_core.threads import torch_threads

        with _EMBED_LOCK, torch_threads(1):
            for t in missing:
                if t not in cache:  # another thread may have embedded it meanwhile
                    cache[t] = embed(t)
    if not texts:
        return np.zeros((0, dim), dtype=np.float32)
    return np.stack([cache[t] for t in texts]).astype(np.float32, copy=False)
