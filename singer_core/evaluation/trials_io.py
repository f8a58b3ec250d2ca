"""Flown trials on disk: trials.json (every scalar field) and trials.npz (the arrays), no pickles.

The evaluation fans out one stage per split; the report stage reads every split's trials back from here.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from singer_core.evaluation.closed_loop import TrialResult

_ARRAYS = ("target", "positions", "distance", "video_rgb", "video_heatmap", "states")


def save_trials(trials: Sequence[TrialResult], folder: str | Path) -> list[Path]:
    """Write trials.json and trials.npz under folder; returns both paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rows, arrays = [], {}
    for i, t in enumerate(trials):
        d = {f.name: getattr(t, f.name) for f in dataclasses.fields(t)}  # asdict would deep-copy the frames
        rows.append({k: v for k, v in d.items() if k not in _ARRAYS})
        for k in _ARRAYS:
            if d[k] is not None:
                arrays[f"{i}/{k}"] = np.asarray(d[k])
    (folder / "trials.json").write_text(json.dumps(rows, indent=1))
    np.savez_compressed(folder / "trials.npz", **arrays)
    return [folder / "trials.json", folder / "trials.npz"]


def load_trials(folder: str | Path) -> list[TrialResult]:
    """The trials `save_trials` wrote, in order."""
    folder = Path(folder)
    rows = json.loads((folder / "trials.json").read_text())
    with np.load(folder / "trials.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    return [TrialResult(**row, **{k: arrays.get(f"{i}/{k}") for k in _ARRAYS}) for i, row in enumerate(rows)]
