"""Procedural scene builder: `SceneParams` -> `GaussianScene` (room or open area plus labelled objects).

Indoor: a room centred on the origin, x in [-Lx/2, Lx/2] (north wall at +x), y in [-Ly/2, Ly/2]
(east wall at +y), floor z = 0, ceiling z = -H, windows and doors cut into the walls. Outdoor: a
ground plane of Lx x Ly, a boundary ring (hedge, fence or wall) with a treeline, and a sky dome;
H is the flight ceiling. Every structure surface is a labelled object too ("floor", "wall", ...),
so negative prompts and collision checks see them.

Determinism: structure element k draws from ``default_rng([seed, 0, k])`` and object i from
``default_rng([seed, 1, i])``, so the same spec gives bit-identical arrays and editing one object
does not reshuffle the others.
"""

from __future__ import annotations

import numpy as np

from singer_core.errors import ConfigError, SceneError
from singer_core.geometry import quat_from_euler, quat_to_rotmat, rot_z
from singer_core.scene.gaussian_scene import GaussianScene, rgb_to_sh_dc
from singer_core.scene.primitives import (
    SurfaceSamples,
    fbm,
    sample_plane,
    sample_shape,
    surfel_frames,
    texture_colors,
)
from singer_core.scene.spec import ObjectParams, OpeningParams, PartParams, SceneParams
from singer_core.scene.templates import template_parts

STRUCTURE_LABELS = frozenset({"floor", "wall", "ceiling", "window", "door", "ground", "hedge", "fence",
                              "treeline", "sky"})
COARSE = 1.5  # treeline trees and window/door frames use this multiple of their base spacing


def object_parts(obj: ObjectParams) -> list[PartParams]:
    """The object's primitives in its own frame at scale 1 (template, explicit parts or one shape)."""
    if obj.template is not None:
        return template_parts(obj.template, obj.color)
    if obj.shape is not None:
        size = [float(s) for s in obj.size]
        color = list(obj.color) if obj.color is not None else [0.6, 0.6, 0.6]
        return [PartParams(obj.shape, size, [0.0, 0.0, -size[2] / 2], [0.0, 0.0, 0.0], color, obj.texture, 0.2)]
    if obj.color is not None:
        return [PartParams(p.shape, p.size, p.offset, p.rotation_deg, list(obj.color), p.texture, p.texture_scale)
                for p in obj.parts]
    return list(obj.parts)


def _part_rotation(part: PartParams) -> np.ndarray:
    roll, pitch, yaw = np.deg2rad(np.asarray(part.rotation_deg, float))
    return quat_to_rotmat(quat_from_euler(roll, pitch, yaw))


def parts_bbox(parts: list[PartParams], position, yaw_deg: float = 0.0,
               scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """World AABB [3], [3] of the parts' bounding boxes once placed (every sampled mean lies inside)."""
    r_obj = rot_z(np.deg2rad(yaw_deg))
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    corners = []
    for p in parts:
        local = signs * (np.asarray(p.size, float) * scale / 2)
        local = local @ _part_rotation(p).T + np.asarray(p.offset, float) * scale
        corners.append(local @ r_obj.T + np.asarray(position, float))
    pts = np.concatenate(corners)
    return pts.min(0), pts.max(0)


def navigable_bounds(spec: SceneParams) -> tuple[np.ndarray, np.ndarray]:
    """Free interior shrunk by bounds_margin: [3], [3] world metres (z from -(H - m) to -m)."""
    lx, ly, h = (float(v) for v in spec.size)
    wall = spec.boundary_depth if spec.kind == "outdoor" and spec.boundary != "none" else 0.0
    m = spec.bounds_margin
    return (np.array([-lx / 2 + wall + m, -ly / 2 + wall + m, -(h - m)]),
            np.array([lx / 2 - wall - m, ly / 2 - wall - m, -m]))


def sky_radius(spec: SceneParams) -> float:
    """Radius (m) of the outdoor sky dome: beyond the area's corners and the treeline."""
    return 0.5 * float(np.hypot(spec.size[0], spec.size[1])) + 4.0


def area_extent(spec: SceneParams) -> tuple[np.ndarray, np.ndarray]:
    """The box objects must stay inside: the room (indoor), or the area's footprint up to the sky
    dome (outdoor, where trees and lamp posts may rise above the flight ceiling)."""
    lx, ly, h = (float(v) for v in spec.size)
    top = h if spec.kind == "indoor" else sky_radius(spec)
    return np.array([-lx / 2, -ly / 2, -top]), np.array([lx / 2, ly / 2, 0.0])


# --- turning samples into a one-object GaussianScene ------------------------------------------------
def _surfels(label: str, s: SurfaceSamples, rgb: np.ndarray, spacing: float, spec: SceneParams,
             rng: np.random.Generator) -> GaussianScene:
    quats, log_scales = surfel_frames(s, spacing, spec.thickness_ratio, spec.surfel_scale_ratio)
    rgb = np.clip(rgb + rng.normal(0.0, spec.color_jitter, rgb.shape), 0.0, 1.0)
    n = len(s)
    return GaussianScene(
        name=label, means=s.points.astype(np.float32), quats=quats, log_scales=log_scales,
        opacities=np.full(n, spec.opacity, np.float32), sh=rgb_to_sh_dc(rgb)[:, None, :],
        object_ids=np.zeros(n, np.int32), objects=GaussianScene.summarise_objects(s.points, np.zeros(n), [label]),
        bounds_min=np.zeros(3), bounds_max=np.zeros(3),
    )


def _place_parts(parts: list[PartParams], position, yaw_deg: float, scale: float, spacing: float, jitter: float,
                 rng: np.random.Generator) -> tuple[SurfaceSamples, np.ndarray]:
    """Sample every part at world-metre spacing, texture it in its own frame, then place it: samples, rgb [N, 3]."""
    r_obj, t_obj = rot_z(np.deg2rad(yaw_deg)), np.asarray(position, float)
    samples, colors = [], []
    for p in parts:
        s = sample_shape(p.shape, np.asarray(p.size, float) * scale, spacing, rng, jitter)
        colors.append(texture_colors(p.texture, s.points, p.color, p.texture_scale * scale, rng))
        s = s.transformed(_part_rotation(p), np.asarray(p.offset, float) * scale)
        samples.append(s.transformed(r_obj, t_obj))
    return SurfaceSamples.concat(samples), np.concatenate(colors)


def _build_parts(label: str, parts: list[PartParams], position, yaw_deg: float, scale: float, spacing: float,
                 spec: SceneParams, rng: np.random.Generator) -> GaussianScene:
    s, rgb = _place_parts(parts, position, yaw_deg, scale, spacing, spec.position_jitter, rng)
    return _surfels(label, s, rgb, spacing, spec, rng)


def _rng(spec: SceneParams, group: int, k: int) -> np.random.Generator:
    """Independent stream per (group, element): 0 = structure, 1 = spec.objects."""
    return np.random.default_rng([spec.seed, group, k])


def _asset_object(obj: ObjectParams) -> GaussianScene:
    """A trained 3DGS PLY placed with its bbox bottom-centre at obj.position."""
    try:
        from singer_core.scene import ply
    except ImportError as e:
        raise SceneError(f"object '{obj.label}' uses asset {obj.asset!r} but singer_core.scene.ply "
                         f"cannot be imported ({e}); install the project completely") from e
    roll, pitch, yaw = (float(v) for v in obj.asset_rotation_deg)
    g = ply.place_gaussians(ply.read_ply(ply.asset_path(obj.asset)), scale=obj.asset_scale * obj.scale,
                            rotation_deg=[roll, pitch, yaw + obj.yaw_deg],
                            translation=[float(v) for v in obj.position], recenter=True)
    return ply.to_scene(g, obj.label, obj.label, np.zeros(3), np.zeros(3))


def build_object(obj: ObjectParams, spec: SceneParams, rng: np.random.Generator) -> GaussianScene:
    """One labelled object as a single-object GaussianScene (world frame)."""
    obj.validate("object")
    if obj.asset is not None:
        if obj.color is not None:
            raise ConfigError(f"object '{obj.label}': color does not apply to PLY assets; remove it")
        return _asset_object(obj)
    spacing = obj.spacing if obj.spacing is not None else spec.gaussian_spacing
    return _build_parts(obj.label, object_parts(obj), obj.position, obj.yaw_deg, obj.scale, spacing, spec, rng)


# --- indoor room -------------------------------------------------------------------------------------
_WALL_NORMALS = {"north": (1, 0), "south": (-1, 0), "east": (0, 1), "west": (0, -1)}  # outward, xy


def _wall_frame(wall: str, spec: SceneParams):
    """(mid-point on the floor [3], outward unit normal [3], 'right as seen from inside' [3], length, yaw_deg)."""
    lx, ly, _ = spec.size
    out = np.array([*_WALL_NORMALS[wall], 0.0])
    mid = out * np.array([lx / 2, ly / 2, 0.0])
    right = np.cross(-out, [0.0, 0.0, 1.0])  # inward normal x down
    length = ly if wall in ("north", "south") else lx
    return mid, out, right, float(length), float(np.rad2deg(np.arctan2(out[1], out[0])))


def _opening_parts(o: OpeningParams) -> tuple[list[PartParams], str]:
    """Pane/panel and frame in the opening's frame (x outward through the wall, y right, z down)."""
    w, h, b = o.width, o.height, (0.0 if o.kind == "door" else o.bottom)
    frame_c = [0.95, 0.95, 0.93] if o.kind == "window" else [0.35, 0.25, 0.18]
    bars = [([0.08, w + 0.12, 0.06], (-0.04, 0.0, b + h)), ([0.08, 0.06, h], (-0.04, -(w + 0.06) / 2, b)),
            ([0.08, 0.06, h], (-0.04, (w + 0.06) / 2, b))]
    if o.kind == "window":
        bars.append(([0.08, w + 0.12, 0.06], (-0.04, 0.0, b - 0.06)))
        bars.append(([0.06, 0.04, h], (-0.035, 0.0, b)))  # mullion
        pane = PartParams("box", [0.02, w, h], [-0.012, 0.0, -(b + h / 2)], [0, 0, 0], [0.72, 0.86, 0.97], "noise", 0.5)
    else:
        pane = PartParams("box", [0.04, w, h], [-0.025, 0.0, -h / 2], [0, 0, 0], [0.45, 0.3, 0.2], "wood", 0.12)
        bars.append(([0.05, 0.12, 0.03], (-0.07, w / 2 - 0.12, 0.95)))  # handle
    parts = [pane] + [PartParams("box", s, [at[0], at[1], -(at[2] + s[2] / 2)], [0, 0, 0], frame_c, "plain", 0.2)
                      for s, at in bars]
    return parts, o.kind


def _room(spec: SceneParams) -> list[GaussianScene]:
    """Floor (normal up, -z), ceiling (normal +z), four walls (normals inward) with openings cut out."""
    lx, ly, h = (float(v) for v in spec.size)
    sp, jit = spec.structure_spacing, spec.position_jitter
    rngs = (_rng(spec, 0, k) for k in range(10_000))
    surfaces = [("floor", sample_plane([0, 0, 0], [0, 1, 0], [1, 0, 0], ly, lx, sp, next(rngs), jit),
                 spec.floor_color, spec.floor_texture),
                ("ceiling", sample_plane([0, 0, -h], [1, 0, 0], [0, 1, 0], lx, ly, sp, next(rngs), jit),
                 spec.ceiling_color, spec.ceiling_texture)]
    for wall in ("north", "east", "south", "west"):
        mid, outward, right, length, _ = _wall_frame(wall, spec)
        s = sample_plane(mid + [0, 0, -h / 2], right, [0, 0, -1], length, h, sp, next(rngs), jit)
        s.normals[:] = -outward
        along, height = (s.points - mid) @ right, -s.points[:, 2]
        keep = np.ones(len(s), bool)
        for o in spec.openings:
            if o.wall == wall:
                b = 0.0 if o.kind == "door" else o.bottom
                keep &= ~((np.abs(along - o.center) < o.width / 2) & (height > b) & (height < b + o.height))
        surfaces.append(("wall", s.mask(keep), spec.wall_color, spec.wall_texture))
    scenes = []
    for label, s, color, tex in surfaces:
        rng = next(rngs)
        scenes.append(_surfels(label, s, texture_colors(tex, s.points, color, spec.texture_scale, rng), sp, spec, rng))
    for o in spec.openings:
        mid, _, right, _, yaw = _wall_frame(o.wall, spec)
        parts, label = _opening_parts(o)
        scenes.append(_build_parts(label, parts, mid + right * o.center, yaw, 1.0, spec.gaussian_spacing * COARSE,
                                   spec, next(rngs)))
    return scenes


# --- outdoor area ------------------------------------------------------------------------------------
def _boundary_parts(spec: SceneParams) -> list[PartParams]:
    """Hedge/wall boxes or fence posts and rails in a band of boundary_depth along the area's edge."""
    lx, ly, _ = (float(v) for v in spec.size)
    d, hb = spec.boundary_depth, spec.boundary_height
    sides = [((lx / 2 - d / 2, 0.0), (d, ly)), ((-lx / 2 + d / 2, 0.0), (d, ly)),
             ((0.0, ly / 2 - d / 2), (lx - 2 * d, d)), ((0.0, -ly / 2 + d / 2), (lx - 2 * d, d))]
    if spec.boundary in ("hedge", "wall"):
        tex = "leaves" if spec.boundary == "hedge" else "brick"
        period = 0.3 if tex == "brick" else 0.2
        return [PartParams("box", [sx, sy, hb], [cx, cy, -hb / 2], [0, 0, 0], spec.boundary_color, tex, period)
                for (cx, cy), (sx, sy) in sides]
    parts = []
    for (cx, cy), (sx, sy) in sides:  # fence: posts every ~2 m and three rails
        along_x = sx > sy
        n = max(2, int(np.ceil(max(sx, sy) / 2.0)) + 1)
        for t in np.linspace(-max(sx, sy) / 2, max(sx, sy) / 2, n):
            px, py = (cx + t, cy) if along_x else (cx, cy + t)
            parts.append(PartParams("box", [0.1, 0.1, hb], [px, py, -hb / 2], [0, 0, 0], spec.boundary_color, "wood",
                                  0.1))
        for frac in (0.25, 0.55, 0.85):
            size = [max(sx, sy), 0.04, 0.12] if along_x else [0.04, max(sx, sy), 0.12]
            parts.append(PartParams("box", size, [cx, cy, -frac * hb], [0, 0, 0], spec.boundary_color, "wood", 0.1))
    return parts


def _treeline(spec: SceneParams) -> list[tuple[str, tuple[float, float], float]]:
    """(template, (x, y), yaw_deg) of trees every treeline_spacing metres along the boundary band."""
    lx, ly, _ = (float(v) for v in spec.size)
    if spec.treeline_spacing <= 0:
        return []
    hx, hy = lx / 2 - spec.boundary_depth / 2, ly / 2 - spec.boundary_depth / 2
    pts = []
    for xs in np.linspace(-hx, hx, max(2, int(round(2 * hx / spec.treeline_spacing)) + 1)):
        pts += [(xs, -hy), (xs, hy)]
    for ys in np.linspace(-hy, hy, max(2, int(round(2 * hy / spec.treeline_spacing)) + 1))[1:-1]:
        pts += [(-hx, ys), (hx, ys)]
    return [("tree" if k % 2 else "pine_tree", p, 37.0 * k) for k, p in enumerate(pts)]


def _sky(spec: SceneParams, rng: np.random.Generator) -> GaussianScene:
    """Upper hemisphere (z < 0) around the area, normals inward, pale near the horizon, with clouds."""
    radius = sky_radius(spec)
    area = 2 * np.pi * radius**2
    n = int(np.ceil(area / spec.sky_spacing**2))
    k = np.arange(n) + 0.5
    up = k / n  # uniform in height = uniform in area (Archimedes)
    rho, phi = np.sqrt(1 - up**2), k * np.pi * (3 - np.sqrt(5)) + rng.uniform(0, 2 * np.pi)
    unit = np.stack([rho * np.cos(phi), rho * np.sin(phi), -up], axis=1)
    helper = np.where(up[:, None] > 0.9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    tan = np.cross(helper, -unit)
    s = SurfaceSamples(unit * radius, -unit, tan / np.linalg.norm(tan, axis=1, keepdims=True),
                       np.full((n, 2), np.sqrt(area / n)))
    horizon = (1 - up)[:, None] ** 3
    rgb = np.asarray(spec.sky_color)[None] * (1 - 0.45 * horizon) + 0.45 * horizon
    cloud = np.clip((fbm(s.points / 6.0, int(rng.integers(0, 2**62))) - 0.55) * 4, 0, 1)[:, None] * (up[:, None] > 0.15)
    return _surfels("sky", s, rgb * (1 - cloud) + 0.97 * cloud, spec.sky_spacing, spec, rng)


def _outdoor(spec: SceneParams) -> list[GaussianScene]:
    """Ground (normal up), boundary ring, treeline (one object) and sky dome."""
    lx, ly, _ = (float(v) for v in spec.size)
    sp = spec.structure_spacing
    rngs = (_rng(spec, 0, k) for k in range(10_000))
    ground_rng = next(rngs)
    ground = sample_plane([0, 0, 0], [0, 1, 0], [1, 0, 0], ly, lx, sp, ground_rng, spec.position_jitter)
    rgb = texture_colors(spec.ground_texture, ground.points, spec.ground_color, spec.texture_scale, ground_rng)
    scenes = [_surfels("ground", ground, rgb, sp, spec, ground_rng)]
    if spec.boundary != "none":
        scenes.append(_build_parts(spec.boundary, _boundary_parts(spec), [0, 0, 0], 0.0, 1.0, sp, spec, next(rngs)))
    trees = _treeline(spec)
    if trees:
        rng = next(rngs)
        placed = [_place_parts(template_parts(name), [x, y, 0.0], yaw, 1.0, sp * COARSE, spec.position_jitter, rng)
                  for name, (x, y), yaw in trees]
        samples = SurfaceSamples.concat([p[0] for p in placed])
        scenes.append(_surfels("treeline", samples, np.concatenate([p[1] for p in placed]), sp * COARSE, spec, rng))
    if spec.sky:
        scenes.append(_sky(spec, next(rngs)))
    return scenes


def build_scene(spec: SceneParams) -> GaussianScene:
    """The whole scene: structure objects first, then spec.objects in order (object ids follow that order)."""
    parts = _room(spec) if spec.kind == "indoor" else _outdoor(spec)
    for i, obj in enumerate(spec.objects):
        parts.append(build_object(obj, spec, _rng(spec, 1, i)))
    lo, hi = navigable_bounds(spec)
    a_lo, a_hi = area_extent(spec)
    meta = {"spec": spec.to_dict(), "kind": spec.kind, "area_min": a_lo.tolist(), "area_max": a_hi.tolist(),
            "structure_labels": sorted(STRUCTURE_LABELS)}
    return GaussianScene.concatenate(spec.name, parts, lo, hi, meta)
