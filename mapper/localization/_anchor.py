"""Drift correction of the shadow tracker during an outage: anchoring to the keyframe database.

The shadow tracker is a visual odometry: through a long outage its prediction
``T_map_shadow @ T_shadow_cam`` drifts away from the map (about 15 cm after 40 s on the synthetic
orbit). Every ``AnchorConfig.every`` covered frames, ``ShadowAnchor.register`` aligns the frame's depth
to the map: point-to-plane ICP (Open3D) from the shadow's prediction against the point clouds of the
nearest keyframes that see the view (keyframes made from trusted poses, so in the map frame). The
alignment is accepted only under a gate: enough keyframe overlap, ICP fitness, inlier RMSE, and a
correction no larger than the drift the shadow can have accumulated since the last accepted anchor.
Its translation is kept only along the directions the geometry constrains (eigenvectors of the mean
``n n^T`` over the correspondences with an eigenvalue of at least ``min_constraint``: one wall alone
lets ICP slide along it, a floor and a wall along their line); with no constrained direction the
alignment is refused. An accepted alignment
moves ``T_map_shadow`` part of the way, about the camera: the Kalman gain of the shadow's position
variance (grown by ``drift_m_per_s`` since the last alignment; zero when the primary handed over)
against the alignment's (``sigma_m``), at most ``gain``, and at most ``max_step_m`` / ``max_step_deg``
per alignment; so a fresh shadow is barely moved by registration noise, a drifted one is pulled back,
and the fused poses never jump. A rejected alignment changes nothing (the shadow's own estimate is the
fallback).

``icp_point_to_plane_reference`` is the readable numpy / scipy implementation of the same ICP that the
tests pin Open3D's fast path against."""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ..datasets._frame import F32, F64
from ._config import AnchorConfig
from ._keyframes import Keyframe, KeyframeDB, depth_cloud, rotation_deg


@dataclass
class AnchorResult:
    accepted: bool
    T_world_cam: F64 | None = None  # the aligned pose, when accepted
    T_icp: F64 | None = None  # what ICP converged to (also when the gate refused it)
    fitness: float = 0.0
    rmse_m: float = float("nan")
    shift_m: float = 0.0  # |ICP pose - prediction|, camera position
    shift_deg: float = 0.0
    constraint: float = 0.0  # smallest eigenvalue of mean(n n^T) over the correspondences, in [0, 1/3]
    constrained_dims: int = 0  # translation directions kept (eigenvalue >= min_constraint)
    keyframes: list[int] = field(default_factory=list)
    ms: float = 0.0
    reason: str = ""


def icp_point_to_plane_reference(
    src: F64, tgt: F64, normals: F64, T_init: F64, max_corr: float, iterations: int
) -> tuple[F64, float, float]:
    """Point-to-plane ICP as Open3D's ``registration_icp`` does it (the slow reference).

    ``src`` [N, 3] source points (their own frame), ``tgt`` / ``normals`` [M, 3] target points and unit
    normals. Per iteration: nearest target point within ``max_corr`` of each transformed source point,
    one Gauss-Newton step on ``sum(((R s + t - q) . n)^2)`` linearised at the identity (rotation as
    ``Rz Ry Rx``), stop when fitness and RMSE change by less than 1e-6. Returns (``T`` [4, 4],
    fitness = matched share of ``src``, RMSE of the matched point-to-point distances)."""
    tree = cKDTree(tgt)

    def corr(T: F64) -> tuple[F64, np.ndarray, np.ndarray, float, float]:
        p = src @ T[:3, :3].T + T[:3, 3]
        d, j = tree.query(p, k=1, distance_upper_bound=max_corr)
        ok = np.isfinite(d)
        fit = float(ok.mean()) if len(src) else 0.0
        rmse = float(np.sqrt(np.mean(d[ok] ** 2))) if ok.any() else 0.0
        return p, ok, j, fit, rmse

    T = T_init.astype(np.float64).copy()
    p, ok, j, fit, rmse = corr(T)
    for _ in range(iterations):
        if not ok.any():
            break
        s, q, n = p[ok], tgt[j[ok]], normals[j[ok]]
        r = np.einsum("ij,ij->i", s - q, n)
        J = np.concatenate([np.cross(s, n), n], axis=1)  # d r / d (rx, ry, rz, tx, ty, tz)
        x = np.linalg.solve(J.T @ J, -J.T @ r)
        U = np.eye(4)
        U[:3, :3] = Rotation.from_euler("xyz", x[:3]).as_matrix()  # extrinsic x, y, z = Rz Ry Rx
        U[:3, 3] = x[3:]
        T = U @ T
        prev = (fit, rmse)
        p, ok, j, fit, rmse = corr(T)
        if abs(prev[0] - fit) < 1e-6 and abs(prev[1] - rmse) < 1e-6:
            break
    return T, fit, rmse


def translation_constraint(normals: F64) -> float:
    """Smallest eigenvalue of the mean ``n n^T`` of unit normals [N, 3]: 1/3 for three orthogonal
    planes seen equally, 0 when some translation does not change any point-to-plane residual."""
    return float(constrained_projector(normals, 0.0)[1])


def constrained_projector(normals: F64, min_eig: float) -> tuple[F64, float, int]:
    """(projector [3, 3] onto the translation directions that the planes with these unit normals
    [N, 3] constrain: eigenvalue of the mean ``n n^T`` at least ``min_eig``, smallest eigenvalue, number
    of directions kept)."""
    if len(normals) < 3:
        return np.zeros((3, 3)), 0.0, 0
    w, V = np.linalg.eigh(normals.T @ normals / len(normals))
    keep = V[:, w >= min_eig] if min_eig > 0 else V
    P: F64 = keep @ keep.T
    return P, float(w[0]), int(keep.shape[1])


def camera_step(T_pred: F64, T_target: F64, s: float) -> F64:
    """The map-frame correction that moves ``T_pred`` the share ``s`` of the way to ``T_target``, about
    the camera (so a rotation does not swing the camera around the map origin)."""
    D = np.linalg.inv(T_pred) @ T_target
    part = np.eye(4)
    part[:3, :3] = Rotation.from_rotvec(Rotation.from_matrix(D[:3, :3]).as_rotvec() * s).as_matrix()
    part[:3, 3] = D[:3, 3] * s
    out: F64 = T_pred @ part @ np.linalg.inv(T_pred)
    return out


def anchor_gain(var_pred: float, config: AnchorConfig) -> float:
    """Share of an alignment to apply: the Kalman gain ``P / (P + R)`` of a prediction with position
    variance ``var_pred`` (m^2) against an alignment with ``R = sigma_m^2``, at most ``gain``."""
    return min(config.gain, var_pred / (var_pred + config.sigma_m**2))


def anchor_correction(T_pred: F64, T_anchor: F64, config: AnchorConfig, gain: float) -> tuple[F64, float]:
    """(map-frame correction ``S``, share applied): ``S @ T_pred`` goes ``gain`` of the way to
    ``T_anchor``, less when that step would exceed ``max_step_m`` or ``max_step_deg``."""
    dm = float(np.linalg.norm(T_anchor[:3, 3] - T_pred[:3, 3]))
    dd = rotation_deg(T_pred[:3, :3].T @ T_anchor[:3, :3])
    s = gain
    if dm * s > config.max_step_m:
        s = config.max_step_m / dm
    if dd * s > config.max_step_deg:
        s = config.max_step_deg / dd
    return camera_step(T_pred, T_anchor, s), s


class ShadowAnchor:
    """Registers covered frames to the keyframe database (see the module docstring)."""

    def __init__(self, db: KeyframeDB, config: AnchorConfig | None = None) -> None:
        self.db = db
        self.config = config or AnchorConfig()
        self._target: tuple[tuple[int, ...], o3d.geometry.PointCloud, F64, F64] | None = None

    def _keyframes(self, T_pred: F64) -> list[Keyframe]:
        c = self.config
        near = [k for k, _ in self.db.nearest(T_pred, c.keyframes + 6) if k.source in c.keyframe_sources]
        seen = [k for k in near if self.db.overlap(k, T_pred) >= c.min_overlap]
        return seen[: c.keyframes]

    def _cloud(self, kfs: list[Keyframe]) -> tuple[o3d.geometry.PointCloud, F64, F64]:
        ids = tuple(k.id for k in kfs)
        if self._target is None or self._target[0] != ids:
            tgt = o3d.geometry.PointCloud()
            for k in kfs:
                tgt += k.cloud
            pts = np.asarray(tgt.points, dtype=np.float64)
            nrm = np.asarray(tgt.normals, dtype=np.float64) if tgt.has_normals() else np.zeros_like(pts)
            self._target = (ids, tgt, pts, nrm)
        return self._target[1], self._target[2], self._target[3]

    def source_points(self, depth: F32) -> F64:
        """Camera-frame points [N, 3] of the frame used for the alignment."""
        c, kc = self.config, self.db.config
        step = max(1, round(self.db.K.width / c.cols))
        return depth_cloud(self.db.K, depth, np.eye(4), step, kc.depth_min, min(kc.depth_max, c.depth_max))

    def register(self, depth: F32, T_pred: F64, slack_m: float) -> AnchorResult:
        """The frame's pose aligned to the map from the prediction ``T_pred``, or a rejection.

        ``slack_m``: how far the prediction may have drifted (a larger correction is refused)."""
        t0 = time.perf_counter()
        c = self.config
        kfs = self._keyframes(T_pred)
        res = AnchorResult(False, keyframes=[k.id for k in kfs])

        def done(reason: str) -> AnchorResult:
            res.reason, res.ms = reason, 1000 * (time.perf_counter() - t0)
            return res

        if not kfs:
            return done("no keyframe sees the view")
        tgt, tgt_pts, tgt_n = self._cloud(kfs)
        if not tgt.has_normals() or len(tgt_pts) < 50:
            return done("keyframe clouds too small")
        src = self.source_points(depth)
        if len(src) < 50:
            return done("too little depth")
        reg = o3d.pipelines.registration
        r = reg.registration_icp(
            o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src)), tgt, c.max_corr_m, T_pred,
            reg.TransformationEstimationPointToPlane(), reg.ICPConvergenceCriteria(max_iteration=c.iterations),
        )  # fmt: skip
        T = np.array(r.transformation, dtype=np.float64)
        res.T_icp = T.copy()
        res.fitness, res.rmse_m = float(r.fitness), float(r.inlier_rmse)
        res.shift_deg = rotation_deg(T_pred[:3, :3].T @ T[:3, :3])
        corr = np.asarray(r.correspondence_set, dtype=np.int64)
        P, res.constraint, res.constrained_dims = constrained_projector(
            tgt_n[corr[:, 1]] if len(corr) else np.zeros((0, 3)), c.min_constraint
        )
        T[:3, 3] = T_pred[:3, 3] + P @ (T[:3, 3] - T_pred[:3, 3])  # slide only where constrained
        res.shift_m = float(np.linalg.norm(T[:3, 3] - T_pred[:3, 3]))
        if res.fitness < c.min_fitness:
            return done(f"fitness {res.fitness:.2f} < {c.min_fitness}")
        if res.rmse_m > c.max_rmse_m:
            return done(f"rmse {100 * res.rmse_m:.2f} cm > {100 * c.max_rmse_m:.2f}")
        if res.constrained_dims == 0:
            return done("no translation direction constrained (degenerate)")
        if res.shift_m > slack_m or res.shift_deg > c.max_shift_deg:
            return done(f"correction {100 * res.shift_m:.1f} cm / {res.shift_deg:.2f} deg beyond the drift")
        res.accepted, res.T_world_cam = True, T
        return done("")
