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


def test_voxel_table_matches_pairwise_overlap() -> None:
    from mapper.semantics._instances import VoxelTable, overlap, overlap_reference

    rng = np.random.default_rng(5)
    arrays = {
        iid: np.unique(voxel_keys(rng.uniform(lo, lo + 0.5, size=(70, 3)), 0.05))
        for iid, lo in ((0, 0.0), (3, 0.2), (7, 0.45), (9, 3.0))
    }
    table = VoxelTable(arrays)
    for _ in range(4):
        a = np.unique(voxel_keys(rng.uniform(0.1, 0.6, size=(50, 3)), 0.05))
        got = table.overlaps(a)
        for iid, b in arrays.items():
            want = overlap_reference(a, b)
            assert got.get(iid, (0.0, 0))[0] == pytest.approx(want) == pytest.approx(overlap(a, b))
        assert 9 not in got  # far away
    assert VoxelTable({}).overlaps(a) == {} and table.overlaps(a[:0]) == {}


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


def _demo_rug_ids(contact_voxels: int) -> tuple[list[int], InstanceMap]:
    """The frames ``cogreal demo`` segments first (2 Hz at its 30 fps clock), at its 320x240."""
    from mapper.datasets import Intrinsics, OrbitTrajectory, SyntheticDataset

    K = Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5).scaled(320, 240)
    ds = SyntheticDataset(intrinsics=K, trajectory=OrbitTrajectory(frames=240))
    seg = GroundTruthSegmenter(ds.layout)
    imap = InstanceMap(InstanceConfig(contact_voxels=contact_voxels))
    for i in (0, 15, 30, 45):
        f = ds[i]
        s = seg.segment(
            SegmentInput(frame_index=i, timestamp=f.timestamp, color=f.color, instance=f.instance)
        )
        imap.integrate(list(s.detections), f.depth, f.intrinsics.matrix(), f.T_world_cam, f.timestamp)
    return [i.id for i in imap.active() if i.label == "rug"], imap


def test_large_flat_object_keeps_one_id() -> None:
    # the rug is seen a strip at a time (the coffee table hides its middle): by overlap alone its
    # fourth view is a new object; the strip continues the known surface, so it keeps the rug's id
    before, _ = _demo_rug_ids(contact_voxels=10**6)
    assert len(before) == 2
    after, imap = _demo_rug_ids(contact_voxels=InstanceConfig().contact_voxels)
    assert len(after) == 1
    chairs = [i for i in imap.active() if i.label == "chair"]
    assert len(chairs) == 2  # two chairs side by side stay two


def test_touching_fragments_merge_unless_seen_apart() -> None:
    imap = InstanceMap(InstanceConfig(voxel_size=0.05, contact_voxels=10))
    slab = np.stack(np.meshgrid(np.arange(0, 2, 0.02), np.arange(0, 0.6, 0.02), [0.01]), -1).reshape(-1, 3)
    left, right = slab[slab[:, 0] < 0.99], slab[slab[:, 0] >= 1.01]
    a = imap.integrate_lifted([_lifted_from_points(imap, "rug", left)], 0.0)[0]
    # the same label, touching: one object (matched by contact, no new id)
    c = imap.integrate_lifted([_lifted_from_points(imap, "rug", right)], 1.0)[0]
    assert c.instance_id == a.instance_id and not c.created and len(imap.active()) == 1
    # another label touching it is another object
    far = InstanceMap(InstanceConfig(voxel_size=0.05, contact_voxels=10))
    far.integrate_lifted([_lifted_from_points(far, "rug", left)], 0.0)
    far.integrate_lifted([_lifted_from_points(far, "sofa", right)], 1.0)
    assert len(far.active()) == 2
    # two same-label detections of one frame are two objects, even where they touch
    imap2 = InstanceMap(InstanceConfig(voxel_size=0.05, contact_voxels=10))
    pair = [_lifted_from_points(imap2, "chair", left), _lifted_from_points(imap2, "chair", right)]
    ids = [x.instance_id for x in imap2.integrate_lifted(pair, 0.0)]
    assert len(set(ids)) == 2
    imap2.integrate_lifted([_lifted_from_points(imap2, "chair", right)], 0.5)
    assert len(imap2.active()) == 2 and not imap2.pending_merges


def test_a_strip_between_two_fragments_merges_them_with_lineage() -> None:
    slab = np.stack(np.meshgrid(np.arange(0, 2, 0.02), np.arange(0, 0.6, 0.02), [0.01]), -1).reshape(-1, 3)
    x = slab[:, 0]
    left, mid, right = slab[x < 0.79], slab[(x >= 0.81) & (x < 1.19)], slab[x >= 1.21]
    for seen_apart in (False, True):
        imap = InstanceMap(InstanceConfig(voxel_size=0.05, contact_voxels=10))
        a = imap.integrate_lifted([_lifted_from_points(imap, "rug", left)], 0.0)[0].instance_id
        b = imap.integrate_lifted([_lifted_from_points(imap, "rug", right)], 0.5)[0].instance_id
        assert a != b  # 40 cm apart: two ids so far
        if seen_apart:  # one frame with two rug masks: two rugs
            pair = [_lifted_from_points(imap, "rug", left), _lifted_from_points(imap, "rug", right)]
            imap.integrate_lifted(pair, 0.7)
        imap.integrate_lifted([_lifted_from_points(imap, "rug", mid)], 1.0)
        rugs = [i.id for i in imap.active()]
        if seen_apart:
            assert len(rugs) == 2 and not imap.pending_merges
        else:
            assert rugs == [a]
            (m,) = imap.pending_merges
            assert (m.absorbed_id, m.survivor_id) == (b, a) and 0 < m.evidence <= 1


# -- small objects in a low-resolution camera, stacked and lying on larger ones ---------------------------


def _robot_views_of_the_coffee_table(n: int = 12):  # type: ignore[no-untyped-def]
    """The robot peers' camera (``tools.robots._camera.RobotCamera``: 160 x 120, 75 degrees, 1 m up,
    pitched 20 degrees down) on two rings around the corpus living room's coffee table, which holds five
    books (three of them overlapping), a cup and a vase: ``(layout, K, frames)`` with each frame's depth,
    instance mask and pose."""
    import math
    from pathlib import Path

    from scene_model import SceneLayout
    from tools.robots._camera import RobotCamera

    root = Path(__file__).resolve().parents[3]
    layout = SceneLayout.model_validate_json(
        (root / "eval_corpus" / "scenes" / "living_room" / "layout.json").read_text()
    )
    cam = RobotCamera(layout)
    table = next(o for o in layout.objects if o.label == "coffee table")
    cx, cy = table.center[0], table.center[1]
    frames = []
    for r in (1.4, 0.9):
        for a in np.linspace(0.0, 2 * math.pi, n, endpoint=False):
            x, y = cx + r * math.cos(a), cy + r * math.sin(a)
            _, depth, inst, T = cam.render(x, y, math.atan2(cy - y, cx - x))
            frames.append((depth, inst, T))
    return layout, cam.K, frames


def test_small_objects_on_a_table_keep_their_own_instances_and_views() -> None:
    """Each book, the cup and the vase on the coffee table is its own instance, and most frames that see
    one whole give it a view. The fixed 2-pixel erosion used to erase the cup (~90 pixels at 1 m) and the
    thin books below ``min_mask_pixels``, a book lying on the table lost the table instance to the table's
    own mask and waited (for a split that could not come), and the overlapping books merged by overlap
    although every frame showed them as separate masks."""
    layout, K, frames = _robot_views_of_the_coffee_table()
    labels = {o.id + 1: o.label for o in layout.objects}
    small = {
        o.id + 1
        for o in layout.objects
        if o.label in ("book", "cup", "vase")
        and o.center[0] > 4.4
        and o.center[0] < 5.2
        and 4.5 < o.center[1] < 5.5
    }
    assert len(small) == 7
    imap = InstanceMap()
    got: dict[int, list[int | None]] = {}
    for i, (depth, inst, T) in enumerate(frames):
        vals, counts = np.unique(inst, return_counts=True)
        dets, gts = [], []
        for v, n in zip(vals.tolist(), counts.tolist(), strict=True):
            if v == 0 or n < 20:
                continue
            dets.append(Detection(label=labels[v], score=1.0, mask=inst == v))
            gts.append(v)
        for a, g in zip(imap.integrate(dets, depth, K.matrix(), T, 0.5 * i), gts, strict=True):
            got.setdefault(g, []).append(a.instance_id)
    owner = {}
    for g in small:
        ids = [imap.resolve(i) for i in got[g] if i is not None]
        assert len(ids) >= 0.7 * len(got[g]), (g, labels[g], got[g])  # most detections give a view
        owner[g] = max(set(ids), key=ids.count)
    assert len(set(owner.values())) == len(small), owner  # no two of them share an instance
    for g, iid in owner.items():
        assert imap.instances[iid].label == labels[g]
        assert imap.instances[iid].status is ObjectStatus.ACTIVE


def test_a_small_whole_mask_is_lifted_less_eroded_a_sliver_at_the_edge_is_not() -> None:
    imap = InstanceMap(InstanceConfig(erode_px=2, min_mask_pixels=30))
    K = np.array([[100.0, 0, 79.5], [0, 100.0, 59.5], [0, 0, 1]])
    depth = np.full((120, 160), 4.0, np.float32)
    depth[50:55, 70:76] = 2.0  # a cup far away: 5 x 6 pixels at 2 m, before a wall 2 m behind it
    cup = np.zeros((120, 160), bool)
    cup[50:56, 70:77] = True  # the mask bleeds a pixel onto the wall on two sides: 42 pixels
    # eroding by 2 or 1 pixel leaves 8 or 20 < 30: not eroded, the wall's 12 pixels dropped by depth
    (lf,) = imap.lift([Detection(label="cup", score=1.0, mask=cup)], depth, K, np.eye(4))
    assert lf is not None
    assert np.allclose(lf.points[:, 2], 2.0)
    assert len(lf.points) == 30  # every pixel of the cup (stride 1 for a small mask)
    assert InstanceMap(InstanceConfig(small_mask_pixels=0)).lift(
        [Detection(label="cup", score=1.0, mask=cup)], depth, K, np.eye(4)
    )[0].points.shape == (9, 3)  # stride 2 on the same pixels
    edge = np.zeros((120, 160), bool)
    edge[50:60, 0:5] = True  # 50 pixels at the image's edge: eroded to 10, not rescued
    assert imap.lift([Detection(label="cup", score=1.0, mask=edge)], depth, K, np.eye(4)) == [None]
    tiny = np.zeros((120, 160), bool)
    tiny[60:65, 60:65] = True  # 25 < 30 pixels before any erosion
    assert imap.lift([Detection(label="cup", score=1.0, mask=tiny)], depth, K, np.eye(4)) == [None]


def test_a_book_on_a_table_in_the_same_frame_gets_its_own_instance() -> None:
    imap = InstanceMap(InstanceConfig(voxel_size=0.05))
    xs, ys = np.meshgrid(np.linspace(0.5, 1.5, 40), np.linspace(0.75, 1.25, 20))
    top = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, 0.45)], axis=1)
    bx, by = np.meshgrid(np.linspace(0.9, 1.1, 8), np.linspace(0.9, 1.1, 8))
    book = np.stack([bx.ravel(), by.ravel(), np.full(bx.size, 0.47)], axis=1)
    (t0,) = imap.integrate_lifted([_lifted_from_points(imap, "table", top)], 0.0)
    both = imap.integrate_lifted(
        [_lifted_from_points(imap, "table", top), _lifted_from_points(imap, "book", book)], 0.5
    )
    assert both[0].instance_id == t0.instance_id
    assert both[1].instance_id is not None and both[1].created  # not left waiting for a split
    assert imap.instances[both[1].instance_id].label == "book"


def test_two_masks_of_one_frame_never_merge_by_overlap() -> None:
    """Two books overlapping on a table (one voxel apart in height) are two masks in every frame: two
    instances, not merged by their voxel overlap nor by a later mask that covers both."""
    imap = InstanceMap(InstanceConfig(voxel_size=0.05))
    ax, ay = np.meshgrid(np.linspace(0.9, 1.1, 8), np.linspace(0.9, 1.1, 8))
    a = np.stack([ax.ravel(), ay.ravel(), np.full(ax.size, 0.47)], axis=1)
    b = a + np.array([0.06, 0.04, 0.02])
    first = imap.integrate_lifted(
        [_lifted_from_points(imap, "book", a), _lifted_from_points(imap, "book", b)], 0.0
    )
    ids = {x.instance_id for x in first}
    assert len(ids) == 2 and None not in ids
    for t in (0.5, 1.0):
        again = imap.integrate_lifted(
            [_lifted_from_points(imap, "book", a), _lifted_from_points(imap, "book", b)], t
        )
        assert [x.instance_id for x in again] == [x.instance_id for x in first]
    imap.integrate_lifted([_lifted_from_points(imap, "book", np.concatenate([a, b]))], 1.5)
    assert not imap.pending_merges and len(imap.active()) == 2
