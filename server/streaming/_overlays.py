"""What the host draws into remote-stereo frames besides the map, as the operator client draws it: the
session's highlighted objects (their Gaussians lit towards yellow), per-object quality as a colour (asked
for by the pose message), the pending and accepted proposals' routes and goals, the robot and its trail,
and the named places (a ring on the spot and its name above it). Gathered from the tool context
(``gather``), applied per eye (``tint``, ``draw``).

Lines and labels are depth-tested against the eye's depth buffer (the TSDF mesh's z-buffer, when the
renderer has a mesh): a route behind a wall is hidden where the wall covers it, as in the client's 3D view.
Segments that cross the eye's near plane are clipped to it."""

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
PLACE = (153, 238, 255)  # the client's #9fe
TRAIL_KEEP = 2000
DEPTH_TOL_M = 0.03  # a line point this far behind the depth buffer's surface still shows
LABEL_UP_M = 0.3  # a place's name floats this far above its point (the client's sprite)


class Route(BaseModel):
    points: list[tuple[float, float]]
    color: tuple[int, int, int]


class Place(BaseModel):
    name: str = Field(min_length=1, max_length=40)
    point: tuple[float, float, float]


class Overlays(BaseModel):
    model_config = ConfigDict(frozen=True)

    highlights: frozenset[int] = frozenset()
    quality: dict[int, tuple[float, float, float]] = Field(default_factory=dict, description="object -> rgb")
    routes: list[Route] = Field(default_factory=list)
    robot: tuple[float, float, float] | None = None  # x, y, yaw
    trail: list[tuple[float, float]] = Field(default_factory=list)
    places: list[Place] = Field(default_factory=list)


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
    places = [
        Place(name=name[:40], point=(float(p[0]), float(p[1]), float(p[2])))
        for name, p in ((r.name or "", r.point) for r in ctx.places().values())
        if name and p is not None and len(p) == 3 and all(np.isfinite(p))
    ]
    return Overlays(
        highlights=highlights, quality=colours, routes=routes, robot=robot, trail=list(trail), places=places
    )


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
    return _pixels(pc, K), pc[:, 2]


def _pixels(pc: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Camera-space points [N, 3] -> pixels [N, 2] (points at or behind the near plane: meaningless)."""
    z = pc[:, 2]
    zs = np.where(z > NEAR, z, 1.0)
    return np.stack([K[0] * pc[:, 0] / zs + K[2], K[1] * pc[:, 1] / zs + K[3]], 1)


def _shown(uv: np.ndarray, z: np.ndarray, depth: np.ndarray | None) -> np.ndarray:
    """Per point: not hidden by the depth buffer (points outside the image count as shown)."""
    vis = z > NEAR
    if depth is None:
        return vis
    h, w = depth.shape
    px, py = np.round(uv[:, 0]).astype(np.int64), np.round(uv[:, 1]).astype(np.int64)
    inside = vis & (px >= 0) & (px < w) & (py >= 0) & (py < h)
    vis[inside] = z[inside] <= depth[py[inside], px[inside]] + DEPTH_TOL_M
    return vis


def _runs(vis: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) of each run of True."""
    d = np.diff(np.r_[0, vis.astype(np.int8), 0])
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _segment(img: np.ndarray, a: np.ndarray, b: np.ndarray, color: tuple[int, int, int], K: np.ndarray,
             thickness: int, depth: np.ndarray | None) -> None:  # fmt: skip
    """The camera-space segment a-b: clipped to the near plane, sampled about once a pixel, each sample
    depth-tested; the shown runs drawn."""
    za, zb = a[2], b[2]
    if za <= NEAR and zb <= NEAR:
        return
    near = NEAR * 1.001
    if za <= NEAR:
        a = a + (b - a) * (near - za) / (zb - za)
    elif zb <= NEAR:
        b = b + (a - b) * (near - zb) / (za - zb)
    lim = 4 * max(img.shape)  # cv2 takes int32 pixels: keep far-off ends in range
    ends = np.clip(_pixels(np.stack([a, b]), K), -lim, lim)
    n = int(min(np.hypot(*(ends[1] - ends[0])), 2 * lim)) + 2
    pc = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    uv = np.clip(_pixels(pc, K), -lim, lim)
    pix = np.round(uv).astype(np.int32)
    for s, e in _runs(_shown(uv, pc[:, 2], depth)):
        if e - s >= 2:
            cv2.polylines(img, [pix[s:e]], False, color, thickness, cv2.LINE_AA)
        else:
            cv2.circle(img, (int(pix[s, 0]), int(pix[s, 1])), max(1, thickness // 2), color, -1, cv2.LINE_AA)


def _polyline(img: np.ndarray, xy: list[tuple[float, float]], height: float, color: tuple[int, int, int],
              T: np.ndarray, K: np.ndarray, thickness: int = 2, depth: np.ndarray | None = None) -> None:  # fmt: skip
    if len(xy) < 2:
        return
    pts = np.c_[np.asarray(xy, float), np.full(len(xy), height)]
    pc = pts @ T[:3, :3].T + T[:3, 3]
    for k in range(len(pts) - 1):
        _segment(img, pc[k], pc[k + 1], color, K, thickness, depth)


def _ring(x: float, y: float, r: float) -> list[tuple[float, float]]:
    return [(x + r * np.cos(a), y + r * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 17)]


def _label(img: np.ndarray, text: str, at: np.ndarray, color: tuple[int, int, int], T: np.ndarray,
           K: np.ndarray, depth: np.ndarray | None) -> None:  # fmt: skip
    """``text`` centred above the map point ``at`` when that point is in front of the eye and not hidden."""
    pc = (T[:3, :3] @ at + T[:3, 3])[None]
    uv = _pixels(pc, K)
    if not _shown(uv, pc[:, 2], depth)[0]:
        return
    h = img.shape[0]
    scale = max(0.3, h / 640)
    text = text.encode("ascii", "replace").decode()  # Hershey fonts are ASCII
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    u, v = uv[0]
    if not (-tw < u < img.shape[1] + tw and 0 < v < h + th):
        return
    org = (round(u - tw / 2), round(v))
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)  # outline
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


def draw(
    img: np.ndarray, T_cam_world: np.ndarray, K: np.ndarray, ov: Overlays, depth: np.ndarray | None = None
) -> np.ndarray:
    """The routes, goals, trail, robot and named places drawn into the eye's RGB image (in place; also
    returned). ``K`` = fx, fy, cx, cy; ``depth`` [H, W] camera z of the nearest surface (inf: none), or
    None for no depth test."""
    T = T_cam_world
    _polyline(img, ov.trail, 0.03, ROBOT, T, K, 1, depth)
    for r in ov.routes:
        if not r.points:
            continue
        _polyline(img, r.points, 0.05, r.color, T, K, 2, depth)
        gx, gy = r.points[-1]
        _polyline(img, _ring(gx, gy, 0.22), 0.04, r.color, T, K, 2, depth)
    for p in ov.places:
        x, y, z = p.point
        _polyline(img, _ring(x, y, 0.12), z + 0.02, PLACE, T, K, 1, depth)
        _label(img, "+ " + p.name, np.array([x, y, z + LABEL_UP_M]), PLACE, T, K, depth)
    if ov.robot is not None:
        x, y, yaw = ov.robot
        _polyline(img, _ring(x, y, 0.22), 0.15, ROBOT, T, K, 3, depth)
        heading = [(x, y), (x + 0.4 * np.cos(yaw), y + 0.4 * np.sin(yaw))]
        _polyline(img, heading, 0.15, (255, 255, 255), T, K, 2, depth)
    return img
