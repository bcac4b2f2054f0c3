"""Per-object rendering quality (``scene_model.ObjectQuality``): PSNR of the *current* map's rendering
against the observed pixels inside the object's mask, pooled over its ``window`` most recent segmented
views.

Each segmented view keeps the observed colour and sensor depth of its mask pixels and its pose; the
tracker re-renders a view whenever the map changed since its last rendering (``stale`` / ``refresh``),
so the published number is the finished map's error on the object's own views, not a prediction made
once when the view arrived (the map then had not fused it yet, and early views were predicted by a
half-empty map: those stale numbers ranked objects against an offline evaluation at rho -0.32). A view
of an object re-observed from new viewpoints is rendered by a map that fused them, so its PSNR rises
as the object's surface fills in.

``quality_reference`` is the slow oracle: the same PSNR from full-frame renderings of each view.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Collection, Sequence

import numpy as np
import numpy.typing as npt

from scene_model import ObjectQuality

from ._errors import SemanticsInputError

U8 = npt.NDArray[np.uint8]
F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
Mask = npt.NDArray[np.bool_]
# the map's rendering of a view: (T_world_cam [4, 4], K [3, 3], width, height, prior) -> [H, W, 3] uint8
# (or None when the map cannot render); prior = (depth [H, W] float32, window m): pixels with depth < 0
# are not needed, > 0 are searched near that depth (``TSDFFusion.raycast``)
Render = Callable[[F64, F64, int, int, tuple[F32, float] | None], U8 | None]


def masked_sse(rendered: U8, observed: U8, mask: Mask) -> tuple[float, int]:
    """Sum of squared errors (colours in [0, 1], summed over channels) and pixel count inside ``mask``."""
    if rendered.shape != observed.shape or rendered.ndim != 3:
        raise SemanticsInputError(
            "rendered", f"shape {rendered.shape} differs from observed {observed.shape}"
        )
    if mask.shape != rendered.shape[:2]:
        raise SemanticsInputError("mask", f"shape {mask.shape} differs from image {rendered.shape[:2]}")
    r = rendered[mask].astype(np.float64) / 255.0
    o = observed[mask].astype(np.float64) / 255.0
    return float(((r - o) ** 2).sum()), int(mask.sum())


def psnr_from_sse(sse: float, pixels: int, channels: int = 3) -> float | None:
    if pixels <= 0:
        return None
    mse = sse / (pixels * channels)
    return 99.0 if mse <= 1e-10 else 10.0 * math.log10(1.0 / mse)


class QualityView:
    """One segmented view as the tracker keeps it: pose, intrinsics, and per object the flat pixel
    indices of its mask with their observed colours; the sensor depth of all those pixels (the
    rendering's search prior); per object the squared error of the latest rendering."""

    __slots__ = ("K", "T", "depth", "generation", "height", "index", "members", "sse", "timestamp", "width")

    def __init__(
        self, index: int, timestamp: float, T_world_cam: F64, K: F64, depth: F32, width: int, height: int
    ) -> None:
        self.index, self.timestamp = index, timestamp
        self.T, self.K = np.asarray(T_world_cam, np.float64), np.asarray(K, np.float64)
        self.depth = depth  # [H, W] float32, the view's sensor depth (kept by reference, never written)
        self.width, self.height = width, height
        self.members: dict[int, tuple[I64, U8]] = {}  # instance -> (flat pixel indices, [N, 3] observed)
        self.sse: dict[int, tuple[float, int]] = {}  # instance -> (sse, pixels) of the latest rendering
        self.generation = -1  # the map generation of the latest rendering (-1: never rendered)

    def prior(self, window: float | None) -> tuple[F32, float]:
        """The rendering's search prior: -1 (not needed) outside the members' pixels; on them 0 (march the
        whole ray) when ``window`` is None, else the sensor depth (search within ``window`` m of it)."""
        p = np.full(self.height * self.width, -1.0, np.float32)
        for idx, _ in self.members.values():
            p[idx] = 0.0 if window is None else self.depth.reshape(-1)[idx]
        return p.reshape(self.height, self.width), 1.0 if window is None else window

    def score(self, rendered: U8, generation: int) -> None:
        """Every member's squared error against ``rendered`` [H, W, 3] uint8."""
        if rendered.shape != (self.height, self.width, 3):
            raise SemanticsInputError(
                "rendered", f"shape {rendered.shape} differs from the view's {(self.height, self.width, 3)}"
            )
        flat = rendered.reshape(-1, 3)
        for iid, (idx, obs) in self.members.items():
            d = (flat[idx].astype(np.float64) - obs.astype(np.float64)) / 255.0
            self.sse[iid] = (float((d * d).sum()), int(idx.size))
        self.generation = generation


def viewpoint_distance(T_a: F64, T_b: F64, metres_per_radian: float = 1.0) -> float:
    """Camera centre distance (m) plus ``metres_per_radian`` times the angle between the optical axes."""
    za, zb = T_a[:3, 2], T_b[:3, 2]
    cos = float(np.dot(za, zb) / max(1e-12, float(np.linalg.norm(za) * np.linalg.norm(zb))))
    return float(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3])) + metres_per_radian * math.acos(
        max(-1.0, min(1.0, cos))
    )


def viewpoint_distances(Ts: Sequence[F64], metres_per_radian: float = 1.0) -> F64:
    """``[n, n]`` ``viewpoint_distance`` of every pair of ``Ts`` (``T_world_cam`` [4, 4] each) at once (the
    pairwise loop is the reference, tested equal); the diagonal is 0."""
    T = np.asarray(Ts, np.float64).reshape(-1, 4, 4)
    c, z = T[:, :3, 3], T[:, :3, 2]
    d = np.sqrt(((c[:, None, :] - c[None, :, :]) ** 2).sum(axis=2))
    nz = np.linalg.norm(z, axis=1)
    cos = (z @ z.T) / np.maximum(1e-12, nz[:, None] * nz[None, :])
    out: F64 = d + metres_per_radian * np.arccos(np.clip(cos, -1.0, 1.0))
    np.fill_diagonal(out, 0.0)
    return out


class QualityTracker:
    """Per-instance PSNR of the current map over up to ``window`` viewpoint-diverse segmented views of the
    instance (its newest always among them)."""

    def __init__(self, window: int = 8, min_pixels: int = 20) -> None:
        if window < 1:
            raise SemanticsInputError("window", f"must be >= 1, got {window}")
        if min_pixels < 1:
            raise SemanticsInputError("min_pixels", f"must be >= 1, got {min_pixels}")
        self.window = window
        self.min_pixels = min_pixels
        self._views: dict[int, QualityView] = {}  # frame index -> view
        self._of: dict[int, deque[int]] = {}  # instance -> frame indices of its recent views (oldest first)
        self.renders = 0  # views rendered so far (refresh work)

    # -- recording ------------------------------------------------------------------------
    def add_view(
        self,
        index: int,
        timestamp: float,
        T_world_cam: F64,
        K: F64,
        color: U8,
        depth: F32,
        masks: Sequence[tuple[int, Mask]],
    ) -> QualityView | None:
        """Record a segmented view: ``masks`` = (instance id, [H, W] bool mask) of its detections. Masks
        under ``min_pixels`` are left out. Returns the view (its rendering still to come: ``stale``)."""
        if color.ndim != 3 or color.shape[2] != 3:
            raise SemanticsInputError("color", f"must be [H, W, 3], got {color.shape}")
        h, w = color.shape[:2]
        if depth.shape != (h, w):
            raise SemanticsInputError("depth", f"shape {depth.shape} differs from colour {(h, w)}")
        view = self._views.get(index)
        if view is None:
            view = QualityView(index, timestamp, T_world_cam, K, depth, w, h)
            self._views[index] = view
        flat = color.reshape(-1, 3)
        for iid, mask in masks:
            if mask.shape != (h, w):
                raise SemanticsInputError("mask", f"shape {mask.shape} differs from image {(h, w)}")
            idx = np.flatnonzero(mask)
            if idx.size < self.min_pixels:
                continue
            if iid in view.members:  # two detections of one view went to one instance: one pixel set
                idx = np.union1d(view.members[iid][0], idx)
            view.members[iid] = (idx.astype(np.int64), flat[idx].copy())
            view.sse.pop(iid, None)
            view.generation = -1
            self._attach(iid, index)
        if not view.members:
            self._views.pop(index, None)
            return None
        return view

    def _attach(self, iid: int, index: int) -> None:
        dq = self._of.setdefault(iid, deque())
        if index not in dq:
            dq.append(index)
            order = sorted(dq, key=lambda i: (self._views[i].timestamp if i in self._views else math.inf, i))
            dq.clear()
            dq.extend(order)
        self._trim(iid)

    def _trim(self, iid: int) -> None:
        """Keep ``window`` viewpoint-diverse views: the newest always; while too many, the view whose two
        nearest other viewpoints are nearest (``viewpoint_distance``, summed; ties: the older) goes, so the
        views spread over the viewpoints seen and an object re-observed from new viewpoints keeps its
        earlier ones too (the number compares the same views before and after)."""
        dq = self._of[iid]
        while len(dq) > self.window:
            ids = list(dq)
            D = viewpoint_distances([self._views[i].T for i in ids])
            best, victim = math.inf, ids[0]
            for a in range(len(ids) - 1):  # never the newest
                d = np.sort(np.delete(D[a], a))
                score = float(d[0] + (d[1] if len(d) > 1 else d[0]))
                if score < best - 1e-9:
                    best, victim = score, ids[a]
            dq.remove(victim)
            self._detach(iid, victim)

    def _detach(self, iid: int, index: int) -> None:
        view = self._views.get(index)
        if view is None:
            return
        view.members.pop(iid, None)
        view.sse.pop(iid, None)
        if not view.members:
            del self._views[index]

    def merge(self, absorbed_id: int, survivor_id: int) -> None:
        """The absorbed instance's views become the survivor's (the ``window`` newest of both kept); a
        view both were in gets one pixel set, re-scored at its next rendering."""
        dq = self._of.pop(absorbed_id, None)
        if not dq:
            return
        mine = self._of.setdefault(survivor_id, deque())
        for index in dq:
            view = self._views[index]
            idx, obs = view.members.pop(absorbed_id)
            s = view.sse.pop(absorbed_id, None)
            if survivor_id in view.members:
                sidx, sobs = view.members[survivor_id]
                allidx, allobs = np.concatenate([sidx, idx]), np.concatenate([sobs, obs])
                idx, first = np.unique(allidx, return_index=True)
                obs = allobs[first]
                old = view.sse.pop(survivor_id, None)
                if s is not None and old is not None:  # until re-rendered: both parts' errors
                    view.sse[survivor_id] = (s[0] + old[0], s[1] + old[1])
                view.generation = -1
            elif s is not None:
                view.sse[survivor_id] = s
            view.members[survivor_id] = (idx, obs)
            if index not in mine:
                mine.append(index)
        order = sorted(mine, key=lambda i: (self._views[i].timestamp, i))
        mine.clear()
        mine.extend(order)
        self._trim(survivor_id)

    def forget(self, instance_id: int) -> None:
        """Drop an instance's views (a removed / split instance)."""
        for index in self._of.pop(instance_id, ()):
            self._detach(instance_id, index)

    # -- rendering ------------------------------------------------------------------------
    def stale(self, generation: int, prefer: Collection[int] = ()) -> list[QualityView]:
        """Views whose latest rendering is older than map ``generation``: first the views of the instances
        in ``prefer`` (those a just-fused frame observed: the map changed where they are), then the rest;
        each group least recently rendered first (ties: the oldest view first)."""
        want = set(prefer)
        out = [v for v in self._views.values() if v.generation < generation]
        out.sort(key=lambda v: (want.isdisjoint(v.members), v.generation, v.timestamp, v.index))
        return out

    def refresh(
        self,
        render: Render,
        generation: int,
        max_views: int | None = None,
        window: float | None = None,
        prefer: Collection[int] = (),
    ) -> int:
        """Re-render up to ``max_views`` stale views (all when None) with ``render``, the views of the
        instances in ``prefer`` first (``stale``); returns how many. ``window``: the rendering searches each
        needed pixel's surface within this many metres of its sensor depth (None: the whole ray, like a
        full rendering)."""
        todo = self.stale(generation, prefer)
        if max_views is not None:
            todo = todo[:max_views]
        for view in todo:
            rendered = render(view.T, view.K, view.width, view.height, view.prior(window))
            self.renders += 1
            if rendered is not None:
                view.score(rendered, generation)
        return len(todo)

    def views(self) -> list[QualityView]:
        return list(self._views.values())

    def views_of(self, instance_id: int) -> list[QualityView]:
        return [self._views[i] for i in self._of.get(instance_id, ())]

    # -- read-out -------------------------------------------------------------------------
    def quality(self, instance_id: int) -> ObjectQuality:
        """PSNR pooled over the instance's views that have a rendering (``views``: how many)."""
        scored = [(v, v.sse[instance_id]) for v in self.views_of(instance_id) if instance_id in v.sse]
        if not scored:
            return ObjectQuality()
        sse = sum(s for _, (s, _) in scored)
        n = sum(c for _, (_, c) in scored)
        return ObjectQuality(
            psnr_db=psnr_from_sse(sse, n),
            views=len(scored),
            pixels=n,
            last_observed=max(v.timestamp for v, _ in scored),
        )


def quality_reference(
    views: Sequence[tuple[U8, U8, Mask]],
) -> ObjectQuality:
    """Oracle: PSNR pooled over (full-frame rendering, observed colour, mask) per view."""
    sse, n = 0.0, 0
    k = 0
    for rendered, observed, mask in views:
        e, c = masked_sse(rendered, observed, mask)
        if c:
            sse, n, k = sse + e, n + c, k + 1
    return ObjectQuality(psnr_db=psnr_from_sse(sse, n), views=k, pixels=n)
