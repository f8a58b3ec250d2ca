"""CLIP's text tower as the semantic field's text encoder (``semantics.encoder: clip``).

CLIPSeg conditions its decoder on CLIP's projected text embedding of the query. Embedding labels and
queries with that same tower makes the rendered semantic field and the CLIPSeg backend agree on what a
phrase means. The tower is read from the local CLIPSeg checkpoint (by default the folder of
``perception.clipseg.weights``), loaded by the perception package's own loader so a missing or broken
folder fails with the same line as CLIPSeg itself; nothing is downloaded.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from singer_core.errors import ConfigError
from singer_core.semantics.cache import encode_cached

KEY = "semantics.model_dir"


class CLIPTextEncoder:
    """Unit-norm CLIP text embeddings (D = the checkpoint's projection_dim, 512 for rd64-refined).

    weights: the CLIPSeg checkpoint folder (Hugging Face layout); device: torch device string.
    Each string is encoded alone (no padding to a batch's longest member), so an embedding depends on its
    string only; strings longer than the tower's context are truncated to it. Encoded strings are kept
    in a per-instance dict, as `MiniLMEncoder` does.
    """

    name = "clip"

    def __init__(self, weights: str | os.PathLike[str] | None, device: str = "cpu") -> None:
        if weights is None or not str(weights).strip():
            raise ConfigError(f"semantics.encoder=clip needs {KEY}: the CLIPSeg checkpoint folder "
                              "(conf/semantics/clip.yaml sets it to perception.clipseg.weights)")
        from singer_core.perception.clipseg import load_clipseg

        try:
            self._clipseg = load_clipseg(weights, device, dtype="float32")
        except ConfigError as e:
            raise ConfigError(f"text encoder 'clip' ({KEY}={weights}): {e}") from e
        cfg = self._clipseg.model.config
        self.dim = int(cfg.projection_dim)
        self.max_tokens = int(cfg.text_config.max_position_embeddings)
        self.model_dir = str(Path(weights))
        self.device = device
        self._cache: dict[str, np.ndarray] = {}

    def clear_cache(self) -> None:
        """Forget the already-encoded strings (the model stays loaded)."""
        self._cache.clear()

    @torch.inference_mode()
    def _embed(self, text: str) -> np.ndarray:
        cs = self._clipseg
        tok = cs.tokenizer([text], padding=True, truncation=True, max_length=self.max_tokens, return_tensors="pt")
        emb = cs.model.get_conditional_embeddings(batch_size=1, input_ids=tok["input_ids"].to(cs.device),
                                                  attention_mask=tok["attention_mask"].to(cs.device))
        e = emb[0].to(torch.float32).cpu().numpy()
        return (e / np.float32(max(float(np.linalg.norm(e)), 1e-12))).astype(np.float32)

    def encode(self, texts: list[str]) -> np.ndarray:
        """texts: T strings -> [T, D] float32 unit rows; already-seen strings come from the cache."""
        return encode_cached("CLIPTextEncoder", texts, self._cache, self._embed, self.dim)
