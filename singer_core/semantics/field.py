"""The semantic field: per-Gaussian query similarity and the query's 3D centroid.

Every Gaussian carries its object's label (``scene.object_ids`` into ``scene.objects``), so the field
is cheap: each label is embedded once per scene, a query once, and the per-Gaussian similarity is a
gather of per-object cosines. ``locate`` turns the query into the goal point the RRT* tree is rooted at:
the decision rule (`decide`) ranks the scene's labels and picks one or fails with one line; that label's
Gaussians are clustered in space and the mean of the best cluster is the goal. ``query_scores`` is the
per-Gaussian score the renderer splats as the semantic channel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from singer_core.errors import QueryError
from singer_core.scene.gaussian_scene import GaussianScene
from singer_core.semantics.decide import Decision, candidate_labels, content_tokens, decide, query_core
from singer_core.semantics.encoder import TextEncoder
from singer_core.semantics.lexicon import Lexicon, load_lexicon, resolve_lexicon
from singer_core.semantics.params import ENCODERS, SemanticsParams

# SemanticsParams re-exported: flows/config imports it here
__all__ = ["BASIC_COLOURS", "ENCODERS", "Localisation", "SemanticsParams", "cluster_points", "colour_names",
           "gaussian_similarity", "label_cosines", "label_embeddings", "locate", "query_embedding", "query_scores",
           "resolve", "sense_ranker"]


@dataclass(frozen=True)
class Localisation:
    """Where a query is in a scene.

    query: the query text
    centroid: [3] world metres, mean of ``points``
    points: [M, 3] world metres, means of the Gaussians in the chosen cluster
    object_ids: objects with Gaussians in the chosen cluster (all carry ``label``), lowest id first
    scores: object id -> cosine(query, label) for those objects
    cluster_score: total similarity of the chosen cluster (sum over its Gaussians)
    num_clusters: clusters of at least min_cluster_size Gaussians of the label that competed
    label: the scene label the query resolved to
    margin: its cosine lead over the runner-up label (inf when it is the scene's only candidate)
    """

    query: str
    centroid: np.ndarray
    points: np.ndarray
    object_ids: list[int]
    scores: dict[int, float]
    cluster_score: float
    num_clusters: int
    label: str = ""
    margin: float = float("inf")

    def to_json(self) -> dict:
        """Small JSON-able summary (no point array) for manifests and logs."""
        return {
            "query": self.query,
            "label": self.label,
            "margin": float(self.margin) if math.isfinite(self.margin) else None,
            "centroid": [float(v) for v in self.centroid],
            "num_points": int(len(self.points)),
            "object_ids": [int(i) for i in self.object_ids],
            "scores": {str(k): float(v) for k, v in self.scores.items()},
            "cluster_score": float(self.cluster_score),
            "num_clusters": int(self.num_clusters),
        }


# --- the field ------------------------------------------------------------------------------------
def label_embeddings(scene: GaussianScene, encoder: TextEncoder) -> np.ndarray:
    """[num_objects, D] float32: each object's label embedded (each distinct label encoded once)."""
    labels = scene.labels
    unique = list(dict.fromkeys(labels))
    if not unique:
        return np.zeros((0, encoder.dim), dtype=np.float32)
    emb = np.asarray(encoder.encode(unique), dtype=np.float32)
    row = {label: i for i, label in enumerate(unique)}
    return emb[[row[label] for label in labels]]


def query_embedding(encoder: TextEncoder, query: str, params: SemanticsParams) -> np.ndarray:
    """[D] unit embedding of what the query names: its `query_core` (command words stripped from the ends)."""
    return encoder.encode([query_core(query, params)])[0]


def gaussian_similarity(scene: GaussianScene, label_emb: np.ndarray, query_emb: np.ndarray) -> np.ndarray:
    """[N] float32 cosine between the query and each Gaussian's object label.

    label_emb: [num_objects, D] unit rows from ``label_embeddings``; query_emb: [D] or [1, D] unit.
    """
    q = np.asarray(query_emb, dtype=np.float32).reshape(-1)
    label_emb = np.asarray(label_emb, dtype=np.float32)
    if label_emb.ndim != 2 or label_emb.shape[0] != len(scene.objects) or label_emb.shape[1] != q.shape[0]:
        raise QueryError(
            f"scene '{scene.name}': label embeddings of shape {label_emb.shape} do not fit {len(scene.objects)} "
            f"objects and a {q.shape[0]}-d query; recompute them with label_embeddings(scene, encoder)"
        )
    return (label_emb @ q).astype(np.float32)[scene.object_ids]


def _anchor(scene: GaussianScene, label_emb: np.ndarray, query_emb: np.ndarray, params: SemanticsParams,
            label: str | None) -> np.ndarray:
    """heatmap "label": the embedding of ``label`` (the label `locate` resolved the query to) or, without one, of
    the candidate label closest to the query; "query" (or no candidate label): the query's own embedding."""
    q = np.asarray(query_emb, dtype=np.float32).reshape(-1)
    if params.heatmap == "query":
        return q
    emb = np.asarray(label_emb, dtype=np.float32)
    if label is not None:
        ids = [o.id for o in scene.objects if o.label == label]
        if not ids:
            raise QueryError(f"scene '{scene.name}' has no object labelled '{label}' to paint the semantic field of; "
                             "pass the label `locate` returned (Localisation.label)")
        return emb[ids[0]]
    cands = set(candidate_labels(scene.labels, params))
    ids = [o.id for o in scene.objects if o.label in cands]
    if not ids:
        return q
    sims = emb[ids] @ q
    return emb[ids[int(np.argmax(sims))]]


def query_scores(
    scene: GaussianScene, label_emb: np.ndarray, query_emb: np.ndarray, params: SemanticsParams,
    label: str | None = None,
) -> np.ndarray:
    """[N] float32 per-Gaussian score in [0, 1] that the renderer splats as the semantic field.

    With ``heatmap: label`` the score measures each label against the label the query resolved to (``label``,
    i.e. `Localisation.label`; without it, the label closest to ``query_emb``), so "the couch" paints exactly the
    image "grey sofa" paints (the policy learns from label queries and sees paraphrases at run time); pass
    ``label`` whenever the query was located: with ``semantics.lexicon`` the resolved label need not be the one
    closest to the query's own embedding ("settee" -> "sofa"). ``heatmap: query`` measures against the query
    text itself. Either cosine is rescaled so ``score_floor`` maps to 0 and 1 stays 1: raw MiniLM cosines of
    unrelated labels are 0.2-0.5, which would paint every wall and floor half-hot. query_emb: from
    `query_embedding`.
    """
    sim = gaussian_similarity(scene, label_emb, _anchor(scene, label_emb, query_emb, params, label))
    lo = np.float32(params.score_floor)
    return np.clip((sim - lo) / (np.float32(1.0) - lo), 0.0, 1.0).astype(np.float32)


def cluster_points(points: np.ndarray, radius: float) -> np.ndarray:
    """Single-linkage clusters at ``radius``: points [M, 3] metres -> [M] int64 cluster labels.

    Dense splats have thousands of Gaussians within a few centimetres of each other, so linking
    every close pair would cost O(M * neighbours) memory. Points are first pooled into voxels of
    side radius / sqrt(3) (any two points in one voxel are within radius, so pooling merges only
    what single linkage merges anyway); voxel means closer than radius are then linked with a
    cKDTree and the links' connected components are the clusters. Isolated points stay exact;
    only gaps within a few centimetres of ``radius`` between two dense voxels are approximate.
    Labels are deterministic (voxel order, then scipy's component numbering).
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return np.zeros(0, dtype=np.int64)
    side = radius / math.sqrt(3.0)
    keys = np.floor((points - points.min(axis=0)) / side).astype(np.int64)
    _, voxel = np.unique(keys, axis=0, return_inverse=True)
    voxel = voxel.reshape(-1)
    nv = int(voxel.max()) + 1
    counts = np.bincount(voxel, minlength=nv).astype(np.float64)
    centres = np.stack([np.bincount(voxel, weights=points[:, k], minlength=nv) for k in range(3)], axis=1)
    centres /= counts[:, None]
    pairs = cKDTree(centres).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(nv, nv))
    _, comp = connected_components(graph, directed=False)
    return comp[voxel].astype(np.int64)


# --- localisation ----------------------------------------------------------------------------------
def _lexicon(params: SemanticsParams) -> Lexicon | None:
    params = resolve_lexicon(params)  # "auto" outside a composed config (tests, scripts)
    return load_lexicon(params.lexicon_dir) if params.lexicon == "wordnet" else None


# Basic colour terms (Berlin & Kay's eleven) at a typical rgb each: the name an object's own Gaussians carry.
BASIC_COLOURS = {"black": (0.05, 0.05, 0.05), "white": (0.92, 0.92, 0.92), "grey": (0.5, 0.5, 0.5),
                 "red": (0.75, 0.12, 0.1), "green": (0.2, 0.55, 0.25), "blue": (0.15, 0.3, 0.7),
                 "yellow": (0.9, 0.8, 0.15), "orange": (0.9, 0.5, 0.1), "brown": (0.5, 0.33, 0.18),
                 "pink": (0.95, 0.6, 0.7), "purple": (0.5, 0.2, 0.6)}
_SH_C0 = 0.28209479177387814  # degree-0 spherical-harmonic constant: rgb = 0.5 + C0 * sh_dc


def colour_names(scene: GaussianScene, share: float) -> dict[str, str]:
    """label -> the basic colour term most of its Gaussians are nearest to, where at least ``share`` of them are
    (every object of the label agreeing); labels already holding a colour term, or of mixed colour, get none.
    "office chair" in the office is mostly blue: "the blue office chair" names it, the black one is another."""
    if share > 1.0:
        return {}
    pal = np.array(list(BASIC_COLOURS.values()), dtype=np.float32)
    names = list(BASIC_COLOURS)
    rgb = np.clip(0.5 + _SH_C0 * np.asarray(scene.sh, dtype=np.float32)[:, 0, :], 0.0, 1.0)
    nearest = ((rgb[:, None, :] - pal[None]) ** 2).sum(-1).argmin(1)
    found: dict[str, set[str]] = {}
    for o in scene.objects:
        m = scene.object_ids == o.id
        if not m.any():
            continue
        counts = np.bincount(nearest[m], minlength=len(names))
        k = int(counts.argmax())
        found.setdefault(o.label, set()).add(names[k] if counts[k] >= share * m.sum() else "")
    out = {}
    for label, cs in found.items():
        if len(cs) == 1 and "" not in cs and not set(label.lower().split()) & (set(BASIC_COLOURS) | {"gray"}):
            out[label] = next(iter(cs))
    return out


def sense_ranker(encoder: TextEncoder):
    """rank(phrase, senses): the senses ordered by the cosine of their description to the phrase, best first
    (stable: WordNet's frequency order breaks ties). The phrase's modifiers are the context that picks a sense."""

    def rank(phrase: str, senses: list) -> list:
        sims = encoder.encode([s.describe() for s in senses]) @ encoder.encode([phrase])[0]
        return [senses[i] for i in sorted(range(len(senses)), key=lambda i: -float(sims[i]))]

    return rank


def _max_cos(a: np.ndarray, b: np.ndarray) -> float:
    return float((a @ b.T).max()) if len(a) and len(b) else float("-inf")


def label_cosines(scene: GaussianScene, query: str, encoder: TextEncoder, params: SemanticsParams,
                  label_emb: np.ndarray | None = None) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(candidate labels, [L] cosine of each to the query, [len(negatives)] cosine of each negative prompt).

    Without a lexicon a cosine is that of the query's core and the label. With ``semantics.lexicon: wordnet``
    both sides are also phrased in WordNet's words (`Lexicon.phrasings`, each noun in the sense whose description
    fits the phrase best): a label scores the best cosine between any phrasing of the query and any of the label
    when that reaches ``synonym_match`` (synonyms name the same thing: "dustbin" ~ "trash can"); a
    phrasing that names the other side's direct hypernym counts only when it says it nearly verbatim (cosine >=
    ``hypernym_match``: "easy chair" -> "armchair", not "kitchen appliance" ~ "fridge"), ``hypernym_discount``
    below a synonym. A label whose Gaussians are mostly one basic colour (`colour_names`) is also phrased with it
    ("blue office chair"). A negative prompt scores its best cosine to any phrasing of the query.
    """
    if label_emb is None:
        label_emb = label_embeddings(scene, encoder)
    labels = candidate_labels(scene.labels, params)
    first: dict[str, int] = {}
    for o in scene.objects:
        first.setdefault(o.label, o.id)
    q = query_embedding(encoder, query, params)
    rows = np.asarray(label_emb, dtype=np.float32)[[first[lab] for lab in labels]] if labels else np.zeros((0, len(q)))
    neg_emb = encoder.encode(list(params.negatives)) if params.negatives else np.zeros((0, len(q)), dtype=np.float32)
    lex = _lexicon(params)
    if lex is None:
        return labels, (rows @ q if labels else np.zeros(0)), (neg_emb @ q if len(neg_emb) else np.zeros(0))
    core = query_core(query, params)
    rank = sense_ranker(encoder)

    def phrase(text: str) -> tuple[list[str], list[str]]:
        return lex.phrasings(content_tokens(text, params), params.lexicon_senses, params.lexicon_candidates, rank)

    q_syn, q_hyp = phrase(core)
    qs = np.concatenate([q[None], encoder.encode(q_syn)]) if q_syn else q[None]
    qh = encoder.encode(q_hyp)
    colours = colour_names(scene, params.colour_share)
    cos = np.empty(len(labels))
    for i, lab in enumerate(labels):
        l_syn, l_hyp = phrase(lab)
        if lab in colours:
            l_syn = [f"{colours[lab]} {lab}", *l_syn]
        ls = np.concatenate([rows[i][None], encoder.encode(l_syn)]) if l_syn else rows[i][None]
        h = max(_max_cos(qh, ls), _max_cos(qs, encoder.encode(l_hyp)))
        own = float(rows[i] @ q)
        s = _max_cos(qs, ls)
        s = s if s >= params.synonym_match else own
        cos[i] = max(s, h - params.hypernym_discount) if h >= params.hypernym_match else s
    neg = (qs @ neg_emb.T).max(axis=0) if len(neg_emb) else np.zeros(0)
    return labels, cos, neg


def resolve(scene: GaussianScene, query: str, encoder: TextEncoder, params: SemanticsParams,
            label_emb: np.ndarray | None = None) -> Decision:
    """The label ``query`` names in ``scene`` (`decide` over the scene's candidate labels), or QueryError."""
    if not isinstance(query, str) or not query.strip():
        raise QueryError(f"scene '{scene.name}': query must be a non-empty string, got {query!r}")
    labels, cos, neg = label_cosines(scene, query, encoder, params, label_emb)
    return decide(query, scene.name, labels, cos, neg, params)


def locate(
    scene: GaussianScene,
    query: str,
    encoder: TextEncoder,
    params: SemanticsParams,
    label_emb: np.ndarray | None = None,
) -> Localisation:
    """Centroid of the object ``query`` names; raises QueryError (one line) when it names none or several.

    label_emb: [num_objects, D] from ``label_embeddings`` when the caller already has it.

    `resolve` picks one label. Its Gaussians are clustered (``cluster_points``); clusters smaller than
    min_cluster_size are dropped; the cluster with the most Gaussians (largest total similarity) wins. When
    two objects carry the same label (two chairs) the one with more Gaussians wins, and an exact tie goes
    to the cluster holding the lowest Gaussian index (the object listed first): deterministic, and the
    caller who wants a particular instance should give it a distinct label.
    """
    if label_emb is None:
        label_emb = label_embeddings(scene, encoder)
    d = resolve(scene, query, encoder, params, label_emb)
    ids = np.array([o.id for o in scene.objects if o.label == d.label], dtype=np.int64)
    idx = np.flatnonzero(np.isin(scene.object_ids, ids))
    comp = cluster_points(scene.means[idx], params.cluster_radius)
    nc = int(comp.max()) + 1 if len(idx) else 0
    size = np.bincount(comp, minlength=nc)
    total = size.astype(np.float64) * d.cosine
    first = np.full(nc, np.iinfo(np.int64).max, dtype=np.int64)
    np.minimum.at(first, comp, idx)
    valid = np.flatnonzero(size >= params.min_cluster_size)
    if len(valid) == 0:
        raise QueryError(
            f"query '{query}' in scene '{scene.name}' names '{d.label}', but its {len(idx)} Gaussians form no cluster of "
            f"at least semantics.min_cluster_size={params.min_cluster_size} within cluster_radius={params.cluster_radius} m; "
            "lower min_cluster_size or raise cluster_radius"
        )
    best = sorted(valid.tolist(), key=lambda c: (-int(size[c]), int(first[c])))[0]
    members = idx[comp == best]
    points = scene.means[members].astype(np.float64)
    object_ids = sorted(int(i) for i in np.unique(scene.object_ids[members]))
    return Localisation(
        query=query,
        centroid=points.mean(axis=0),
        points=points,
        object_ids=object_ids,
        scores={i: d.cosine for i in object_ids},
        cluster_score=float(total[best]),
        num_clusters=len(valid),
        label=d.label,
        margin=d.margin,
    )
