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

Each view's own score is published too (``ObjectQuality.view_scores``: per view its squared error and
pixel count), with its **prediction** when the mapper made one: the squared error of the map's rendering
of the view's pose taken *before* the map fused the frame (``add_view(predicted=...)``), a true
novel-view score. A reader comparing two versions can then pool the same views before and after (the
window's views change between them: new views push old ones out), and score a view that was new in
between by its prediction (the map before it) against its rendering after.

``quality_reference`` is the slow oracle: the same PSNR from full-frame renderings of each view.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Collection, Sequence

import numpy as np
import numpy.typing as npt

from scene_model import BaselineScore, ObjectQuality, ViewScore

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
    rendering's search prior); per object the squared error of the latest rendering; per object the
    colours the map predicted at those pixels before it fused the view (``predicted``, when made)."""

    __slots__ = (
        "K",
        "T",
        "baselines",
        "depth",
        "generation",
        "height",
        "index",
        "members",
        "predicted",
        "predicted_generation",
        "sse",
        "timestamp",
        "width",
    )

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
        # instance -> [N, 3] the prediction's colours at the member's pixels (aligned with members' indices)
        self.predicted: dict[int, U8] = {}
        self.predicted_generation: int | None = None  # the map generation the prediction was rendered at
        # baseline key -> (its generation, instance -> [N, 3] its rendering's colours at the member's pixels):
        # the view rendered by each map held since before it (``SemanticMapper.hold_baseline``)
        self.baselines: dict[str, tuple[int, dict[int, U8]]] = {}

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

    def predicted_sse(self, instance_id: int) -> float | None:
        """The member's squared error of the prediction (None: no prediction for it)."""
        return self._sse(self.predicted.get(instance_id), instance_id)

    def baseline_sse(self, instance_id: int) -> list[tuple[str, float, int]]:
        """(key, squared error, generation) of each baseline's rendering of the member."""
        out: list[tuple[str, float, int]] = []
        for key, (gen, cols) in self.baselines.items():
            e = self._sse(cols.get(instance_id), instance_id)
            if e is not None:
                out.append((key, e, gen))
        return out

    def _sse(self, colours: U8 | None, instance_id: int) -> float | None:
        if colours is None:
            return None
        d = (colours.astype(np.float64) - self.members[instance_id][1].astype(np.float64)) / 255.0
        return float((d * d).sum())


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
        predicted: tuple[U8, int] | None = None,
        *,
        baselines: Sequence[tuple[str, U8, int]] = (),
    ) -> QualityView | None:
        """Record a segmented view: ``masks`` = (instance id, [H, W] bool mask) of its detections. Masks
        under ``min_pixels`` are left out. ``predicted`` = (the map's [H, W, 3] rendering of the view made
        before it fused the frame, that map's generation): kept at the members' pixels, each member's
        prediction score. ``baselines`` = (key, [H, W, 3] rendering, generation) of the view by each held
        baseline map: kept likewise (``ViewScore.baselines``). Returns the view (its rendering still to
        come: ``stale``)."""
        if color.ndim != 3 or color.shape[2] != 3:
            raise SemanticsInputError("color", f"must be [H, W, 3], got {color.shape}")
        h, w = color.shape[:2]
        if depth.shape != (h, w):
            raise SemanticsInputError("depth", f"shape {depth.shape} differs from colour {(h, w)}")
        if predicted is not None:
            if predicted[0].shape != color.shape or predicted[0].dtype != np.uint8:
                raise SemanticsInputError(
                    "predicted",
                    f"must be {color.shape} uint8 like the colour, got {predicted[0].shape} {predicted[0].dtype}",
                )
            if predicted[1] < 0:
                raise SemanticsInputError("predicted", f"generation must be >= 0, got {predicted[1]}")
        for i, (key, img, gen) in enumerate(baselines):
            if not isinstance(key, str) or not key:
                raise SemanticsInputError(f"baselines[{i}]", f"key must be a non-empty string, got {key!r}")
            if img.shape != color.shape or img.dtype != np.uint8:
                raise SemanticsInputError(
                    f"baselines[{i}]",
                    f"must be {color.shape} uint8 like the colour, got {img.shape} {img.dtype}",
                )
            if gen < 0:
                raise SemanticsInputError(f"baselines[{i}]", f"generation must be >= 0, got {gen}")
        view = self._views.get(index)
        if view is None:
            view = QualityView(index, timestamp, T_world_cam, K, depth, w, h)
            self._views[index] = view
        if predicted is not None and view.predicted_generation is None and not view.members:
            view.predicted_generation = int(predicted[1])
        if not view.members:
            for key, _, gen in baselines:
                view.baselines.setdefault(key, (int(gen), {}))
        bflat = {
            key: img.reshape(-1, 3)
            for key, img, gen in baselines
            if key in view.baselines and view.baselines[key][0] == gen
        }
        pflat = (
            predicted[0].reshape(-1, 3)
            if predicted is not None and view.predicted_generation == predicted[1]
            else None
        )
        flat = color.reshape(-1, 3)
        for iid, mask in masks:
            if mask.shape != (h, w):
                raise SemanticsInputError("mask", f"shape {mask.shape} differs from image {(h, w)}")
            idx = np.flatnonzero(mask)
            if idx.size < self.min_pixels:
                continue
            had = iid in view.members
            if had:  # two detections of one view went to one instance: one pixel set
                idx = np.union1d(view.members[iid][0], idx)
            view.members[iid] = (idx.astype(np.int64), flat[idx].copy())
            if pflat is not None and (not had or iid in view.predicted):
                view.predicted[iid] = pflat[idx].copy()
            else:  # a member recorded without the prediction has none
                view.predicted.pop(iid, None)
            for key, (_, cols) in view.baselines.items():  # likewise each baseline's rendering
                bf = bflat.get(key)
                if bf is not None and (not had or iid in cols):
                    cols[iid] = bf[idx].copy()
                else:
                    cols.pop(iid, None)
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
        view.predicted.pop(iid, None)
        for _, cols in view.baselines.values():
            cols.pop(iid, None)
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
            pred = view.predicted.pop(absorbed_id, None)
            bpred = {key: cols.pop(absorbed_id, None) for key, (_, cols) in view.baselines.items()}
            if survivor_id in view.members:
                sidx, sobs = view.members[survivor_id]
                allidx, allobs = np.concatenate([sidx, idx]), np.concatenate([sobs, obs])
                idx, first = np.unique(allidx, return_index=True)
                obs = allobs[first]
                spred = view.predicted.pop(survivor_id, None)
                if pred is not None and spred is not None:  # one prediction per pixel: the union's
                    view.predicted[survivor_id] = np.concatenate([spred, pred])[first]
                for key, (_, cols) in view.baselines.items():  # each baseline's likewise
                    sb, ab = cols.pop(survivor_id, None), bpred[key]
                    if sb is not None and ab is not None:
                        cols[survivor_id] = np.concatenate([sb, ab])[first]
                # until re-rendered: both parts' errors (the pixels both held counted twice), not published
                old = view.sse.pop(survivor_id, None)
                if s is not None and old is not None:
                    view.sse[survivor_id] = (s[0] + old[0], s[1] + old[1])
                view.generation = -1
            else:
                if s is not None:
                    view.sse[survivor_id] = s
                if pred is not None:
                    view.predicted[survivor_id] = pred
                for key, (_, cols) in view.baselines.items():
                    ab = bpred[key]
                    if ab is not None:
                        cols[survivor_id] = ab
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
    def quality(self, instance_id: int, generation: int | None = None) -> ObjectQuality:
        """PSNR pooled over the instance's views that have a rendering (``views``: how many), each view's
        own score in ``view_scores`` (its prediction's too, when made) once every scored view has been
        rendered since its last change (a merge's pooled error is not one rendering's: no per-view scores
        until it is re-rendered). ``generation``: the map's, published with them."""
        scored = [(v, v.sse[instance_id]) for v in self.views_of(instance_id) if instance_id in v.sse]
        if not scored:
            return ObjectQuality(generation=generation)
        sse = sum(s for _, (s, _) in scored)
        n = sum(c for _, (_, c) in scored)
        per: list[ViewScore] = []
        if all(v.generation >= 0 and c == v.members[instance_id][0].size for v, (_, c) in scored):
            for v, (e, c) in scored:
                p = v.predicted_sse(instance_id)
                per.append(
                    ViewScore(
                        view=v.index,
                        timestamp=v.timestamp,
                        pixels=c,
                        sse=e,
                        generation=v.generation,
                        predicted_sse=p,
                        predicted_generation=None if p is None else v.predicted_generation,
                        baselines=tuple(
                            BaselineScore(key=k, sse=e, generation=g)
                            for k, e, g in v.baseline_sse(instance_id)
                        ),
                    )
                )
        if generation is not None and any(v.generation > generation for v, _ in scored):
            generation = None  # the caller's count is behind a rendering: not published
        return ObjectQuality(
            psnr_db=psnr_from_sse(sse, n),
            views=len(scored),
            pixels=n,
            last_observed=max(v.timestamp for v, _ in scored),
            view_scores=tuple(per),
            generation=generation,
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
