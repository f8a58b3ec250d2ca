"""`once_per_key`: the process-wide model caches (text encoder, CLIPSeg, WordNet) load once however many stage threads
ask at the same moment."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from singer_core.once import once_per_key


def test_threads_asking_together_compute_the_value_once_and_share_it():
    calls = []
    release = threading.Event()

    @once_per_key(maxsize=2)
    def load(name: str) -> object:
        calls.append(name)
        release.wait(5)  # every other thread arrives while this one is still loading
        return object()

    with ThreadPoolExecutor(16) as pool:
        futures = [pool.submit(load, "minilm") for _ in range(16)]
        release.set()
        values = [f.result(10) for f in futures]
    assert calls == ["minilm"]
    assert all(v is values[0] for v in values)


def test_a_slow_key_does_not_block_another_key():
    release = threading.Event()

    @once_per_key(maxsize=4)
    def load(name: str) -> str:
        if name == "slow":
            assert release.wait(10), "the fast key never finished while the slow one was loading"
        return name.upper()

    with ThreadPoolExecutor(2) as pool:
        slow = pool.submit(load, "slow")
        assert pool.submit(load, "fast").result(5) == "FAST"
        release.set()
        assert slow.result(5) == "SLOW"


def test_a_failed_call_caches_nothing_and_the_oldest_value_is_evicted():
    attempts = []

    @once_per_key(maxsize=1)
    def load(name: str) -> str:
        attempts.append(name)
        if len(attempts) == 1:
            raise OSError("weights not readable yet")
        return name

    with pytest.raises(OSError):
        load("a")
    assert load("a") == "a" and load("a") == "a"
    assert attempts == ["a", "a"]
    load("b")  # maxsize 1: "a" goes
    load("a")
    assert attempts == ["a", "a", "b", "a"]
    with pytest.raises(ValueError, match="maxsize"):
        once_per_key(0)


def test_after_a_failure_the_waiting_callers_retry_one_at_a_time():
    """A load that raises while others wait: they retry in turn under the key's lock, never two at once."""
    running, overlaps, calls = [0], [], []
    first_started, release = threading.Event(), threading.Event()
    guard = threading.Lock()

    @once_per_key(maxsize=2)
    def load(name: str) -> str:
        with guard:
            running[0] += 1
            overlaps.append(running[0])
            calls.append(name)
        try:
            if len(calls) == 1:
                first_started.set()
                release.wait(5)
                raise OSError("first load fails")
            return name
        finally:
            with guard:
                running[0] -= 1

    with ThreadPoolExecutor(6) as pool:
        first = pool.submit(load, "k")
        assert first_started.wait(5)
        others = [pool.submit(load, "k") for _ in range(5)]
        release.set()
        with pytest.raises(OSError):
            first.result(5)
        assert [f.result(5) for f in others] == ["k"] * 5
    assert max(overlaps) == 1 and len(calls) == 2  # one failed load, then one that every waiter shares
