"""Open a dataset by path, guessing its layout (or as the preset says)."""

from __future__ import annotations

from pathlib import Path

from .._errors import DatasetNotFoundError
from ._frame import Intrinsics, SequenceDataset
from ._redwood import PRIMESENSE, RedwoodDataset
from ._replica import REPLICA, ReplicaDataset
from ._rosbag import RosbagDataset
from ._synthetic import DepthNoise, OrbitTrajectory, SyntheticDataset, bundled_layout
from ._tum import TUM_DEFAULT, TUMDataset


def detect_kind(path: Path) -> str:
    if path.is_file() and path.suffix == ".json":
        return "synthetic"
    if path.suffix in {".bag", ".mcap", ".db3"} or (path / "metadata.yaml").is_file():
        return "rosbag"
    if (path / "rgb.txt").is_file():
        return "tum"
    if (path / "results").is_dir() and (path / "traj.txt").is_file():
        return "replica"
    return "redwood"


def open_dataset(
    spec: str,
    kind: str = "auto",
    intrinsics: Intrinsics | None = None,
    synthetic_frames: int = 240,
    synthetic_size: tuple[int, int] = (640, 480),
    synthetic_noise: bool = True,
) -> SequenceDataset:
    """``spec``: a folder or bag, a layout ``.json``, or ``synthetic`` / ``synthetic:<bundled-name>``."""
    if spec == "synthetic" or spec.startswith("synthetic:") or kind == "synthetic":
        if spec.endswith(".json"):
            from scene_model import SceneLayout

            layout = SceneLayout.load(spec)
        else:
            layout = bundled_layout(spec.split(":", 1)[1] if ":" in spec else "livingroom")
        w, h = synthetic_size
        K = intrinsics or Intrinsics(
            width=w, height=h, fx=w * 0.82, fy=w * 0.82, cx=(w - 1) / 2, cy=(h - 1) / 2
        )
        return SyntheticDataset(
            layout,
            intrinsics=K,
            trajectory=OrbitTrajectory(frames=synthetic_frames),
            noise=DepthNoise() if synthetic_noise else None,
        )
    path = Path(spec)
    if not path.exists():
        raise DatasetNotFoundError(spec, "dataset path does not exist")
    kind = detect_kind(path) if kind == "auto" else kind
    if kind == "tum":
        return TUMDataset(path, intrinsics or TUM_DEFAULT)
    if kind == "replica":
        return ReplicaDataset(path, intrinsics or REPLICA)
    if kind == "rosbag":
        return RosbagDataset(path, intrinsics=intrinsics)
    return RedwoodDataset(path, intrinsics or PRIMESENSE)
