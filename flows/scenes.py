"""Built scenes for the CLI (`singer scenes`, `singer render`): the same content-addressed `scene` stage the
DAG uses, so the CLI, evaluation and generation share one cache entry per spec."""

from __future__ import annotations

from pathlib import Path

from singer_core.scene import GaussianScene
from singer_core.scene.spec import SceneParams
from tasks.scene import get_scene as _built
from tasks.stage import StageContext


def get_scene(spec: SceneParams, artifacts: Path) -> GaussianScene:
    """Load the built scene for ``spec`` from the cache under `artifacts`, building (and caching) it if absent."""
    return _built(spec, StageContext(str(artifacts)))
