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
    """torch's count is process-wide: a block must not see it changed by another thread's block starting or ending.
    Two blocks of 1 thread overlap (the first ends while the second runs); a block of 2 threads waits for them."""
    import threading
    import time

    default = torch.get_num_threads()
    seen: dict[str, list[int]] = {"a": [], "b": [], "c": []}
    order: list[str] = []
    b_started, a_done = threading.Event(), threading.Event()

    def block(name: str, n: int, hold: float, started: threading.Event | None = None) -> None:
        with torch_threads(n):
            order.append(f"{name} in")
            if started:
                started.set()
            end = time.monotonic() + hold
            while time.monotonic() < end:
                seen[name].append(torch.get_num_threads())
                time.sleep(0.01)
            order.append(f"{name} out")

    def a() -> None:
        block("a", 1, 0.3)
        a_done.set()

    with ThreadPoolExecutor(max_workers=3) as pool:
        fa = pool.submit(a)
        time.sleep(0.05)
        fb = pool.submit(block, "b", 1, 0.6, b_started)  # overlaps a, outlives it
        b_started.wait(5)
        fc = pool.submit(block, "c", 2, 0.1)  # another count: waits for both
        for f in (fa, fb, fc):
            f.result(timeout=10)
    assert a_done.is_set()
    assert set(seen["a"]) == {1} and set(seen["b"]) == {1} and set(seen["c"]) == {2}  # b kept 1 after a ended
    assert order.index("c in") > order.index("b out") > order.index("a out")
    assert torch.get_num_threads() == default


def test_a_nested_block_keeps_the_outer_count():
    default = torch.get_num_threads()
    with torch_threads(1):
        with torch_threads(2):  # same thread: waiting for itself would deadlock
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == default
