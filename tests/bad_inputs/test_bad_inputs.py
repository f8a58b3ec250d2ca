"""The bad-input corpus (cases.yaml, ply/) through the `singer` CLI: every case is one `error:` line naming the
file, key or value and what to do, exit status 2, and no traceback unless --debug.

The cases run the CLI in this process (typer's runner: the same code as the console script, without paying the
imports per case); what a terminal sees from a real process, Prefect's logs of a failed task included, is checked
by tests/flows/test_faults.py (its full-disk step). The store cases (a checkpoint of another architecture, a
corrupted Zarr chunk) work on copies of the session's smoke pipeline outputs.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import torch
import yaml
from prefect.logging.configuration import ensure_logging_setup
from typer.testing import CliRunner

HERE = Path(__file__).resolve().parent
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
    ensure_logging_setup()  # Prefect's console handler binds sys.stderr once: the real one, not a CliRunner stream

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


def test_debug_shows_the_traceback(stores, monkeypatch):
    """--debug re-raises instead of printing the line. (What a terminal sees from a real process, Prefect's logs of
    a failed task included, is checked by the full-disk step of tests/flows/test_faults.py.)"""
    import flows.cli
    from singer_core.errors import ConfigError

    monkeypatch.setitem(flows.cli._DEBUG, "on", False)
    monkeypatch.setenv("SINGER_DEBUG", "")  # undone afterwards: the "1" the CLI sets must not leak into later tests
    ensure_logging_setup()
    result = CliRunner().invoke(flows.cli.app, ["--debug", "status", *SMOKE, "seed=-1", f"paths.artifacts={stores['art']}"])
    assert isinstance(result.exception, ConfigError) and result.exit_code == 1
    assert "seed must be a non-negative integer" in str(result.exception)
    assert os.environ.get("SINGER_DEBUG") == "1"  # Dask workers and the console filter see it too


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


class _Payload:
    """Unpickling this runs code (writes a file): what a malicious 'checkpoint' would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.write_text, (self.marker, "pwned"))


def test_foreign_and_pickled_checkpoints_are_refused_without_running_code(tmp_path):
    """Another network's state dict, and a 'checkpoint' whose unpickling would run code: both refused by the
    loader every checkpoint goes through (torch.load weights_only=True); the code never runs."""
    from singer_core.policy.svnet import CheckpointError, load_checkpoint

    foreign, evil, marker = tmp_path / "resnet.pt", tmp_path / "evil.pt", tmp_path / "marker"
    torch.save({"conv1.weight": torch.zeros(8, 3, 3, 3)}, foreign)
    torch.save({"format": "singer-svnet", "evil": _Payload(marker)}, evil)
    with pytest.raises(CheckpointError, match=f"{foreign} is not an SV-Net checkpoint"):
        load_checkpoint(foreign)
    with pytest.raises(CheckpointError, match=r"is not a loadable SV-Net checkpoint \(UnpicklingError\); retrain it"):
        load_checkpoint(evil)
    assert not marker.exists()


def test_corrupted_zarr_chunk_fails_verify_and_training(stores, cli, tmp_path):
    art = _learning_copy(stores, tmp_path)
    stage = art / "cache" / "dataset" / stores["summary"]["dataset_key"]
    ok = cli(["verify", *SMOKE], art)  # no path: the dataset the config generates
    assert ok.exit_code == 0 and ok.stdout.startswith(f"ok: {stage / 'dataset.zarr'}: "), ok.output
    chunk = stage / "dataset.zarr" / "action" / "c" / "0" / "0"
    raw = bytearray(chunk.read_bytes())
    raw[len(raw) // 3] ^= 0x5A
    chunk.write_bytes(bytes(raw))
    line = one_error_line(cli(["verify", str(stage)], art).stderr)
    assert "corrupt file action/c/0/0 (action samples 0.." in line and f"delete {stage}" in line
    line = one_error_line(cli(["train", *SMOKE], art).stderr)
    assert line.startswith("error: refusing to train: dataset ") and "corrupt file action/c/0/0" in line
    assert not (art / "cache" / "train_command").exists() or not any((art / "cache" / "train_command").glob("[!.]*"))
    assert len(list((art / "cache" / "train_history").glob("[!.]*"))) == 1  # the earlier output is kept
