"""Semantic field: per-Gaussian similarity, clustering and query localisation on synthetic scenes."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from singer_core.errors import ConfigError, QueryError
from singer_core.scene.gaussian_scene import GaussianScene
from singer_core.semantics import (
    MiniLMEncoder,
    SemanticsParams,
    cluster_points,
    gaussian_similarity,
    label_embeddings,
    locate,
    query_embedding,
    query_scores,
)
from tests.configs import load_group

CONF = Path(__file__).resolve().parents[2] / "conf" / "semantics" / "minilm.yaml"


@pytest.fixture(scope="module")
def encoder() -> MiniLMEncoder:
    return MiniLMEncoder(device="cpu")


class CountingEncoder:
    """Wraps an encoder and records every string it is asked to encode."""

    def __init__(self, inner):
        self.inner, self.name, self.dim, self.seen = inner, inner.name, inner.dim, []

    def encode(self, texts):
        self.seen.extend(texts)
        return self.inner.encode(texts)


def box(centre, size, step=0.1) -> np.ndarray:
    """[M, 3] lattice filling an axis-aligned box (world metres)."""
    axes = [np.arange(c - s / 2, c + s / 2 + 1e-9, step) for c, s in zip(centre, size)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def make_scene(parts: list[tuple[str, np.ndarray]], name="office") -> GaussianScene:
    """A GaussianScene with one object per (label, points) part, small isotropic grey Gaussians."""
    means = np.concatenate([p for _, p in parts]).astype(np.float32)
    ids = np.concatenate([np.full(len(p), i) for i, (_, p) in enumerate(parts)]).astype(np.int32)
    n = len(means)
    return GaussianScene(
        name=name,
        means=means,
        quats=np.tile(np.array([0, 0, 0, 1], np.float32), (n, 1)),
        log_scales=np.full((n, 3), np.log(0.03), np.float32),
        opacities=np.full(n, 0.9, np.float32),
        sh=np.zeros((n, 1, 3), np.float32),
        object_ids=ids,
        objects=GaussianScene.summarise_objects(means, ids, [label for label, _ in parts]),
        bounds_min=np.array([-1.0, -3.0, -3.0]),
        bounds_max=np.array([6.0, 3.0, 0.0]),
    )


@pytest.fixture(scope="module")
def office() -> GaussianScene:
    """Office chair and desk in a room: floor at z = 0 (room above at negative z), wall at x = 5."""
    return make_scene(
        [
            ("office chair", box([1.0, 0.0, -0.5], [0.4, 0.4, 0.4])),
            ("desk", box([3.0, 0.0, -0.6], [0.8, 0.4, 0.2])),
            ("wall", box([5.0, 0.0, -1.5], [0.0, 4.0, 3.0], step=0.2)),
            ("floor", box([2.5, 0.0, 0.0], [6.0, 4.0, 0.0], step=0.2)),
        ]
    )


def test_yaml_gives_the_dataclass():
    params = load_group(SemanticsParams, CONF)
    assert isinstance(params, SemanticsParams) and params == SemanticsParams()


@pytest.mark.parametrize(
    "key, value",
    [("threshold", 1.5), ("margin", -0.1), ("negative_margin", 3.0), ("cluster_radius", 0.0), ("min_cluster_size", 0),
     ("negatives", ["wall", ""]), ("command_words", ["fly to"]), ("stop_words", [""]), ("heatmap", "both"),
     ("encoder", "bert")],
)
def test_params_are_validated(key, value):
    with pytest.raises(ConfigError, match=f"semantics.{key}"):
        SemanticsParams(**{key: value})


def test_label_embeddings_encode_each_label_once(office, encoder):
    scene = make_scene([("chair", box([0, 0, -1], [0.2] * 3)), ("chair", box([2, 0, -1], [0.2] * 3))])
    counting = CountingEncoder(encoder)
    emb = label_embeddings(scene, counting)
    assert counting.seen == ["chair"]
    assert emb.shape == (2, encoder.dim) and np.array_equal(emb[0], emb[1])


def test_gaussian_similarity_is_the_gathered_object_cosine(office, encoder):
    emb = label_embeddings(office, encoder)
    q = encoder.encode(["a chair for the office"])[0]
    sim = gaussian_similarity(office, emb, q)
    assert sim.shape == (office.num_gaussians,) and sim.dtype == np.float32
    for obj in office.objects:
        expected = float(encoder.encode([obj.label])[0] @ q)
        np.testing.assert_allclose(sim[office.object_ids == obj.id], expected, atol=1e-6)
    with pytest.raises(QueryError, match="label_embeddings"):
        gaussian_similarity(office, emb[:2], q)


@pytest.mark.parametrize(
    "query, label",
    [("office chair", "office chair"), ("a chair for the office", "office chair"), ("fly to the desk", "desk")],
)
def test_locate_finds_the_right_object(office, encoder, query, label):
    loc = locate(office, query, encoder, SemanticsParams())
    target = office.object_by_label(label)
    np.testing.assert_allclose(loc.centroid, target.centroid, atol=1e-5)
    assert loc.object_ids == [target.id] and len(loc.points) == target.num_gaussians
    assert loc.label == label and loc.scores[target.id] >= SemanticsParams().threshold
    assert loc.margin >= SemanticsParams().margin
    js = loc.to_json()
    assert js["num_points"] == target.num_gaussians and js["label"] == label


def test_negatives_suppress_the_wall_only_when_configured(office, encoder):
    with pytest.raises(QueryError, match="suppressed by semantics.negatives"):
        locate(office, "the wall", encoder, SemanticsParams())
    loc = locate(office, "the wall", encoder, SemanticsParams(negatives=[]))
    np.testing.assert_allclose(loc.centroid, office.object_by_label("wall").centroid, atol=1e-5)


def test_two_same_label_objects_pick_one_cluster(encoder):
    small, big = box([0.0, 0.0, -1.0], [0.3] * 3), box([3.0, 0.0, -1.0], [0.5] * 3)
    scene = make_scene([("chair", small), ("chair", big), ("wall", box([5, 0, -1.5], [0, 4, 3], 0.2))])
    loc = locate(scene, "the chair", encoder, SemanticsParams())
    np.testing.assert_allclose(loc.centroid, big.mean(0), atol=1e-5)  # more Gaussians: larger total
    assert loc.object_ids == [1] and loc.num_clusters == 2
    # Equal instances: the one listed first wins, whichever side of the room it stands on.
    for first, second in [([0.0, 0.0, -1.0], [3.0, 0.0, -1.0]), ([3.0, 0.0, -1.0], [0.0, 0.0, -1.0])]:
        twin = make_scene([("chair", box(first, [0.3] * 3)), ("chair", box(second, [0.3] * 3))])
        locs = [locate(twin, "the chair", encoder, SemanticsParams()) for _ in range(2)]
        np.testing.assert_allclose(locs[0].centroid, first, atol=1e-5)
        assert np.array_equal(locs[0].points, locs[1].points)


def test_no_match_lists_the_closest_labels(office, encoder):
    with pytest.raises(QueryError) as err:
        locate(office, "spaceship", encoder, SemanticsParams())
    msg = str(err.value)
    assert msg.startswith("query 'spaceship' matches nothing in scene 'office' (best label ")
    assert "< semantics.threshold 0.46); closest labels: " in msg and "lower semantics.threshold" in msg and "\n" not in msg
    for label in ("office chair", "desk"):  # the candidates; wall and floor are negatives, never targets
        assert f"{label} 0." in msg or f"{label} -0." in msg


def test_small_clusters_are_ignored(office, encoder):
    params = dataclasses.replace(SemanticsParams(), min_cluster_size=10_000)
    with pytest.raises(QueryError, match="min_cluster_size"):
        locate(office, "office chair", encoder, params)


def _exact_clusters(points, radius):
    pairs = cKDTree(points).query_pairs(radius, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
    return connected_components(g, directed=False)[1]


def _same_partition(a, b) -> bool:
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))


def test_cluster_points_agrees_with_exact_single_linkage_on_sparse_points():
    rng = np.random.default_rng(0)
    lattice = box([0, 0, 0], [4.0, 4.0, 1.0], step=0.5)
    pts = lattice[rng.random(len(lattice)) < 0.8]
    pts = pts + rng.uniform(-0.1, 0.1, pts.shape)  # neighbours 0.3-0.7 m apart: never one voxel at r = 0.35
    labels = cluster_points(pts, 0.35)
    assert _same_partition(labels, _exact_clusters(pts, 0.35))
    assert 1 < len(set(labels.tolist())) < len(pts)


def test_cluster_points_separates_dense_blobs():
    rng = np.random.default_rng(1)
    blobs = [rng.normal(c, 0.05, (2000, 3)) for c in ([0, 0, -1], [1, 0, -1], [0, 1.5, -1])]
    labels = cluster_points(np.concatenate(blobs), 0.3)
    assert len(set(labels.tolist())) == 3
    assert all(len(set(labels[i * 2000 : (i + 1) * 2000].tolist())) == 1 for i in range(3))
    assert cluster_points(np.zeros((0, 3)), 0.3).shape == (0,)


def test_query_scores_rescale_cosines_to_the_unit_interval():
    scene = _scene_for_scores()
    emb = np.eye(3, dtype=np.float32)
    q = np.array([1.0, 0.0, 0.0], np.float32)
    emb[1] = np.array([0.7, np.sqrt(1 - 0.49), 0.0], np.float32)  # cosine 0.7 with the query
    params = SemanticsParams(score_floor=0.4)
    s = query_scores(scene, emb, q, params)
    np.testing.assert_allclose(s[scene.object_ids == 0], 1.0, atol=1e-6)
    np.testing.assert_allclose(s[scene.object_ids == 1], 0.5, atol=1e-6)  # (0.7 - 0.4) / 0.6
    np.testing.assert_allclose(s[scene.object_ids == 2], 0.0, atol=1e-6)  # cosine 0 is below the floor
    with pytest.raises(ConfigError, match="semantics.score_floor"):
        SemanticsParams(score_floor=1.0)


def _scene_for_scores():
    from singer_core.scene.gaussian_scene import GaussianScene

    n = 9
    means = np.zeros((n, 3), np.float32)
    ids = (np.arange(n) % 3).astype(np.int32)
    return GaussianScene(
        name="s", means=means, quats=np.tile([0, 0, 0, 1.0], (n, 1)).astype(np.float32),
        log_scales=np.full((n, 3), -3.0, np.float32), opacities=np.full(n, 0.9, np.float32),
        sh=np.zeros((n, 1, 3), np.float32), object_ids=ids,
        objects=GaussianScene.summarise_objects(means, ids, ["a", "b", "c"]),
        bounds_min=np.array([-1.0, -1, -1]), bounds_max=np.array([1.0, 1, 0]),
    )


def test_a_paraphrase_paints_the_image_its_label_paints(office, encoder):
    """heatmap: label scores every Gaussian against the label the query resolved to; heatmap: query against the text."""
    emb, params = label_embeddings(office, encoder), SemanticsParams()
    label = query_scores(office, emb, query_embedding(encoder, "office chair", params), params)
    para = query_scores(office, emb, query_embedding(encoder, "please fly to the chair for the office", params), params)
    assert np.array_equal(para, label)
    raw = dataclasses.replace(params, heatmap="query")
    text = query_scores(office, emb, query_embedding(encoder, "please fly to the chair for the office", raw), raw)
    chair = office.object_ids == office.object_by_label("office chair").id
    assert not np.array_equal(text, label) and text[chair].max() < label[chair].max() == 1.0
    # The exact label gives the same field either way.
    assert np.array_equal(query_scores(office, emb, query_embedding(encoder, "office chair", raw), raw), label)


def test_polite_wrappers_do_not_change_what_is_located(office, encoder):
    for query in ("please fly to the desk", "could you go to the desk please", "take me to the desk now"):
        loc = locate(office, query, encoder, SemanticsParams())
        assert loc.label == "desk" and loc.scores[loc.object_ids[0]] == pytest.approx(
            float(encoder.encode(["the desk"])[0] @ encoder.encode(["desk"])[0]), abs=1e-6)


def test_near_tie_between_two_objects_fails_listing_both(encoder):
    scene = make_scene([("red chair", box([0, 0, -0.5], [0.4] * 3)), ("green chair", box([3, 0, -0.5], [0.4] * 3)),
                        ("floor", box([1.5, 0, 0], [5, 3, 0], 0.2))])
    with pytest.raises(QueryError) as err:
        locate(scene, "the chair", encoder, SemanticsParams())
    msg = str(err.value)
    assert msg.startswith("query 'the chair' is ambiguous in scene 'office': ") and "\n" not in msg
    assert "red chair 0." in msg and "green chair 0." in msg
    assert "query='red chair'" in msg or "query='green chair'" in msg
    assert locate(scene, "the green chair", encoder, SemanticsParams()).label == "green chair"
