"""Redwood / Open3D reconstruction-system layout: ``image/`` or ``color/``, ``depth/``, optional
``rgbd.match`` and a ``.log`` camera-to-world trajectory."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from .._errors import DatasetError, DatasetNotFoundError
from ._frame import Frame, Intrinsics, PoseSample, SequenceDataset
from ._io import read_color, read_depth, read_log

PRIMESENSE = Intrinsics(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)
_IMG = (".jpg", ".jpeg", ".png")


class RedwoodDataset(SequenceDataset):
    def __init__(
        self,
        root: str | Path,
        intrinsics: Intrinsics = PRIMESENSE,
        depth_scale: float = 1000.0,
        fps: float = 30.0,
        trajectory: str | None = None,
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetNotFoundError(str(self.root), "dataset folder does not exist")
        self.name = self.root.name
        self.intrinsics = intrinsics
        self.depth_scale = depth_scale
        self.fps = fps
        match = self.root / "rgbd.match"
        if match.is_file():
            pairs = [ln.split() for ln in match.read_text().splitlines() if ln.strip()]
            self._pairs = [(self.root / c, self.root / d) for d, c in (p[:2] for p in pairs)]
        else:
            cdir = next((self.root / n for n in ("image", "color", "rgb") if (self.root / n).is_dir()), None)
            ddir = self.root / "depth"
            if cdir is None or not ddir.is_dir():
                raise DatasetNotFoundError(str(self.root), "needs image/ (or color/) and depth/ folders")
            colors = sorted(p for p in cdir.iterdir() if p.suffix.lower() in _IMG)
            depths = sorted(p for p in ddir.iterdir() if p.suffix.lower() == ".png")
            if len(colors) != len(depths):
                raise DatasetError(str(self.root), f"{len(colors)} colour vs {len(depths)} depth images")
            self._pairs = list(zip(colors, depths, strict=True))
        if not self._pairs:
            raise DatasetError(str(self.root), "no frames")
        logs = (
            [self.root / trajectory]
            if trajectory
            else sorted(self.root.glob("trajectory*.log")) or sorted(self.root.glob("*.log"))
        )
        self._poses = read_log(logs[0]) if logs else None
        if self._poses is not None and len(self._poses) < len(self._pairs):
            raise DatasetError(str(logs[0]), f"{len(self._poses)} poses for {len(self._pairs)} frames")

    def __len__(self) -> int:
        return len(self._pairs)

    def _load(self, index: int) -> Frame:
        cpath, dpath = self._pairs[index]
        return Frame(
            index=index,
            timestamp=index / self.fps,
            color=read_color(cpath),
            depth=read_depth(dpath, self.depth_scale),
            intrinsics=self.intrinsics,
            T_world_cam=None if self._poses is None else self._poses[index],
        )

    def reference_trajectory(self) -> Sequence[PoseSample] | None:
        if self._poses is None:
            return None
        return [PoseSample(timestamp=i / self.fps, T=self._poses[i]) for i in range(len(self))]
