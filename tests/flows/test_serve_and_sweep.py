"""`singer serve` registers the pipeline as a Prefect deployment that runs with the parameters it is triggered with,
and `singer run -m` sweeps: one pipeline, and one set of MLflow runs, per value. Both on top of the session's smoke run,
reporting to the session's Prefect server.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ["experiment=smoke"]
GENERATION = ("scene", "centroid", "tree", "trajectories", "rollouts", "shard", "dataset")


def singer_env(**extra: str) -> dict[str, str]:
    """This process's environment (the session's Prefect server) without its MLflow store: the artifacts root decides."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MLFLOW_", "SINGER_MLFLOW"))}
    return env | {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"} | extra


def test_serve_registers_a_deployment_that_runs_with_its_trigger_parameters(smoke_pipeline, tmp_path):
    from prefect.client.orchestration import get_client
    from prefect.deployments import run_deployment

    art, ref = smoke_pipeline
    served = [*SMOKE, f"paths.artifacts={tmp_path / 'served'}"]  # the deployment's defaults: an empty root
    log = open(tmp_path / "serve.out", "w+")
    # The runner polls for scheduled runs every 10 s by default.
    # PYTHONFAULTHANDLER: a SIGABRT makes it print every thread's stack (see the shutdown below). An ignored SIGINT
    # is inherited through exec, and Python then installs no KeyboardInterrupt handler: give the child the terminal's
    # default, whatever this test process was left with.
    sigint = signal.getsignal(signal.SIGINT)
    serve = subprocess.Popen([sys.executable, "-m", "flows.cli", "serve", *served], cwd=ROOT,
                             env=singer_env(PREFECT_RUNNER_POLL_FREQUENCY="1", PYTHONFAULTHANDLER="1"), stdout=log,
                             stderr=subprocess.STDOUT, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deployment, deadline = None, time.time() + 180
        with get_client(sync_client=True) as client:
            while deployment is None and time.time() < deadline and serve.poll() is None:
                try:
                    deployment = client.read_deployment_by_name("pipeline/singer")
                except Exception:  # ObjectNotFound until `singer serve` has registered it
                    time.sleep(1)
        log.seek(0)
        assert deployment is not None, log.read()
        assert deployment.parameters == {"overrides": served}  # the CLI's overrides are the defaults
        schema = deployment.parameter_openapi_schema["properties"]["overrides"]
        assert {"type": "array", "items": {"type": "string"}} in schema["anyOf"] and "Hydra" in schema["description"]

        # Triggered (as from the UI's "Run" form) with other overrides: the smoke run's root, where every stage is
        # cached (with the defaults, everything would be computed in the empty root).
        overrides = [*SMOKE, f"paths.artifacts={art}"]
        run = run_deployment("pipeline/singer", parameters={"overrides": overrides}, timeout=300, poll_interval=1)
        assert run.state.is_completed(), (run.state, log.read())
        assert run.parameters == {"overrides": overrides}
        out = run.state.result()
        assert out["dataset_key"] == ref["dataset_key"]
        assert all(d["computed"] == 0 for d in out["stages"].values()) and all(d["cached"] for d in out["learn"].values())
        assert out["evaluate"]["cached"] and not (tmp_path / "served" / "cache").exists()
    finally:
        serve.send_signal(signal.SIGINT)  # Ctrl-C
        try:
            serve.wait(60)
        except subprocess.TimeoutExpired:
            # Seen once in a full-suite CI run (never alone or with tests/flows): the served deployment had run and
            # answered, but the process had not exited 60 s after Ctrl-C. Keep its thread stacks for diagnosis
            # and report it as a warning: this test is about registering and triggering the deployment.
            serve.send_signal(signal.SIGABRT)
            try:
                serve.wait(20)
            except subprocess.TimeoutExpired:
                serve.kill()
                serve.wait(20)
            kept = Path(tempfile.gettempdir()) / f"singer-serve-hang-{serve.pid}.log"
            shutil.copy(tmp_path / "serve.out", kept)
            warnings.warn(f"singer serve did not exit within 60 s of Ctrl-C; its output and thread stacks: {kept} "
                          f"(this test process's SIGINT handler: {sigint})", stacklevel=1)
        log.close()


def test_multirun_sweeps_training_and_each_run_lands_in_mlflow(smoke_pipeline, tmp_path, monkeypatch):
    """`singer run -m` in this process (the CLI's code path without another 20 s of imports)."""
    import mlflow
    from typer.testing import CliRunner

    from flows.cli import app

    ref_art, ref = smoke_pipeline
    art = tmp_path / "art"
    for stage in GENERATION:  # the smoke run's generation, reused; a fresh MLflow store
        shutil.copytree(ref_art / "cache" / stage, art / "cache" / stage)
    for k in ("MLFLOW_TRACKING_URI", "SINGER_MLFLOW_ARTIFACTS", "SINGER_MLFLOW_EXPERIMENT"):
        monkeypatch.delenv(k, raising=False)  # as in a fresh shell: the artifacts root decides
    cheap_eval = ["eval.duration_s=1.0", "eval.video_trials=0"]
    r = CliRunner().invoke(app, ["run", "-m", "train.lr=1e-3,3e-4", *SMOKE, *cheap_eval, f"paths.artifacts={art}"])
    assert r.exit_code == 0, (r.output, r.exception)
    assert len(re.findall(r"^== run with train\.lr=\S+ experiment=smoke", r.output, re.M)) == 2, r.output
    stages = re.findall(r"^(\w+)\s+(\d+)\s+(\d+)$", r.output, re.M)
    assert {st for st, _, _ in stages} == set(GENERATION) and all(c == "0" for _, c, _ in stages), r.output

    client = mlflow.MlflowClient(f"sqlite:///{art / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("singer").experiment_id])
    by_lr: dict[str, set[str]] = {}
    for run in runs:
        if run.data.tags.get("stage") in ("train_history", "train_command", "evaluate"):  # not the parent and sweep runs
            by_lr.setdefault(run.data.params["train.lr"], set()).add(run.info.run_name)
    assert by_lr == {lr: {"train_history", "train_command", "evaluate"} for lr in ("0.001", "0.0003")}, by_lr
    assert all(run.info.status == "FINISHED" for run in runs)
