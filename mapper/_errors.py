"""The mapper's error tree.

``MapperError``
 - ``DatasetError`` (bad or missing input data: a path, a file format, a frame's shape) -> client mistake
   - ``DatasetNotFoundError``
   - ``MessageError`` (one live message that cannot be fused: ``kind`` counts it, e.g. ``encoding``)
 - ``StreamError`` (a live stream failed: ROS 2 missing or down, no CameraInfo in time) -> runtime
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


class MessageError(DatasetError):
    """One live message (ROS 2) is unusable; ``kind`` is the counter it goes to (``encoding``, ``size``,
    ``frame``, ``non_finite``, ``stamp``, ``no_info``, ...), ``field`` what was wrong."""

    def __init__(self, kind: str, field: str, reason: str) -> None:
        super().__init__(field, reason)
        self.kind = kind


class StreamError(MapperError, RuntimeError):
    """A live input stream failed or never started (ROS 2 not installed, no CameraInfo in time)."""
