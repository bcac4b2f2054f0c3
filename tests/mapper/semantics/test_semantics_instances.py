"""Lifting, voxel keys, association, merges, splits and instance ids for Gaussians."""

from __future__ import annotations

import numpy as np
import pytest

from mapper.semantics import (
    Detection,
    GroundTruthSegmenter,
    InstanceConfig,
    InstanceMap,
    SegmentInput,
    SemanticsInputError,
    backproject,
    backproject_reference,
    key_centers,
    voxel_keys,
)
from scene_model import ObjectStatus


def _pose(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:3, :3] = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    T[:3, 3] = t
    return T


def test_backproject_matches_reference() -> None:
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 4.0, size=(17, 23)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0.0
    depth[0, 0] = 20.0  # beyond max_depth
    mask = rng.random(depth.shape) < 0.6
    K = np.array([[30.0, 0, 11.0], [0, 31.0, 8.5], [0, 0, 1]])
    T = _pose(0.4, (0.3, -1.0, 2.0))
    for stride in (1, 2, 3):
        fast, pf = backproject(depth, K, T, mask, stride=stride)
        slow, ps = backproject_reference(depth, K, T, mask, stride=stride)
        assert fast.shape[0] > 10
        np.testing.assert_allclose(fast, slow, atol=1e-9)
        np.testing.assert_array_equal(pf, ps)
    with pytest.raises(SemanticsInputError, match="mask"):
        backproject(depth, K, T, mask[:-1])


def test_overlap_matches_reference() -> None:
    from mapper.semantics._instances import overlap, overlap_reference

    rng = np.random.default_rng(3)
    for _ in range(5):
        a = np.unique(voxel_keys(rng.uniform(0, 0.5, size=(60, 3)), 0.05))
        b = np.unique(voxel_keys(rng.uniform(0.2, 0.7, size=(80, 3)), 0.05))
        assert overlap(a, b) == pytest.approx(overlap_reference(a, b))
    assert overlap(a, a) == 1.0 and overlap(a, a[:0]) == 0.0


def test_voxel_keys_roundtrip() -> None:
    pts = np.array([[0.01, 0.02, 0.03], [-1.234, 5.0, -0.001], [100.0, -100.0, 3.3]])
    keys = voxel_keys(pts, 0.05)
    c = key_centers(keys, 0.05)
    assert np.all(np.abs(c - pts) <= 0.025 + 1e-9)
    assert voxel_keys(pts + 0.001, 0.05)[0] == keys[0]


def _integrate(imap: InstanceMap, ds, i: int):  # type: ignore[no-untyped-def]
    f = ds[i]
    seg = GroundTruthSegmenter(ds.layout).segment(
        SegmentInput(frame_index=i, timestamp=f.timestamp, color=f.color, instance=f.instance)
    )
    return f, seg, imap.integrate(seg.detections, f.depth, f.intrinsics.matrix(), f.T_world_cam, f.timestamp)


def test_association_keeps_ids_across_views(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    imap = InstanceMap()
    gt_of: dict[int, set[int]] = {}
    for i in range(0, 40, 4):
        f, seg, assigns = _integrate(imap, sem_synthetic, i)
        for a in assigns:
            if a.instance_id is None:
                continue
            gt = np.bincount(f.instance[seg.detections[a.detection].mask]).argmax()
            gt_of.setdefault(imap.resolve(a.instance_id), set()).add(int(gt))
    # every surviving instance is one ground-truth object; the two chairs/armchairs stay apart
    active = {i.id for i in imap.active()}
    for iid in active:
        assert len(gt_of[iid]) == 1, (iid, gt_of[iid])
    # one instance per object, except the large thin rug, seen in occluded fragments that no
    # view of this short arc joins (merged later when one view covers two fragments)
    rug = next(o.id + 1 for o in sem_synthetic.layout.objects if o.label == "rug")
    per_gt: dict[int, int] = {}
    for iid in active:
        (g,) = gt_of[iid]
        per_gt[g] = per_gt.get(g, 0) + 1
    assert {g: n for g, n in per_gt.items() if g != rug} == {g: 1 for g in per_gt if g != rug}
    assert len(per_gt) >= 9
    labels = [i.label for i in imap.active()]
    assert labels.count("chair") == 2


def _box_points(center: tuple[float, float, float], size: float, n: int = 400) -> np.ndarray:
    rng = np.random.default_rng(1)
    return np.asarray(center) + rng.uniform(-size / 2, size / 2, size=(n, 3))


def _lifted_from_points(imap: InstanceMap, label: str, pts: np.ndarray):  # type: ignore[no-untyped-def]
    from mapper.semantics._instances import _Lifted

    det = Detection(label=label, score=1.0, mask=np.ones((2, 2), bool))
    return _Lifted(det, pts, np.unique(voxel_keys(pts, imap.config.voxel_size)))


def test_merge_when_one_view_covers_two_fragments() -> None:
    imap = InstanceMap(InstanceConfig(voxel_size=0.05))
    full = _box_points((1.0, 1.0, 0.5), 0.6, 2000)
    left, right = full[full[:, 0] < 0.95], full[full[:, 0] > 1.05]
    a = imap.integrate_lifted([_lifted_from_points(imap, "table", left)], 0.0)[0]
    b = imap.integrate_lifted([_lifted_from_points(imap, "table", right)], 0.5)[0]
    assert a.created and b.created and a.instance_id != b.instance_id
    c = imap.integrate_lifted([_lifted_from_points(imap, "table", full)], 1.0)[0]
    assert c.instance_id == a.instance_id
    assert [(m.absorbed_id, m.survivor_id) for m in imap.pending_merges] == [(b.instance_id, a.instance_id)]
    assert imap.instances[b.instance_id].status is ObjectStatus.ABSORBED
    assert imap.resolve(b.instance_id) == a.instance_id
    # a different label does not merge
    imap2 = InstanceMap(InstanceConfig(voxel_size=0.05))
    imap2.integrate_lifted([_lifted_from_points(imap2, "table", left)], 0.0)
    imap2.integrate_lifted([_lifted_from_points(imap2, "chair", right)], 0.5)
    imap2.integrate_lifted([_lifted_from_points(imap2, "table", full)], 1.0)
    assert not imap2.pending_merges


def test_split_after_two_frames_of_evidence() -> None:
    imap = InstanceMap(InstanceConfig(voxel_size=0.05, split_min_frames=2))
    p1, p2 = _box_points((1.0, 1.0, 0.4), 0.4), _box_points((1.6, 1.0, 0.4), 0.4)
    both = np.concatenate([p1, p2])
    src = imap.integrate_lifted([_lifted_from_points(imap, "chair", both)], 0.0)[0].instance_id
    assert src is not None
    pair = [_lifted_from_points(imap, "chair", p1), _lifted_from_points(imap, "chair", p2)]
    first = imap.integrate_lifted(pair, 0.5)
    assert not imap.pending_splits  # one frame of evidence: wait
    assert [a.instance_id for a in first].count(None) == 1
    second = imap.integrate_lifted(pair, 1.0)
    (split,) = imap.pending_splits
    assert split.source_id == src and len(split.result_ids) == 2
    assert {a.instance_id for a in second} == set(split.result_ids)
    assert imap.instances[src].status is ObjectStatus.REMOVED
    # the parts do not merge back
    imap.integrate_lifted(pair, 1.5)
    assert not imap.pending_merges and len(imap.active()) == 2


def test_instance_ids_for_gaussian_means(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    imap = InstanceMap()
    f, seg, assigns = _integrate(imap, sem_synthetic, 0)
    for a in assigns:
        if a.instance_id is None:
            continue
        pts, _ = backproject(f.depth, f.intrinsics.matrix(), f.T_world_cam, seg.detections[a.detection].mask)
        ids = imap.instance_ids_at(pts)
        assert np.mean(ids == a.instance_id) > 0.7
    far = imap.instance_ids_at(np.array([[50.0, 50.0, 50.0]]))
    assert far.tolist() == [-1]
