"""The mapper's error tree.

``MapperError``
 - ``DatasetError`` (bad or missing input data: a path, a file format, a frame's shape) -> client mistake
   - ``DatasetNotFoundError``
 - ``ConfigError`` (bad configuration value or unknown preset) -> client mistake
 - ``PoseError`` (no pose can be produced for a frame: outside the external trajectory, tracking lost)
 - ``FusionError`` (Open3D failed inside integration / raycasting) -> developer / runtime error
 - ``RasterizerError`` (a tensor with the wrong shape, dtype or device reached the rasterizer)
 - ``PlyError`` (a Gaussian PLY that cannot be read back)

Third-party exceptions (Open3D, OpenCV, rosbags, torch) are mapped at the boundary with ``raise ... from exc``.
"""

from __future__ import annotations


class MapperError(Exception):
    """Root of every error the mapper raises."""


class DatasetError(MapperError, ValueError):
    """Input data is malformed: ``field`` names what, the message says why."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class DatasetNotFoundError(DatasetError, FileNotFoundError):
    """A dataset path or a file it needs does not exist."""


class ConfigError(MapperError, ValueError):
    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class PoseError(MapperError, RuntimeError):
    """No pose could be produced for a frame."""


class FusionError(MapperError, RuntimeError):
    """Open3D failed during integration or raycasting."""


class RasterizerError(MapperError, ValueError):
    """A tensor with the wrong shape/dtype/device reached the Gaussian rasterizer."""


class PlyError(MapperError, ValueError):
    """A Gaussian PLY file cannot be parsed."""
