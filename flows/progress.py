"""Progress of a run: a bar per stage on a terminal, or one line per finished stage instance in a log.

Under nohup, CI or a scheduler there is no terminal; a bar would print nothing until the end, so each stage
instance prints one line as it finishes instead: elapsed time of the run, the stage and its label, whether it
was computed (and in how long, with its throughput) or cached.
"""

from __future__ import annotations

import resource
import sys
import time
from collections import defaultdict
from collections.abc import Callable

# What each stage's summary counts, for a throughput figure in the log lines.
_COUNTS = {"rollouts": "kept", "shard": "samples", "dataset": "samples",
           "evaluate_split": "trials", "dagger_fly": "labels"}
_UNITS = {"rollouts": "rollouts", "evaluate_split": "trials", "dagger_fly": "labels"}


class StageProgress:
    """bars: rich progress bars (a terminal); lines: one line per finished stage instance on stdout (a log; stderr keeps
    only errors, one line each)."""

    def __init__(self, enabled: bool, lines: bool = False) -> None:
        self.enabled = enabled
        self.lines = lines and not enabled
        self.futures: dict[str, list] = defaultdict(list)
        self.order: list = []
        self.labels: dict[int, str] = {}
        self._progress = None
        self._bars: dict[str, int] = {}
        self._t0 = time.perf_counter()

    def track(self, future, stage: str, label: str = "") -> None:
        self.futures[stage].append(future)
        self.order.append(future)
        self.labels[id(future)] = label

    def __enter__(self) -> StageProgress:
        self._t0 = time.perf_counter()
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._progress = Progress(TextColumn("{task.description:<14}"), BarColumn(), MofNCompleteColumn(),
                                      TimeElapsedColumn(), transient=False)
            self._progress.__enter__()
        return self

    def line(self, stage: str, label: str, record: dict | None, cached: bool) -> None:
        """One log line for a finished stage instance (lines mode only)."""
        if not self.lines:
            return
        t = time.perf_counter() - self._t0
        what = "cached"
        if not cached and record is not None:
            dt = float(record.get("elapsed_s") or 0.0)
            what = f"computed in {dt:.1f} s"
            summary = record.get("summary") or {}
            n = summary.get(_COUNTS.get(stage, ""), 0)
            trained = summary.get("samples_per_s")  # training measures its own: {stage: samples/s of optimiser steps}
            rate = sum(trained.values()) if isinstance(trained, dict) else (n / dt if n and dt > 0 else 0.0)
            if rate:
                what += f", {rate:,.0f}" if rate >= 100 else f", {rate:.2g}"
                what += f" {_UNITS.get(stage, 'samples')}/s"
        # Not print(): the flows' log_prints would route it to Prefect's logger, which the terminal filters to warnings.
        sys.stdout.write(f"[{t:7.1f} s] {stage:<19} {label:<40} {what}\n")
        sys.stdout.flush()

    def run_inline(self, stage: str, label: str, cached: bool, fn: Callable[[], dict]) -> dict:
        """Run one stage instance in this process, advancing its bar or printing its line."""
        if self.enabled and stage not in self._bars:
            self._bars[stage] = self._progress.add_task(stage, total=None)
        record = fn()
        if self.enabled:
            self._progress.advance(self._bars[stage])
        self.line(stage, label, record, cached)
        return record

    def drain(self, cached: set[int] | None = None) -> None:
        """Block until every tracked future is done, advancing the bars (or printing lines); raises the first failure.
        cached: ids of the futures whose stage was in the store before the run."""
        if self.enabled or self.lines:
            from prefect.futures import as_completed

            bars = {st: self._progress.add_task(st, total=len(fs)) for st, fs in self.futures.items()} if self.enabled else {}
            owner = {id(f): st for st, fs in self.futures.items() for f in fs}
            for f in as_completed(list(self.order)):
                st = owner[id(f)]
                if self.enabled:
                    self._progress.advance(bars[st])
                elif f.state.is_completed():
                    self.line(st, self.labels[id(f)], _record(f), id(f) in (cached or set()))
        for f in self.order:
            f.wait()
        # Upstream tasks were submitted first: the first failure in submission order is the cause.
        for f in self.order:
            if f.state.is_failed() or f.state.is_crashed():
                f.result()

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.__exit__(*exc)


def _record(future) -> dict | None:
    try:
        return future.result()
    except Exception:  # noqa: BLE001 - a failed stage is reported by drain() after the loop
        return None


def peak_rss_line() -> str:
    """The run's peak resident memory: this process, and the largest of its finished child processes (Dask workers,
    compilers), from getrusage. A figure to watch as the data grows: generation streams rollout batches into shards,
    so it should not grow with the number of branches. (A child forked from this process counts the pages it
    shared with it until it exec'd, so the child figure can echo this process's size.)"""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return f"peak RSS: {own:,.0f} MiB this process, {kids:,.0f} MiB largest finished child process"
