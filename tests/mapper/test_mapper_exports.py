"""Pin the mapper's public names (other packages code against them)."""

import mapper
import mapper.datasets
import mapper.gaussians

PINNED = {
    "Mapper", "MapperConfig", "load_preset", "TSDFFusion", "FusionConfig", "ExternalPoses", "PoseManager",
    "PoseSourceKind", "ORBTracker", "MapperError", "DatasetError", "ConfigError", "FusionError", "PoseError",
    "RasterizerError", "PlyError", "psnr", "ssim", "ate_rmse",
}  # fmt: skip


def test_exports() -> None:
    assert set(mapper.__all__) >= PINNED
    for mod in (mapper, mapper.datasets, mapper.gaussians):
        for name in mod.__all__:
            assert hasattr(mod, name), (mod.__name__, name)
    assert {"Frame", "SyntheticDataset", "RosbagDataset", "open_dataset"} <= set(mapper.datasets.__all__)
    assert {"GaussianModel", "render_sorted", "render_dense_reference"} <= set(mapper.gaussians.__all__)
