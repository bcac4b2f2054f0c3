"""SPZ encoding (fast path pinned to the per-Gaussian reference), the stream's snapshot and delta
artefacts, and persistent ids through densification and pruning."""

from __future__ import annotations

import gzip
import math

import numpy as np
import pytest
import torch

from mapper import PlyError
from mapper.datasets import Intrinsics
from mapper.gaussians import (
    GaussianArrays,
    SplatPublisher,
    arrays_of,
    checksum,
    decode_reference,
    decode_spz,
    encode_spz,
    quantise,
    quantise_reference,
)
from scene_model import DeltaHeader, SnapshotValidationError, SplatsHeader, record_bytes


def _arrays(n: int, degree: int = 0, seed: int = 0) -> GaussianArrays:
    r = np.random.default_rng(seed)
    k = (degree + 1) ** 2 - 1
    return GaussianArrays(
        means=(r.normal(size=(n, 3)) * 3).astype(np.float32),
        log_scales=np.log(r.uniform(0.005, 0.2, size=(n, 3))).astype(np.float32),
        quats=r.normal(size=(n, 4)).astype(np.float32),
        opacity_logits=r.normal(size=n).astype(np.float32) * 2,
        sh_dc=r.normal(size=(n, 3)).astype(np.float32) * 0.8,
        sh_rest=(r.normal(size=(n, k, 3)) * 0.3).astype(np.float32),
    )


@pytest.mark.parametrize("degree", [0, 1, 3])
def test_quantise_matches_reference_and_roundtrips_within_a_step(degree: int) -> None:
    g = _arrays(200, degree)
    q = quantise(g)
    np.testing.assert_array_equal(q, quantise_reference(g))
    assert q.shape == (200, record_bytes(degree)) and record_bytes(0) == 19
    spz = encode_spz(q, degree)
    content = decode_spz(spz)
    np.testing.assert_array_equal(content.records, q)
    back = decode_reference(content.records, degree, content.fractional_bits)
    assert np.abs(back.means - g.means).max() <= 0.5 / 4096 + 1e-6
    assert np.abs(back.log_scales - g.log_scales).max() <= 0.5 / 16 + 1e-5
    assert np.abs(back.sh_dc - np.clip(g.sh_dc, -3.33, 3.33)).max() <= 0.5 / (0.15 * 255) + 1e-5
    alpha = 1 / (1 + np.exp(-g.opacity_logits))
    assert np.abs(1 / (1 + np.exp(-back.opacity_logits)) - alpha).max() <= 0.5 / 255 + 1e-4
    qn = g.quats / np.linalg.norm(g.quats, axis=1, keepdims=True)
    qn = np.where(qn[:, :1] < 0, -qn, qn)
    # 8 bits per x, y, z (SPZ v2): coarse where w is small
    assert np.abs(np.abs((back.quats * qn).sum(1)) - 1).max() < 6e-3
    # the file is the SPZ v2 layout: a gzip'd 16-byte header, then each field for all Gaussians
    raw = gzip.decompress(spz)
    assert raw[:4] == b"NGSP" and int.from_bytes(raw[4:8], "little") == 2
    assert int.from_bytes(raw[8:12], "little") == 200 and raw[12] == degree and raw[13] == 12
    assert raw[16 : 16 + 9] == bytes(q[0, :9]) and raw[16 + 9 * 200] == q[0, 9]


def test_spz_bytes_per_gaussian_is_at_most_twenty() -> None:
    g = _arrays(5000)
    spz = encode_spz(quantise(g), 0)
    assert len(spz) / 5000 <= 20.0


def test_decode_spz_rejects_garbage() -> None:
    with pytest.raises(PlyError, match="gzip"):
        decode_spz(b"not gzip")
    with pytest.raises(PlyError, match="SPZ v2"):
        decode_spz(gzip.compress(b"XXXX" + bytes(12)))
    good = gzip.decompress(encode_spz(quantise(_arrays(3)), 0))
    with pytest.raises(PlyError, match="body"):
        decode_spz(gzip.compress(good[:-1]))


def _apply(resident: dict[int, tuple[bytes, int]], delta: bytes) -> None:
    """A client's application of a ``splat_delta`` (the test's own, byte-level)."""
    h = DeltaHeader.parse(delta)
    at = h.SIZE
    rec = 4 + h.record_bytes
    for _ in range(h.n_added + h.n_changed):
        gid = int.from_bytes(delta[at : at + 4], "little")
        old = resident.get(gid, (b"", -1))
        resident[gid] = (delta[at + 4 : at + rec], old[1])
        at += rec
    for _ in range(h.n_removed):
        del resident[int.from_bytes(delta[at : at + 4], "little")]
        at += 4
    for _ in range(h.n_relabel):
        gid = int.from_bytes(delta[at : at + 4], "little")
        resident[gid] = (resident[gid][0], int.from_bytes(delta[at + 4 : at + 8], "little", signed=True))
        at += 8
    assert at == len(delta)


def _resident_of(snapshot: bytes) -> dict[int, tuple[bytes, int]]:
    h = SplatsHeader.parse(snapshot)
    content = decode_spz(SplatsHeader.spz_of(snapshot))
    at = h.SIZE + h.spz_bytes
    ids = np.frombuffer(snapshot, "<u4", h.n, at)
    inst = np.frombuffer(snapshot, "<i4", h.n, at + 4 * h.n)
    return {int(i): (bytes(content.records[k]), int(inst[k])) for k, i in enumerate(ids)}


def _check(resident: dict[int, tuple[bytes, int]]) -> int:
    ids = np.array(sorted(resident), np.uint32)
    recs = np.array([list(resident[int(i)][0]) for i in ids], np.uint8).reshape(len(ids), -1)
    inst = np.array([resident[int(i)][1] for i in ids], np.int32)
    return checksum(ids, recs, inst)


def test_deltas_carry_exactly_what_changed_beyond_a_step() -> None:
    pub = SplatPublisher()
    g = _arrays(300, seed=1)
    ids = np.arange(300, dtype=np.int64) * 7 + 5
    inst = np.full(300, -1, np.int64)
    inst[:40] = 3
    first = pub.publish(4, g, ids, inst)
    assert first.delta is None and len(first.added) == 300 and len(first.relabelled) == 40
    resident = _resident_of(first.snapshot)
    # next publish: 10 moved by 1 cm, 10 moved by a tenth of a step (not changed), 20 removed, 15 added,
    # 5 relabelled
    means = g.means.copy()
    means[0:10, 0] += 0.01
    means[10:20, 0] += 0.1 / 4096
    keep = np.ones(300, bool)
    keep[100:120] = False
    extra = _arrays(15, seed=2)
    g2 = GaussianArrays(
        *(np.concatenate([getattr(g, f)[keep] if f != "means" else means[keep], getattr(extra, f)])
          for f in ("means", "log_scales", "quats", "opacity_logits", "sh_dc", "sh_rest"))
    )  # fmt: skip
    ids2 = np.concatenate([ids[keep], np.arange(10_000, 10_015)])
    inst2 = np.concatenate([inst[keep], np.full(15, -1)])
    inst2[50:55] = 9
    out = pub.publish(9, g2, ids2, inst2)
    assert out.delta is not None and out.base_version == 4
    h = DeltaHeader.parse(out.delta)
    assert (h.version, h.base_version, h.n_added, h.n_removed, h.n_relabel) == (9, 4, 15, 20, 5)
    # the 1 cm moves, and the sub-step moves only where they crossed a rounding boundary
    changed = set(out.changed.tolist())
    assert set(ids[:10].tolist()) <= changed and changed <= set(ids[:20].tolist())
    assert sorted(out.removed.tolist()) == sorted(ids[100:120].tolist())
    per_changed = (len(out.delta) - h.SIZE - 4 * h.n_removed - 8 * h.n_relabel) / (h.n_added + h.n_changed)
    assert per_changed == 4 + 19 <= 24
    _apply(resident, out.delta)
    assert _check(resident) == _check(_resident_of(out.snapshot))


def test_splat_artefact_headers_reject_bad_bytes() -> None:
    pub = SplatPublisher()
    g = _arrays(5)
    snap = pub.publish(1, g, np.arange(5), np.full(5, -1)).snapshot
    with pytest.raises(SnapshotValidationError):
        SplatsHeader.parse(snap[:-1])
    with pytest.raises(SnapshotValidationError):
        SplatsHeader.parse(b"XXXX" + snap[4:])
    d = pub.publish(2, g, np.arange(5) + 1, np.full(5, -1)).delta
    assert d is not None
    with pytest.raises(SnapshotValidationError):
        DeltaHeader.parse(d + b"\0")
    with pytest.raises(ValueError, match="unique"):
        pub.publish(3, g, np.zeros(5, np.int64), np.full(5, -1))


def test_ids_persist_through_densify_and_prune() -> None:
    from mapper import FusionConfig, TSDFFusion
    from mapper.gaussians import GaussianConfig, GaussianMapper

    K_full = Intrinsics(width=64, height=48, fx=60, fy=60, cx=31.5, cy=23.5)
    cfg = GaussianConfig(render_width=32, render_height=24, split_scale=0.01, densify_grad=1e-3)
    gm = GaussianMapper(TSDFFusion(FusionConfig(block_count=64, device="CPU:0")), K_full, cfg)
    means = torch.tensor([[0.0, 0, 2], [0.1, 0, 2], [0.2, 0, 2], [0.3, 0, 2]])
    gm._append(means, torch.tensor([0.005, 0.005, 0.05, 0.05]), torch.full((4, 3), 0.5))
    before = gm.model.ids.tolist()
    p = gm.stream.publish(1, arrays_of(gm.model), gm.model.ids.numpy(), gm.model.instance.numpy())
    assert sorted(p.added.tolist()) == before
    gm._grad_acc = torch.tensor([0.02, 1e-5, 0.02, 1e-5])
    gm._grad_cnt = torch.tensor([10.0, 10, 10, 10])
    gm.densify()  # row 0 cloned (new id), row 2 split (keeps its id, moves; a new id for the sibling)
    gm._keep(torch.tensor([True, False, True, True, True, True]))  # prune id of row 1
    ids = gm.model.ids.tolist()
    assert ids[:3] == [before[0], before[2], before[3]] and len(set(ids)) == 5
    p2 = gm.stream.publish(2, arrays_of(gm.model), gm.model.ids.numpy(), gm.model.instance.numpy())
    assert p2.removed.tolist() == [before[1]]
    assert sorted(p2.added.tolist()) == sorted(set(ids) - set(before))
    assert p2.changed.tolist() == [before[2]]  # the split parent moved and shrank; the rest did not
    assert math.isfinite(float(gm.model.means.sum()))
