"""The `singer` CLI as a user runs it: a subprocess per command, one error line for bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent


def singer(*args: str, artifacts: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "flows.cli", *args, f"paths.artifacts={artifacts}"]
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("artifacts")


def test_render_writes_what_the_drone_sees(artifacts: Path, tmp_path: Path):
    out = tmp_path / "view"
    r = singer("render", "scene=office", "query=office chair", "--out", str(out), artifacts=artifacts)
    assert r.returncode == 0, r.stderr
    for name in ("rgb.png", "depth.png", "semantic.png"):
        img = cv2.imread(str(out / name))
        assert img is not None and img.shape[:2] == (72, 128), name
        assert img.std() > 5, f"{name} is blank"
    view = json.loads((out / "view.json").read_text())
    assert view["query_in_view"] and not view["collided"]
    # The heatmap is hottest (turbo red) where the chair is: the hottest pixel is reddish, the coldest bluish.
    heat = cv2.cvtColor(cv2.imread(str(out / "semantic.png")), cv2.COLOR_BGR2RGB).astype(int)
    assert (heat[..., 0] - heat[..., 2]).max() > 100 and (heat[..., 2] - heat[..., 0]).max() > 50


def test_render_at_an_explicit_pose_is_deterministic(artifacts: Path, tmp_path: Path):
    outs = []
    for k in range(2):
        out = tmp_path / f"v{k}"
        r = singer("render", "scene=office", "query=wooden desk", "pose=[0.0,0.0,-1.2,45.0]", "--out", str(out),
                   artifacts=artifacts)
        assert r.returncode == 0, r.stderr
        outs.append(cv2.imread(str(out / "rgb.png")))
    assert np.array_equal(outs[0], outs[1])


def test_render_shows_what_the_configured_backend_sees(artifacts: Path, tmp_path: Path):
    """perception=clipseg: semantic.png is CLIPSeg's heatmap of the RGB frame (tiny random checkpoint), not the field's."""
    from tests.perception.test_clipseg import write_checkpoint

    weights = write_checkpoint(tmp_path / "clipseg-tiny")
    pose = "pose=[3.0,-3.0,-1.0,0.0]"  # the same view for both backends, looking at the office chair
    heat = {}
    for backend, extra in (("semantic_field", []), ("clipseg", ["perception=clipseg", f"perception.clipseg.weights={weights}",
                                                                "perception.clipseg.render_scale=1"])):
        out = tmp_path / backend
        r = singer("render", "scene=office", "query=office chair", pose, *extra, "--out", str(out),  # fits the tiny 16-token tower
                   artifacts=artifacts)
        assert r.returncode == 0, r.stderr
        view = json.loads((out / "view.json").read_text())
        assert view["perception"] == backend and view["label"] == "office chair"
        heat[backend] = cv2.imread(str(out / "semantic.png"))
        assert heat[backend].shape[:2] == (72, 128)
    assert not np.array_equal(heat["semantic_field"], heat["clipseg"])


def test_scenes_lists_shipped_scenes(artifacts: Path):
    r = singer("scenes", "--json", artifacts=artifacts)
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    names = {row["name"] for row in rows}
    assert {"office", "living_room", "warehouse", "park", "courtyard"} <= names
    structure = {"floor", "wall", "ceiling", "window", "ground", "sky"}
    labels = {lab for row in rows for lab in row["labels"]} - structure
    assert len(labels) >= 15
    assert all(10_000 <= row["gaussians"] <= 100_000 for row in rows)
    assert any("donut" in row["labels"] for row in rows)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["render", "scene=atlantis"], "scene"),
        (["render", "drone.mas=2"], "mas"),
        (["render", "drone.mass=heavy"], "mass"),
        (["render", "drone.mass=-1"], "drone.mass"),
        (["render", "query=flying saucer"], "closest labels"),
        (["render", "query=the chair"], "is ambiguous in scene 'office'"),
        (["render", "query=office chair", "perception=clipseg", "perception.clipseg.weights=/no/such/folder"],
         "perception.clipseg.weights: '/no/such/folder' is not a folder"),
        (["render", "pose=[1,2]"], "pose"),
    ],
)
def test_bad_input_is_one_clear_line_and_status_2(artifacts: Path, args: list[str], fragment: str):
    r = singer(*args, artifacts=artifacts)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.stderr
    assert fragment in lines[0]
    assert "Traceback" not in r.stderr
