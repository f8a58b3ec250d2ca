"""A Dask worker plugin for the runner tests (loaded as a worker preload or registered by a client).

It appends one JSON line per task execution (worker pid, task key, time) to `SINGER_TEST_DASK_LOG`, and, when
`SINGER_TEST_DASK_KILL` names part of a task key, makes the worker that starts the `SINGER_TEST_DASK_KILL_NTH`-th
such task (counted over all workers, from the log) exit `SINGER_TEST_DASK_KILL_AFTER_S` seconds into it — the marker
file `SINGER_TEST_DASK_KILL_MARKER` records the key and the task's state at that moment (it must still be
executing), so it happens once per test.
"""

from __future__ import annotations

import json
import os
import threading
import time

from distributed.diagnostics.plugin import WorkerPlugin


class Probe(WorkerPlugin):
    """Records task executions; kills its worker in the middle of the first matching task."""

    name = "singer-test-probe"

    def __init__(self, log: str, kill: str = "", marker: str = "", after_s: float = 0.5, nth: int = 1) -> None:
        self.log, self.kill, self.marker, self.after_s, self.nth = log, kill, marker, after_s, nth

    def setup(self, worker) -> None:
        self.worker = worker

    def transition(self, key, start: str, finish: str, **kwargs) -> None:
        if finish != "executing":
            return
        with open(self.log, "a") as f:
            f.write(json.dumps({"pid": os.getpid(), "key": str(key), "t": time.time()}) + "\n")
        if not self.kill or self.kill not in str(key):
            return
        if sum(self.kill in e["key"] for e in executions(self.log)) < self.nth:
            return
        try:
            fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return

        def die() -> None:
            ts = self.worker.state.tasks.get(key)
            os.write(fd, json.dumps({"key": str(key), "state": ts.state if ts else "gone", "pid": os.getpid()}).encode())
            os.close(fd)
            os._exit(1)  # the worker process dies mid-task; its nanny starts a new one

        threading.Timer(self.after_s, die).start()


def from_env() -> Probe:
    return Probe(os.environ["SINGER_TEST_DASK_LOG"], os.environ.get("SINGER_TEST_DASK_KILL", ""),
                 os.environ.get("SINGER_TEST_DASK_KILL_MARKER", ""),
                 float(os.environ.get("SINGER_TEST_DASK_KILL_AFTER_S", "0.5")),
                 int(os.environ.get("SINGER_TEST_DASK_KILL_NTH", "1")))


async def dask_setup(worker) -> None:
    """Worker preload entry point (`distributed.worker.preload`)."""
    await worker.plugin_add(from_env())


def executions(log) -> list[dict]:
    """The recorded executions, in order."""
    with open(log) as f:
        return [json.loads(line) for line in f if line.strip()]
