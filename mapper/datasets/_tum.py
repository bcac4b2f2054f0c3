"""TUM RGB-D layout: ``rgb.txt``, ``depth.txt`` (``timestamp path``), optional ``groundtruth.txt``
(``timestamp tx ty tz qx qy qz qw``), depth PNG scaled by 5000."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .._errors import DatasetError, DatasetNotFoundError
from .._geometry import interpolate_poses, pose_from_tq
from ._frame import F64, Frame, Intrinsics, PoseSample, SequenceDataset
from ._io import read_color, read_depth

TUM_DEFAULT = Intrinsics(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)


def read_stamped_list(path: Path) -> list[tuple[float, list[str]]]:
    if not path.is_file():
        raise DatasetNotFoundError(str(path), "file does not exist")
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.replace(",", " ").split()
        try:
            out.append((float(parts[0]), parts[1:]))
        except ValueError as exc:
            raise DatasetError(f"{path}:{n}", "first column must be a timestamp") from exc
    return out


def associate(a: Sequence[float], b: Sequence[float], max_dt: float) -> list[tuple[int, int]]:
    """Greedy one-to-one nearest-timestamp matching (the TUM ``associate.py`` rule)."""
    bt = np.asarray(b)
    cands: list[tuple[float, int, int]] = []
    for i, t in enumerate(a):
        if len(bt) == 0:
            break
        d = np.abs(bt - t)
        for j in np.nonzero(d <= max_dt)[0].tolist():
            cands.append((float(d[j]), i, int(j)))
    cands.sort()
    used_a: set[int] = set()
    used_b: set[int] = set()
    pairs = []
    for _, ia, jb in cands:
        if ia not in used_a and jb not in used_b:
            used_a.add(ia)
            used_b.add(jb)
            pairs.append((ia, jb))
    return sorted(pairs)


class TUMDataset(SequenceDataset):
    def __init__(
        self,
        root: str | Path,
        intrinsics: Intrinsics = TUM_DEFAULT,
        depth_scale: float = 5000.0,
        max_dt: float = 0.02,
    ) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetNotFoundError(str(self.root), "dataset folder does not exist")
        self.name = self.root.name
        self.intrinsics = intrinsics
        self.depth_scale = depth_scale
        rgb = read_stamped_list(self.root / "rgb.txt")
        depth = read_stamped_list(self.root / "depth.txt")
        pairs = associate([t for t, _ in rgb], [t for t, _ in depth], max_dt)
        if not pairs:
            raise DatasetError(str(self.root), f"no rgb/depth pair within {max_dt} s")
        self._frames = [(rgb[i][0], self.root / rgb[i][1][0], self.root / depth[j][1][0]) for i, j in pairs]
        self._gt_t: F64 | None = None
        self._gt_T: F64 | None = None
        gt = self.root / "groundtruth.txt"
        if gt.is_file():
            rows = read_stamped_list(gt)
            if any(len(v) != 7 for _, v in rows):
                raise DatasetError(str(gt), "rows must be 'timestamp tx ty tz qx qy qz qw'")
            self._gt_t = np.array([t for t, _ in rows])
            vals = np.array([[float(x) for x in v] for _, v in rows])
            self._gt_T = np.stack([pose_from_tq(v[:3], v[3:]) for v in vals])

    def __len__(self) -> int:
        return len(self._frames)

    def _pose_at(self, t: float) -> F64 | None:
        if self._gt_t is None or self._gt_T is None:
            return None
        if t < self._gt_t[0] - 0.02 or t > self._gt_t[-1] + 0.02:
            return None
        tc = float(np.clip(t, self._gt_t[0], self._gt_t[-1]))
        out: F64 = interpolate_poses(self._gt_t, self._gt_T, np.array([tc]))[0]
        return out

    def _load(self, index: int) -> Frame:
        t, c, d = self._frames[index]
        return Frame(
            index=index,
            timestamp=t,
            color=read_color(c),
            depth=read_depth(d, self.depth_scale),
            intrinsics=self.intrinsics,
            T_world_cam=self._pose_at(t),
        )

    def reference_trajectory(self) -> Sequence[PoseSample] | None:
        out = []
        for t, _, _ in self._frames:
            T = self._pose_at(t)
            if T is not None:
                out.append(PoseSample(timestamp=t, T=T))
        return out or None
