"""The shard stage: render + perceive each rollout batch and write it as one Zarr part (per rollout batch)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from singer_core.data import DatasetParams, ShardWriter
from singer_core.errors import SingerError
from singer_core.once import once_per_key
from singer_core.perception.params import PerceptionParams
from singer_core.render import RenderParams, make_renderer
from singer_core.render.camera import CameraParams
from tasks.planning import stable_id
from tasks.rollouts import load_rollouts
from tasks.scene import centroid_query, load_centroid, load_scene
from tasks.stage import Node, Stage, StageContext, drop, node


# --- perception inputs (checked and fingerprinted once per plan) ----------------------------------
def clipseg_onnx_path(perception: PerceptionParams, artifacts: str | Path) -> Path:
    """perception.clipseg.onnx, or <artifacts>/perception/clipseg.onnx when it is empty."""
    path = perception.clipseg.onnx if perception.clipseg else ""
    return Path(path) if path else Path(artifacts) / "perception" / "clipseg.onnx"


def perceive_inputs(camera: CameraParams, render: RenderParams, perception: PerceptionParams,
                    artifacts: str | Path) -> dict:
    """The perception part of the shard stage's inputs. For CLIPSeg this checks the weights folder (and the ONNX export for
    engine=onnx) before any work and fingerprints their content once per plan: the key follows the content
    (weights_digest, onnx_digest), not the folders' paths."""
    inputs = {"camera": camera, "render": render, "perception": perception, "weights_digest": "", "onnx_digest": ""}
    if perception.backend != "clipseg":
        return inputs
    from singer_core.perception.clipseg import check_weights, folder_digest
    from singer_core.perception.clipseg_onnx import check_onnx, file_digest

    c = perception.clipseg
    inputs["weights_digest"] = folder_digest(check_weights(c.weights))
    if c.engine == "onnx":
        onnx = clipseg_onnx_path(perception, artifacts)
        inputs["onnx_digest"] = file_digest(check_onnx(onnx))
        c = dataclasses.replace(c, onnx=str(onnx))
    return {**inputs, "perception": dataclasses.replace(perception, clipseg=c)}


def _perceive_slice(inputs: dict) -> dict:
    """Semantic field: camera, render and normaliser. CLIPSeg adds what changes its numbers — the weights'
    and export's content, engine, score, render scale — and leaves out where files live and batch sizes."""
    p: PerceptionParams = inputs["perception"]
    # The rate changes the data only when data generation perceives at it (data_at_rate); off, both stay out, so
    # the shards keep the keys they had before the option existed.
    perception = drop(p, "clipseg") if p.data_at_rate else drop(p, "rate_hz", "clipseg", "data_at_rate")
    if p.backend == "clipseg":
        c = p.clipseg
        what = {"engine": c.engine, "score": c.score, "render_scale": c.render_scale,
                "weights_digest": inputs["weights_digest"]}
        if c.engine == "onnx":
            what |= {"onnx_dtype": c.onnx_dtype, "onnx_digest": inputs["onnx_digest"]}
        perception["clipseg"] = what
    return {"camera": inputs["camera"], "render": drop(inputs["render"], "max_batch"), "perception": perception}


@once_per_key(maxsize=2)
def clipseg_model(weights: str, digest: str, device: str):
    """One loaded CLIPSeg checkpoint per process, weights content and device: loading takes seconds and would
    otherwise repeat for every rollout batch."""
    from singer_core.perception.clipseg import load_clipseg

    return load_clipseg(weights, device, digest)


def _rollouts_folder(ctx: StageContext, n: Node) -> Path:
    """The folder of the rollout batch this shard reads: the expert's `rollouts` stage or any other stage that
    writes the same `rollouts.npz` (a DAgger round); the node records which (`rollouts_stage`)."""
    return ctx.store.path(n.inputs["rollouts_stage"], n.upstream["rollouts"])


def _perceive(ctx: StageContext, n: Node, states: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Render + perceive states [R, T, 10] at times t [T]: images [R, T, 3, H, W] uint8 and semantic [R, T, H, W]
    float32; with perception.data_at_rate only the steps the on-board clock perceives are rendered, the others hold.

    CLIPSeg frames are RGB renders at `render_camera`'s resolution; the semantic field renders the query's
    similarity channel. ctx.threads pins torch's CPU threads while rendering: more threads than free cores
    makes CPU splatting 10-50x slower."""
    import torch  # here, not at the top: planning (`singer status`) imports this module without torch

    from singer_core.perception.factory import make_backend, onboard_steps, perceive_sequences, render_camera
    from singer_core.threads import torch_threads

    inp = n.inputs
    camera, perception = inp["camera"], inp["perception"]
    sc = load_scene(ctx.input(n, "scene"))
    _, scores = load_centroid(ctx.input(n, "centroid"))
    renderer = make_renderer(sc, render_camera(perception, camera), inp["render"], ctx.device)
    clipseg = None
    if perception.backend == "clipseg":  # onnx runs the images; torch only encodes the query
        dev = "cpu" if perception.clipseg.engine == "onnx" else ctx.device
        clipseg = clipseg_model(perception.clipseg.weights, inp["weights_digest"], dev)
    backend = make_backend(perception, centroid_query(ctx.input(n, "centroid")), (camera.height, camera.width),
                           ctx.device, clipseg=clipseg, weights_digest=inp["weights_digest"])
    sim = torch.as_tensor(scores, dtype=torch.float32, device=str(getattr(renderer, "device", ctx.device)))
    with torch_threads(ctx.threads):
        due = onboard_steps(t, perception.rate_hz) if perception.data_at_rate else None
        return perceive_sequences(backend, renderer, camera, states, sim, due=due)


def _shard_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    """Render + perceive one rollout batch and write it as one Zarr part (`staging/part-000000`): the perceived
    frames are stored once, compressed, in the shard. ids: {"scene": name, "query": text}; ids in the arrays are
    stable hashes of those names; source: 0 for expert rollouts, k for DAgger round k."""
    ids, dataset = n.inputs["ids"], n.inputs["dataset"]
    ro = load_rollouts(_rollouts_folder(ctx, n))
    r, t = ro["states"].shape[:2]
    if r == 0:
        return {"samples": 0}
    images, semantic = _perceive(ctx, n, ro["states"].astype(np.float64), ro["t"])
    sid, qid = stable_id("scene", ids["scene"]), stable_id("query", ids["query"])
    rep = lambda a: np.repeat(np.asarray(a, np.int32), t)  # noqa: E731 - per-rollout id -> per-sample
    batch = {
        "image": images.reshape(r * t, *images.shape[2:]),
        "semantic": semantic.reshape(r * t, *semantic.shape[2:]),
        "state": ro["states"].reshape(r * t, -1),
        "action": ro["actions"].reshape(r * t, -1),
        "theta": np.repeat(ro["theta"], t, axis=0),
        "t": np.tile(ro["t"], r),
        "scene_id": np.full(r * t, sid, np.int32),
        "query_id": np.full(r * t, qid, np.int32),
        "tree_id": np.full(r * t, stable_id("tree", ids["scene"], ids["query"]), np.int32),
        "branch_id": rep(ro["branch_ids"]),
        "rollout_id": rep(ro["rollout_ids"]),
        "source": np.full(r * t, n.inputs["source"], np.int32),
    }
    ShardWriter(tmp / "staging", dataset, n.inputs["action_low"], n.inputs["action_high"]).write(
        0, batch, scenes={sid: ids["scene"]}, queries={qid: ids["query"]})
    return {"samples": r * t, "windows": r, "frames": r * t}


def _shard_slice(inputs: dict) -> dict:
    """The perceive slice (`_perceive_slice`), the dataset layout and the target's names; the source only when it
    is nonzero (a DAgger round), so expert shards keep one key whatever feeds DAgger. The action bounds are the
    drone's, checked only; which stage wrote the rollouts is in the upstream key already."""
    out = {**_perceive_slice(inputs), "dataset": inputs["dataset"], "ids": inputs["ids"]}
    if inputs["source"]:
        out["source"] = inputs["source"]
    return out


SHARD = Stage("shard", "render + perceive + shard", "4", "perception",
              "camera, render (without max_batch), perception (rate_hz only with data_at_rate; CLIPSeg: weights and "
              "export content), "
              "dataset, the target's scene and query names, source (a DAgger round; only when nonzero)",
              {"scene": "scene", "centroid": "centroid", "rollouts": "rollouts"}, _shard_body, _shard_slice)
# shard 2: parts record their action bounds (checked again by `singer verify`)
# shard 3: renders + perceives itself (the perceive stage is folded in) and writes the `source` array
# shard 4: image and semantic one window per file (no sharding codec), so the dataset stage links them


def shard_node(scene: Node, centroid: Node, rollouts: Node, perceive_in: dict, dataset: DatasetParams,
               scene_name: str, query: str, action_low: list[float], action_high: list[float], source: int = 0,
               label: str | None = None) -> Node:
    """One shard of a rollout batch. perceive_in: from `perceive_inputs` (computed once per plan: it fingerprints
    CLIPSeg weights); rollouts: any stage whose output folder holds `rollouts.npz` (`tasks.rollouts.load_rollouts`);
    source: 0 for expert rollouts, k for DAgger round k."""
    if int(source) < 0:
        raise SingerError(f"shard source must be >= 0 (0 = expert, k = DAgger round k), got {source}; a bug in the plan")
    inputs = {**perceive_in, "dataset": dataset, "ids": {"scene": scene_name, "query": query},
              "action_low": list(action_low), "action_high": list(action_high), "source": int(source),
              "rollouts_stage": rollouts.name}
    return node(SHARD, inputs, rollouts.label if label is None else label, scene=scene, centroid=centroid,
                rollouts=rollouts)
