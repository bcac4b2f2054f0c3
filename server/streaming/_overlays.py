"""What the host draws into remote-stereo frames besides the map, as the operator client draws it: the
session's highlighted objects (their Gaussians lit towards yellow), per-object quality as a colour (asked
for by the pose message), the pending and accepted proposals' routes and goals, the robot and its trail.
Gathered from the tool context once per frame (``gather``), applied per eye (``tint``, ``draw``)."""

from __future__ import annotations

import colorsys
from collections import deque

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from tools import SceneEmptyError, ToolContext

NEAR = 0.05
HIGHLIGHT = np.array([1.0, 0.85, 0.1], np.float32)
PENDING = (255, 204, 51)  # the client's 0xffcc33
ACCEPTED = (51, 221, 119)  # 0x33dd77
ROBOT = (58, 160, 255)  # 0x3aa0ff
TRAIL_KEEP = 2000


class Route(BaseModel):
    points: list[tuple[float, float]]
    color: tuple[int, int, int]


class Overlays(BaseModel):
    model_config = ConfigDict(frozen=True)

    highlights: frozenset[int] = frozenset()
    quality: dict[int, tuple[float, float, float]] = Field(default_factory=dict, description="object -> rgb")
    routes: list[Route] = Field(default_factory=list)
    robot: tuple[float, float, float] | None = None  # x, y, yaw
    trail: list[tuple[float, float]] = Field(default_factory=list)


def quality_rgb(psnr_db: float | None, coverage: float | None) -> tuple[float, float, float]:
    """The client's ``qualityColor``: PSNR 15 dB red .. 30 dB green, darker below 50 % coverage."""
    if psnr_db is None:
        return (0.53, 0.53, 0.53)
    t = min(1.0, max(0.0, (psnr_db - 15.0) / 15.0))
    r, g, b = colorsys.hls_to_rgb(t * 0.33, 0.5, 0.9)
    k = 0.5 + 0.5 * min(1.0, (1.0 if coverage is None else coverage) / 0.5)
    return (r * k, g * k, b * k)


def gather(
    ctx: ToolContext, session_id: str | None, trail: deque[tuple[float, float]], quality: bool
) -> Overlays:
    """The overlays of ``session_id`` (none of a session's own without one) from the newest state; none
    before the mapper's first version (the eyes show the background until then)."""
    highlights: frozenset[int] = frozenset()
    routes: list[Route] = []
    try:
        view = ctx.view()  # the newest snapshot; it also places a robot that has no pose yet
    except SceneEmptyError:
        return Overlays(highlights=highlights, quality={}, routes=routes, robot=None, trail=list(trail))
    pose = ctx.robot.pose()
    robot = None if pose is None else (pose.x, pose.y, pose.yaw)
    if robot is not None and (not trail or np.hypot(trail[-1][0] - robot[0], trail[-1][1] - robot[1]) > 0.05):
        trail.append((robot[0], robot[1]))
    if session_id is not None:
        highlights = frozenset(ctx.session(session_id, create=False).highlights)
        for p in ctx.proposals.list(session_id):
            if p.status not in ("pending", "accepted"):
                continue
            pts: list[tuple[float, float]] = []
            if robot is not None and p.status == "pending":
                pts.append((robot[0], robot[1]))
            for w in p.waypoints:
                pts += [(q.x, q.y) for q in w.path]
                pts.append((w.pose.x, w.pose.y))
            routes.append(Route(points=pts, color=PENDING if p.status == "pending" else ACCEPTED))
    colours: dict[int, tuple[float, float, float]] = {}
    if quality:
        for o in view.scene.objects:
            colours[o.id] = quality_rgb(o.quality.psnr_db if o.quality else None, o.coverage)
    return Overlays(highlights=highlights, quality=colours, routes=routes, robot=robot, trail=list(trail))


def new_trail() -> deque[tuple[float, float]]:
    return deque(maxlen=TRAIL_KEEP)


def tint(rgb: np.ndarray, object_ids: np.ndarray | None, ov: Overlays) -> np.ndarray:
    """Per-Gaussian colours [N, 3] with the quality colours and the highlights applied (a copy)."""
    if object_ids is None or (not ov.highlights and not ov.quality):
        return rgb
    out = rgb.copy()
    if ov.quality:
        ids = np.fromiter(ov.quality, np.int64, len(ov.quality))
        cols = np.array([ov.quality[i] for i in ids.tolist()], np.float32).reshape(-1, 3)
        order = np.argsort(ids)
        pos = np.searchsorted(ids[order], object_ids)
        pos = np.clip(pos, 0, len(ids) - 1)
        hit = ids[order][pos] == object_ids
        out[hit] = 0.3 * out[hit] + 0.7 * cols[order][pos[hit]]
    if ov.highlights:
        lit = np.isin(object_ids, np.fromiter(ov.highlights, np.int64, len(ov.highlights)))
        out[lit] = 0.4 * out[lit] + 0.6 * HIGHLIGHT
    return out


def _project(pts: np.ndarray, T_cam_world: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pc = pts @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    z = pc[:, 2]
    zs = np.where(z > NEAR, z, 1.0)
    return np.stack([K[0] * pc[:, 0] / zs + K[2], K[1] * pc[:, 1] / zs + K[3]], 1), z


def _polyline(img: np.ndarray, xy: list[tuple[float, float]], height: float, color: tuple[int, int, int],
              T: np.ndarray, K: np.ndarray, thickness: int = 2) -> None:  # fmt: skip
    if len(xy) < 2:
        return
    pts = np.c_[np.asarray(xy, float), np.full(len(xy), height)]
    uv, z = _project(pts, T, K)
    lim = 4 * max(img.shape)  # cv2 takes int32 pixels: keep far-off ends in range
    for a in range(len(pts) - 1):
        if z[a] <= NEAR or z[a + 1] <= NEAR:  # behind the eye: not drawn (no clipping)
            continue
        p0 = tuple(int(v) for v in np.clip(np.round(uv[a]), -lim, lim))
        p1 = tuple(int(v) for v in np.clip(np.round(uv[a + 1]), -lim, lim))
        cv2.line(img, p0, p1, color, thickness, cv2.LINE_AA)


def draw(img: np.ndarray, T_cam_world: np.ndarray, K: np.ndarray, ov: Overlays) -> np.ndarray:
    """The routes, goals, trail and robot drawn into the eye's RGB image (in place; also returned).
    ``K`` = fx, fy, cx, cy."""
    _polyline(img, ov.trail, 0.03, ROBOT, T_cam_world, K, 1)
    for r in ov.routes:
        _polyline(img, r.points, 0.05, r.color, T_cam_world, K)
        gx, gy = r.points[-1]
        ring = [(gx + 0.22 * np.cos(a), gy + 0.22 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 17)]
        _polyline(img, ring, 0.04, r.color, T_cam_world, K)
    if ov.robot is not None:
        x, y, yaw = ov.robot
        body = [(x + 0.22 * np.cos(a), y + 0.22 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 17)]
        _polyline(img, body, 0.15, ROBOT, T_cam_world, K, 3)
        _polyline(
            img,
            [(x, y), (x + 0.4 * np.cos(yaw), y + 0.4 * np.sin(yaw))],
            0.15,
            (255, 255, 255),
            T_cam_world,
            K,
        )
    return img
