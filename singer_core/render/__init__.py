"""Splatting renderers behind one `Renderer` protocol, chosen by `make_renderer`.

`render.backend=torch` (default, CPU or CUDA) is the project's own EWA splatting; `render.backend=gsplat`
calls gsplat's CUDA rasteriser. Both take the same scene, camera and poses and return `RenderOutput`.
The other names load their submodule on first use (`singer_core.lazy`): `CameraParams` and `RenderParams`
come without torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from singer_core.lazy import lazy_exports

if TYPE_CHECKING:
    import torch

    from singer_core.render.base import Renderer
    from singer_core.render.camera import CameraParams
    from singer_core.render.params import RenderParams
    from singer_core.scene.gaussian_scene import GaussianScene


def make_renderer(
    scene: GaussianScene, camera: CameraParams, params: RenderParams, device: str | torch.device = "cpu"
) -> Renderer:
    """The one factory: the backend named by ``params.backend`` on ``device``."""
    if params.backend == "gsplat":
        from singer_core.render.gsplat_backend import GsplatRenderer

        return GsplatRenderer(scene, camera, params, device)
    from singer_core.render.torch_backend import TorchSplatRenderer

    return TorchSplatRenderer(scene, camera, params, device)


_names, __getattr__, __dir__ = lazy_exports(__name__, {
    "base": ("Renderer", "RenderOutput"),
    "camera": ("CameraParams",),
    "params": ("RenderParams",),
    "torch_backend": ("TorchSplatRenderer",),
})
__all__ = [*_names, "make_renderer"]
