"""The MPC worker processes (runner.mpc_processes): workers end with the process that started them,
SIGKILL included (that they give the stage's labels: tests/flows/test_dagger_round.py)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time


def test_workers_end_with_the_process_that_started_them(tmp_path):
    script = ("import os, sys, time; sys.path.insert(0, os.getcwd()); from tasks.mpc_pool import mpc_pool; "
              "print(mpc_pool(1).submit(os.getpid).result(), flush=True); time.sleep(60)")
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


def test_a_worker_process_flies_the_same_rollout_batch_as_the_stage_thread(smoke_pipeline, tmp_path):
    """Generation's rollout batch in a worker (runner.mpc_processes) and in the stage's thread under the CasADi lock:
    the same windows, bit for bit, so the setting never changes a dataset."""
    import shutil

    import numpy as np

    from flows.config import load_config
    from flows.plan import make_plan
    from tasks.mpc_pool import shutdown
    from tasks.rollouts import load_rollouts
    from tasks.stage import StageContext, run_stage

    ref_art, _ = smoke_pipeline
    cfg = load_config(["experiment=smoke", f"paths.artifacts={ref_art}"])
    ro = make_plan(cfg).targets[0].rollouts[0]
    out = {}
    for procs in (0, 1):
        art = tmp_path / f"p{procs}"
        shutil.copytree(ref_art / "cache", art / "cache", ignore=shutil.ignore_patterns("rollouts"))
        try:
            rec = run_stage(ro, StageContext(str(art), threads=1, mpc_processes=procs))
        finally:
            shutdown()
        assert rec["summary"]["kept"] > 0
        out[procs] = load_rollouts(art / "cache" / ro.name / ro.key)
    assert out[0].keys() == out[1].keys()
    for k in out[0]:
        assert np.array_equal(out[0][k], out[1][k]), k


def test_workers_outlive_the_thread_that_started_them_and_a_dead_one_is_replaced():
    """A stage's thread submits first and may end long before the process (a flow's thread pool ends with the flow,
    and one process may run several flows): the workers it spawned stay (the kernel's parent-death signal would fire
    at that thread's end). A worker that dies breaks the pool; the next job gets a new one."""
    import threading

    from tasks.mpc_pool import mpc_pool, run_job, shutdown

    try:
        first: list[int] = []
        t = threading.Thread(target=lambda: first.append(mpc_pool(1).submit(os.getpid).result()))
        t.start()
        t.join()
        time.sleep(1.5)
        assert run_job(1, os.getpid) == first[0], "the worker died with the thread that started it"
        os.kill(first[0], signal.SIGKILL)
        time.sleep(1.0)
        replacement = run_job(1, os.getpid)
        assert replacement != first[0] and os.path.exists(f"/proc/{replacement}")
    finally:
        shutdown()
