"""Live RGB-D ingest from ROS 2 (``cogreal map ros2``, ``cogreal demo --ros2``): colour + depth
``sensor_msgs/Image``, ``CameraInfo`` and a pose topic, paired by approximate time, as mapper frames.

Nothing here imports rclpy until ``Ros2Source.start()``; ``replay`` is the test / demo publisher that
plays a recorded dataset as ROS 2 messages. Shares no code with ``tools.robots`` (only message types)."""

from ._config import QoSConfig, Ros2IngestConfig
from ._decode import decode_color, decode_depth, intrinsics_of, pose_of, stamp_of
from ._matcher import ApproxTimeMatcher, MatcherStats, match_reference
from ._source import Ros2IngestStats, Ros2Source

__all__ = [
    "ApproxTimeMatcher",
    "MatcherStats",
    "QoSConfig",
    "Ros2IngestConfig",
    "Ros2IngestStats",
    "Ros2Source",
    "decode_color",
    "decode_depth",
    "intrinsics_of",
    "match_reference",
    "pose_of",
    "stamp_of",
]
