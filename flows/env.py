"""Embedded defaults: a project-local Prefect home and MLflow store under the artifacts root.

Must run before `prefect` or `mlflow` is imported (their settings are read at import time).
"""

from __future__ import annotations

import json
import logging
import os
import urllib.request
from pathlib import Path

SERVER_FILE = "servers.json"  # written by `singer ui` so `singer run` can reuse its Prefect server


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
