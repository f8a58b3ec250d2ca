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


def test_blocks_in_two_threads_each_keep_their_count_throughout():
    """The count is per thread: a block in another thread starting, setting another count and ending (restoring the
    process default) changes nothing for a block still running, even one on a thread that was fresh when it began."""
    import time

    seen: dict[str, list[int]] = {"a": [], "b": [], "c": []}

    def block(name: str, n: int, start: float, hold: float) -> None:
        time.sleep(start)
        with torch_threads(n):
            end = time.monotonic() + hold
            while time.monotonic() < end:
                x = torch.randn(128, 128)
                (x @ x).sum()  # a parallel region inside the block
                seen[name].append(torch.get_num_threads())
                time.sleep(0.005)

    default = torch.get_num_threads()
    with ThreadPoolExecutor(max_workers=3) as pool:  # fresh pool threads, as Prefect's are at the first stage
        futures = [pool.submit(block, "a", 1, 0.0, 0.5), pool.submit(block, "b", 2, 0.1, 0.2),
                   pool.submit(block, "c", 1, 0.15, 0.5)]  # b ends (restoring) while a and c still run
        for f in futures:
            f.result(timeout=10)
    assert set(seen["a"]) == {1} and set(seen["b"]) == {2} and set(seen["c"]) == {1}
    assert torch.get_num_threads() == default


def test_a_nested_block_sets_its_count_and_gives_the_outer_one_back():
    default = torch.get_num_threads()
    with torch_threads(1):
        with torch_threads(2):
            assert torch.get_num_threads() == 2
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == default
