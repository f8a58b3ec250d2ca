"""The bad-input corpus (cases.yaml, ply/) through the `singer` CLI: every case is one `error:` line naming the
file, key or value and what to do, exit status 2, and no traceback unless --debug.

Most cases run the CLI in this process (typer's runner: the same code as the console script, without paying
the imports per case); two run as real processes to show what a terminal sees, Prefect's logs included. The
store cases (a checkpoint of another architecture, a corrupted Zarr chunk) work on copies of the session's
smoke pipeline outputs.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from typer.testing import CliRunner

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
CASES = yaml.safe_load((HERE / "cases.yaml").read_text())
ROOM = ["scene=office", "scene.size=[3.0,3.0,2.0]", "scene.openings=[]"]  # a small room: the asset is read at once
SMOKE = ["experiment=smoke"]


@pytest.fixture(scope="module")
def stores(smoke_pipeline, tmp_path_factory) -> dict:
    """Artifacts roots seeded from the uninterrupted smoke run: its scene and centroid (generate cases)."""
    ref, summary = smoke_pipeline
    art = tmp_path_factory.mktemp("bad-inputs")
    for stage in ("scene", "centroid"):
        shutil.copytree(ref / "cache" / stage, art / "cache" / stage)
    return {"ref": ref, "summary": summary, "art": art}


@pytest.fixture
def cli(monkeypatch, stores):
    """Run `singer ARGS` in-process; MLflow writes go to the run's own root (not the session's store)."""
    runner = CliRunner()

    def run(args: list[str], art: Path | None = None):
        art = art or stores["art"]
        monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{art / 'mlflow.db'}")
        from flows.cli import app

        own = any(a.startswith("paths.artifacts=") for a in args)  # a case about the artifacts root itself
        return runner.invoke(app, [*args] if own else [*args, f"paths.artifacts={art}"])

    return run


def one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr[-3000:]
    assert "Traceback" not in stderr
    return lines[0]


@pytest.mark.parametrize("case", CASES, ids=[c["id"] for c in CASES])
def test_bad_input_is_one_clear_line_and_status_2(case, cli, tmp_path):
    regular_file = tmp_path / "a-file"
    regular_file.write_text("not a folder")
    args = [a.replace("{ply}", str(HERE / "ply")).replace("{file}", str(regular_file)) for a in case["args"]]
    extra = ROOM if case["id"].startswith("ply_") else []
    result = cli([args[0], *SMOKE, *extra, *args[1:]])
    assert result.exit_code == 2, (result.exit_code, result.output[-2000:], result.exception)
    assert isinstance(result.exception, SystemExit), result.exception
    line = one_error_line(result.stderr)
    for fragment in case["expect"]:
        assert fragment in line, (fragment, line)


def test_a_terminal_sees_one_line_and_debug_shows_the_traceback(stores):
    """Real processes: Prefect's task-failure logs stay off the terminal; --debug brings the traceback back."""
    art = stores["art"]

    def singer(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "flows.cli", *args, *SMOKE, f"paths.artifacts={art}"], cwd=ROOT,
                              capture_output=True, text=True, timeout=600)

    r = singer("generate", "planner.rho=5.0")  # fails inside the tree task of the Prefect flow
    assert r.returncode == 2
    assert "planner: no free space" in one_error_line(r.stderr)
    r = singer("--debug", "status", "seed=-1")
    assert r.returncode != 0 and "Traceback" in r.stderr and "ConfigError" in r.stderr


def _learning_copy(stores, tmp_path: Path) -> Path:
    """A root holding the smoke run's dataset and stage-1 checkpoint, so `singer train` runs stage 2 only."""
    ref, summary = stores["ref"], stores["summary"]
    art = tmp_path / "art"
    for stage, key in (("dataset", summary["dataset_key"]), ("train_history", summary["learn"]["train_history"]["key"])):
        shutil.copytree(ref / "cache" / stage / key, art / "cache" / stage / key)
    return art


def test_checkpoint_of_another_architecture(stores, cli, tmp_path):
    from singer_core.policy.svnet import SVNet, save_checkpoint
    from singer_core.policy.train import TrainParams

    art = _learning_copy(stores, tmp_path)
    hist = art / "cache" / "train_history" / stores["summary"]["learn"]["train_history"]["key"] / "history.pt"
    save_checkpoint(SVNet(TrainParams(latent_dim=4).model_config(36, 64)), hist, "history", {})
    line = one_error_line(cli(["train", *SMOKE], art).stderr)
    assert str(hist) in line and "history latent width 4, config asks 8 (train.latent_dim)" in line and "retrain" in line

    torch.save({"conv1.weight": torch.zeros(8, 3, 3, 3)}, hist)  # some other network's state dict
    result = cli(["train", *SMOKE], art)
    assert result.exit_code == 2 and f"{hist} is not an SV-Net checkpoint" in one_error_line(result.stderr)


class _Payload:
    """Unpickling this runs code (writes a file): what a malicious 'checkpoint' would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "pwned"))


def test_pickled_code_in_a_checkpoint_is_never_run(stores, cli, tmp_path):
    art = _learning_copy(stores, tmp_path)
    hist = art / "cache" / "train_history" / stores["summary"]["learn"]["train_history"]["key"] / "history.pt"
    marker = tmp_path / "marker"
    torch.save({"format": "singer-svnet", "evil": _Payload(marker)}, hist)
    line = one_error_line(cli(["train", *SMOKE], art).stderr)
    assert "is not a loadable SV-Net checkpoint (UnpicklingError)" in line
    assert not marker.exists()


def test_corrupted_zarr_chunk_fails_verify_and_training(stores, cli, tmp_path):
    art = _learning_copy(stores, tmp_path)
    stage = art / "cache" / "dataset" / stores["summary"]["dataset_key"]
    ok = cli(["verify", str(stage)], art)
    assert ok.exit_code == 0 and ok.stdout.startswith("ok: "), ok.output
    chunk = stage / "dataset.zarr" / "action" / "c" / "0" / "0"
    raw = bytearray(chunk.read_bytes())
    raw[len(raw) // 3] ^= 0x5A
    chunk.write_bytes(bytes(raw))
    line = one_error_line(cli(["verify", str(stage)], art).stderr)
    assert "corrupt file action/c/0/0 (action samples 0.." in line and f"delete {stage}" in line
    line = one_error_line(cli(["train", *SMOKE], art).stderr)
    assert line.startswith("error: refusing to train: dataset ") and "corrupt file action/c/0/0" in line
    assert not (art / "cache" / "train_command").exists() or not any((art / "cache" / "train_command").glob("[!.]*"))
    np.testing.assert_equal(len(list((art / "cache" / "train_history").glob("[!.]*"))), 1)  # earlier output kept
