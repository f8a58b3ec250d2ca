"""DAgger relabelling in worker processes (runner.relabel_processes): workers end with the process that started them,
SIGKILL included (that they give the stage's labels: tests/flows/test_dagger_round.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time


def test_workers_end_with_the_process_that_started_them(tmp_path):
    script = ("import os, sys, time; sys.path.insert(0, os.getcwd()); from tasks.relabel import relabel_pool; "
              "print(relabel_pool(1).submit(os.getpid).result(), flush=True); time.sleep(60)")
    proc = subprocess.Popen([sys.executable, "-c", script], cwd=os.getcwd(), stdout=subprocess.PIPE, text=True,
                            stderr=subprocess.DEVNULL)  # its resource tracker reports the semaphores it cleans up
    try:
        worker = int(proc.stdout.readline())
        assert worker != proc.pid and os.path.exists(f"/proc/{worker}")
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        deadline = time.time() + 20
        while os.path.exists(f"/proc/{worker}") and time.time() < deadline:
            try:  # a zombie until its new parent reaps it: gone for our purposes once it is no longer running
                if open(f"/proc/{worker}/stat").read().split(")")[-1].split()[0] == "Z":
                    break
            except OSError:
                break
            time.sleep(0.2)
        state = open(f"/proc/{worker}/stat").read().split(")")[-1].split()[0] if os.path.exists(f"/proc/{worker}") else "gone"
        assert state in ("gone", "Z"), f"relabelling worker {worker} outlived its parent (state {state})"
    finally:
        if proc.poll() is None:
            proc.kill()
