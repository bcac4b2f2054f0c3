"""Image and trajectory file helpers shared by the loaders."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .._errors import DatasetError, DatasetNotFoundError
from ._frame import F32, F64, U8


def read_color(path: Path) -> U8:
    """``[H, W, 3] uint8`` RGB."""
    if not path.is_file():
        raise DatasetNotFoundError(str(path), "colour image does not exist")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DatasetError(str(path), "OpenCV cannot decode this colour image")
    return np.ascontiguousarray(img[:, :, ::-1])


def read_depth(path: Path, depth_scale: float) -> F32:
    """``[H, W] float32`` metres from a 16-bit PNG holding ``metres * depth_scale``."""
    if not path.is_file():
        raise DatasetNotFoundError(str(path), "depth image does not exist")
    raw = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH)
    if raw is None:
        raise DatasetError(str(path), "OpenCV cannot decode this depth image")
    if raw.ndim != 2:
        raise DatasetError(str(path), f"depth must be single-channel, got shape {raw.shape}")
    return (raw.astype(np.float32) / np.float32(depth_scale)).astype(np.float32)


def write_depth(path: Path, depth: F32, depth_scale: float) -> None:
    raw = np.clip(np.round(depth * depth_scale), 0, 65535).astype(np.uint16)
    if not cv2.imwrite(str(path), raw):
        raise DatasetError(str(path), "OpenCV cannot write this depth image")


def write_color(path: Path, color: U8) -> None:
    if not cv2.imwrite(str(path), np.ascontiguousarray(color[:, :, ::-1])):
        raise DatasetError(str(path), "OpenCV cannot write this colour image")


def read_log(path: Path) -> list[F64]:
    """Redwood/Open3D ``.log``: per pose a line of three ints, then four matrix rows (camera-to-world)."""
    if not path.is_file():
        raise DatasetNotFoundError(str(path), "trajectory file does not exist")
    lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip()]
    if len(lines) % 5:
        raise DatasetError(str(path), f"{len(lines)} non-empty lines is not a multiple of 5")
    out: list[F64] = []
    for k in range(0, len(lines), 5):
        if len(lines[k]) != 3:
            raise DatasetError(f"{path}:{k + 1}", "expected a header line of three integers")
        try:
            T = np.array([[float(x) for x in row] for row in lines[k + 1 : k + 5]], dtype=np.float64)
        except ValueError as exc:
            raise DatasetError(f"{path}:{k + 2}", "matrix rows must be numbers") from exc
        if T.shape != (4, 4):
            raise DatasetError(f"{path}:{k + 2}", "expected four rows of four numbers")
        out.append(T)
    return out


def write_log(path: Path, poses: list[F64]) -> None:
    rows = []
    for i, T in enumerate(poses):
        rows.append(f"{i} {i} {i + 1}")
        rows.extend(" ".join(f"{v:.8f}" for v in r) for r in T)
    path.write_text("\n".join(rows) + "\n")
