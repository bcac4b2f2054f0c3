"""RGB-D inputs: one frame model and loaders for Redwood/Open3D, TUM, Replica (NICE-SLAM), ROS bags,
and the procedural synthetic renderer."""

from ._align import (
    AlignedDataset,
    GravityAlignConfig,
    GravityAlignment,
    estimate_gravity_alignment,
    gravity_align,
    is_synthetic,
)
from ._frame import Dataset, Frame, Intrinsics, PoseSample, SequenceDataset
from ._io import read_log, write_log
from ._open import detect_kind, open_dataset
from ._redwood import PRIMESENSE, RedwoodDataset
from ._replica import REPLICA, ReplicaDataset
from ._rosbag import RosbagDataset, RosbagTopics
from ._synthetic import (
    DEFAULT_LAYOUT,
    DepthNoise,
    OrbitTrajectory,
    SyntheticDataset,
    SyntheticRenderer,
    bundled_layout,
)
from ._tum import TUM_DEFAULT, TUMDataset, associate

__all__ = [
    "DEFAULT_LAYOUT",
    "PRIMESENSE",
    "REPLICA",
    "TUM_DEFAULT",
    "AlignedDataset",
    "Dataset",
    "DepthNoise",
    "Frame",
    "GravityAlignConfig",
    "GravityAlignment",
    "Intrinsics",
    "OrbitTrajectory",
    "PoseSample",
    "RedwoodDataset",
    "ReplicaDataset",
    "RosbagDataset",
    "RosbagTopics",
    "SequenceDataset",
    "SyntheticDataset",
    "SyntheticRenderer",
    "TUMDataset",
    "associate",
    "bundled_layout",
    "detect_kind",
    "estimate_gravity_alignment",
    "gravity_align",
    "is_synthetic",
    "open_dataset",
    "read_log",
    "write_log",
]
