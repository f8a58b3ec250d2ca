"""Render stages pin torch's CPU threads (runner.threads_per_worker) and must give the count back: Prefect's
pool thread that ran them runs the next stage too."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import torch

from singer_core.threads import torch_threads


def _stage(n: int | None) -> tuple[int, int]:
    before = torch.get_num_threads()
    with torch_threads(n):
        inside = torch.get_num_threads()
    assert torch.get_num_threads() == before
    return inside, before


def test_a_pinned_stage_restores_the_count_for_the_next_stage_on_its_thread():
    with ThreadPoolExecutor(max_workers=1) as pool:  # one pool thread runs both stages, as Prefect's may
        default = pool.submit(torch.get_num_threads).result()
        target = 1 if default > 1 else 2
        assert pool.submit(_stage, target).result() == (target, default)
        assert pool.submit(torch.get_num_threads).result() == default
        assert pool.submit(_stage, None).result() == (default, default)
