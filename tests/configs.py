"""One loader for the tests: a config group's YAML (or the whole composed config) as the typed dataclasses the
code receives, validated the way Hydra composition validates them."""

from __future__ import annotations

from pathlib import Path
from typing import TypeVar

from omegaconf import OmegaConf

CONF = Path(__file__).resolve().parent.parent / "conf"
T = TypeVar("T")


def load_group(cls: type[T], option: str | Path) -> T:
    """`load_group(DroneParams, "drone/default")`: conf/drone/default.yaml merged over the dataclass's schema (an
    unknown key or a wrong type fails as at start-up); a path to any YAML file works too."""
    path = Path(option) if str(option).endswith(".yaml") else CONF / f"{option}.yaml"
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(cls), OmegaConf.load(path)))  # type: ignore[return-value]


def scene_spec(name: str):
    """conf/scene/NAME.yaml as a SceneParams, through the factory's own loader."""
    from flows.config import load_scene_spec

    return load_scene_spec(name)
