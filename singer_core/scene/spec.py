"""Typed scene configs: `SceneParams` (the `scene` config group), `ObjectParams`, `PartParams`, `OpeningParams`.

Frames (DESIGN.md): world x north, y east, z down; the floor/ground is z = 0 and the room is at
negative z. An object's own frame is x forward, y right, z down with its origin at the centre of its
base on the floor, so a part 0.7 m above the floor has offset z = -0.7.

Validation lives in ``SceneParams.__post_init__`` and walks the nested specs with their full key path
("scene.objects[3].shape ..."). OmegaConf builds children before their parent, so a child that
validated itself would lose that path; ``PartParams``/``ObjectParams``/``OpeningParams`` therefore expose
``validate(key)`` and the builder calls it for specs built outside a ``SceneParams``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from singer_core.errors import ConfigError
from singer_core.scene.part import SHAPES, TEXTURES, PartParams, _check_choice, _check_color, _check_positive, _check_vec

KINDS = ("indoor", "outdoor")
WALLS = ("north", "south", "east", "west")
OPENING_KINDS = ("window", "door")
BOUNDARIES = ("hedge", "fence", "wall", "none")


@dataclass(frozen=True)
class ObjectParams:
    """A labelled object: a template, explicit parts, one primitive (shape + size) or a 3DGS PLY asset.

    label: what a person would call it ("office chair"); every Gaussian of the object carries it
    template: a name from ``templates.TEMPLATES``; parts: explicit primitives in the object frame;
    shape/size/texture: a single primitive standing on the floor (size [3] metres)
    position: [3] world metres of the base centre (z = 0 on the floor, -0.75 on a 0.75 m table)
    yaw_deg: heading about world z (down), degrees; scale: uniform scale of the geometry
    color: [3] rgb overriding the template's main colour (or every part's colour), None keeps it
    spacing: Gaussian spacing for this object (metres), None uses the scene's gaussian_spacing
    asset: PLY file name (resolved by ``ply.asset_path``) or path; asset_scale multiplies the PLY's
    coordinates; asset_rotation_deg: [3] roll, pitch, yaw applied to the asset before yaw_deg
    """

    label: str = "object"
    template: str | None = None
    parts: list[PartParams] = field(default_factory=list)
    shape: str | None = None
    size: list[float] = field(default_factory=lambda: [0.5, 0.5, 0.5])
    texture: str = "plain"
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw_deg: float = 0.0
    scale: float = 1.0
    color: list[float] | None = None
    spacing: float | None = None
    asset: str | None = None
    asset_scale: float = 1.0
    asset_rotation_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])

    @property
    def sources(self) -> list[str]:
        """Which of template | parts | shape | asset are set (a valid object has exactly one)."""
        given = (("template", self.template), ("parts", self.parts or None), ("shape", self.shape),
                 ("asset", self.asset))
        return [k for k, v in given if v is not None]

    def validate(self, key: str = "object") -> None:
        from singer_core.scene.templates import TEMPLATES

        if not self.label or not self.label.strip():
            raise ConfigError(f"{key}.label must be a non-empty name a person would query, got {self.label!r}")
        if len(self.sources) != 1:
            raise ConfigError(f"{key} ('{self.label}') needs exactly one of template, parts, shape or asset, "
                              f"got {self.sources or 'none'}")
        if self.template is not None and self.template not in TEMPLATES:
            raise ConfigError(f"{key}.template: unknown template {self.template!r}; "
                              f"known: {', '.join(sorted(TEMPLATES))}")
        for i, p in enumerate(self.parts):
            p.validate(f"{key}.parts[{i}]")
        if self.shape is not None:
            _check_choice(f"{key}.shape", self.shape, SHAPES)
            _check_vec(f"{key}.size", self.size)
            if any(not float(s) > 0 for s in self.size):
                raise ConfigError(f"{key}.size must be 3 positive extents (metres), got {list(self.size)}")
            _check_choice(f"{key}.texture", self.texture, TEXTURES)
        _check_vec(f"{key}.position", self.position)
        if float(self.position[2]) > 1e-6:
            raise ConfigError(f"{key}.position z must be <= 0 (z points down, the floor is z = 0), "
                              f"got {self.position[2]}")
        _check_positive(f"{key}.scale", self.scale)
        if self.color is not None:
            _check_color(f"{key}.color", self.color)
        if self.spacing is not None:
            _check_positive(f"{key}.spacing", self.spacing)
        _check_positive(f"{key}.asset_scale", self.asset_scale)
        _check_vec(f"{key}.asset_rotation_deg", self.asset_rotation_deg)


@dataclass(frozen=True)
class OpeningParams:
    """A window or door cut into an indoor wall.

    wall: north (x = +Lx/2) | south | east (y = +Ly/2) | west; center: metres along the wall from its
    middle (towards +y on north/south walls, +x on east/west); bottom: sill height above the floor
    (metres, 0 for doors); width, height: metres
    """

    kind: str = "window"
    wall: str = "north"
    center: float = 0.0
    bottom: float = 0.9
    width: float = 1.2
    height: float = 1.2

    def validate(self, key: str, size: list[float]) -> None:
        _check_choice(f"{key}.kind", self.kind, OPENING_KINDS)
        _check_choice(f"{key}.wall", self.wall, WALLS)
        _check_positive(f"{key}.width", self.width)
        _check_positive(f"{key}.height", self.height)
        length = size[1] if self.wall in ("north", "south") else size[0]
        if abs(self.center) + self.width / 2 > length / 2 - 0.05:
            raise ConfigError(f"{key} ({self.wall} wall) spans beyond the wall of length {length} m: "
                              f"center {self.center}, width {self.width}")
        bottom = 0.0 if self.kind == "door" else self.bottom  # doors always start at the floor
        if bottom < 0 or bottom + self.height > size[2] - 0.05:
            raise ConfigError(f"{key}.bottom/height must fit under the {size[2]} m ceiling, "
                              f"got bottom {bottom}, height {self.height}")


@dataclass(frozen=True)
class SceneParams:
    """A procedural scene: the `scene` config group (conf/scene/<name>.yaml).

    kind: indoor (room centred on the origin: x in [-Lx/2, Lx/2], y in [-Ly/2, Ly/2], floor z = 0,
    ceiling z = -H) | outdoor (ground of Lx x Ly with a boundary ring; H is the flight ceiling)
    size: [Lx, Ly, H] metres; seed: seeds every random choice (jitter, textures)
    gaussian_spacing: mean distance between neighbouring object Gaussians (metres)
    thickness_ratio: surfel normal std / spacing; surfel_scale_ratio: in-plane std / cell size
    opacity: of every procedural Gaussian, in (0, 1); color_jitter: per-Gaussian rgb noise std
    position_jitter: fraction of a grid cell by which a surface sample moves in-plane, in [0, 1]
    bounds_margin: metres the navigable bounds stay away from walls, floor and ceiling
    structure fields (flat, not a nested dataclass: OmegaConf cannot merge YAML into a nested frozen
    dataclass): indoor floor/wall/ceiling colour and texture and ``openings``; outdoor ground, a
    boundary ring (hedge | fence | wall | none) of boundary_height x boundary_depth metres along the
    edge, trees every treeline_spacing metres (0 = none) and a sky dome; structure_spacing and
    sky_spacing: Gaussian spacing of these large surfaces (metres)
    """

    name: str = "scene"
    kind: str = "indoor"
    seed: int = 0
    size: list[float] = field(default_factory=lambda: [10.0, 8.0, 3.0])
    gaussian_spacing: float = 0.06
    thickness_ratio: float = 0.1
    surfel_scale_ratio: float = 0.6
    opacity: float = 0.95
    color_jitter: float = 0.03
    position_jitter: float = 0.3
    bounds_margin: float = 0.4
    # structure (indoor): floor, 4 walls with openings, ceiling; texture_scale: their pattern period (m)
    floor_color: list[float] = field(default_factory=lambda: [0.55, 0.45, 0.35])
    floor_texture: str = "wood"
    wall_color: list[float] = field(default_factory=lambda: [0.85, 0.83, 0.78])
    wall_texture: str = "noise"
    ceiling_color: list[float] = field(default_factory=lambda: [0.93, 0.93, 0.92])
    ceiling_texture: str = "plain"
    texture_scale: float = 0.6
    openings: list[OpeningParams] = field(default_factory=list)
    # structure (outdoor): ground, boundary ring, treeline, sky dome
    ground_color: list[float] = field(default_factory=lambda: [0.32, 0.5, 0.22])
    ground_texture: str = "grass"
    boundary: str = "hedge"
    boundary_color: list[float] = field(default_factory=lambda: [0.18, 0.38, 0.15])
    boundary_height: float = 1.4
    boundary_depth: float = 0.6
    treeline_spacing: float = 4.0
    sky: bool = True
    sky_color: list[float] = field(default_factory=lambda: [0.62, 0.78, 0.95])
    structure_spacing: float = 0.12
    sky_spacing: float = 0.6
    objects: list[ObjectParams] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.name or self.name in (".", "..") or not all(c.isalnum() or c in "_-." for c in self.name):
            raise ConfigError(f"scene.name must be a plain name (letters, digits, _ - .), got {self.name!r}: it names "
                              "output folders such as <paths.artifacts>/render/<name>")
        _check_choice("scene.kind", self.kind, KINDS)
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"scene.seed must be a non-negative integer, got {self.seed!r}")
        _check_vec("scene.size", self.size)
        if any(not float(s) > 0 for s in self.size):
            raise ConfigError(f"scene.size must be [Lx, Ly, H] positive metres, got {list(self.size)}")
        _check_positive("scene.gaussian_spacing", self.gaussian_spacing)
        if not 0.0 < self.thickness_ratio <= 1.0:
            raise ConfigError(f"scene.thickness_ratio must be in (0, 1], got {self.thickness_ratio}")
        _check_positive("scene.surfel_scale_ratio", self.surfel_scale_ratio)
        if not 0.0 < self.opacity < 1.0:
            raise ConfigError(f"scene.opacity must be in (0, 1), got {self.opacity}")
        if self.color_jitter < 0:
            raise ConfigError(f"scene.color_jitter must be >= 0, got {self.color_jitter}")
        if not 0.0 <= self.position_jitter <= 1.0:
            raise ConfigError(f"scene.position_jitter must be in [0, 1], got {self.position_jitter}")
        self._validate_structure()
        inner = min(self.size[0], self.size[1]) / 2 - (self.boundary_depth if self.kind == "outdoor" else 0.0)
        limit = min(inner, self.size[2] / 2)
        if not 0.0 <= self.bounds_margin < limit:
            raise ConfigError(f"scene.bounds_margin must be in [0, {limit:.2f}) for size {list(self.size)}, "
                              f"got {self.bounds_margin}")
        half = (self.size[0] / 2, self.size[1] / 2)
        for i, obj in enumerate(self.objects):
            key = f"scene.objects[{i}]"
            obj.validate(key)
            x, y = float(obj.position[0]), float(obj.position[1])
            if abs(x) > half[0] or abs(y) > half[1]:
                raise ConfigError(f"{key}.position {list(obj.position)} ('{obj.label}') lies outside the "
                                  f"{self.size[0]} x {self.size[1]} m area centred on the origin")

    def _validate_structure(self) -> None:
        for name in ("floor", "wall", "ceiling", "ground", "boundary", "sky"):
            _check_color(f"scene.{name}_color", getattr(self, f"{name}_color"))
        for name in ("floor", "wall", "ceiling", "ground"):
            _check_choice(f"scene.{name}_texture", getattr(self, f"{name}_texture"), TEXTURES)
        _check_choice("scene.boundary", self.boundary, BOUNDARIES)
        for name in ("texture_scale", "boundary_height", "boundary_depth", "structure_spacing", "sky_spacing"):
            _check_positive(f"scene.{name}", getattr(self, name))
        if self.treeline_spacing < 0:
            raise ConfigError(f"scene.treeline_spacing must be >= 0 (0 = no trees), got {self.treeline_spacing}")
        if self.kind == "outdoor" and self.openings:
            raise ConfigError("scene.openings only apply to indoor scenes; remove them or set scene.kind=indoor")
        for i, o in enumerate(self.openings):
            o.validate(f"scene.openings[{i}]", list(self.size))

    def to_dict(self) -> dict:
        """JSON-able nested dict (goes into GaussianScene.meta['spec'])."""
        return dataclasses.asdict(self)
