"""Replica in the NICE-SLAM layout: ``results/frameNNNNNN.jpg``, ``results/depthNNNNNN.png`` (scale 6553.5)
and ``traj.txt`` (one row-major camera-to-world 4x4 per line)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .._errors import DatasetError, DatasetNotFoundError
from ._frame import F64, Frame, Intrinsics, PoseSample, SequenceDataset
from ._io import read_color, read_depth

REPLICA = Intrinsics(width=1200, height=680, fx=600.0, fy=600.0, cx=599.5, cy=339.5)


def read_traj(path: Path) -> list[F64]:
    if not path.is_file():
        raise DatasetNotFoundError(str(path), "traj.txt does not exist")
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            v = np.array([float(x) for x in line.split()], dtype=np.float64)
        except ValueError as exc:
            raise DatasetError(f"{path}:{n}", "values must be numbers") from exc
        if v.size != 16:
            raise DatasetError(f"{path}:{n}", f"expected 16 numbers, got {v.size}")
        out.append(v.reshape(4, 4))
    return out


class ReplicaDataset(SequenceDataset):
    def __init__(
        self,
        root: str | Path,
        intrinsics: Intrinsics = REPLICA,
        depth_scale: float = 6553.5,
        fps: float = 30.0,
    ) -> None:
        self.root = Path(root)
        res = self.root / "results"
        if not res.is_dir():
            raise DatasetNotFoundError(str(res), "Replica (NICE-SLAM layout) needs a results/ folder")
        self.name = self.root.name
        self.intrinsics = intrinsics
        self.depth_scale = depth_scale
        self.fps = fps
        self._colors = sorted(res.glob("frame*.jpg")) or sorted(res.glob("frame*.png"))
        self._depths = sorted(res.glob("depth*.png"))
        if not self._colors or len(self._colors) != len(self._depths):
            raise DatasetError(str(res), f"{len(self._colors)} frames vs {len(self._depths)} depth images")
        self._poses = read_traj(self.root / "traj.txt")
        if len(self._poses) < len(self._colors):
            raise DatasetError("traj.txt", f"{len(self._poses)} poses for {len(self._colors)} frames")

    def __len__(self) -> int:
        return len(self._colors)

    def _load(self, index: int) -> Frame:
        return Frame(
            index=index,
            timestamp=index / self.fps,
            color=read_color(self._colors[index]),
            depth=read_depth(self._depths[index], self.depth_scale),
            intrinsics=self.intrinsics,
            T_world_cam=self._poses[index],
        )

    def reference_trajectory(self) -> Sequence[PoseSample] | None:
        return [PoseSample(timestamp=i / self.fps, T=self._poses[i]) for i in range(len(self))]
