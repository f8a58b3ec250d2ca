"""`singer ui`: the Prefect server and the MLflow UI on loopback, for this artifacts root; and the body of the
temporary Prefect server a `singer` command starts for itself (`python -m flows.servers PARENT_PID PORT`).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from flows.env import SERVER_FILE
from singer_core.errors import SingerError
from tasks.lifetime import die_with


def _wait(url: str, timeout: float, proc: subprocess.Popen, what: str, log: Path) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        if proc.poll() is not None:
            raise SingerError(f"{what} exited with status {proc.returncode}; see {log}")
        try:
            with urllib.request.urlopen(url, timeout=2) as r:  # noqa: S310 - loopback URL we built
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.5)
    raise SingerError(f"{what} did not answer at {url} within {timeout:.0f} s; see {log}")


def start_servers(artifacts: str | os.PathLike, host: str, prefect_port: int, mlflow_port: int) -> dict:
    """Start both servers as child processes; returns their URLs and process ids (also in servers.json)."""
    root = Path(artifacts).resolve()
    logs = root / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ}
    env.pop("PREFECT_API_URL", None)
    # The UI is a single-page app that calls the API at PREFECT_UI_API_URL, which defaults to port 4200
    # whatever --port says: point it at this server.
    p_env = {**env, "PREFECT_UI_ENABLED": "true", "PREFECT_UI_API_URL": f"http://{host}:{prefect_port}/api",
             "PREFECT_SERVER_API_HOST": host, "PREFECT_SERVER_API_PORT": str(prefect_port)}
    # MLflow 3 starts a pool of GenAI job runners (LLM judges) beside the UI; nothing here uses them.
    m_env = {"MLFLOW_SERVER_ENABLE_JOB_EXECUTION": "false", **env}
    p_log, m_log = logs / "prefect-server.log", logs / "mlflow-ui.log"
    prefect = subprocess.Popen(
        [sys.executable, "-m", "prefect", "server", "start", "--host", host, "--port", str(prefect_port)],
        env=p_env, stdout=open(p_log, "w"), stderr=subprocess.STDOUT, start_new_session=True)
    (root / "mlruns").mkdir(exist_ok=True)
    mlflow = subprocess.Popen(
        [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", os.environ["MLFLOW_TRACKING_URI"],
         "--default-artifact-root", str(root / "mlruns"), "--host", host, "--port", str(mlflow_port), "--workers", "1"],
        env=m_env, stdout=open(m_log, "w"), stderr=subprocess.STDOUT, start_new_session=True)
    info = {"prefect_api": f"http://{host}:{prefect_port}/api", "prefect_ui": f"http://{host}:{prefect_port}",
            "mlflow_ui": f"http://{host}:{mlflow_port}", "pids": {"prefect": prefect.pid, "mlflow": mlflow.pid}}
    try:
        _wait(info["prefect_api"] + "/health", 120, prefect, "the Prefect server", p_log)
        _wait(info["mlflow_ui"] + "/health", 120, mlflow, "the MLflow UI", m_log)
    except SingerError:
        stop(info)
        raise
    (root / SERVER_FILE).write_text(json.dumps(info, indent=1))
    return info


def _group_alive(pgid: int) -> bool:
    """Whether any process of group `pgid` is still there; the leader, our child, is reaped when it has ended."""
    try:
        os.waitpid(pgid, os.WNOHANG)
    except ChildProcessError:
        pass  # not our child (another process started it) or already reaped
    try:
        os.killpg(pgid, 0)
    except (ProcessLookupError, PermissionError):
        return False
    return True


def stop(info: dict, grace_s: float = 20.0) -> None:
    """End both servers' process groups (each server has helper processes): SIGTERM, then SIGKILL whatever is still
    there `grace_s` later. A graceful shutdown can hang (uvicorn waits for open connections, Prefect for its
    services), and a server left behind keeps its port and the database open."""
    pgids = list(info["pids"].values())
    for pgid in pgids:
        try:
            os.killpg(pgid, signal.SIGTERM)
        except (ProcessLookupError, PermissionError):
            pass
    _wait_gone(pgids, grace_s)
    for pgid in pgids:
        if _group_alive(pgid):
            try:
                os.killpg(pgid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
    _wait_gone(pgids, 5.0)  # SIGKILL is not instant: reap the leaders once they are gone


def _wait_gone(pgids: list[int], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and any(_group_alive(g) for g in pgids):
        time.sleep(0.1)


def serve_forever(artifacts: str | os.PathLike, info: dict) -> None:
    """Block until Ctrl-C or SIGTERM, then stop both servers and forget them."""

    def _terminate(_sig: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _terminate)
    try:
        while True:
            time.sleep(1)
    except KeyboardInterrupt:
        pass
    finally:
        stop(info)
        (Path(artifacts).resolve() / SERVER_FILE).unlink(missing_ok=True)


# --- the temporary server's process ------------------------------------------------------------------
def _temporary_prefect_server(parent: int, port: int) -> None:
    """The Prefect API (no UI, ephemeral services: what Prefect's own temporary server runs) on loopback:port,
    for as long as `parent` lives."""
    die_with(parent)
    import uvicorn

    os.environ.update({"PREFECT_UI_ENABLED": "false", "PREFECT__SERVER_EPHEMERAL": "1", "PREFECT__SERVER_FINAL": "1"})
    uvicorn.run("prefect.server.api.server:create_app", factory=True, host="127.0.0.1", port=port, log_level="error",
                lifespan="on", timeout_graceful_shutdown=5)


if __name__ == "__main__":
    _temporary_prefect_server(int(sys.argv[1]), int(sys.argv[2]))
