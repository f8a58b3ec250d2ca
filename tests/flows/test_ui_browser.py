"""`singer ui` in a real browser: after the session's smoke pipeline, both UIs, loaded in headless Chromium,
show that run — the Prefect UI its flow run, the MLflow UI its runs.

The smoke run reported to the session's Prefect server; as a user's `singer run` leaves its records in the
artifacts root's Prefect database, `singer ui` is started on a consistent copy of that database (two servers on
one sqlite file would fight over writes). Chromium is Debian's package (`.ci/run` installs it).
"""

from __future__ import annotations

import html
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import free_port

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = next((p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None)
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="chromium is not installed (.ci/run installs Debian's "
                                                           "chromium: apt-get install chromium)")


def page_text(url: str, profile: Path, budget_ms: int = 20_000) -> str:
    """The page's DOM after its scripts ran (virtual time: the SPA's API calls complete), as plain text."""
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--no-first-run",
           "--disable-dev-shm-usage", f"--user-data-dir={profile}", f"--virtual-time-budget={budget_ms}", "--dump-dom",
           url]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=True).stdout
    dom = re.sub(r"<(script|style)\b.*?</\1>", " ", dom, flags=re.S)
    return re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", " ", dom)))


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return not Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z")  # a zombie is gone too


@pytest.fixture
def smoke_flow_run(smoke_pipeline) -> dict:
    """The session smoke pipeline's flow run (the first `pipeline` run on its artifacts root)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowFilter, FlowFilterName
    from prefect.client.schemas.sorting import FlowRunSort

    art, _ = smoke_pipeline
    with get_client(sync_client=True) as client:
        runs = client.read_flow_runs(flow_filter=FlowFilter(name=FlowFilterName(any_=["pipeline"])),
                                     sort=FlowRunSort.START_TIME_ASC, limit=200)
    runs = [r for r in runs if f"paths.artifacts={art}" in (r.parameters.get("overrides") or [])]
    assert runs and runs[0].state_name == "Completed"
    return {"id": str(runs[0].id), "name": runs[0].name, "art": art}


def test_prefect_and_mlflow_uis_show_the_smoke_run(smoke_flow_run, tmp_path):
    import mlflow

    art = smoke_flow_run["art"]
    home = tmp_path / "prefect-home"  # `singer ui`'s Prefect home: a snapshot of the database the run wrote to
    home.mkdir()
    with sqlite3.connect(Path(os.environ["PREFECT_HOME"]) / "prefect.db") as src, \
            sqlite3.connect(home / "prefect.db") as dst:
        src.backup(dst)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "MLFLOW_", "SINGER_MLFLOW"))}
    env |= {"PREFECT_HOME": str(home), "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    pp, mp = free_port(), free_port()
    log = open(tmp_path / "ui.out", "w+")
    ui = subprocess.Popen([sys.executable, "-m", "flows.cli", "ui", f"paths.artifacts={art}", "--prefect-port", str(pp),
                           "--mlflow-port", str(mp)], cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
    pids: dict[str, int] = {}
    try:
        deadline = time.time() + 300
        while time.time() < deadline and ui.poll() is None:
            log.seek(0)
            if m := re.search(r"pids: prefect (\d+), mlflow (\d+)", log.read()):
                pids = {"prefect": int(m[1]), "mlflow": int(m[2])}
                break
            time.sleep(1)
        log.seek(0)
        assert pids, f"singer ui did not come up:\n{log.read()}"
        out = log.read()
        assert f"http://127.0.0.1:{pp}" in out and f"http://127.0.0.1:{mp}" in out

        text = page_text(f"http://127.0.0.1:{pp}/runs/flow-run/{smoke_flow_run['id']}", tmp_path / "chrome-prefect")
        assert "Can't connect to Server API" not in text, text[:2000]
        assert smoke_flow_run["name"] in text and "pipeline" in text and "Completed" in text, text[:2000]

        client = mlflow.MlflowClient(f"sqlite:///{art / 'mlflow.db'}")
        exp = client.get_experiment_by_name("singer")
        names = {r.info.run_name for r in client.search_runs([exp.experiment_id])}
        assert {"train_history", "train_command", "evaluate"} <= names
        text = page_text(f"http://127.0.0.1:{mp}/#/experiments/{exp.experiment_id}/runs", tmp_path / "chrome-mlflow")
        assert all(n in text for n in names), (names, text[:2000])
    finally:
        for pid in pids.values():  # stop both servers by their process ids (each leads its process group)
            try:
                os.killpg(pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        ui.terminate()
        ui.wait(60)
        log.close()
    deadline = time.time() + 60
    while time.time() < deadline and any(alive(p) for p in pids.values()):
        time.sleep(0.5)
    assert not any(alive(p) for p in pids.values()), pids
    assert not (art / "servers.json").exists()  # `singer ui` forgot the servers it started
