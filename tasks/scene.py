"""Scene and semantics stages: build each scene once per spec, then locate each query's centroid in it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from singer_core.once import once_per_key
from singer_core.scene import GaussianScene, build_scene
from singer_core.scene.spec import SceneParams
from singer_core.semantics import SemanticsParams, label_embeddings, locate, make_encoder, query_scores
from singer_core.semantics.field import query_embedding
from tasks.stage import Node, Stage, StageContext, drop, node, run_stage
from tasks.store import to_jsonable


# --- scene (per spec) ----------------------------------------------------------------------------
def _scene_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    scene = build_scene(n.inputs)
    scene.save(tmp / "scene.npz")
    return {"name": scene.name, "gaussians": scene.num_gaussians, "labels": sorted(set(scene.labels))}


SCENE = Stage("scene", "scene build", "1", "scene", "the scene spec (conf/scene/<name>.yaml)", {}, _scene_body)


def scene_node(spec: SceneParams) -> Node:
    return node(SCENE, spec, spec.name)


def load_scene(folder: Path) -> GaussianScene:
    """The built scene in a scene stage's output folder."""
    return GaussianScene.load(Path(folder) / "scene.npz")


def get_scene(spec: SceneParams, ctx: StageContext) -> GaussianScene:
    """The built scene for `spec`, from the store (built and published first if absent): `singer render`,
    `singer scenes`, evaluation and generation share one cache entry per spec."""
    n = scene_node(spec)
    run_stage(n, ctx)
    return load_scene(ctx.store.path(SCENE.name, n.key))


# --- centroid (per scene x query) ----------------------------------------------------------------
def text_encoder(semantics: SemanticsParams):
    """One text encoder per process and semantics config: loading MiniLM takes seconds and would otherwise repeat
    for every centroid and evaluation split. Cached on the config's content (its JSON), not on the object."""
    return _encoder(json.dumps(to_jsonable(semantics), sort_keys=True))


@once_per_key(maxsize=4)
def _encoder(content: str):
    return make_encoder(SemanticsParams(**json.loads(content)), "cpu")


def _centroid_body(ctx: StageContext, n: Node, tmp: Path) -> dict:
    query, semantics = n.inputs["query"], n.inputs["semantics"]
    sc = load_scene(ctx.input(n, "scene"))
    enc = text_encoder(semantics)
    emb = label_embeddings(sc, enc)
    loc = locate(sc, query, enc, semantics, label_emb=emb)
    scores = query_scores(sc, emb, query_embedding(enc, query, semantics), semantics, label=loc.label)
    np.save(tmp / "scores.npy", scores)
    info = {"query": query, "label": loc.label, "margin": loc.to_json()["margin"], "centroid": loc.centroid.tolist(),
            "points": int(len(loc.points)), "objects": [sc.objects[i].label for i in loc.object_ids]}
    (tmp / "centroid.json").write_text(json.dumps(info, indent=1))
    return info


def _centroid_slice(inputs: dict) -> dict:
    """The query and the semantics config; with a text encoder read from a folder (semantics=clip), the folder's
    content digest instead of its path, as the perceive stage does for CLIPSeg."""
    if not inputs.get("encoder_digest"):
        return {"query": inputs["query"], "semantics": inputs["semantics"]}
    return {"query": inputs["query"], "semantics": drop(inputs["semantics"], "model_dir"),
            "encoder_digest": inputs["encoder_digest"]}


CENTROID = Stage("centroid", "locate centroid", "3", "scene", "query, semantics (an encoder folder by its content)",
                 {"scene": "scene"}, _centroid_body, _centroid_slice)


def encoder_digest(semantics: SemanticsParams) -> str:
    """The content digest of the text encoder's folder when it is read from one the user names (semantics=clip);
    "" for the packaged MiniLM. Checks the folder before any work."""
    if semantics.encoder != "clip":
        return ""
    from singer_core.perception.clipseg import check_weights, folder_digest

    return folder_digest(check_weights(semantics.model_dir or ""))


def centroid_node(scene: Node, query: str, semantics: SemanticsParams, encoder_digest: str = "") -> Node:
    """encoder_digest: from `encoder_digest` (computed once per plan)."""
    inputs = {"query": query, "semantics": semantics, "encoder_digest": encoder_digest}
    return node(CENTROID, inputs, f"{scene.label} / {query}", scene=scene)


def load_centroid(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """(centroid [3] world m, per-Gaussian query scores [N]) of a centroid stage's output folder."""
    folder = Path(folder)
    return np.array(json.loads((folder / "centroid.json").read_text())["centroid"]), np.load(folder / "scores.npy")


def centroid_query(folder: Path) -> str:
    return json.loads((Path(folder) / "centroid.json").read_text())["query"]
