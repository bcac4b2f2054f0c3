"""CognitiveReality mapper: RGB-D inputs, pose sources, TSDF fusion, Gaussians, evaluation, and the
hook that turns the mapper's state into a Scene Model version (:meth:`Mapper.scene_model`)."""

from ._beacon import IngestBeacon
from ._config import (
    CameraConfig,
    DatasetConfig,
    EvalConfig,
    MapperConfig,
    PoseConfig,
    load_preset,
    preset_names,
)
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
from ._fusion import FusionConfig, NoiseModel, RaycastResult, TSDFFusion, TSDFSnapshot
from ._geometry import ate_rmse, interpolate_poses, look_at, umeyama_rigid
from ._mapper import EvalResult, FrameResult, HeldOut, Mapper, Timings
from ._metrics import psnr, ssim, ssim_reference
from ._poses import (
    ExternalPoses,
    GateConfig,
    PoseEstimate,
    PoseManager,
    PoseSourceKind,
    SupervisionGate,
    sharpness,
)
from ._threads import background_priority
from ._tracking import OdometryTracker, ORBTracker, TrackerConfig, TrackResult, make_tracker
from .datasets import DepthNoise

__all__ = [
    "CameraConfig",
    "ConfigError",
    "DatasetConfig",
    "DatasetError",
    "DatasetNotFoundError",
    "DepthNoise",
    "EvalConfig",
    "EvalResult",
    "ExternalPoses",
    "FrameResult",
    "FusionConfig",
    "FusionError",
    "GateConfig",
    "HeldOut",
    "IngestBeacon",
    "Mapper",
    "MapperConfig",
    "MapperError",
    "NoiseModel",
    "ORBTracker",
    "OdometryTracker",
    "PlyError",
    "PoseConfig",
    "PoseError",
    "PoseEstimate",
    "PoseManager",
    "PoseSourceKind",
    "RasterizerError",
    "RaycastResult",
    "SupervisionGate",
    "TSDFFusion",
    "TSDFSnapshot",
    "Timings",
    "TrackResult",
    "TrackerConfig",
    "ate_rmse",
    "background_priority",
    "interpolate_poses",
    "load_preset",
    "look_at",
    "make_tracker",
    "preset_names",
    "psnr",
    "sharpness",
    "ssim",
    "ssim_reference",
    "umeyama_rigid",
]
