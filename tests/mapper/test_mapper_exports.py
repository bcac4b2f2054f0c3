"""Pin the mapper's public names exactly (other packages code against them; an accidental export or a
lost one fails here)."""

import mapper
import mapper.datasets
import mapper.gaussians

PINNED = {
    "CameraConfig", "ConfigError", "DatasetConfig", "DatasetError", "DatasetNotFoundError",
    "DepthNoise", "EvalConfig", "EvalResult", "ExternalPoses", "FrameResult", "FusionConfig",
    "FusionError", "GateConfig", "IngestBeacon", "HeldOut", "Mapper", "MapperConfig", "MapperError", "NoiseModel",
    "ORBTracker", "OdometryTracker", "PlyError", "PoseConfig", "PoseError", "PoseEstimate",
    "PoseManager", "PoseSourceKind", "RasterizerError", "RaycastResult", "SupervisionGate",
    "TSDFFusion", "TSDFSnapshot", "Timings", "TrackResult", "TrackerConfig", "ate_rmse", "background_priority", "interpolate_poses",
    "load_preset", "look_at", "make_tracker", "preset_names", "psnr", "sharpness", "ssim",
    "ssim_reference", "umeyama_rigid"
}  # fmt: skip

DATASETS = {
    "AlignedDataset", "DEFAULT_LAYOUT", "Dataset", "DepthNoise", "Frame", "GravityAlignConfig",
    "GravityAlignment", "Intrinsics", "OrbitTrajectory", "PRIMESENSE", "PoseSample", "REPLICA",
    "RedwoodDataset", "ReplicaDataset", "RosbagDataset", "RosbagTopics", "SequenceDataset",
    "SyntheticDataset", "SyntheticRenderer", "TUMDataset", "TUM_DEFAULT", "associate",
    "bundled_layout", "detect_kind", "estimate_gravity_alignment", "gravity_align", "is_synthetic",
    "open_dataset", "read_log", "write_log"
}  # fmt: skip

GAUSSIANS = {
    "Camera", "DisplayModel", "GaussianArrays", "GaussianConfig", "GaussianMapper", "GaussianModel",
    "GaussianParams", "GaussianStats", "GsplatRasterizer", "Rasterizer", "RenderOutput",
    "SplatDelta", "SplatPublisher", "SplatState", "SpzContent", "TiledRasterizer",
    "TorchRasterizer", "TrainView", "arrays_of", "checksum", "decode_reference", "decode_spz",
    "default_rasterizer", "delta_bytes", "diff", "encode_spz", "eval_sh", "make_state", "project",
    "quantise", "quantise_reference", "quat_to_rotmat", "removal_delta", "removal_delta_reference",
    "render_dense_reference", "render_display", "render_sorted", "render_tiled", "rgb_to_dc", "sh_coeffs",
    "snapshot_bytes"
}  # fmt: skip


def test_exports() -> None:
    assert set(mapper.__all__) == PINNED
    assert set(mapper.datasets.__all__) == DATASETS
    assert set(mapper.gaussians.__all__) == GAUSSIANS
    for mod in (mapper, mapper.datasets, mapper.gaussians):
        assert len(mod.__all__) == len(set(mod.__all__)), mod.__name__
        for name in mod.__all__:
            assert hasattr(mod, name), (mod.__name__, name)
