"""Rigid-transform helpers: quaternions (x, y, z, w), pose interpolation, trajectory alignment."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .datasets._frame import F64


def pose_from_tq(t: F64, q_xyzw: F64) -> F64:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(q_xyzw).as_matrix()
    T[:3, 3] = t
    return T


def tq_from_pose(T: F64) -> tuple[F64, F64]:
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_quat()


def interpolate_poses(times: F64, poses: F64, query: F64) -> F64:
    """SLERP rotation + linear translation. ``times`` [N] increasing, ``poses`` [N, 4, 4], ``query`` [M]
    inside ``[times[0], times[-1]]``. Returns [M, 4, 4]."""
    times = np.asarray(times, dtype=np.float64)
    query = np.atleast_1d(np.asarray(query, dtype=np.float64))
    if len(times) == 1:
        return np.repeat(poses[:1], len(query), axis=0)
    slerp = Slerp(times, Rotation.from_matrix(poses[:, :3, :3]))
    out = np.repeat(np.eye(4)[None], len(query), axis=0)
    out[:, :3, :3] = slerp(query).as_matrix()
    for k in range(3):
        out[:, k, 3] = np.interp(query, times, poses[:, k, 3])
    return out


def umeyama_rigid(src: F64, dst: F64) -> F64:
    """Rigid ``T`` (no scale) minimising ``|| T src - dst ||``; ``src``, ``dst`` [N, 3]."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    H = (src - mu_s).T @ (dst - mu_d)
    U, _, Vt = np.linalg.svd(H)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(Vt.T @ U.T))
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = mu_d - R @ mu_s
    return T


def ate_rmse(estimated: F64, reference: F64, align: bool = True) -> float:
    """Absolute trajectory error (RMSE of positions, metres) of [N, 4, 4] poses, after rigid alignment."""
    p, q = estimated[:, :3, 3], reference[:, :3, 3]
    if align and len(p) >= 3:
        T = umeyama_rigid(p, q)
        p = p @ T[:3, :3].T + T[:3, 3]
    return float(np.sqrt(np.mean(np.sum((p - q) ** 2, axis=1))))


def look_at(eye: F64, target: F64, up: F64 | None = None) -> F64:
    """``T_world_cam`` (OpenCV camera: z forward, y down) at ``eye`` looking at ``target``."""
    up = np.array([0.0, 0.0, 1.0]) if up is None else up
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T
