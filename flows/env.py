"""Embedded defaults: a project-local Prefect home and MLflow store under the artifacts root, and the temporary
Prefect server of a `singer` command when no `singer ui` server runs.

`configure` must run before `prefect` or `mlflow` is imported (their settings are read at import time).
"""

from __future__ import annotations

import atexit
import json
import logging
import os
import socket
import subprocess
import sys
import time
import urllib.request
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

SERVER_FILE = "servers.json"  # written by `singer ui` so `singer run` can reuse its Prefect server
SWEEP_ENV = "SINGER_SWEEP"  # set by `singer run -m` / `singer train -m` for its members (`sweep`)


def configure(artifacts: str | os.PathLike) -> dict:
    """Set Prefect/MLflow defaults (the user's own environment variables win). Returns the URLs used."""
    root = Path(artifacts).resolve()
    prefect_home = root / "prefect"
    prefect_home.mkdir(parents=True, exist_ok=True)  # sqlite cannot create its file in a missing folder
    os.environ.setdefault("PREFECT_HOME", str(prefect_home))
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("PREFECT_LOCAL_STORAGE_PATH", str(prefect_home / "results"))
    os.environ.setdefault("PREFECT_RESULTS_PERSIST_BY_DEFAULT", "true")
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
    os.environ.setdefault("PREFECT_SERVER_API_HOST", "127.0.0.1")  # the temporary server: loopback only
    # No "Join the Prefect Community" sign-up dialog over a fresh home in `singer ui` (nor upgrade banners).
    os.environ.setdefault("PREFECT_SERVER_UI_SHOW_PROMOTIONAL_CONTENT", "false")
    os.environ.setdefault("PREFECT_RUNNER_SERVER_HOST", "127.0.0.1")  # `singer serve`'s runner, should its webserver be on
    # The temporary server needs more than the default 20 s to come up on a busy 2-core machine.
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    os.environ.setdefault("MLFLOW_TRACKING_URI", f"sqlite:///{root / 'mlflow.db'}")
    os.environ.setdefault("MLFLOW_LOGGING_LEVEL", "WARNING")  # not "Creating initial MLflow database tables..." per store
    logging.getLogger("mlflow").setLevel(os.environ["MLFLOW_LOGGING_LEVEL"])  # if mlflow was imported already
    os.environ.setdefault("SINGER_MLFLOW_ARTIFACTS", str(root / "mlruns"))
    if "PREFECT_API_URL" not in os.environ:
        url = running_prefect_server(root)
        if url:
            os.environ["PREFECT_API_URL"] = url
    quiet_prefect_console()
    return {"prefect": os.environ.get("PREFECT_API_URL", "ephemeral"), "mlflow": os.environ["MLFLOW_TRACKING_URI"]}


def ensure_writable(artifacts: str | os.PathLike) -> Path:
    """Fail before any work if the artifacts root cannot be written; then remove what writers that died
    (kill -9, OOM, power loss) left in temporary folders, so crashed runs do not pile up on disk."""
    from singer_core.errors import StorageError
    from tasks.store import StageStore

    root = Path(artifacts)
    try:
        if root.exists() and not root.is_dir():
            raise NotADirectoryError(20, "Not a directory (it is a file)")
        root.mkdir(parents=True, exist_ok=True)
        probe = root / f".write-probe-{os.getpid()}"
        probe.write_text("ok")
        probe.unlink()
    except OSError as e:
        raise StorageError(
            f"artifacts folder {root.resolve()} is not writable ({e.strerror}); set paths.artifacts=/a/writable/folder"
        ) from e
    StageStore(root).sweep()
    return root


def running_prefect_server(root: Path) -> str | None:
    """The API URL of a Prefect server `singer ui` started for this artifacts root, if it answers."""
    f = root / SERVER_FILE
    if not f.is_file():
        return None
    try:
        url = json.loads(f.read_text())["prefect_api"]
        with urllib.request.urlopen(url.rstrip("/") + "/health", timeout=2) as r:  # noqa: S310 - loopback URL we wrote
            return url if r.status == 200 else None
    except (OSError, ValueError, KeyError):
        return None


@contextmanager
def sweep(overrides: list[str] | None, on: bool = True) -> Iterator[None]:
    """While the block runs, the flows this process runs are members of one `-m` sweep (`on`), so that MLflow groups
    their parent runs under one sweep run (flows.pipeline reads SWEEP_ENV: an id and the sweep's overrides)."""
    if not on:
        yield
        return
    saved = os.environ.get(SWEEP_ENV)
    os.environ[SWEEP_ENV] = json.dumps({"id": uuid.uuid4().hex, "overrides": list(overrides or [])})
    try:
        yield
    finally:
        if saved is None:
            os.environ.pop(SWEEP_ENV, None)
        else:
            os.environ[SWEEP_ENV] = saved


def temporary_prefect_server(artifacts: str | os.PathLike) -> str | None:
    """Start a Prefect server that lives exactly as long as this process, and point this process at it.

    Without a server (neither `singer ui`'s nor PREFECT_API_URL), Prefect would start its own temporary one: a
    child that an atexit hook stops, so a `singer` killed with SIGKILL (the OOM killer, a scheduler) left it running
    with parent pid 1. This one is `flows.servers` run as a child that ends with its parent however the parent ends
    (`tasks.lifetime.die_with`). Call it from the main thread, just before a flow needs the API: the kernel's
    parent-death signal follows the thread that started the child. Returns the API URL, or None when a server was
    configured already. The server's output goes to `<artifacts>/logs/prefect-temporary.log`.
    """
    from singer_core.errors import SingerError

    if "PREFECT_API_URL" in os.environ:
        return None
    root = Path(artifacts).resolve()
    (root / "logs").mkdir(parents=True, exist_ok=True)
    log_path = root / "logs" / "prefect-temporary.log"
    timeout = float(os.environ.get("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180"))
    for _attempt in range(3):  # a free port can be taken between probing it and the server binding it
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        url = f"http://127.0.0.1:{port}/api"
        with open(log_path, "a") as log:
            proc = subprocess.Popen([sys.executable, "-m", "flows.servers", str(os.getpid()), str(port)],
                                    stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        atexit.register(_stop, proc)
        if _healthy(url, proc, timeout):
            os.environ["PREFECT_API_URL"] = url
            refresh_prefect_settings()
            return url
        _stop(proc)
    raise SingerError(f"the temporary Prefect server did not come up within {timeout:.0f} s; see {log_path} (or start "
                      "`singer ui` with the same paths.artifacts and rerun)")


def _healthy(url: str, proc: subprocess.Popen, timeout: float) -> bool:
    """Whether the server at `url` answers before `timeout` s pass or `proc` exits (a port taken: try another)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            with urllib.request.urlopen(url + "/health", timeout=2) as r:  # noqa: S310 - loopback URL we built
                if r.status == 200:
                    return True
        except OSError:
            time.sleep(0.2)
    return False


def _stop(proc: subprocess.Popen) -> None:
    """SIGTERM, then SIGKILL after 10 s (at exit, or after a failed start)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def refresh_prefect_settings() -> None:
    """Prefect reads its settings into a global context when imported: make it see PREFECT_* variables set since
    (the API URL of a server started after the import). Nothing to do before Prefect is imported."""
    if "prefect" not in sys.modules:
        return
    import prefect.context

    refresh = getattr(prefect.context, "refresh_global_settings_context", None)
    if refresh is not None:
        refresh()


class _RunErrorsOffConsole(logging.Filter):
    """Keeps flow/task-run ERROR records (tracebacks of a failed stage) off the terminal: the CLI reports
    the failure itself, as one line for a SingerError. They still reach the Prefect API (the UI's logs);
    `singer --debug` (SINGER_DEBUG=1) shows them on the terminal too."""

    def filter(self, record: logging.LogRecord) -> bool:
        if os.environ.get("SINGER_DEBUG") or record.levelno < logging.ERROR:
            return True
        return not record.name.startswith(("prefect.flow_runs", "prefect.task_runs"))


def quiet_prefect_console() -> None:
    """Install `_RunErrorsOffConsole` on Prefect's console handler (set up when prefect is imported)."""
    from prefect.logging.configuration import ensure_logging_setup
    from prefect.logging.handlers import PrefectConsoleHandler

    ensure_logging_setup()

    for handler in logging.getLogger().handlers:
        if isinstance(handler, PrefectConsoleHandler) and not any(
                isinstance(f, _RunErrorsOffConsole) for f in handler.filters):
            handler.addFilter(_RunErrorsOffConsole())
