"""Gaussians over the TSDF: model + 3DGS PLY, pluggable rasterizers (pure torch / gsplat), online optimiser."""

from ._model import GaussianModel
from ._optimizer import GaussianConfig, GaussianMapper, GaussianStats, TrainView
from ._rasterize import (
    Camera,
    GaussianParams,
    GsplatRasterizer,
    Rasterizer,
    RenderOutput,
    TorchRasterizer,
    default_rasterizer,
    project,
    quat_to_rotmat,
    render_dense_reference,
    render_sorted,
)
from ._sh import eval_sh, rgb_to_dc, sh_coeffs

__all__ = [
    "Camera",
    "GaussianConfig",
    "GaussianMapper",
    "GaussianModel",
    "GaussianParams",
    "GaussianStats",
    "GsplatRasterizer",
    "Rasterizer",
    "RenderOutput",
    "TorchRasterizer",
    "TrainView",
    "default_rasterizer",
    "eval_sh",
    "project",
    "quat_to_rotmat",
    "render_dense_reference",
    "render_sorted",
    "rgb_to_dc",
    "sh_coeffs",
]
