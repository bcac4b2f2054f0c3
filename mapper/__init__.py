"""CognitiveReality mapper: RGB-D inputs, pose sources, TSDF fusion, Gaussians, evaluation."""

from ._errors import (
    ConfigError,
    DatasetError,
    DatasetNotFoundError,
    FusionError,
    MapperError,
    PlyError,
    PoseError,
    RasterizerError,
)
from .datasets import DepthNoise

__all__ = [
    "ConfigError",
    "DatasetError",
    "DatasetNotFoundError",
    "DepthNoise",
    "FusionError",
    "MapperError",
    "PlyError",
    "PoseError",
    "RasterizerError",
]
