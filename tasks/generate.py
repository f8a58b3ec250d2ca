"""Prefect tasks: thin, one per DAG stage, each with its cache key; they call `tasks.stages`, which
calls singer_core.

Prefect's cache key is the stage key, but only once the stage's output exists in the artifact
store: the store is the source of truth, Prefect's persisted result an accelerator (and the
"Cached" state in the UI). Delete artifacts/cache and everything recomputes, whatever Prefect kept.
"""

from __future__ import annotations

import dataclasses
import json
import threading

from prefect import task

from tasks import stages as S
from tasks.store import StageStore


def _cached_when_done(stage: str, key_of):
    def key_fn(_ctx, params: dict) -> str | None:
        key = key_of(params)
        return f"{stage}-{key}" if StageStore(params["artifacts"]).done(stage, key) else None

    return key_fn


_ENCODERS: dict[str, object] = {}
_ENCODER_LOCK = threading.Lock()


def _encoder(semantics):
    """One text encoder per worker process and semantics config (loading MiniLM takes seconds)."""
    from singer_core.semantics import make_encoder

    key = json.dumps(dataclasses.asdict(semantics), sort_keys=True)
    with _ENCODER_LOCK:
        if key not in _ENCODERS:
            _ENCODERS[key] = make_encoder(semantics, "cpu")
        return _ENCODERS[key]


_CLIPSEG: dict[tuple[str, str], object] = {}


def _clipseg(inputs, device: str):
    """One loaded CLIPSeg checkpoint per worker process, weights content and device (perception=clipseg):
    loading it takes seconds and would otherwise repeat for every rollout batch. None for the semantic field."""
    perception = inputs.perception
    if perception.backend != "clipseg":
        return None
    from singer_core.perception.clipseg import load_clipseg

    dev = "cpu" if perception.clipseg.engine == "onnx" else device  # onnx runs the images; torch only encodes the query
    key = (inputs.weights_digest, dev)
    with _ENCODER_LOCK:
        if key not in _CLIPSEG:
            _CLIPSEG[key] = load_clipseg(perception.clipseg.weights, dev, inputs.weights_digest)
        return _CLIPSEG[key]


@task(name="scene build", cache_key_fn=_cached_when_done("scene", lambda p: S.scene_key(p["spec"])))
def scene_task(artifacts: str, spec) -> dict:
    return S.run_scene(StageStore(artifacts), spec)


@task(name="locate centroid",
      cache_key_fn=_cached_when_done("centroid", lambda p: S.centroid_key(p["scene"], p["query"], p["semantics"])))
def centroid_task(artifacts: str, scene: str, query: str, semantics) -> dict:
    return S.run_centroid(StageStore(artifacts), scene, query, semantics, encoder=_encoder(semantics))


@task(name="RRT* tree", cache_key_fn=_cached_when_done("tree", lambda p: S.tree_key(p["scene"], p["centroid"], p["inputs"])))
def tree_task(artifacts: str, scene: str, centroid: str, inputs) -> dict:
    return S.run_tree(StageStore(artifacts), scene, centroid, inputs)


@task(name="branches + trajectories", cache_key_fn=_cached_when_done(
    "trajectories", lambda p: S.trajectories_key(p["scene"], p["centroid"], p["tree"], p["inputs"])))
def trajectories_task(artifacts: str, scene: str, centroid: str, tree: str, inputs) -> dict:
    return S.run_trajectories(StageStore(artifacts), scene, centroid, tree, inputs)


@task(name="rollout batch", cache_key_fn=_cached_when_done(
    "rollouts", lambda p: S.rollouts_key(p["scene"], p["trajectories"], p["inputs"], p["branches"])))
def rollouts_task(artifacts: str, scene: str, trajectories: str, inputs, branches: list[int]) -> dict:
    return S.run_rollouts(StageStore(artifacts), scene, trajectories, inputs, branches)


@task(name="render + perceive", cache_key_fn=_cached_when_done(
    "perceive", lambda p: S.perceive_key(p["scene"], p["centroid"], p["rollouts"], p["inputs"])))
def perceive_task(artifacts: str, scene: str, centroid: str, rollouts: str, inputs, device: str,
                  threads: int = 1) -> dict:
    store = StageStore(artifacts)
    done = store.done("perceive", S.perceive_key(scene, centroid, rollouts, inputs))
    return S.run_perceive(store, scene, centroid, rollouts, inputs, device, threads,
                          clipseg=None if done else _clipseg(inputs, device))


@task(name="shard write", cache_key_fn=_cached_when_done(
    "shard", lambda p: S.shard_key(p["rollouts"], p["perceive"], p["dataset"], p["ids"])))
def shard_task(artifacts: str, rollouts: str, perceive: str, dataset, ids: dict, action_low, action_high) -> dict:
    return S.run_shard(StageStore(artifacts), rollouts, perceive, dataset, ids, action_low, action_high)


@task(name="dataset manifest", cache_key_fn=_cached_when_done("dataset", lambda p: S.dataset_key(p["shards"], p["dataset"])))
def dataset_task(artifacts: str, shards: list[str], dataset, config: dict) -> dict:
    return S.run_dataset(StageStore(artifacts), shards, dataset, config)
