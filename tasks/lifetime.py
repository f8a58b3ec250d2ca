"""Child processes that end with the process that started them (the temporary Prefect server, the relabelling
workers): a `singer` killed with SIGKILL leaves nothing running."""

from __future__ import annotations

import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with(parent: int, grace_s: float = 10.0, kernel_signal: bool = True) -> None:
    """Make this process end when `parent` does, however it ends (kill -9 included).

    On Linux (`kernel_signal`) the kernel sends SIGTERM the moment the parent dies (prctl PR_SET_PDEATHSIG); everywhere
    a daemon thread also watches for the re-parenting (the parent's pid is no longer ours, checked every 0.5 s) and
    sends the same SIGTERM. Either way, whatever still runs `grace_s` later (a graceful shutdown that hangs) is ended
    with os._exit. The kernel's signal fires when the *thread* that started this process ends, not the process:
    children started from short-lived threads (a process pool's workers, spawned by whichever thread submits first)
    pass kernel_signal=False and rely on the watcher.
    """
    if kernel_signal and sys.platform == "linux":
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) != 0:
            raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")

    def watch() -> None:
        while os.getppid() == parent:  # checked after prctl: a parent that died before it is seen here
            time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(grace_s)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()
