"""Semantic evaluation on a synthetic scene with ground truth.

Ground truth: points sampled on every layout object's surface (1 per ``gt_spacing``^2), kept where the
reconstruction saw them (within ``observed_radius`` of the TSDF surface) and not on a face that rests
on the floor. Labels are transferred from the semantic primitives (Label Splats and the appearance
Gaussians' ``instance`` column) to each ground-truth point by a k=5 majority among the primitives
within ``transfer_radius`` (none in reach: "unlabeled", which counts as wrong).

- mIoU / mAcc: class IoU and accuracy averaged over the ground-truth classes; f-mIoU / f-Acc: the same
  weighted by class frequency (f-Acc is the point accuracy).
- semantic coverage: the fraction of observed ground-truth object points with a primitive of their own
  class within ``transfer_radius``; with and without Label Splats.
- centroid error: each ground-truth object against the published object of its class whose centroid is
  nearest (cm; the ground truth is the primitive's volumetric centre).
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from scene_model import SceneLayout

from ._semantic_mapper import SemanticMapper, SemanticsConfig

F64 = npt.NDArray[np.float64]
UNLABELED = "<unlabeled>"


class EvalConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    k: int = Field(default=5, ge=1)
    transfer_radius: float = Field(default=0.05, gt=0)
    observed_radius: float = Field(default=0.04, gt=0)
    gt_spacing: float = Field(default=0.02, gt=0)


class SemanticScores(BaseModel):
    model_config = ConfigDict(frozen=True)

    miou: float
    macc: float
    fmiou: float
    facc: float
    per_class_iou: dict[str, float]
    points: int


def gt_surface_points(
    layout: SceneLayout, spacing: float = 0.02, seed: int = 0
) -> tuple[F64, list[str], npt.NDArray[np.int64]]:
    """Points on every object's surface, their class labels and layout ids (faces on the floor dropped)."""
    from mapper.datasets._synthetic import _object_mesh

    pts: list[F64] = []
    labels: list[str] = []
    ids: list[npt.NDArray[np.int64]] = []
    for obj in layout.objects:
        mesh = _object_mesh(obj)
        n = max(50, int(mesh.get_surface_area() / (spacing * spacing)))
        rng = np.random.default_rng(seed + obj.id)
        p = _sample_mesh(np.asarray(mesh.vertices), np.asarray(mesh.triangles), n, rng)
        p = p[p[:, 2] > layout.floor_z + 0.002]
        pts.append(p)
        labels += [obj.label] * len(p)
        ids.append(np.full(len(p), obj.id, dtype=np.int64))
    return np.concatenate(pts), labels, np.concatenate(ids)


def _sample_mesh(v: F64, tri: npt.NDArray[np.int32], n: int, rng: np.random.Generator) -> F64:
    """``n`` points uniformly on a triangle mesh (area-weighted triangles, uniform barycentrics)."""
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    t = rng.choice(len(tri), size=n, p=area / area.sum())
    r1, r2 = rng.random(n), rng.random(n)
    s1 = np.sqrt(r1)
    out: F64 = (1 - s1)[:, None] * a[t] + (s1 * (1 - r2))[:, None] * b[t] + (s1 * r2)[:, None] * c[t]
    return out


def transfer_labels(
    query: F64, points: F64, labels: Sequence[str], k: int = 5, radius: float = 0.05
) -> list[str]:
    """k-nearest majority label (within ``radius``) per query point; ties -> the nearest's label."""
    from scipy.spatial import cKDTree

    if len(points) == 0:
        return [UNLABELED] * len(query)
    tree = cKDTree(points)
    kk = min(k, len(points))
    d, j = tree.query(query, k=kk, distance_upper_bound=radius)
    if kk == 1:
        d, j = d[:, None], j[:, None]
    lab = np.asarray(labels, dtype=object)
    out: list[str] = []
    for row_d, row_j in zip(d, j, strict=True):
        ok = np.isfinite(row_d)
        if not ok.any():
            out.append(UNLABELED)
            continue
        votes = Counter(lab[row_j[ok]].tolist())
        top = max(votes.values())
        nearest = str(lab[row_j[ok][0]])
        out.append(nearest if votes[nearest] == top else str(max(votes, key=lambda x: (votes[x], x))))
    return out


def transfer_labels_reference(
    query: F64, points: F64, labels: Sequence[str], k: int = 5, radius: float = 0.05
) -> list[str]:
    """Brute-force oracle for ``transfer_labels``."""
    out = []
    for q in query:
        d = np.linalg.norm(points - q, axis=1) if len(points) else np.zeros(0)
        order = [int(i) for i in np.argsort(d, kind="stable")[:k] if d[i] <= radius]
        if not order:
            out.append(UNLABELED)
            continue
        votes = Counter(labels[i] for i in order)
        top = max(votes.values())
        nearest = labels[order[0]]
        out.append(nearest if votes[nearest] == top else max(votes, key=lambda x: (votes[x], x)))
    return out


def segmentation_scores(truth: Sequence[str], pred: Sequence[str]) -> SemanticScores:
    """mIoU, mAcc, f-mIoU, f-Acc over the classes present in ``truth`` (percent)."""
    t = np.asarray(truth, dtype=object)
    p = np.asarray(pred, dtype=object)
    classes = sorted(set(t.tolist()))
    ious, accs, freqs = [], [], []
    per: dict[str, float] = {}
    for c in classes:
        tc, pc = t == c, p == c
        tp = float(np.sum(tc & pc))
        fn = float(np.sum(tc & ~pc))
        fp = float(np.sum(~tc & pc))
        iou = tp / (tp + fp + fn) if tp + fp + fn > 0 else 0.0
        acc = tp / (tp + fn) if tp + fn > 0 else 0.0
        ious.append(iou)
        accs.append(acc)
        freqs.append(float(tc.sum()))
        per[c] = 100 * iou
    f = np.asarray(freqs) / max(1.0, float(np.sum(freqs)))
    return SemanticScores(
        miou=100 * float(np.mean(ious)) if ious else 0.0,
        macc=100 * float(np.mean(accs)) if accs else 0.0,
        fmiou=100 * float(np.sum(f * np.asarray(ious))) if ious else 0.0,
        facc=100 * float(np.sum(f * np.asarray(accs))) if accs else 0.0,
        per_class_iou=per,
        points=len(t),
    )


def coverage(query: F64, truth: Sequence[str], points: F64, labels: Sequence[str], radius: float) -> float:
    """Fraction of ``query`` points with a primitive of their own class within ``radius``."""
    from scipy.spatial import cKDTree

    if len(query) == 0:
        return 0.0
    if len(points) == 0:
        return 0.0
    tree = cKDTree(points)
    lab = np.asarray(labels, dtype=object)
    hits = 0
    for q, t, near in zip(query, truth, tree.query_ball_point(query, radius), strict=True):
        del q
        if near and any(lab[j] == t for j in near):
            hits += 1
    return hits / len(query)


def centroid_errors_cm(
    layout: SceneLayout,
    objects: Sequence[tuple[str, tuple[float, float, float]]],
    truth: dict[int, tuple[float, float, float]] | None = None,
) -> dict[int, float]:
    """Per ground-truth object (layout id): distance (cm) from its centre (``truth[id]`` if given, else
    the layout box centre) to the nearest published object of its class; objects without one are
    left out."""
    out: dict[int, float] = {}
    for g in layout.objects:
        ref = truth.get(g.id) if truth is not None else g.center
        if ref is None:
            continue
        cands = [np.linalg.norm(np.subtract(c, ref)) for lab, c in objects if lab == g.label]
        if cands:
            out[g.id] = 100 * float(min(cands))
    return out


def centroid_error_cm(
    layout: SceneLayout,
    objects: Sequence[tuple[str, tuple[float, float, float]]],
    truth: dict[int, tuple[float, float, float]] | None = None,
) -> float:
    """Mean of ``centroid_errors_cm`` (cm), NaN when no object could be scored."""
    errs = list(centroid_errors_cm(layout, objects, truth).values())
    return float(np.mean(errs)) if errs else math.nan


class QualityAgreement(BaseModel):
    """The published per-object PSNR (what ``quality_report`` serves) against an offline evaluation of the
    same objects' pixels on the held-out views, rendered by the finished map."""

    model_config = ConfigDict(frozen=True)

    rank_correlation: float = Field(description="Spearman's rho across the objects scored by both")
    objects: int
    published_psnr: dict[str, float]
    offline_psnr: dict[str, float]
    offline_views: int


class ObjectRow(BaseModel):
    """One ground-truth object in the per-object table."""

    model_config = ConfigDict(frozen=True)

    object: str = Field(description="label#layout id")
    coverage: float = Field(description="percent of its observed ground-truth points covered (own class)")
    observed_points: int
    centroid_error_cm: float | None = Field(description="box centre vs the layout box centre")
    centroid_error_observed_cm: float | None = Field(description="vs the box of its observed surface")
    views: int = Field(description="segmented views in which its ground-truth mask has pixels")
    pixels: int = Field(description="its ground-truth mask pixels over those views")
    label_splats: int = Field(description="Label Splats of the published object of its class nearest to it")


def per_object_table(
    layout: SceneLayout,
    q: F64,
    truth_ids: npt.NDArray[np.int64],
    points: F64,
    labels: Sequence[str],
    radius: float,
    errors: dict[int, float],
    errors_observed: dict[int, float],
    views: dict[int, tuple[int, int]],
    splats_of: dict[int, int],
) -> list[ObjectRow]:
    """Coverage, centroid errors, views and pixels per ground-truth object (``q``: its observed
    ground-truth points, ``truth_ids`` their layout ids)."""
    from scipy.spatial import cKDTree

    tree = cKDTree(points) if len(points) else None
    lab = np.asarray(labels, dtype=object)
    rows = []
    for g in layout.objects:
        m = truth_ids == g.id
        n = int(m.sum())
        hit = 0
        if tree is not None and n:
            for near in tree.query_ball_point(q[m], radius):
                hit += bool(near) and any(lab[j] == g.label for j in near)
        v, px = views.get(g.id, (0, 0))
        e, eo = errors.get(g.id), errors_observed.get(g.id)
        rows.append(
            ObjectRow(
                object=f"{g.label}#{g.id}",
                coverage=round(100.0 * hit / n, 1) if n else 0.0,
                observed_points=n,
                centroid_error_cm=None if e is None else round(e, 1),
                centroid_error_observed_cm=None if eo is None else round(eo, 1),
                views=v,
                pixels=px,
                label_splats=splats_of.get(g.id, 0),
            )
        )
    return rows


def format_table(rows: Sequence[ObjectRow]) -> str:
    """The per-object table as Markdown."""
    out = [
        "| object | coverage % | observed GT points | centroid error cm | vs observed surface cm | views | "
        "pixels | Label Splats |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        out.append(
            f"| {r.object} | {r.coverage} | {r.observed_points} | {r.centroid_error_cm} | "
            f"{r.centroid_error_observed_cm} | {r.views} | {r.pixels} | {r.label_splats} |"
        )
    return "\n".join(out)


def observed_box_centres(
    layout: SceneLayout,
    gt: F64,
    gt_ids: npt.NDArray[np.int64],
    seen: npt.NDArray[np.bool_],
    min_points: int = 20,
) -> dict[int, tuple[float, float, float]]:
    """Like with like: per object, the same box estimator the map uses (``object_box`` centre) run on the
    ground-truth surface points the reconstruction saw (``seen``), so the unseen back of an object
    (against a wall) is not counted as the map's error."""
    from ._geometry import object_box

    out = {}
    for g in layout.objects:
        p = gt[(gt_ids == g.id) & seen]
        if len(p) >= min_points:
            out[g.id] = object_box(p)[0].center
    return out


class SemanticRunMetrics(BaseModel):
    """What ``cogreal map --semantics`` adds to metrics.json (names are the metrics.json keys)."""

    model_config = ConfigDict(frozen=True)

    semantic_miou: float
    semantic_macc: float
    semantic_fmiou: float
    semantic_facc: float
    semantic_miou_no_label_splats: float
    semantic_coverage: float
    semantic_coverage_no_label_splats: float
    centroid_error_cm: float
    centroid_error_cm_no_label_splats: float
    centroid_error_cm_point_mean: float = Field(
        description="centroid = mean of the Label Splats instead of the box centre"
    )
    centroid_error_cm_observed: float = Field(
        default=math.nan,
        description="published box centre vs the same box estimator on the observed ground-truth surface",
    )
    centroid_errors_cm: dict[str, float] = Field(
        default_factory=dict, description="per ground-truth object (label#layout id): box centre error"
    )
    per_object: list[ObjectRow] = Field(
        default_factory=list, description="per ground-truth object: coverage, centroid errors, views, pixels"
    )
    quality_agreement: QualityAgreement | None = Field(
        default=None, description="published per-object PSNR vs an offline evaluation on held-out views"
    )
    quality_rank_correlation: float = math.nan
    psnr: float = Field(description="held-out PSNR of this benchmark's pipeline with semantics")
    psnr_no_semantics: float
    psnr_tsdf_baseline_benchmark: float = Field(
        default=math.nan, description="the TSDF colour alone on the same views, same pipeline"
    )
    fps: float = Field(description="ingest fps with semantics: median of the paced passes")
    fps_no_semantics: float = Field(description="ingest fps without: median of the passes")
    fps_ratio: float = Field(default=math.nan, description="median paired ratio with / without")
    fps_ratio_min: float = math.nan
    fps_ratio_max: float = math.nan
    fps_ratio_ci95: tuple[float, float] = Field(
        default=(math.nan, math.nan), description="bootstrap 95% interval of the mean paired ratio"
    )
    fps_frame_ms_ratio: float = Field(default=math.nan, description="paired ratio of median frame times")
    fps_cpu_ratio: float = Field(default=math.nan, description="paired ratio of ingest CPU time per frame")
    fps_late: int = Field(default=0, description="paced: frames not done when the next one arrived")
    fps_late_no_semantics: int = 0
    fps_overlapped: int = Field(default=0, description="ingests that began while a semantic stage ran")
    fps_sustained: float = Field(default=math.nan, description="paced: frames / wall time with semantics")
    fps_sustained_no_semantics: float = math.nan
    fps_runs: list[float] = Field(default_factory=list)
    fps_no_semantics_runs: list[float] = Field(default_factory=list)
    fps_segmenter_requests: int = 0
    fps_segmenter_dropped: int = 0
    fps_integrate_ms: float = Field(default=0.0, description="semantic work per segmentation (its thread)")
    fps_load_avg: float = math.nan
    fps_pace: float | None = 1.0
    segmenter_dropped: int
    segmenter_requests: int
    semantic_rate_hz: float
    label_splats: int
    gaussians: int
    objects: int
    frames: int
    gt_points: int
    per_class_iou: dict[str, float]
    wall_s: float


def semantic_primitives(
    sem: SemanticMapper,
    gaussian_means: F64 | None,
    gaussian_instance: npt.NDArray[np.int64] | None,
    use_label_splats: bool,
) -> tuple[F64, list[str]]:
    """Positions and class labels of every primitive that carries an instance id."""
    labels_of = {i.id: i.label for i in sem.instances.active()}
    pts: list[F64] = []
    labs: list[str] = []
    if use_label_splats and len(sem.splats):
        ids = sem.splats.instance_ids(sem.instances.resolve)
        keep = np.array([int(i) in labels_of for i in ids], dtype=bool)
        pts.append(sem.splats.positions[keep])
        labs += [labels_of[int(i)] for i in ids[keep]]
        if sem.completed_ids.size:  # the fused surface completed from them (finish())
            cids = np.array([sem.instances.resolve(int(i)) for i in sem.completed_ids], np.int64)
            ck = np.array([int(i) in labels_of for i in cids], dtype=bool)
            pts.append(sem.completed_points[ck])
            labs += [labels_of[int(i)] for i in cids[ck]]
    if gaussian_means is not None and gaussian_instance is not None and len(gaussian_means):
        keep = np.array([int(i) in labels_of for i in gaussian_instance], dtype=bool)
        pts.append(np.asarray(gaussian_means, dtype=np.float64)[keep])
        labs += [labels_of[int(i)] for i in gaussian_instance[keep]]
    return (np.concatenate(pts) if pts else np.zeros((0, 3))), labs


def score_semantics(
    layout: SceneLayout,
    sem: SemanticMapper,
    surface_points: F64,
    gaussian_means: F64 | None,
    gaussian_instance: npt.NDArray[np.int64] | None,
    config: EvalConfig | None = None,
) -> dict[str, Any]:
    """All semantic scores of one finished run (with and without Label Splats)."""
    from scipy.spatial import cKDTree

    cfg = config or EvalConfig()
    gt, gt_labels, gt_ids = gt_surface_points(layout, cfg.gt_spacing)
    if len(surface_points):
        d, _ = cKDTree(surface_points).query(gt, k=1, distance_upper_bound=cfg.observed_radius)
        seen = np.isfinite(d)
    else:
        seen = np.zeros(len(gt), dtype=bool)
    q = gt[seen]
    truth = [gt_labels[i] for i in np.nonzero(seen)[0]]
    out: dict[str, Any] = {"gt_points": len(q)}
    for tag, use in (("", True), ("_no_label_splats", False)):
        pts, labs = semantic_primitives(sem, gaussian_means, gaussian_instance, use)
        pred = transfer_labels(q, pts, labs, cfg.k, cfg.transfer_radius)
        s = segmentation_scores(truth, pred)
        out[f"semantic_miou{tag}"] = s.miou
        if not tag:
            out.update(
                semantic_macc=s.macc,
                semantic_fmiou=s.fmiou,
                semantic_facc=s.facc,
                per_class_iou=s.per_class_iou,
            )
        out[f"semantic_coverage{tag}"] = 100 * coverage(q, truth, pts, labs, cfg.transfer_radius)
        if use:
            objs = [(o.label, o.centroid) for o in sem.objects(True)]
            means = []
            for o in sem.instances.active():
                p, _ = sem.object_points(o.id, True)
                if len(p):
                    c = p.mean(axis=0)
                    means.append((o.label, (float(c[0]), float(c[1]), float(c[2]))))
            out["centroid_error_cm_point_mean"] = centroid_error_cm(layout, means)
            obs = observed_box_centres(layout, gt, gt_ids, seen)
            out["centroid_error_cm_observed"] = centroid_error_cm(layout, objs, obs)
            errs = centroid_errors_cm(layout, objs)
            out["centroid_errors_cm"] = {
                f"{g.label}#{g.id}": round(e, 1)
                for g in layout.objects
                for gid, e in errs.items()
                if gid == g.id
            }
            splats_of: dict[int, int] = {}
            for g in layout.objects:
                best = None
                for ob in sem.objects(True):
                    if ob.label == g.label:
                        d = float(np.linalg.norm(np.subtract(ob.centroid, g.center)))
                        if best is None or d < best[0]:
                            best = (d, ob.points if ob.from_label_splats else 0)
                if best is not None:
                    splats_of[g.id] = best[1]
            out["per_object"] = per_object_table(
                layout,
                q,
                gt_ids[seen],
                pts,
                labs,
                cfg.transfer_radius,
                errs,
                centroid_errors_cm(layout, objs, obs),
                {k: (v[0], v[1]) for k, v in sem.gt_views.items()},
                splats_of,
            )
        else:
            objs = []
            for o in sem.instances.active():
                if gaussian_means is not None and gaussian_instance is not None:
                    m = gaussian_instance == o.id
                    if m.any():
                        c = np.asarray(gaussian_means)[m].mean(axis=0)
                        objs.append((o.label, (float(c[0]), float(c[1]), float(c[2]))))
        out[f"centroid_error_cm{tag}"] = centroid_error_cm(layout, objs)
    return out


def _spearman(a: Sequence[float], b: Sequence[float]) -> float:
    from scipy.stats import spearmanr

    if len(a) < 3:
        return math.nan
    rho = float(spearmanr(a, b).statistic)
    return rho if math.isfinite(rho) else math.nan


def quality_agreement(
    dataset: Any, sem: SemanticMapper, render: Any, every: int = 8, min_pixels: int = 20
) -> QualityAgreement:
    """Per ground-truth object: the published object of its class nearest to it (its ``quality.psnr_db``)
    and the PSNR of ``render(frame) -> [H, W, 3] uint8`` against the observed colour inside the object's
    ground-truth mask, pooled over the held-out frames (``index % every == every - 1``)."""
    from ._quality import masked_sse, psnr_from_sse

    layout = dataset.layout
    published: dict[str, float] = {}
    objs = sem.objects(True)
    for g in layout.objects:
        cands = [o for o in objs if o.label == g.label and o.quality.psnr_db is not None]
        if cands:
            best = min(cands, key=lambda o: float(np.linalg.norm(np.subtract(o.centroid, g.center))))
            published[f"{g.label}#{g.id}"] = float(best.quality.psnr_db)  # type: ignore[arg-type]
    sse: dict[str, float] = {}
    pix: dict[str, int] = {}
    views = 0
    for f in dataset:
        if not held_out(f.index, every) or f.instance is None:
            continue
        views += 1
        rendered = render(f)
        for g in layout.objects:
            mask = f.instance == g.id + 1
            if int(mask.sum()) < min_pixels:
                continue
            e, n = masked_sse(rendered, f.color, mask)
            name = f"{g.label}#{g.id}"
            sse[name] = sse.get(name, 0.0) + e
            pix[name] = pix.get(name, 0) + n
    offline = {k: v for k in sse if (v := psnr_from_sse(sse[k], pix[k])) is not None}
    both = sorted(set(offline) & set(published))
    return QualityAgreement(
        rank_correlation=_spearman([published[k] for k in both], [offline[k] for k in both]),
        objects=len(both),
        published_psnr={k: round(published[k], 2) for k in both},
        offline_psnr={k: round(offline[k], 2) for k in both},
        offline_views=views,
    )


def held_out(index: int, every: int = 8) -> bool:
    return index % every == every - 1


class _Pipeline:
    """One mapping pipeline over dataset poses: TSDF fusion + Gaussians (+ the semantic layer)."""

    def __init__(
        self,
        dataset: Any,
        segmenter: Any | None,
        semantics: SemanticsConfig,
        fusion_voxel: float,
        seed: int,
        *,
        weighting: str = "noise",
        gaussian_size: tuple[int, int] = (160, 120),
    ) -> None:
        from mapper._fusion import FusionConfig, TSDFFusion
        from mapper.gaussians._optimizer import GaussianConfig, GaussianMapper

        from ._live import FusionHooks

        fcfg = FusionConfig.model_validate(
            {"voxel_size": fusion_voxel, "raycast_weight_threshold": 0.01, "weighting": weighting}
        )
        self.fusion = TSDFFusion(fcfg)
        # the mapper's default seed weight (2.0) is out of reach of noise-weighted far surfaces
        w, h = gaussian_size
        # no optimiser thread here: every supervision view is kept (max_pending) and taken in at finish()
        gcfg = GaussianConfig(seed_min_weight=0.02, render_width=w, render_height=h, max_pending=100_000)
        self.gm = GaussianMapper(self.fusion, dataset.intrinsics, gcfg, seed=seed)
        self.sem = (
            SemanticMapper(segmenter, semantics, hooks=FusionHooks(self.fusion))
            if segmenter is not None
            else None
        )
        self.frames = 0
        self.t_ingest = 0.0

    def ingest(self, f: Any) -> None:
        t0 = time.perf_counter()
        K = f.intrinsics.matrix()
        if self.sem is not None:
            self.sem.add_frame(
                f.index, f.timestamp, f.color, f.depth, K, f.T_world_cam, f.instance, process=False
            )
        self.fusion.integrate(f.depth, f.color, f.intrinsics, f.T_world_cam)
        if self.sem is not None:
            self.sem.process_ready()
        self.t_ingest += time.perf_counter() - t0
        self.frames += 1
        if not held_out(f.index):
            self.gm.submit(f.index, f.timestamp, f.color, f.depth, f.T_world_cam)

    def finish(self, dataset: Any, gaussian_steps: int, seed: int) -> dict[str, Any]:
        import torch

        from mapper.gaussians._optimizer import downsample

        if self.sem is not None:
            self.sem.finish()
        torch.manual_seed(seed)
        self.gm.process_pending()
        self.gm.optimise_for(1e9, max_steps=gaussian_steps)
        psnrs, base_psnrs = [], []
        for f in dataset:
            if not held_out(f.index):
                continue
            r = self.fusion.raycast(self.gm.K, f.T_world_cam)
            out = self.gm.render(f.T_world_cam, torch.from_numpy(r.color))
            obs, _valid = downsample(f.color, f.depth, self.gm.K.width, self.gm.K.height)
            mse = float(((out.color.clamp(0, 1).cpu() - obs) ** 2).mean())
            psnrs.append(10 * math.log10(1 / max(mse, 1e-10)))
            mse_b = float(((torch.from_numpy(r.color) - obs) ** 2).mean())
            base_psnrs.append(10 * math.log10(1 / max(mse_b, 1e-10)))
        means = self.gm.model.means.detach().cpu().numpy().astype(np.float64)
        inst = None
        if self.sem is not None:
            inst = self.sem.instance_ids_at(means)
            self.gm.model.instance = torch.from_numpy(inst)  # the column the Gaussian model carries
        surface, _ = self.fusion.surface_points()
        agreement = None
        if self.sem is not None and getattr(dataset, "layout", None) is not None:

            def render_tsdf(fr: Any) -> Any:
                r = self.fusion.raycast(fr.intrinsics, fr.T_world_cam)
                return np.round(np.clip(r.color, 0, 1) * 255).astype(np.uint8)

            agreement = quality_agreement(dataset, self.sem, render_tsdf)
        return {
            "quality_agreement": agreement,
            "frames": self.frames,
            "fps": self.frames / self.t_ingest if self.t_ingest > 0 else 0.0,
            "psnr": float(np.mean(psnrs)) if psnrs else math.nan,
            "psnr_tsdf": float(np.mean(base_psnrs)) if base_psnrs else math.nan,
            "gaussians": len(self.gm.model),
            "means": means,
            "instance": inst,
            "surface": surface,
            "sem": self.sem,
        }

    def close(self) -> None:
        if self.sem is not None:
            self.sem.close()


def evaluate_semantics(
    dataset: Any,
    segmenter: Any,
    semantics: SemanticsConfig | None = None,
    *,
    fusion_voxel: float = 0.03,
    gaussian_steps: int = 150,
    eval_config: EvalConfig | None = None,
    weighting: str = "noise",
    gaussian_size: tuple[int, int] = (160, 120),
    fps_repeats: int = 3,
    fps_pace: float | None = 1.0,
) -> SemanticRunMetrics:
    """The issue's semantic benchmark: a pipeline without and one with semantics on the same frames
    (quality: mIoU, coverage, centroids, PSNR; deterministic, segmentations integrated in line), then
    the ingest frame rate with and without semantics in the live configuration (``measure_ingest_fps``:
    alternating paced passes, semantics in their own threads at ``rate_hz`` of wall time)."""
    from ._ingest_fps import measure_ingest_fps

    t0 = time.perf_counter()
    sc = semantics or SemanticsConfig()
    opts: dict[str, Any] = {"weighting": weighting, "gaussian_size": gaussian_size}
    a = _Pipeline(dataset, None, sc, fusion_voxel, 0, **opts)
    b = _Pipeline(dataset, segmenter, sc, fusion_voxel, 0, **opts)
    try:
        for i, f in enumerate(dataset):
            first, second = (a, b) if i % 2 == 0 else (b, a)
            first.ingest(f)
            second.ingest(f)
        base = a.finish(dataset, gaussian_steps, seed=0)
        run = b.finish(dataset, gaussian_steps, seed=0)
    finally:
        a.close()
        b.close()
    sem: SemanticMapper = run["sem"]
    scores = score_semantics(dataset.layout, sem, run["surface"], run["means"], run["instance"], eval_config)
    st = sem.stats()
    speed = measure_ingest_fps(
        dataset, segmenter, sc, repeats=fps_repeats, fusion_voxel=fusion_voxel, pace=fps_pace
    )
    sem_passes = [p for p in speed.passes if p.semantics]
    return SemanticRunMetrics(
        semantic_miou=scores["semantic_miou"],
        semantic_macc=scores["semantic_macc"],
        semantic_fmiou=scores["semantic_fmiou"],
        semantic_facc=scores["semantic_facc"],
        semantic_miou_no_label_splats=scores["semantic_miou_no_label_splats"],
        semantic_coverage=scores["semantic_coverage"],
        semantic_coverage_no_label_splats=scores["semantic_coverage_no_label_splats"],
        centroid_error_cm=scores["centroid_error_cm"],
        centroid_error_cm_no_label_splats=scores["centroid_error_cm_no_label_splats"],
        centroid_error_cm_point_mean=scores["centroid_error_cm_point_mean"],
        centroid_error_cm_observed=scores["centroid_error_cm_observed"],
        centroid_errors_cm=scores["centroid_errors_cm"],
        per_object=scores["per_object"],
        quality_agreement=run["quality_agreement"],
        quality_rank_correlation=(
            run["quality_agreement"].rank_correlation if run["quality_agreement"] is not None else math.nan
        ),
        psnr=run["psnr"],
        psnr_no_semantics=base["psnr"],
        psnr_tsdf_baseline_benchmark=run["psnr_tsdf"],
        fps=speed.fps,
        fps_no_semantics=speed.fps_no_semantics,
        fps_ratio=speed.ratio,
        fps_ratio_min=speed.ratio_min,
        fps_ratio_max=speed.ratio_max,
        fps_ratio_ci95=speed.ratio_ci95,
        fps_frame_ms_ratio=speed.frame_ms_ratio,
        fps_cpu_ratio=speed.cpu_ratio,
        fps_late=speed.late,
        fps_late_no_semantics=speed.late_no_semantics,
        fps_overlapped=sum(p.overlapped for p in sem_passes),
        fps_sustained=speed.sustained_fps,
        fps_sustained_no_semantics=speed.sustained_fps_no_semantics,
        fps_runs=[round(p.fps, 2) for p in sem_passes],
        fps_no_semantics_runs=[round(p.fps, 2) for p in speed.passes if not p.semantics],
        fps_segmenter_requests=sum(p.requests for p in sem_passes),
        fps_segmenter_dropped=sum(p.dropped for p in sem_passes),
        fps_integrate_ms=float(np.mean([p.integrate_ms for p in sem_passes])) if sem_passes else 0.0,
        fps_load_avg=float(np.mean([p.load_avg_1min for p in speed.passes])),
        fps_pace=fps_pace,
        segmenter_dropped=st.dropped,
        segmenter_requests=st.requested,
        semantic_rate_hz=sc.rate_hz,
        label_splats=len(sem.splats),
        gaussians=run["gaussians"],
        objects=len(sem.objects()),
        frames=run["frames"],
        gt_points=scores["gt_points"],
        per_class_iou=scores["per_class_iou"],
        wall_s=time.perf_counter() - t0,
    )
