"""CLIPSeg backend on a tiny randomly initialised checkpoint saved like CIDAS/clipseg-rd64-refined.

The checkpoint folder is made with `save_pretrained` (model, tokenizer) and a hand-written
preprocessor_config.json with the real checkpoint's values, so the real loading code
(`from_pretrained(local_files_only=True)`), preprocessing, batching, ONNX export and onnxruntime run
on it. The tokenizer is a real `CLIPTokenizer` over a hand-made byte-level BPE vocabulary: no hub.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import zarr
from typer.testing import CliRunner

from singer_core.data import DatasetParams, SingerDataset, finalize_dataset
from singer_core.errors import ConfigError, SingerError
from singer_core.perception import RunningNormalizer, heatmap
from singer_core.perception.clipseg import CLIPSegBackend, CLIPSegParams, check_weights, load_clipseg
from singer_core.perception.clipseg_onnx import INPUT_NAMES, OUTPUT_NAME, CLIPSegOnnx, export_onnx, onnx_parity
from singer_core.perception.clipseg_preprocess import pil_taps, preprocess
from singer_core.perception.factory import make_backend, perceive_sequences, render_camera
from singer_core.perception.semantic_field import PerceptionParams, SemanticFieldBackend
from singer_core.render import RenderOutput, RenderParams, make_renderer
from singer_core.render.camera import CameraParams
from tasks import perception as S
from tasks.stage import Node, StageContext, run_stage
from tasks.store import StageStore
from tests.perception.test_factory import box_scene, rollout_states

QUERY = "red chair"
# CIDAS/clipseg-rd64-refined's preprocessor_config.json
PREPROCESSOR = {"do_normalize": True, "do_resize": True, "do_rescale": True, "rescale_factor": 1 / 255,
                "image_mean": [0.485, 0.456, 0.406], "image_std": [0.229, 0.224, 0.225], "resample": 2,
                "size": {"height": 352, "width": 352}, "image_processor_type": "ViTImageProcessor",
                "processor_class": "CLIPSegProcessor"}


def write_tokenizer(root: Path) -> None:
    """A byte-level BPE vocabulary over the letters, with a few merges, in CLIP's file layout."""
    from transformers import CLIPTokenizer

    letters = "abcdefghijklmnopqrstuvwxyz"
    vocab = [*letters, *(c + "</w>" for c in letters)]
    merges = [("c", "h"), ("ch", "a"), ("r", "e"), ("d</w>", ""), ("i", "r</w>")]
    vocab += ["ch", "cha", "re", "ir</w>", "<|startoftext|>", "<|endoftext|>"]
    (root / "vocab.json").write_text(json.dumps({t: i for i, t in enumerate(vocab)}))
    (root / "merges.txt").write_text("#version: 0.2\n" + "\n".join(f"{a} {b}" for a, b in merges if b) + "\n")
    CLIPTokenizer(str(root / "vocab.json"), str(root / "merges.txt")).save_pretrained(root)


def write_checkpoint(root: Path, seed: int = 0) -> Path:
    """Tiny CLIPSeg (ViT 2 heads x 32 wide, 4 layers, patch 16; 2-layer text tower) in HF layout."""
    from transformers import CLIPSegConfig, CLIPSegForImageSegmentation

    root.mkdir(parents=True, exist_ok=True)
    write_tokenizer(root)
    n_vocab = len(json.loads((root / "vocab.json").read_text()))
    cfg = CLIPSegConfig(
        text_config=dict(vocab_size=n_vocab, hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                         max_position_embeddings=16, bos_token_id=n_vocab - 2, eos_token_id=n_vocab - 1, pad_token_id=n_vocab - 1),
        vision_config=dict(hidden_size=32, intermediate_size=64, num_hidden_layers=4, num_attention_heads=2, image_size=64,
                           patch_size=16),
        projection_dim=16, extract_layers=[0, 1, 2], reduce_dim=8, decoder_num_attention_heads=2, decoder_intermediate_size=32,
        use_complex_transposed_convolution=True, initializer_factor=0.3)
    torch.manual_seed(seed)
    CLIPSegForImageSegmentation(cfg).eval().save_pretrained(root)
    (root / "preprocessor_config.json").write_text(json.dumps(PREPROCESSOR, indent=2))
    return root


@pytest.fixture(scope="module")
def weights(tmp_path_factory) -> Path:
    return write_checkpoint(tmp_path_factory.mktemp("clipseg") / "clipseg-tiny")


@pytest.fixture(scope="module")
def model(weights):
    return load_clipseg(weights, "cpu")


@pytest.fixture(scope="module")
def onnx_path(model, tmp_path_factory) -> Path:
    return export_onnx(model, tmp_path_factory.mktemp("onnx") / "clipseg.onnx", "float32", 17)


def params(weights: Path, **kw) -> PerceptionParams:
    c = dict(weights=str(weights), engine="torch", onnx="", onnx_dtype="auto", score="logits", render_scale=2, batch_size=2,
             opset=17, parity_batch=3, parity_tol=1e-3, parity_tol_fp16=5e-2)
    return PerceptionParams("clipseg", "minmax", 1e-6, 12.0, CLIPSegParams(**{**c, **kw}))


def frames(b: int, h: int = 24, w: int = 32, seed: int = 0) -> torch.Tensor:
    """[b, h, w, 3] uint8 with structure (a bright square) plus noise, so logits vary over the image."""
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 60, (b, h, w, 3))
    img[:, h // 4: h // 2, w // 3: 2 * w // 3] += 180
    return torch.from_numpy(img.astype(np.uint8))


# --- weights folder -----------------------------------------------------------------------------------
def test_missing_or_incomplete_weights_fail_with_the_key_and_how_to_get_them(weights, tmp_path):
    with pytest.raises(ConfigError, match=r"perception\.clipseg\.weights: .*nope.* is not a folder.*huggingface-cli download "
                                          r"CIDAS/clipseg-rd64-refined --local-dir"):
        load_clipseg(tmp_path / "nope")
    partial = tmp_path / "partial"
    shutil.copytree(weights, partial)
    (partial / "model.safetensors").unlink()
    (partial / "preprocessor_config.json").unlink()
    with pytest.raises(ConfigError, match=r"incomplete \(missing model weights, preprocessor_config.json\).*"
                                          r"perception\.clipseg\.weights=<folder>"):
        check_weights(partial)
    broken = tmp_path / "broken"
    shutil.copytree(weights, broken)
    (broken / "model.safetensors").write_bytes(b"not a safetensors file")
    with pytest.raises(ConfigError, match=r"perception\.clipseg\.weights: cannot load CLIPSeg from .*broken"):
        load_clipseg(broken)
    with pytest.raises(ConfigError, match="is empty"):
        check_weights("")


def test_factory_plan_fails_before_any_work_when_weights_are_missing(tmp_path):
    cam, rp = CameraParams(16, 12, 80.0, 0.05, 50.0), RenderParams()
    with pytest.raises(ConfigError, match=r"perception\.clipseg\.weights.*huggingface-cli download"):
        S.perceive_inputs(cam, rp, params(tmp_path / "absent"), tmp_path)
    assert not (tmp_path / "cache").exists()


# --- preprocessing ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("hw", [(24, 32), (72, 128), (360, 640), (500, 300), (352, 352)])
def test_preprocessing_matches_the_processor(weights, model, hw):
    from transformers import CLIPSegProcessor

    processor = CLIPSegProcessor.from_pretrained(str(weights), local_files_only=True)
    imgs = np.random.default_rng(hw[0]).integers(0, 256, (2, *hw, 3), dtype=np.uint8)
    ref = processor(images=list(imgs), return_tensors="pt")["pixel_values"]
    got = preprocess(torch.from_numpy(imgs), model.spec)
    assert got.shape == ref.shape == (2, 3, 352, 352) and got.dtype == torch.float32
    # PIL-backed processor: bit-exact 8-bit resize, so only float32 rounding of (x/255 - mean)/std remains.
    tol = 1e-5 if model.spec.backend == "pil" else 1.01 / 255 / min(model.spec.std)
    assert float((got - ref).abs().max()) <= tol
    as_float = preprocess(torch.from_numpy(imgs).float() / 255.0, model.spec)  # renders arrive as float in [0, 1]
    assert torch.equal(as_float, got)


def test_pil_taps_are_normalised_fixed_point_filters():
    for n_in, n_out in ((128, 352), (640, 352), (360, 352)):
        idx, w = pil_taps(n_in, n_out, "bilinear")
        assert idx.min() >= 0 and idx.max() < n_in
        assert np.all(np.abs(w.sum(1) - 2 ** 22) <= idx.shape[1])  # rows sum to 1.0 in 22-bit fixed point
        assert np.array_equal(w, np.round(w))


# --- the network -----------------------------------------------------------------------------------------
def test_logits_match_transformers_forward_and_the_query_is_encoded_once(model):
    pv = preprocess(frames(3), model.spec)
    emb = model.encode_query(QUERY)
    assert emb.shape == (1, model.projection_dim)
    tok = model.tokenizer([QUERY] * 3, padding=True, return_tensors="pt")
    with torch.no_grad():
        by_text = model.model(pixel_values=pv, input_ids=tok["input_ids"], attention_mask=tok["attention_mask"])
        by_emb = model.model(pixel_values=pv, conditional_embeddings=emb.expand(3, -1)).logits
    torch.testing.assert_close(by_text.conditional_embeddings, emb.expand(3, -1), rtol=1e-5, atol=1e-6)
    fast = model.logits(pv, emb.expand(3, -1))
    assert fast.shape == (3, 352, 352)
    torch.testing.assert_close(fast, by_emb, rtol=1e-5, atol=1e-5 * float(by_emb.abs().max()))
    assert float(fast.std()) > 0.01 * float(fast.abs().max())  # not a constant map
    assert len(model.net.layers) == 3  # extract_layers [0, 1, 2] of 4: the unused last layer is not run


def test_batches_agree_with_single_frames_and_come_back_at_policy_resolution(model):
    norm = RunningNormalizer("minmax")
    emb = model.encode_query(QUERY)
    rgb = frames(5).float() / 255.0
    batched = CLIPSegBackend(model, emb, norm, (12, 16), "logits", batch_size=2)
    one = CLIPSegBackend(model, emb, norm, (12, 16), "logits", batch_size=1)
    out = RenderOutput(rgb=rgb, depth=rgb[..., 0], alpha=rgb[..., 0])
    raw = batched.score(out)
    assert raw.shape == (5, 12, 16) and raw.dtype == np.float32
    np.testing.assert_allclose(raw, one.score(out), rtol=1e-4, atol=1e-4 * np.abs(raw).max())
    prob = CLIPSegBackend(model, emb, norm, (12, 16), "sigmoid", batch_size=4).score(out)
    np.testing.assert_allclose(prob, 1 / (1 + np.exp(-raw.astype(np.float64))), rtol=1e-4, atol=1e-5)
    other = CLIPSegBackend(model, model.encode_query("chair"), norm, (12, 16)).score(out)
    assert np.abs(other - raw).max() > 1e-3  # the query conditions the logits


def test_policy_image_is_the_same_kind_as_the_semantic_fields(model):
    """Both backends send their score through the same normaliser and turbo: same score -> same image."""
    p = PerceptionParams("semantic_field", "minmax", 1e-6, 12.0)
    clip = CLIPSegBackend(model, model.encode_query(QUERY), p.normalizer_obj(), (12, 16))
    sem = SemanticFieldBackend(p)
    rgb = frames(4).float() / 255.0
    state, images, raw = clip.perceive(clip.reset(4), RenderOutput(rgb=rgb, depth=rgb[..., 0], alpha=rgb[..., 0]))
    assert images.shape == (4, 3, 12, 16) and images.dtype == np.uint8
    channels = torch.from_numpy(raw)[..., None]
    s_state, s_images, s_raw = sem.perceive(sem.reset(4), RenderOutput(rgb=rgb[:, :12, :16], depth=channels[..., 0],
                                                                       alpha=channels[..., 0], channels=channels))
    assert np.array_equal(images, s_images) and np.array_equal(raw, s_raw)
    np.testing.assert_array_equal(state.hi, s_state.hi)
    _, again = heatmap(p.normalizer_obj(), clip.reset(4), raw)
    assert np.array_equal(images, again)


# --- ONNX ----------------------------------------------------------------------------------------------------
def test_onnx_export_has_dynamic_batch_and_matches_torch(model, onnx_path):
    session = CLIPSegOnnx(onnx_path, "cpu")
    ins, outs = session.session.get_inputs(), session.session.get_outputs()
    assert [i.name for i in ins] == list(INPUT_NAMES) and [o.name for o in outs] == [OUTPUT_NAME]
    assert ins[0].shape == ["batch", 3, 352, 352] and ins[1].shape == ["batch", 16] and outs[0].shape[0] == "batch"
    assert session.spec == model.spec and session.providers == ["CPUExecutionProvider"]
    emb = model.encode_query(QUERY)
    for b in (1, 3):
        pv = preprocess(frames(b, seed=b), model.spec)
        ref = model.logits(pv, emb.expand(b, -1))
        got = session.logits(pv, emb.expand(b, -1))
        assert got.shape == ref.shape == (b, 352, 352)
        assert float((got - ref).abs().max()) <= 1e-3
    report = onnx_parity(model, session, QUERY, 3, (24, 32), seed=0, tol=1e-3)
    assert report["passed"] and [r["batch"] for r in report["batches"]] == [1, 3] and 0 < report["max_abs_diff"] <= 1e-3
    assert not onnx_parity(model, session, QUERY, 3, (24, 32), seed=0, tol=report["max_abs_diff"] / 2)["passed"]


def test_onnx_engine_drives_the_backend_like_torch(weights, model, onnx_path):
    p = params(weights, engine="onnx", onnx=str(onnx_path))
    b_onnx = make_backend(p, QUERY, (12, 16), "cpu", clipseg=model)
    b_torch = make_backend(params(weights), QUERY, (12, 16), "cpu", clipseg=model)
    assert isinstance(b_onnx.engine, CLIPSegOnnx)
    rgb = frames(3).float() / 255.0
    out = RenderOutput(rgb=rgb, depth=rgb[..., 0], alpha=rgb[..., 0])
    a, b = b_onnx.score(out), b_torch.score(out)
    assert float(np.abs(a - b).max()) <= 1e-3
    with pytest.raises(ConfigError, match=r"perception\.clipseg\.onnx: .* does not exist; run `singer perception export`"):
        make_backend(replace(p, clipseg=replace(p.clipseg, onnx=str(onnx_path) + ".missing")), QUERY, (12, 16), clipseg=model)


def test_cli_export_writes_the_model_and_a_parity_report(weights, tmp_path):
    from flows.cli import app

    art = tmp_path / "art"
    r = CliRunner().invoke(app, ["perception", "export", f"perception.clipseg.weights={weights}", f"paths.artifacts={art}",
                                 "perception.clipseg.render_scale=1", "perception.clipseg.parity_batch=2", "query=red chair"])
    assert r.exit_code == 0, r.output
    model_path, report_path = art / "perception" / "clipseg.onnx", art / "perception" / "clipseg.parity.json"
    assert model_path.is_file() and f"onnx: {model_path}" in r.output
    report = json.loads(report_path.read_text())
    assert report["passed"] and report["max_abs_diff"] <= 1e-3 and report["tolerance"] == 1e-3
    assert report["image_hw"] == [72, 128] and [b["batch"] for b in report["batches"]] == [1, 2]
    assert report["inputs"]["pixel_values"] == ["batch", 3, 352, 352] and report["outputs"]["logits"] == ["batch", 352, 352]
    bad = CliRunner().invoke(app, ["perception", "export", f"perception.clipseg.weights={tmp_path / 'none'}",
                                   f"paths.artifacts={art}"])
    assert bad.exit_code == 2
    lines = [ln for ln in bad.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: perception.clipseg.weights") and "huggingface-cli download" in lines[0]


# --- the factory's shard stage (render + perceive + write) -----------------------------------------------
DATASET = DatasetParams(control_hz=20.0, window_s=0.2, image_height=12, image_width=16, shard_windows=2,
                        compression_level=3)
LOW, HIGH = [0.0, -8.0, -8.0, -3.0], [1.0, 8.0, 8.0, 3.0]


def upstream(name: str, key: str, label: str = "") -> SimpleNamespace:
    """A stand-in upstream node with a chosen key: shard_node reads only its stage name, key and label."""
    return SimpleNamespace(name=name, key=key, label=label)


def shard(perceive_in: dict, source: int = 0, rollouts: str = "rollouts", keys=("sc", "ce", "ro")) -> Node:
    sc, ce, ro = (upstream(n, k) for n, k in zip(("scene", "centroid", rollouts), keys))
    return S.shard_node(sc, ce, ro, perceive_in, DATASET, "box", QUERY, LOW, HIGH, source=source)


def test_stage_key_follows_backend_and_weights_content_not_paths(weights, tmp_path):
    cam, rp = CameraParams(16, 12, 80.0, 0.05, 50.0), RenderParams()
    sem = PerceptionParams("semantic_field", "max", 1e-6, 12.0)
    key = lambda inputs, **kw: shard(inputs, **kw).key  # noqa: E731
    n_sem = shard(S.perceive_inputs(cam, rp, sem, tmp_path))
    # The shard's slice holds the perceive slice the folded perceive stage had (the semantic field's as before
    # CLIPSeg existed), the dataset layout and the names; the source only when nonzero.
    legacy = {"camera": cam, "render": {k: v for k, v in rp.__dict__.items() if k != "max_batch"},
              "perception": {"backend": "semantic_field", "normalizer": "max", "eps": 1e-6}}
    assert n_sem.config == {**legacy, "dataset": DATASET, "ids": {"scene": "box", "query": QUERY}}
    assert set(n_sem.upstream) == {"scene", "centroid", "rollouts"} and n_sem.key == key(n_sem.inputs)
    assert shard(n_sem.inputs, source=2).config == {**n_sem.config, "source": 2}
    k_clip = key(S.perceive_inputs(cam, rp, params(weights), tmp_path))
    moved = tmp_path / "elsewhere"
    shutil.copytree(weights, moved)
    assert key(S.perceive_inputs(cam, rp, params(moved, batch_size=7), tmp_path)) == k_clip  # where and how big: not what
    other = write_checkpoint(tmp_path / "retrained", seed=1)
    keys = {n_sem.key, k_clip, key(S.perceive_inputs(cam, rp, params(other), tmp_path)),
            key(S.perceive_inputs(cam, rp, params(weights, score="sigmoid"), tmp_path)),
            key(S.perceive_inputs(cam, rp, params(weights, render_scale=3), tmp_path)),
            key(n_sem.inputs, source=1)}
    assert len(keys) == 6
    with pytest.raises(SingerError, match="source must be >= 0"):
        shard(n_sem.inputs, source=-1)


def publish_upstream(store: StageStore, scene, states: np.ndarray, rollouts_stage: str = "rollouts") -> None:
    """Scene, centroid and a rollout batch (rollouts.npz as `tasks.rollouts` writes it) under keys sc, ce, ro."""
    r, t = states.shape[:2]

    def centroid(d: Path) -> dict:
        np.save(d / "scores.npy", (scene.object_ids == 1).astype(np.float32))
        (d / "centroid.json").write_text(json.dumps({"query": QUERY, "centroid": [2.0, 0.0, -1.0]}))
        return {}

    def rollouts(d: Path) -> dict:
        np.savez(d / "rollouts.npz", states=states.astype(np.float32), actions=np.full((r, t, 4), 0.5, np.float32),
                 theta=np.tile([[1.0, 1.2]], (r, 1)).astype(np.float32), t=np.arange(t, dtype=np.float32) / 20,
                 branch_ids=np.arange(r, dtype=np.int32) // 2, rollout_ids=np.arange(r, dtype=np.int32),
                 start_times=np.zeros(r))
        return {}

    store.publish("scene", "sc", lambda d: {"path": str(scene.save(d / "scene.npz"))})
    store.publish("centroid", "ce", centroid)
    store.publish(rollouts_stage, "ro", rollouts)


def test_shard_stage_renders_rgb_for_clipseg_and_writes_policy_images(weights, model, tmp_path):
    cam, rp = CameraParams(16, 12, 80.0, 0.05, 50.0), RenderParams()
    p = params(weights)
    assert (render_camera(p, cam).width, render_camera(p, cam).height) == (32, 24)
    store, scene, states = StageStore(tmp_path), box_scene(), rollout_states(3, 4)
    publish_upstream(store, scene, states)
    inputs = S.perceive_inputs(cam, rp, p, tmp_path)
    rec = run_stage(shard(inputs), StageContext(str(tmp_path)))
    assert rec["summary"]["samples"] == 12 and rec["config"]["perception"]["clipseg"]["weights_digest"] == inputs["weights_digest"]
    assert not (store.path("shard", rec["key"]) / "obs.npz").exists()  # the frames live in the shard only
    part = zarr.open_group(str(store.path("shard", rec["key"]) / "staging" / "part-000000"), mode="r")
    image, semantic = part["image"][...].reshape(3, 4, 3, 12, 16), part["semantic"][...].reshape(3, 4, 12, 16)
    assert image.dtype == np.uint8 and semantic.dtype == np.float16
    np.testing.assert_array_equal(part["source"][...], np.zeros(12, np.int32))
    np.testing.assert_array_equal(part["rollout_id"][...], np.repeat(np.arange(3), 4))
    # The same frames by hand: RGB at 32x24, CLIPSeg per frame, the normaliser running forward in each rollout.
    renderer = make_renderer(scene, render_camera(p, cam), rp, "cpu")
    backend = make_backend(p, QUERY, (12, 16), clipseg=model)
    images, raw = perceive_sequences(backend, renderer, cam, states.astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(semantic, raw.astype(np.float16), rtol=1e-3, atol=1e-3)
    assert np.array_equal(image, images)
    flat = states.reshape(-1, 10)
    frames_rgb = renderer.render(torch.as_tensor(cam.world_from_camera(flat[:, :3], flat[:, 6:10]), dtype=torch.float32)).rgb
    assert frames_rgb.shape == (12, 24, 32, 3) and float(frames_rgb.std()) > 0.01  # real RGB renders, not blank
    state = backend.reset(3)
    for k in range(4):
        state, step, _ = backend.perceive(state, RenderOutput(rgb=frames_rgb.reshape(3, 4, 24, 32, 3)[:, k],
                                                              depth=frames_rgb[:3, ..., 0], alpha=frames_rgb[:3, ..., 0]))
        assert np.array_equal(step, images[:, k])


def test_shard_reads_rollouts_of_any_stage_and_records_their_source(tmp_path):
    """A DAgger round's rollouts (another stage writing rollouts.npz) become a shard with source = the round,
    through the dataset reader and its per-window ids."""
    cam, rp = CameraParams(16, 12, 80.0, 0.05, 50.0), RenderParams()
    sem = PerceptionParams("semantic_field", "max", 1e-6, 12.0)
    store, scene, states = StageStore(tmp_path), box_scene(), rollout_states(4, 4)
    publish_upstream(store, scene, states, rollouts_stage="dagger_round")
    n = shard(S.perceive_inputs(cam, rp, sem, tmp_path), source=3, rollouts="dagger_round")
    rec = run_stage(n, StageContext(str(tmp_path)))
    assert rec["summary"] == {"samples": 16, "windows": 4, "frames": 16} and rec["config"]["source"] == 3
    staging = store.path("shard", n.key) / "staging"
    ds = SingerDataset.open(finalize_dataset(staging, tmp_path / "ds.zarr", DATASET, expected_parts=1))
    np.testing.assert_array_equal(ds["source"][...], np.full(16, 3, np.int32))
    np.testing.assert_array_equal(ds.window_ids()["source"], np.full(4, 3, np.int32))
    # What the field shows: the red chair is ahead of the first poses, so their semantic images are not blank.
    assert float(ds["semantic"][...].astype(np.float32).max()) > 0.1


def test_closed_loop_evaluation_perceives_with_clipseg_on_rgb(weights, model):
    """perception=clipseg flies with the images it was trained on: CLIPSeg of the RGB view at render scale."""
    from singer_core.dynamics import DroneParams
    from singer_core.evaluation.closed_loop import EvalParams, EvalSplit, EvalTarget, EvalTask, FlightSetup, fly_trials
    from singer_core.sim import SimParams
    from singer_core.sim.rollouts import RandomizationParams

    drone = DroneParams(mass=1.144, k_th=1.144 * 9.81 / 0.41, gravity=9.81, thrust_min=0.0, thrust_max=1.0,
                        omega_max=[5.0, 5.0, 5.0], radius=0.2, physics_hz=100, control_hz=20)
    cam, p = CameraParams(16, 12, 80.0, 0.05, 50.0), params(weights)
    setup = FlightSetup(drone, cam, RenderParams(), SimParams(0.3, 2.0, 1.0), p,
                        RandomizationParams([1.0, 1.0], [1.0, 1.0], 0.0, 0.0, 0.0, 0.0, 1))
    scene = box_scene()
    task = EvalTask(scene, QUERY, np.array([2.0, 0.0, -1.0]), np.zeros(scene.num_gaussians, np.float32))  # no field
    seen: list[dict] = []

    class Hover:
        def reset(self, batch):
            return None

        def act(self, state, obs):
            seen.append({k: np.copy(v) for k, v in obs.items()})
            return state, np.tile([drone.hover_thrust, 0.0, 0.0, 0.0], (len(obs["t"]), 1))

    x0 = rollout_states(2, 1)[:, 0]
    backend = make_backend(p, QUERY, (12, 16), clipseg=model)
    eval_params = EvalParams(splits=[EvalSplit("easy", [EvalTarget("box", QUERY)])], duration_s=0.1, video_trials=0)
    fly_trials(Hover(), task, setup, eval_params, x0, np.tile([drone.mass, drone.k_th], (2, 1)), backend=backend)
    rgb = make_renderer(scene, render_camera(p, cam), RenderParams(), "cpu").render(
        torch.as_tensor(cam.world_from_camera(x0[:, :3], x0[:, 6:10]), dtype=torch.float32))
    assert rgb.rgb.shape == (2, 24, 32, 3)
    state, images, raw = backend.perceive(backend.reset(2), rgb)
    assert len(seen) == 2 and np.abs(raw).max() > 0  # the semantic field here is all zeros; CLIPSeg's logits are not
    np.testing.assert_allclose(seen[0]["semantic"], raw, rtol=1e-5, atol=1e-5)
    assert np.array_equal(seen[0]["image"], images)
