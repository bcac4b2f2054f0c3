"""Online 3D instances: 2D detections lifted through depth + pose, associated by voxel overlap and
label agreement, created, merged and split with lineage.

Association score of a detection ``D`` (its lifted voxel set) against an instance ``I``::

    overlap = |D & I| / min(|D|, |I|)          # a partial view of a big object still matches
    score   = overlap * (1 if label(D) == label(I) else label_mismatch_factor)

Greedy one-to-one assignment per frame by descending score (>= ``match_score``). A detection whose
candidates include two instances with the same label above the threshold merges them (evidence =
the lower score); two instances that come to overlap by ``merge_overlap`` with the same label merge
too. Two disjoint detections of one frame that both fall mostly inside one instance are split
evidence; after ``split_min_frames`` such frames the instance splits into one new id per part.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from scene_model import ObjectStatus

from ._errors import SemanticsInputError
from ._lift import backproject, key_centers, voxel_keys
from ._segmenter import Detection

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


class InstanceConfig(BaseModel):
    """How masks become 3D instances."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    voxel_size: float = Field(default=0.05, gt=0, description="association voxel, metres")
    stride: int = Field(default=2, ge=1, description="pixel stride when lifting masks")
    erode_px: int = Field(default=2, ge=0, description="mask erosion before lifting (depth-edge bleeding)")
    min_mask_pixels: int = Field(default=30, ge=1, description="pixels a mask must keep to be lifted")
    small_mask_pixels: int = Field(
        default=400,
        ge=0,
        description="a mask with fewer pixels than this after erosion is lifted at every pixel (stride 1), "
        "and one that ``erode_px`` would leave under ``min_mask_pixels`` is eroded less (down to none), "
        "its bleeding pixels dropped by depth instead (``bleed_depth_m``): a small object in a "
        "low-resolution camera (a cup at 1 m in 160 x 120 is ~90 pixels) is not erased by a fixed erosion",
    )
    bleed_depth_m: float = Field(
        default=0.15,
        gt=0,
        le=10,
        description="a less-eroded mask keeps the pixels within max(this, the mask's own width at its "
        "depth) of its median depth",
    )
    min_voxels: int = Field(default=3, ge=1, description="detections lifting to fewer voxels are ignored")
    max_depth: float = Field(default=8.0, gt=0)
    match_score: float = Field(default=0.3, gt=0, le=1)
    label_mismatch_factor: float = Field(default=0.5, ge=0, le=1)
    merge_overlap: float = Field(default=0.5, gt=0, le=1)
    contact_voxels: int = Field(
        default=10,
        ge=1,
        description="same-label surfaces sharing at least this many neighbouring voxels are one object "
        "(large flat objects seen a strip at a time); 0 overlap otherwise needed. Pairs seen as two "
        "detections in one frame never join by contact",
    )
    split_overlap: float = Field(default=0.6, gt=0, le=1)
    split_min_frames: int = Field(default=2, ge=1)


@dataclass
class Instance:
    """Runtime state of one instance (not a wire type: see ``publish`` for the Scene Model)."""

    id: int
    first_seen: float
    last_seen: float
    voxels: dict[int, int] = field(default_factory=dict)  # voxel key -> hit count
    label_votes: dict[str, float] = field(default_factory=dict)
    views: int = 0
    status: ObjectStatus = ObjectStatus.ACTIVE
    absorbed_into: int | None = None
    split_into: tuple[int, ...] = ()
    split_evidence: int = 0

    @property
    def label(self) -> str:
        return (
            max(self.label_votes.items(), key=lambda kv: (kv[1], kv[0]))[0] if self.label_votes else "object"
        )

    @property
    def label_confidence(self) -> float:
        total = sum(self.label_votes.values())
        return max(self.label_votes.values()) / total if total > 0 else 0.0

    def key_array(self) -> I64:
        return np.fromiter(self.voxels.keys(), dtype=np.int64, count=len(self.voxels))


class PendingMerge(BaseModel):
    model_config = ConfigDict(frozen=True)
    absorbed_id: int
    survivor_id: int
    evidence: float = Field(ge=0, le=1)
    timestamp: float


class PendingSplit(BaseModel):
    model_config = ConfigDict(frozen=True)
    source_id: int
    result_ids: tuple[int, ...]
    evidence: float = Field(ge=0, le=1)
    timestamp: float


class Assignment(BaseModel):
    """Which instance a detection of a frame went to (``instance_id`` None: not used)."""

    model_config = ConfigDict(frozen=True)
    detection: int
    instance_id: int | None
    score: float
    created: bool = False


class _Lifted:
    __slots__ = ("det", "keys", "label", "points", "score")

    def __init__(self, det: Detection, points: F64, keys: I64) -> None:
        self.det, self.points, self.keys = det, points, keys
        self.label, self.score = det.label, det.score


def _erode(mask: npt.NDArray[np.bool_], px: int) -> npt.NDArray[np.bool_]:
    if px <= 0:
        return mask
    import cv2

    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    out: npt.NDArray[np.bool_] = cv2.erode(mask.astype(np.uint8), k) > 0
    return out


_NEIGHBOURS = np.array(
    [(di << 42) + (dj << 21) + dk for di in (-1, 0, 1) for dj in (-1, 0, 1) for dk in (-1, 0, 1)],
    dtype=np.int64,
)


def overlap(a: I64, b: I64) -> float:
    """Overlap of two unique voxel-key sets: the keys of ``a`` with a ``b`` voxel among their 26
    neighbours or themselves, over ``min(|a|, |b|)``. The one-voxel tolerance keeps a surface that
    lies on a voxel boundary from flickering between two cells."""
    if a.size == 0 or b.size == 0:
        return 0.0
    near = np.isin(a[:, None] + _NEIGHBOURS[None, :], b).any(axis=1)
    return min(1.0, float(near.sum()) / float(min(a.size, b.size)))


def dilate(keys: I64) -> I64:
    """The unique keys of ``keys`` and their 26 neighbours (sorted)."""
    if keys.size == 0:
        return keys
    out: I64 = np.unique((keys[:, None] + _NEIGHBOURS[None, :]).ravel())
    return out


class VoxelTable:
    """Every given instance's *dilated* voxel keys in one sorted table: ``near_counts(a)`` gives, for all
    of them at once, how many keys of ``a`` have one of their voxels among their 26 neighbours or
    themselves, i.e. ``|a & dilate(b)|`` (``overlap`` is the one-pair oracle). One search per key of
    ``a``; ``dilated`` passes dilations computed before (``InstanceMap`` caches them per instance)."""

    def __init__(self, arrays: dict[int, I64], dilated: dict[int, I64] | None = None) -> None:
        self.sizes = {iid: int(a.size) for iid, a in arrays.items()}
        dil = [
            dilated[iid] if dilated is not None and iid in dilated else dilate(a) for iid, a in arrays.items()
        ]
        if arrays:
            k = np.concatenate(dil)
            i = np.concatenate([np.full(d.size, iid, np.int64) for iid, d in zip(arrays, dil, strict=True)])
        else:
            k = i = np.zeros(0, np.int64)
        o = np.argsort(k, kind="stable")
        self.keys, self.ids = k[o], i[o]

    def near_counts(self, a: I64) -> dict[int, int]:
        if a.size == 0 or self.keys.size == 0:
            return {}
        lo = np.searchsorted(self.keys, a, "left")
        cnt = np.searchsorted(self.keys, a, "right") - lo
        m = cnt > 0
        if not m.any():
            return {}
        c = cnt[m]
        first = np.cumsum(c) - c
        at = np.repeat(lo[m] - first, c) + np.arange(int(c.sum()), dtype=np.int64)
        n = np.bincount(self.ids[at])  # each instance's dilation holds a key once
        return {int(i): int(n[i]) for i in np.nonzero(n)[0]}

    def overlaps(self, a: I64) -> dict[int, tuple[float, int]]:
        """``{instance: (overlap(a, its keys), near count)}`` for every instance ``a`` touches."""
        out = {}
        for iid, n in self.near_counts(a).items():
            out[iid] = (min(1.0, n / float(min(a.size, self.sizes[iid]))), n)
        return out


def overlap_reference(a: I64, b: I64) -> float:
    """Slow oracle for ``overlap`` on unpacked voxel indices."""
    from ._lift import key_centers

    if a.size == 0 or b.size == 0:
        return 0.0
    ca = np.round(key_centers(a, 1.0) - 0.5).astype(np.int64)
    cb = {tuple(v) for v in np.round(key_centers(b, 1.0) - 0.5).astype(np.int64).tolist()}
    hits = 0
    for i, j, k in ca.tolist():
        if any((i + di, j + dj, k + dk) in cb for di in (-1, 0, 1) for dj in (-1, 0, 1) for dk in (-1, 0, 1)):
            hits += 1
    return min(1.0, hits / min(a.size, b.size))


class InstanceMap:
    """All instances seen so far, with pending lineage events for the publisher."""

    def __init__(self, config: InstanceConfig | None = None) -> None:
        self.config = config or InstanceConfig()
        self.instances: dict[int, Instance] = {}
        self._next_id = 0
        self.pending_merges: list[PendingMerge] = []
        self.pending_splits: list[PendingSplit] = []
        self._no_merge: set[tuple[int, int]] = set()
        self._distinct: set[tuple[int, int]] = set()  # same label, seen as two detections in one frame
        self._dilated: dict[int, tuple[int, I64]] = {}  # id -> (voxel count it was made at, dilation)
        self._revision = 0
        self._lookup_cache: tuple[int, tuple[I64, I64]] | None = None

    # -- queries --------------------------------------------------------------------------
    @property
    def revision(self) -> int:
        """Bumped by every change of the instances (an integrated frame, a merge, a split): an id's
        ``resolve`` and an instance's voxels are those of the revision they were read at."""
        return self._revision

    def active(self) -> list[Instance]:
        return [i for i in self.instances.values() if i.status is ObjectStatus.ACTIVE]

    def resolve(self, instance_id: int) -> int:
        """Follow merges to the surviving id (split sources stay as they are)."""
        seen = set()
        while True:
            inst = self.instances[instance_id]
            if inst.absorbed_into is None or instance_id in seen:
                return instance_id
            seen.add(instance_id)
            instance_id = inst.absorbed_into

    def instance_ids_at(self, points: F64) -> I64:
        """``[N] int64`` the active instance whose voxel (or, failing that, a neighbouring voxel) holds
        each point, -1 for none. This is the column the Gaussian model carries (``instance_id``)."""
        if self._lookup_cache is None or self._lookup_cache[0] != self._revision:
            best: dict[int, tuple[int, int]] = {}
            for inst in self.active():
                for k, n in inst.voxels.items():
                    if n > best.get(k, (0, -1))[0]:
                        best[k] = (n, inst.id)
            keys = np.fromiter(best.keys(), dtype=np.int64, count=len(best))
            ids = np.fromiter((v[1] for v in best.values()), dtype=np.int64, count=len(best))
            order = np.argsort(keys)
            self._lookup_cache = (self._revision, (keys[order], ids[order]))
        table_keys, table_ids = self._lookup_cache[1]
        q = voxel_keys(np.asarray(points, dtype=np.float64).reshape(-1, 3), self.config.voxel_size)
        out = np.full(q.size, -1, dtype=np.int64)
        if table_keys.size == 0 or q.size == 0:
            return out
        # the own voxel first (offset 0 is the centre of _NEIGHBOURS), then the 26 neighbours
        for off in (0, *(int(o) for o in _NEIGHBOURS if o != 0)):
            miss = out < 0
            if not miss.any():
                break
            qk = q[miss] + off
            pos = np.clip(np.searchsorted(table_keys, qk), 0, table_keys.size - 1)
            found = table_keys[pos] == qk
            sub = out[miss]
            sub[found] = table_ids[pos[found]]
            out[miss] = sub
        return out

    # -- update ---------------------------------------------------------------------------
    def lift(
        self, detections: Sequence[Detection], depth: npt.NDArray[np.floating], K: F64, T_world_cam: F64
    ) -> list[_Lifted | None]:
        out: list[_Lifted | None] = []
        cfg = self.config
        for det in detections:
            if det.mask.shape != depth.shape:
                raise SemanticsInputError("mask", f"shape {det.mask.shape} differs from depth {depth.shape}")
            m = self._lift_mask(det.mask, depth, K)
            if m is None:
                out.append(None)
                continue
            stride = cfg.stride if int(m.sum()) >= cfg.small_mask_pixels else 1
            pts, _ = backproject(depth, K, T_world_cam, m, stride=stride, max_depth=cfg.max_depth)
            keys = np.unique(voxel_keys(pts, cfg.voxel_size))
            out.append(_Lifted(det, pts, keys) if keys.size >= cfg.min_voxels else None)
        return out

    def _lift_mask(
        self, mask: npt.NDArray[np.bool_], depth: npt.NDArray[np.floating], K: F64
    ) -> npt.NDArray[np.bool_] | None:
        """The pixels of ``mask`` to lift, or None when too few are left: eroded by ``erode_px``, or, when
        that leaves fewer than ``min_mask_pixels`` of a mask the image holds whole (a small object, not a
        sliver at the image's edge), by the largest erosion that does not (down to none), with the pixels
        off the mask's median depth by more than its bleed tolerance dropped."""
        cfg = self.config
        need = cfg.min_mask_pixels
        m = _erode(mask, cfg.erode_px)
        if int(m.sum()) >= need:
            return m
        if int(mask.sum()) < need or mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any():
            return None  # too small before erosion, or cut by the image's edge (a sliver of something larger)
        for px in range(cfg.erode_px - 1, -1, -1):  # the largest erosion that leaves enough (0: the mask)
            m = _erode(mask, px)
            if int(m.sum()) >= need:
                break
        rows, cols = np.nonzero(m)
        d = np.asarray(depth[rows, cols], dtype=np.float64)
        ok = (d > 0) & (d <= cfg.max_depth) & np.isfinite(d)
        if int(ok.sum()) < need:
            return None
        rows, cols, d = rows[ok], cols[ok], d[ok]
        z = float(np.median(d))
        extent_px = math.hypot(float(rows.max() - rows.min() + 1), float(cols.max() - cols.min() + 1))
        near = np.abs(d - z) <= max(cfg.bleed_depth_m, extent_px * z / float(min(K[0, 0], K[1, 1])))
        if int(near.sum()) < need:
            return None
        keep = np.zeros_like(mask)
        keep[rows[near], cols[near]] = True
        return keep

    def integrate(
        self,
        detections: Sequence[Detection],
        depth: npt.NDArray[np.floating],
        K: F64,
        T_world_cam: F64,
        timestamp: float,
    ) -> list[Assignment]:
        """Associate one frame's detections; returns one ``Assignment`` per detection."""
        lifted = self.lift(detections, depth, K, T_world_cam)
        return self.integrate_lifted(lifted, timestamp)

    def integrate_lifted(self, lifted: Sequence[_Lifted | None], timestamp: float) -> list[Assignment]:
        cfg = self.config
        active = self.active()
        arrays = {inst.id: inst.key_array() for inst in active}
        labels = {inst.id: inst.label for inst in active}
        table = VoxelTable(arrays, self._dilations(arrays))
        # score matrix (sparse)
        cand: list[list[tuple[float, int, float]]] = []  # per detection: (score, id, overlap)
        for lf in lifted:
            row: list[tuple[float, int, float]] = []
            if lf is not None:
                for iid, (ov, near) in table.overlaps(lf.keys).items():
                    same_label = labels[iid] == lf.label
                    s = ov * (1.0 if same_label else cfg.label_mismatch_factor)
                    if s < cfg.match_score and same_label and near >= cfg.contact_voxels:
                        s = cfg.match_score  # a new strip of a large surface, continuing it
                    if s >= cfg.match_score:
                        row.append((s, iid, ov))
                if len(row) > 1:
                    # equal scores (the one-voxel tolerance saturates on stacked small objects): the
                    # instance that holds more of the mask's own voxels first
                    exact = {iid: int(np.isin(lf.keys, arrays[iid]).sum()) for _, iid, _ in row}
                    row.sort(key=lambda c: (c[0], exact[c[1]], c[1]), reverse=True)
            cand.append(row)

        # merges: one detection strongly on two same-label instances
        for i, row in enumerate(cand):
            lf = lifted[i]
            same = [(s, iid) for s, iid, _ in row if lf is not None and labels[iid] == lf.label]
            if len(same) >= 2:
                ids = sorted(iid for _, iid in same)
                survivor = ids[0]
                for other in ids[1:]:
                    if (survivor, other) in self._no_merge:
                        continue
                    if (survivor, other) in self._distinct:
                        continue  # two masks of one frame before: one mask over both is under-segmentation
                    ev = min(s for s, iid in same if iid in (survivor, other))
                    self._merge(other, survivor, ev, timestamp)
        if self.pending_merges and any(m.timestamp == timestamp for m in self.pending_merges):
            # ids changed: re-resolve candidates
            for row_i, row in enumerate(cand):
                merged: dict[int, tuple[float, int, float]] = {}
                for s, iid, ov in row:
                    r = self.resolve(iid)
                    if r not in merged or merged[r][0] < s:
                        merged[r] = (s, r, ov)
                cand[row_i] = sorted(merged.values(), reverse=True)

        # split evidence: >= 2 disjoint detections mostly inside one instance
        best_of: dict[int, list[int]] = {}
        for i, row in enumerate(cand):
            if row and row[0][2] >= cfg.split_overlap:
                best_of.setdefault(row[0][1], []).append(i)
        split_done: set[int] = set()
        split_pending: set[int] = set()  # same-label disjoint parts inside one instance, evidence short
        for iid, dets in best_of.items():
            if len(dets) < 2:
                continue
            parts = [lifted[d] for d in dets]
            disjoint = all(
                overlap(parts[a].keys, parts[b].keys) < 0.2  # type: ignore[union-attr]
                for a in range(len(parts))
                for b in range(a + 1, len(parts))
            )
            if not disjoint:
                continue
            inst = self.instances[iid]
            inst.split_evidence += 1
            split_pending.add(iid)
            if inst.split_evidence >= cfg.split_min_frames:
                new_ids = self._split(inst, [p for p in parts if p is not None], timestamp)
                split_done.add(iid)
                for d, nid in zip(dets, new_ids, strict=True):
                    cand[d] = [(1.0, nid, 1.0)]

        # greedy one-to-one
        order = sorted(
            ((row[0][0] if row else 0.0, i) for i, row in enumerate(cand) if lifted[i] is not None),
            reverse=True,
        )
        taken: set[int] = set()
        out: list[Assignment | None] = [None] * len(lifted)
        for _, i in order:
            lf = lifted[i]
            assert lf is not None
            chosen: tuple[float, int] | None = None
            contested = False
            for s, iid, _ov in cand[i]:
                if iid in taken:
                    # a part of an instance that may split waits for it; any other mask that lost its
                    # instance to another mask of the frame is another object (a book on the table)
                    contested = contested or (
                        iid in split_pending and iid not in split_done and labels.get(iid) == lf.label
                    )
                    continue
                chosen = (s, iid)
                break
            if chosen is None and contested:
                out[i] = Assignment(detection=i, instance_id=None, score=0.0)  # possible split: wait
                continue
            if chosen is None:
                inst = self._new(timestamp)
                chosen = (1.0, inst.id)
                created = True
            else:
                created = False
            taken.add(chosen[1])
            self._observe(self.instances[chosen[1]], lf, timestamp)
            out[i] = Assignment(detection=i, instance_id=chosen[1], score=chosen[0], created=created)
        for i in range(len(lifted)):
            if out[i] is None:
                out[i] = Assignment(detection=i, instance_id=None, score=0.0)
        # two same-label detections of one frame on two instances: two objects (never joined by contact)
        seen = sorted({a.instance_id for a in out if a is not None and a.instance_id is not None})
        for x, a_id in enumerate(seen):
            for b_id in seen[x + 1 :]:
                if self.instances[a_id].label == self.instances[b_id].label:
                    self._distinct.add((a_id, b_id))

        self._merge_overlapping(timestamp)
        self._revision += 1
        return [a for a in out if a is not None]

    def _dilations(self, arrays: dict[int, I64]) -> dict[int, I64]:
        """Cached ``dilate`` per instance: voxel sets only grow, so an unchanged count is an unchanged set."""
        out = {}
        for iid, a in arrays.items():
            got = self._dilated.get(iid)
            if got is None or got[0] != a.size:
                got = (int(a.size), dilate(a))
                self._dilated[iid] = got
            out[iid] = got[1]
        return out

    # -- lineage --------------------------------------------------------------------------
    def _new(self, timestamp: float) -> Instance:
        inst = Instance(id=self._next_id, first_seen=timestamp, last_seen=timestamp)
        self._next_id += 1
        self.instances[inst.id] = inst
        return inst

    def _observe(self, inst: Instance, lf: _Lifted, timestamp: float) -> None:
        for k in lf.keys.tolist():
            inst.voxels[k] = inst.voxels.get(k, 0) + 1
        inst.label_votes[lf.label] = inst.label_votes.get(lf.label, 0.0) + lf.score
        inst.views += 1
        inst.last_seen = max(inst.last_seen, timestamp)

    def _merge(self, absorbed_id: int, survivor_id: int, evidence: float, timestamp: float) -> None:
        a, s = self.instances[absorbed_id], self.instances[survivor_id]
        if a.status is not ObjectStatus.ACTIVE or s.status is not ObjectStatus.ACTIVE:
            return
        for k, n in a.voxels.items():
            s.voxels[k] = s.voxels.get(k, 0) + n
        for lab, v in a.label_votes.items():
            s.label_votes[lab] = s.label_votes.get(lab, 0.0) + v
        s.views += a.views
        s.first_seen = min(s.first_seen, a.first_seen)
        s.last_seen = max(s.last_seen, a.last_seen)
        a.status = ObjectStatus.ABSORBED
        a.absorbed_into = survivor_id
        for x, y in [p for p in self._distinct if absorbed_id in p]:
            other = y if x == absorbed_id else x
            if other != survivor_id:
                self._distinct.add((min(other, survivor_id), max(other, survivor_id)))
        self.pending_merges.append(
            PendingMerge(
                absorbed_id=absorbed_id,
                survivor_id=survivor_id,
                evidence=float(min(1.0, evidence)),
                timestamp=timestamp,
            )
        )
        self._revision += 1

    def merge(self, absorbed_id: int, survivor_id: int, evidence: float, timestamp: float) -> None:
        """Merge two instances explicitly (e.g. an auditor found them to be one object)."""
        for name, iid in (("absorbed_id", absorbed_id), ("survivor_id", survivor_id)):
            if iid not in self.instances or self.instances[iid].status is not ObjectStatus.ACTIVE:
                raise SemanticsInputError(name, f"{iid} is not an active instance")
        if absorbed_id == survivor_id:
            raise SemanticsInputError("absorbed_id", "cannot merge an instance into itself")
        self._merge(absorbed_id, survivor_id, evidence, timestamp)

    def _merge_overlapping(self, timestamp: float) -> None:
        """Same-label instances that overlap by ``merge_overlap``, or touch over ``contact_voxels`` and were
        never two detections of one frame, are one object: the younger id is absorbed."""
        cfg = self.config
        act = sorted(self.active(), key=lambda i: i.id)
        arrays = {i.id: i.key_array() for i in act}
        table = VoxelTable(arrays, self._dilations(arrays))
        for x in range(len(act)):
            a = act[x]
            if a.status is not ObjectStatus.ACTIVE:
                continue
            ovs = table.overlaps(arrays[a.id])
            for y in range(x + 1, len(act)):
                b = act[y]
                if b.status is not ObjectStatus.ACTIVE or b.id not in ovs:
                    continue
                if a.label != b.label or (a.id, b.id) in self._no_merge:
                    continue
                if (a.id, b.id) in self._distinct:
                    continue  # seen as two masks of one frame: two objects, however near (stacked books)
                ov, near = ovs[b.id]
                if ov >= cfg.merge_overlap or near >= cfg.contact_voxels:
                    self._merge(b.id, a.id, ov, timestamp)
                    arrays[a.id] = a.key_array()
                    # a grew: its overlaps with the younger ones (their keys are unchanged) again
                    ovs = {
                        iid: (min(1.0, n / float(min(arrays[a.id].size, arrays[iid].size))), n)
                        for iid, n in VoxelTable(
                            {i.id: arrays[i.id] for i in act[x + 1 :] if i.status is ObjectStatus.ACTIVE},
                            self._dilations(arrays),
                        )
                        .near_counts(arrays[a.id])
                        .items()
                    }

    def _split(self, inst: Instance, parts: Sequence[_Lifted], timestamp: float) -> list[int]:
        keys = inst.key_array()
        centers = key_centers(keys, self.config.voxel_size)
        part_centroids = np.stack([p.points.mean(axis=0) for p in parts])
        nearest = np.argmin(((centers[:, None, :] - part_centroids[None]) ** 2).sum(-1), axis=1)
        new: list[Instance] = []
        for j, p in enumerate(parts):
            child = self._new(timestamp)
            child.first_seen = inst.first_seen
            sel = keys[nearest == j]
            child.voxels = {int(k): inst.voxels[int(k)] for k in sel}
            child.label_votes = {p.label: p.score}
            child.views = inst.views
            new.append(child)
        inst.status = ObjectStatus.REMOVED
        inst.split_into = tuple(c.id for c in new)
        ids = [c.id for c in new]
        for a in ids:
            for b in ids:
                if a < b:
                    self._no_merge.add((a, b))
        self.pending_splits.append(
            PendingSplit(source_id=inst.id, result_ids=tuple(ids), evidence=1.0, timestamp=timestamp)
        )
        self._revision += 1
        return ids
