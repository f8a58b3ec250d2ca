"""`PartParams`: one primitive of an object, and the checks every scene spec shares.

Its own module so that the object templates (`templates.py`) and the scene specs (`spec.py`, which checks
template names) both build on it without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from singer_core.errors import ConfigError

SHAPES = ("box", "cylinder", "sphere")
TEXTURES = ("plain", "noise", "stripes", "checker", "wood", "brick", "grass", "tiles", "fabric", "leaves", "metal")


def _check_vec(key: str, v, n: int = 3) -> None:
    if v is None or len(v) != n:
        raise ConfigError(f"{key} must be a list of {n} numbers, got {v!r}")


def _check_color(key: str, c) -> None:
    _check_vec(key, c)
    if any(not 0.0 <= float(x) <= 1.0 for x in c):
        raise ConfigError(f"{key} must be rgb in 0..1, got {list(c)}")


def _check_choice(key: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ConfigError(f"{key} must be {'|'.join(choices)}, got {value!r}")


def _check_positive(key: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"{key} must be > 0, got {value}")


@dataclass(frozen=True)
class PartParams:
    """One primitive of an object.

    shape: box | cylinder (axis along object z) | sphere (ellipsoid)
    size: [3] full extents in metres (box edges; cylinder/sphere diameters x, y and height z)
    offset: [3] part centre in the object frame (metres, z down: -0.7 is 0.7 m above the base)
    rotation_deg: [3] roll, pitch, yaw (ZYX) of the part about its centre, degrees
    color: [3] rgb in 0..1; texture: a name from TEXTURES; texture_scale: pattern period (metres)
    """

    shape: str = "box"
    size: list[float] = field(default_factory=lambda: [0.2, 0.2, 0.2])
    offset: list[float] = field(default_factory=lambda: [0.0, 0.0, -0.1])
    rotation_deg: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    color: list[float] = field(default_factory=lambda: [0.6, 0.6, 0.6])
    texture: str = "plain"
    texture_scale: float = 0.2

    def validate(self, key: str = "part") -> None:
        _check_choice(f"{key}.shape", self.shape, SHAPES)
        _check_vec(f"{key}.size", self.size)
        if any(not float(s) > 0 for s in self.size):
            raise ConfigError(f"{key}.size must be 3 positive extents (metres), got {list(self.size)}")
        _check_vec(f"{key}.offset", self.offset)
        _check_vec(f"{key}.rotation_deg", self.rotation_deg)
        _check_color(f"{key}.color", self.color)
        _check_choice(f"{key}.texture", self.texture, TEXTURES)
        _check_positive(f"{key}.texture_scale", self.texture_scale)
