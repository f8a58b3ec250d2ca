"""Shared fixtures: one Prefect server per test session (a temporary server costs 5-13 s per
process), offline model hub, and the project root."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest
import torch

from flows.env import refresh_prefect_settings

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")
os.environ.setdefault("TRANSFORMERS_VERBOSITY", "error")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
# One torch thread: with a Prefect server and subprocesses beside the tests on 2 cores, more threads than free
# cores make CPU splatting 10-50x slower (thread thrash), and results do not depend on it.
torch.set_num_threads(1)


@pytest.fixture
def one_thread():
    """One torch thread for the test, restored after it (a test that sets its own count cannot leak it)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_http(url: str, timeout: float) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.5)
    raise RuntimeError(f"{url} did not answer within {timeout} s")


@pytest.fixture(scope="session")
def prefect_server():
    """A Prefect API server on a free loopback port that dies with the test session; every flow in it uses it."""
    home = Path(tempfile.mkdtemp(prefix="singer-prefect-"))
    port = free_port()
    env = {**os.environ, "PREFECT_HOME": str(home), "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
           "PREFECT_UI_ENABLED": "false", "PREFECT_LOGGING_LEVEL": "WARNING"}
    env.pop("PREFECT_API_URL", None)
    log = open(home / "server.log", "w")
    # the body `singer` runs for its temporary server: it ends with this pytest process, even one killed with -9
    proc = subprocess.Popen([sys.executable, "-m", "flows.servers", str(os.getpid()), str(port)], env=env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}/api"
    try:
        wait_http(url + "/health", 120)
    except RuntimeError:
        proc.kill()
        raise
    saved = {k: os.environ.get(k) for k in ("PREFECT_API_URL", "PREFECT_HOME")}
    os.environ["PREFECT_API_URL"] = url
    os.environ["PREFECT_HOME"] = str(home)
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
    os.environ.setdefault("PREFECT_RESULTS_PERSIST_BY_DEFAULT", "true")
    os.environ.setdefault("PREFECT_LOCAL_STORAGE_PATH", str(home / "results"))
    refresh_prefect_settings()  # test modules imported prefect at collection, before this server existed
    yield url
    proc.terminate()
    try:
        proc.wait(20)
    except subprocess.TimeoutExpired:
        proc.kill()
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    refresh_prefect_settings()


@pytest.fixture(scope="session")
def smoke_pipeline(prefect_server, tmp_path_factory):
    """One uninterrupted smoke-preset pipeline from an empty artifacts root, run once per session in this
    process: (artifacts root, summary). The pipeline test checks it and reruns on top of it; the fault
    tests compare their interrupted runs with it (its MLflow store is the process's default afterwards)."""
    from flows.env import configure

    art = tmp_path_factory.mktemp("pipeline")
    os.environ.pop("MLFLOW_TRACKING_URI", None)
    configure(art)  # the MLflow sqlite store of this artifacts root
    from flows.pipeline import pipeline_flow

    return art, pipeline_flow(["experiment=smoke", f"paths.artifacts={art}"])
