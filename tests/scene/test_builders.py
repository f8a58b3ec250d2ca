"""Procedural scenes: shipped configs load and build, determinism, geometry invariants, free space, errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from omegaconf import OmegaConf
from scipy import ndimage
from scipy.spatial import cKDTree

from singer_core.errors import ConfigError
from singer_core.geometry import quat_to_rotmat
from singer_core.scene import (
    STRUCTURE_LABELS,
    TEMPLATES,
    ObjectParams,
    SceneParams,
    area_extent,
    build_object,
    build_scene,
    object_parts,
    parts_bbox,
)
from singer_core.scene.primitives import sample_box, sample_cylinder, sample_ellipsoid, surfel_frames, texture_colors
from singer_core.scene.spec import TEXTURES
from tests.configs import load_group, scene_spec

CONF = Path(__file__).resolve().parents[2] / "conf" / "scene"
SHIPPED = sorted(p.stem for p in CONF.glob("*.yaml"))

try:
    import singer_core.scene.ply  # noqa: F401

    HAS_PLY = True
except ImportError:
    HAS_PLY = False


def _uses_asset(spec: SceneParams) -> bool:
    return any(o.asset is not None for o in spec.objects)


def load(name: str) -> SceneParams:
    """The factory's own loader (flows.config.load_scene_spec: Hydra's structured merge)."""
    spec = scene_spec(name)
    assert isinstance(spec, SceneParams)
    return spec


@pytest.fixture(scope="module")
def built() -> dict:
    out = {}
    for name in SHIPPED:
        spec = load(name)
        if _uses_asset(spec) and not HAS_PLY:
            continue
        out[name] = (spec, build_scene(spec))
    return out


def test_ships_the_promised_scenes():
    assert {"office", "living_room", "warehouse", "park", "courtyard", "donut_kitchen"} <= set(SHIPPED)
    kinds = {name: load(name).kind for name in SHIPPED}
    assert kinds["park"] == kinds["courtyard"] == "outdoor" and kinds["office"] == kinds["donut_kitchen"] == "indoor"


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scene_builds_within_budget(name, built):
    if name not in built:
        pytest.skip("scene uses a PLY asset and singer_core.scene.ply is not importable")
    spec, scene = built[name]
    assert 10_000 <= scene.num_gaussians <= 100_000
    assert np.all(scene.bounds_min < scene.bounds_max)
    assert json.loads(json.dumps(scene.meta["spec"])) == spec.to_dict()
    assert load_group(SceneParams, CONF / f"{name}.yaml") == spec  # a plain structured merge gives the same spec
    counts = np.bincount(scene.object_ids, minlength=len(scene.objects))
    assert (counts > 0).all(), "every object (structure included) has Gaussians"
    assert "floor" in scene.labels if spec.kind == "indoor" else "ground" in scene.labels


def test_labels_are_many_and_unique_per_scene(built):
    everything = set()
    for spec, _ in built.values():
        labels = [o.label for o in spec.objects]
        assert len(labels) == len(set(labels)), f"{spec.name}: duplicate object labels"
        assert not set(labels) & STRUCTURE_LABELS
        everything |= set(labels)
    assert len(everything) >= 15, sorted(everything)


def test_same_seed_identical_other_seed_differs():
    spec = load("living_room")
    a, b = build_scene(spec), build_scene(load("living_room"))
    assert a.digest() == b.digest()
    c = build_scene(dataclasses.replace(spec, seed=spec.seed + 1))
    assert c.digest() != a.digest() and c.labels == a.labels  # same layout, new jitter and textures


def test_objects_stay_inside_their_parts_and_the_area(built):
    for spec, scene in built.values():
        lo_area, hi_area = area_extent(spec)
        offset = len(scene.objects) - len(spec.objects)  # structure objects come first
        for i, obj in enumerate(spec.objects):
            pts = scene.means[scene.object_ids == offset + i]
            assert scene.objects[offset + i].label == obj.label
            assert (pts >= lo_area - 1e-3).all() and (pts <= hi_area + 1e-3).all(), f"{spec.name}/{obj.label}"
            rec = scene.objects[offset + i]
            assert np.allclose(rec.bbox_min, pts.min(0)) and np.allclose(rec.bbox_max, pts.max(0))
            if obj.asset is None:
                lo, hi = parts_bbox(object_parts(obj), obj.position, obj.yaw_deg, obj.scale)
                assert (pts >= lo - 1e-4).all() and (pts <= hi + 1e-4).all(), f"{spec.name}/{obj.label}"


def test_quaternions_unit_and_scales_finite(built):
    for _, scene in built.values():
        assert np.allclose(np.linalg.norm(scene.quats, axis=1), 1.0, atol=1e-5)
        assert np.isfinite(scene.log_scales).all() and ((scene.opacities > 0) & (scene.opacities < 1)).all()


def test_box_surfel_normals_follow_face_normals():
    size = np.array([0.8, 0.5, 0.3])
    s = sample_box(size, 0.05, np.random.default_rng(0))
    quats, log_scales = surfel_frames(s, 0.05, 0.1, 0.6)
    normal = quat_to_rotmat(quats)[:, :, 2]
    on_face = np.isclose(np.abs(s.points), size / 2, atol=1e-9)
    assert (on_face.sum(1) >= 1).all()
    for k in range(3):
        for sign in (-1, 1):
            sel = on_face[:, k] & (np.sign(s.points[:, k]) == sign) & (on_face.sum(1) == 1)
            assert sel.any()
            assert np.allclose(normal[sel, k], sign, atol=1e-5)
    assert np.allclose(np.exp(log_scales[:, 2]), 0.005)  # normal std = thickness_ratio * spacing
    assert (np.exp(log_scales[:, :2]) <= 0.6 * 0.05 + 1e-6).all()


def test_placed_box_top_face_points_up_and_sides_turn_with_yaw():
    spec = SceneParams(name="t")
    obj = ObjectParams(label="crate", shape="box", size=[1.0, 0.6, 0.4], position=[1.0, 2.0, 0.0], yaw_deg=30.0)
    g = build_object(obj, spec, np.random.default_rng(1))
    normal = quat_to_rotmat(g.quats)[:, :, 2]
    top = np.isclose(g.means[:, 2], -0.4, atol=1e-5)
    assert np.allclose(normal[top], [0.0, 0.0, -1.0], atol=1e-5)  # up is -z
    local_x = (g.means[:, :2] - [1.0, 2.0]) @ [np.cos(np.pi / 6), np.sin(np.pi / 6)]
    front = np.isclose(local_x, 0.5, atol=1e-4)
    assert front.any() and np.allclose(normal[front], [np.cos(np.pi / 6), np.sin(np.pi / 6), 0.0], atol=1e-4)


def test_curved_primitives_have_outward_unit_normals():
    rng = np.random.default_rng(2)
    for s in (sample_cylinder([0.6, 0.4, 1.0], 0.05, rng), sample_ellipsoid([0.8, 0.5, 0.3], 0.05, rng)):
        assert np.allclose(np.linalg.norm(s.normals, axis=1), 1.0)
        assert (np.sum(s.normals * s.points, axis=1) > -1e-9).all()
    e = sample_ellipsoid([0.8, 0.5, 0.3], 0.05, rng)
    assert np.allclose(np.sum((e.points / [0.4, 0.25, 0.15]) ** 2, axis=1), 1.0)


def test_every_template_and_texture_builds():
    spec = SceneParams(name="t")
    rng = np.random.default_rng(3)
    for name in TEMPLATES:
        obj = ObjectParams(label=name, template=name)
        for i, p in enumerate(object_parts(obj)):
            p.validate(f"{name}.parts[{i}]")
        g = build_object(obj, spec, rng)
        assert g.num_gaussians > 50 and g.means[:, 2].max() <= 1e-4, name  # nothing below the floor
    pts = rng.uniform(-1, 1, (500, 3))
    for tex in TEXTURES:
        rgb = texture_colors(tex, pts, [0.5, 0.4, 0.3], 0.2, np.random.default_rng(4))
        assert rgb.shape == (500, 3) and np.isfinite(rgb).all()
        assert np.array_equal(rgb, texture_colors(tex, pts, [0.5, 0.4, 0.3], 0.2, np.random.default_rng(4)))


def test_bounds_hold_free_space(built):
    rng = np.random.default_rng(5)
    for spec, scene in built.values():
        tree = cKDTree(scene.opaque_points(0.5))
        probe = rng.uniform(scene.bounds_min, scene.bounds_max, (2000, 3))
        dist, _ = tree.query(probe)
        assert (dist > 0.3).mean() > 0.6, f"{spec.name}: {(dist > 0.3).mean():.2f}"


def test_drone_can_fly_between_objects_at_cruise_altitude(built):
    """A 0.2 m drone at z in [-1.5, -1.0]: the free cells of the bounds form one large connected region."""
    radius, cell = 0.2, 0.1
    for spec, scene in built.values():
        pts = scene.opaque_points(0.5)
        slab = pts[(pts[:, 2] > -1.5 - radius) & (pts[:, 2] < -1.0 + radius)]
        lo, hi = scene.bounds_min[:2], scene.bounds_max[:2]
        gx, gy = np.meshgrid(np.arange(lo[0], hi[0], cell), np.arange(lo[1], hi[1], cell), indexing="ij")
        dist, _ = cKDTree(slab[:, :2]).query(np.stack([gx.ravel(), gy.ravel()], 1))
        free = (dist > radius + cell / 2).reshape(gx.shape)
        labels, n = ndimage.label(free)
        largest = np.bincount(labels.ravel())[1:].max() if n else 0
        assert free.mean() > 0.6, f"{spec.name}: only {free.mean():.2f} of the cruise slab is free"
        assert largest > 0.95 * free.sum(), f"{spec.name}: free space splits into pockets"


@pytest.mark.parametrize("boundary, sky, treeline", [("fence", False, 3.0), ("none", True, 0.0), ("wall", False, 0.0)])
def test_outdoor_variants_build(boundary, sky, treeline):
    spec = SceneParams(name="yard", kind="outdoor", size=[10.0, 8.0, 3.0], boundary=boundary, sky=sky,
                     treeline_spacing=treeline, structure_spacing=0.2,
                     objects=[ObjectParams(label="bench", template="bench", position=[1.0, 1.0, 0.0])])
    scene = build_scene(spec)
    assert ("sky" in scene.labels) == sky and ("treeline" in scene.labels) == (treeline > 0)
    assert (boundary in scene.labels) == (boundary != "none")
    lo, hi = scene.bounds_min, scene.bounds_max
    wall = 0.0 if boundary == "none" else spec.boundary_depth
    inset = wall + spec.bounds_margin
    assert np.allclose(lo, [-5 + inset, -4 + inset, -2.6]) and np.allclose(hi, [5 - inset, 4 - inset, -0.4])


@pytest.mark.skipif(not HAS_PLY, reason="singer_core.scene.ply is not importable")
def test_asset_object_stands_at_its_position_at_the_asked_size():
    spec = SceneParams(name="t")
    obj = ObjectParams(label="donut", asset="donut_fused.ply", asset_scale=1.45, asset_rotation_deg=[180.0, 0.0, 0.0],
                     position=[1.0, 2.0, -0.5], yaw_deg=40.0)
    g = build_object(obj, spec, np.random.default_rng(0))
    assert g.num_gaussians == 45_624 and g.labels == ["donut"]
    lo, hi = g.means.min(0), g.means.max(0)
    assert np.isclose(hi[2], -0.5, atol=1e-4)  # bbox bottom on the table top
    assert np.allclose((lo[:2] + hi[:2]) / 2, [1.0, 2.0], atol=0.03)
    assert 0.25 < np.hypot(*(hi[:2] - lo[:2])) / np.sqrt(2) < 0.4  # ~0.3 m across
    with pytest.raises(ConfigError, match="color"):
        build_object(dataclasses.replace(obj, color=[1.0, 0.0, 0.0]), spec, np.random.default_rng(0))


def _spec_from(overrides: dict) -> SceneParams:
    base = {"name": "bad", "size": [8.0, 6.0, 3.0], "objects": [{"label": "box", "shape": "box"}]}
    base.update(overrides)
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(SceneParams), OmegaConf.create(base)))


CHAIR = {"label": "chair", "template": "office_chair"}


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"objects": [CHAIR, CHAIR, CHAIR, {"label": "crate", "shape": "cube"}]},
         r"scene\.objects\[3\]\.shape must be box\|cylinder\|sphere, got 'cube'"),
        ({"objects": [{"label": "chair", "template": "throne"}]}, r"scene\.objects\[0\]\.template.*office_chair"),
        ({"objects": [{"label": "x", "parts": [{"shape": "box", "color": [2.0, 0.0, 0.0]}]}]},
         r"scene\.objects\[0\]\.parts\[0\]\.color"),
        ({"objects": [{"label": "x", "template": "desk", "shape": "box"}]}, r"scene\.objects\[0\].*exactly one"),
        ({"objects": [{"label": "x", "template": "desk", "position": [9.0, 0.0, 0.0]}]},
         r"scene\.objects\[0\]\.position .* lies outside"),
        ({"objects": [{"label": "x", "template": "desk", "position": [0.0, 0.0, 0.5]}]},
         r"scene\.objects\[0\]\.position z"),
        ({"size": [8.0, -6.0, 3.0]}, r"scene\.size"),
        ({"kind": "space"}, r"scene\.kind must be indoor\|outdoor"),
        ({"opacity": 1.5}, r"scene\.opacity"),
        ({"bounds_margin": 2.0}, r"scene\.bounds_margin"),
        ({"floor_texture": "marble"}, r"scene\.floor_texture"),
        ({"openings": [{"wall": "north", "width": 9.0}]}, r"scene\.openings\[0\]"),
        ({"openings": [{"wall": "up"}]}, r"scene\.openings\[0\]\.wall"),
    ],
)
def test_bad_specs_name_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        _spec_from(overrides)


def test_unknown_yaml_key_is_a_config_error(tmp_path, monkeypatch):
    import flows.config

    (tmp_path / "scene").mkdir()
    (tmp_path / "scene" / "typo.yaml").write_text("name: typo\nfloor_colour: [0.1, 0.2, 0.3]\n")
    monkeypatch.setattr(flows.config, "CONF_DIR", tmp_path)
    with pytest.raises(ConfigError, match="floor_colour"):
        flows.config.load_scene_spec("typo")
    with pytest.raises(ConfigError, match="unknown scene 'missing'; shipped scenes: typo"):
        flows.config.load_scene_spec("missing")
