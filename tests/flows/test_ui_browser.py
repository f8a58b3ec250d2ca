"""`singer ui` in a real browser (headless Chromium, Debian's package: `.ci/run` installs it).

- After the session's smoke pipeline, both UIs show that run: the Prefect UI its flow run, the MLflow UI its runs.
  The smoke run reported to the session's Prefect server; as a user's `singer run` leaves its records in the
  artifacts root's Prefect database, `singer ui` is started on a consistent copy of that database (two servers on
  one sqlite file would fight over writes).
- Browsing experiments (issue 19): with `singer ui` up, two `singer run`s of the smoke preset with different
  learning rates; MLflow lists both as parent runs with the dataset, compares them side by side, and shows each
  one's stage runs and dataset (the content digest `singer verify` prints); the Prefect runs page lists both flow
  runs by preset and overrides, with no sign-up dialog over it.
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
from collections.abc import Iterator
from contextlib import contextmanager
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
           "--disable-dev-shm-usage", f"--user-data-dir={profile}", f"--virtual-time-budget={budget_ms}",
           "--window-size=1600,1000", "--dump-dom", url]  # a desktop window: lists render only the rows in view
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=180, check=True).stdout
    dom = re.sub(r"<(script|style)\b.*?</\1>", " ", dom, flags=re.S)
    return re.sub(r"\s+", " ", html.unescape(re.sub(r"<[^>]+>", " ", dom)))


def page_text_with(url: str, profile: Path, expected: list[str], tries: int = 3) -> str:
    """`page_text` of a page whose list renders lazily (Prefect's V1 runs list is a virtual scroller, drawn when
    the browser reports it in view, which headless Chromium sometimes does only after the dump): loaded again, in a
    fresh profile, until every `expected` string is there, `tries` times at most; the last text either way."""
    for i in range(tries):
        text = page_text(url, profile.with_name(f"{profile.name}-{i}"), budget_ms=60_000)
        if all(e in text for e in expected):
            break
    return text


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


@contextmanager
def singer_ui(art: Path, env: dict[str, str], out: Path) -> Iterator[tuple[int, int]]:
    """`singer ui` for the artifacts root `art` on free ports: yields (Prefect port, MLflow port). Afterwards both
    servers are gone and `singer ui` forgot them."""
    pp, mp = free_port(), free_port()
    log = open(out, "w+")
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
        text = log.read()
        assert f"http://127.0.0.1:{pp}" in text and f"http://127.0.0.1:{mp}" in text
        yield pp, mp
    finally:
        ui.terminate()  # what a user's Ctrl-C or `kill` does: `singer ui` stops both servers itself
        ui.wait(90)
        log.close()
    left = [p for p in pids.values() if alive(p)]
    for pid in left:  # clean up after a failure only
        os.killpg(pid, signal.SIGKILL)
    assert not left, f"servers still running after `singer ui` ended: {pids}"
    assert not (art / "servers.json").exists()  # `singer ui` forgot the servers it started


def fresh_env(**extra: str) -> dict[str, str]:
    """A fresh shell's environment: no Prefect server or MLflow store of the test session; the artifacts root decides."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "MLFLOW_", "SINGER_"))}
    return env | {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"} | extra


def test_prefect_and_mlflow_uis_show_the_smoke_run(smoke_flow_run, tmp_path):
    import mlflow

    art = smoke_flow_run["art"]
    home = tmp_path / "prefect-home"  # `singer ui`'s Prefect home: a snapshot of the database the run wrote to
    home.mkdir()
    with sqlite3.connect(Path(os.environ["PREFECT_HOME"]) / "prefect.db") as src, \
            sqlite3.connect(home / "prefect.db") as dst:
        src.backup(dst)
    env = fresh_env(PREFECT_HOME=str(home), PREFECT_SERVER_ANALYTICS_ENABLED="false")
    with singer_ui(art, env, tmp_path / "ui.out") as (pp, mp):
        text = page_text(f"http://127.0.0.1:{pp}/runs/flow-run/{smoke_flow_run['id']}", tmp_path / "chrome-prefect")
        assert "Can't connect to Server API" not in text, text[:2000]
        assert smoke_flow_run["name"] in text and "pipeline" in text and "Completed" in text, text[:2000]

        client = mlflow.MlflowClient(f"sqlite:///{art / 'mlflow.db'}")
        exp = client.get_experiment_by_name("singer")
        runs = client.search_runs([exp.experiment_id])
        assert {"train_history", "train_command", "evaluate"} <= {r.info.run_name for r in runs}
        text = page_text(f"http://127.0.0.1:{mp}/#/experiments/{exp.experiment_id}/runs", tmp_path / "chrome-mlflow")
        # The stage runs are folded under their pipeline's parent run, the first of which is the smoke run's.
        parents = {r.info.run_name for r in runs if r.data.tags.get("singer.kind") == "pipeline"}
        assert "smoke" in parents and all(n in text for n in parents), (parents, text[:2000])


GENERATION = ("scene", "centroid", "tree", "trajectories", "rollouts", "shard", "dataset")


def test_two_runs_compare_in_mlflow_under_their_parents_and_prefect_opens_on_the_runs(smoke_pipeline, tmp_path):
    import mlflow

    from singer_core.data import verify_dataset

    ref_art, ref = smoke_pipeline
    art = tmp_path / "art"
    for stage in GENERATION:  # the session smoke run's data, reused; training, evaluation, MLflow and Prefect fresh
        shutil.copytree(ref_art / "cache" / stage, art / "cache" / stage)
    digest = verify_dataset(ref["dataset_path"]).content_digest  # what `singer verify` prints
    dataset = f"dataset-{ref['dataset_key']}"
    env = fresh_env()
    with singer_ui(art, env, tmp_path / "ui.out") as (pp, mp):
        labels = {}
        for lr in ("1e-3", "3e-4"):
            overrides = ["experiment=smoke", f"train.lr={lr}", "eval.duration_s=1.0", "eval.video_trials=1"]
            r = subprocess.run([sys.executable, "-m", "flows.cli", "run", *overrides, f"paths.artifacts={art}"], cwd=ROOT,
                               env=env, capture_output=True, text=True, timeout=900)
            assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
            labels[lr] = "smoke · " + " ".join(overrides[1:])  # paths.* says where, not what: not in the name

        client = mlflow.MlflowClient(f"sqlite:///{art / 'mlflow.db'}")
        exp = client.get_experiment_by_name("singer").experiment_id
        runs = client.search_runs([exp])
        parents = {r.info.run_name: r for r in runs if r.data.tags.get("singer.kind") == "pipeline"}
        assert parents.keys() == set(labels.values()), [r.info.run_name for r in runs]
        children = {name: {r.info.run_name for r in runs if r.data.tags.get("mlflow.parentRunId") == p.info.run_id}
                    for name, p in parents.items()}
        assert all(c == {"train_history", "train_command", "evaluate"} for c in children.values()), children
        for p in parents.values():
            evaluate = next(r for r in runs if r.info.run_name == "evaluate" and
                            r.data.tags["mlflow.parentRunId"] == p.info.run_id)
            logged = {a.path for group in ("report", "evaluation") for a in client.list_artifacts(evaluate.info.run_id, group)}
            assert {"report/rollouts.mp4", "report/trajectories_easy_office_office_chair.png",
                    "evaluation/table.json"} <= logged, logged
            assert "easy/policy/outcome.goal" in evaluate.data.metrics and "easy/policy/outcome.goal" in p.data.metrics

        mlflow_ui = f"http://127.0.0.1:{mp}/#/experiments/{exp}"
        text = page_text(f"{mlflow_ui}/runs", tmp_path / "chrome-runs")
        assert all(n in text for n in parents) and text.count(dataset) >= 2, text[:3000]  # the Dataset column

        ids = ",".join(f'"{p.info.run_id}"' for p in parents.values())
        text = page_text(f"http://127.0.0.1:{mp}/#/compare-runs?runs=[{ids}]&experiments=[\"{exp}\"]", tmp_path / "chrome-cmp")
        assert "Comparing 2 Runs" in text and all(n in text for n in parents), text[:3000]
        assert re.search(r"train\.lr (0\.001 0\.0003|0\.0003 0\.001)", text), text[:3000]
        assert re.search(rf"dataset_digest {digest} {digest}", text), text[:3000]  # the same data under both

        for name, p in parents.items():  # each parent's page: its stage runs and its dataset
            text = page_text(f"{mlflow_ui}/runs/{p.info.run_id}", tmp_path / f"chrome-{p.info.run_id}")
            nested = re.search(r"Child runs (.*?) Source", text)
            assert nested and {c.strip() for c in nested[1].split(",")} == children[name], text[:3000]
            assert f"{dataset} ({digest}) training" in text, text[:3000]

        # Prefect: the runs pages of both UIs (V1, where the sign-up dialog was, and V2, where "/" leads) list both
        # flow runs by their labels, with no community sign-up (nor any other promotion) over them.
        for page, sep in (("runs", " "), ("v2/runs", " / ")):
            names = [f"pipeline{sep}{label}" for label in labels.values()]
            text = page_text_with(f"http://127.0.0.1:{pp}/{page}", tmp_path / f"chrome-{page.replace('/', '-')}", names)
            assert "community" not in text.lower() and "Notify me about Prefect updates" not in text, text[:3000]
            assert all(n in text for n in names), text[:3000]
        assert {p.data.tags["singer.prefect_flow_run"] for p in parents.values()} == set(labels.values())
