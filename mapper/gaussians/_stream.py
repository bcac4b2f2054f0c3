"""What the mapper publishes for the scene stream: per version a snapshot of the Gaussians (a ``.spz``
file with their persistent ids and object ids) and a delta against the previous publish (the ids added,
changed beyond one quantisation step, removed, and relabelled), in the layouts of ``scene_model._splats``.

A Gaussian keeps its id (``GaussianModel.ids``) through optimisation, densification (a split parent keeps
its id, the clone or second child gets a new one) and pruning, so "changed" is a byte comparison of the
quantised record of the same id at the two publishes: a move smaller than the quantisation step sends
nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from scene_model import DeltaHeader, SplatsHeader, record_bytes

from ._spz import GaussianArrays, encode_spz, quantise


@dataclass(frozen=True)
class SplatState:
    """The quantised Gaussians of one publish, sorted by id."""

    version: int
    ids: np.ndarray  # [N] uint32, ascending
    records: np.ndarray  # [N, record_bytes] uint8
    instance: np.ndarray  # [N] int32, -1 = no object
    sh_degree: int
    fractional_bits: int


@dataclass(frozen=True)
class SplatDelta:
    """The change report of one publish (ids), with the encoded artefacts."""

    version: int
    base_version: int | None
    added: np.ndarray
    changed: np.ndarray
    removed: np.ndarray
    relabelled: np.ndarray
    snapshot: bytes = field(repr=False)
    delta: bytes | None = field(repr=False)


def make_state(
    version: int,
    g: GaussianArrays,
    ids: np.ndarray,
    instance: np.ndarray,
    fractional_bits: int = 12,
) -> SplatState:
    n = len(g)
    if ids.shape != (n,) or instance.shape != (n,):
        raise ValueError(f"ids {ids.shape} and instance {instance.shape} must be ({n},)")
    if n and (int(ids.min()) < 0 or int(ids.max()) > 0xFFFFFFFF):
        raise ValueError("Gaussian ids must fit 32 bits")
    order = np.argsort(ids, kind="stable")
    sid = ids[order].astype(np.uint32)
    if n > 1 and not np.all(sid[1:] > sid[:-1]):
        raise ValueError("Gaussian ids must be unique")
    return SplatState(
        version=version,
        ids=sid,
        records=quantise(g, fractional_bits)[order],
        instance=instance[order].astype(np.int32),
        sh_degree=g.sh_degree,
        fractional_bits=fractional_bits,
    )


def snapshot_bytes(s: SplatState) -> bytes:
    spz = encode_spz(s.records, s.sh_degree, s.fractional_bits)
    h = SplatsHeader(s.version, len(s.ids), len(spz), s.sh_degree, s.fractional_bits)
    return h.pack() + spz + s.ids.astype("<u4").tobytes() + s.instance.astype("<i4").tobytes()


def diff(prev: SplatState, cur: SplatState) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(added, changed, removed, relabelled) ids from ``prev`` to ``cur``; relabelled covers the added
    Gaussians that belong to an object, so a client never has to guess an added one's object."""
    common, ip, ic = np.intersect1d(prev.ids, cur.ids, assume_unique=True, return_indices=True)
    added_mask = np.ones(len(cur.ids), bool)
    added_mask[ic] = False
    removed_mask = np.ones(len(prev.ids), bool)
    removed_mask[ip] = False
    moved = np.any(prev.records[ip] != cur.records[ic], axis=1)
    relab = prev.instance[ip] != cur.instance[ic]
    new_lab = added_mask & (cur.instance != -1)
    relabelled = np.union1d(common[relab], cur.ids[new_lab]).astype(np.uint32)
    return cur.ids[added_mask], common[moved], prev.ids[removed_mask], relabelled


def delta_bytes(
    prev: SplatState, cur: SplatState, *, same_version: bool = False
) -> tuple[bytes, tuple[np.ndarray, ...]]:
    """The ``splat_delta`` artefact from ``prev`` to ``cur`` and its (added, changed, removed, relabelled).
    ``same_version``: both are the same map version and only the set differs (a server's choice of a
    client's bounded resident set, ``server.streaming._resident``)."""
    if same_version and cur.version != prev.version:
        raise ValueError(f"same_version needs one version ({cur.version} vs {prev.version})")
    if not same_version and cur.version <= prev.version:
        raise ValueError(f"a delta needs a newer version ({cur.version} after {prev.version})")
    if (cur.sh_degree, cur.fractional_bits) != (prev.sh_degree, prev.fractional_bits):
        raise ValueError("a delta cannot change the SH degree or the fixed point")
    added, changed, removed, relabelled = diff(prev, cur)
    rb = record_bytes(cur.sh_degree)

    def records(ids: np.ndarray) -> bytes:
        rows = np.searchsorted(cur.ids, ids)
        out = np.empty((len(ids), 4 + rb), np.uint8)
        out[:, :4] = ids.astype("<u4").view(np.uint8).reshape(-1, 4)
        out[:, 4:] = cur.records[rows]
        return out.tobytes()

    lab = np.empty((len(relabelled), 2), "<i4")
    lab[:, 0] = relabelled.astype("<u4").view("<i4")
    lab[:, 1] = cur.instance[np.searchsorted(cur.ids, relabelled)]
    h = DeltaHeader(
        version=cur.version, base_version=prev.version, n_added=len(added), n_changed=len(changed),
        n_removed=len(removed), n_relabel=len(relabelled), record_bytes=rb, sh_degree=cur.sh_degree,
        fractional_bits=cur.fractional_bits,
    )  # fmt: skip
    body = h.pack() + records(added) + records(changed) + removed.astype("<u4").tobytes() + lab.tobytes()
    return body, (added, changed, removed, relabelled)


class SplatPublisher:
    """Keeps the previous publish's quantised state and makes each new publish's snapshot and delta."""

    def __init__(self, fractional_bits: int = 12) -> None:
        self.fractional_bits = fractional_bits
        self.state: SplatState | None = None

    def publish(self, version: int, g: GaussianArrays, ids: np.ndarray, instance: np.ndarray) -> SplatDelta:
        cur = make_state(version, g, ids, instance, self.fractional_bits)
        prev = self.state
        empty = np.zeros(0, np.uint32)
        delta: bytes | None = None
        parts: tuple[np.ndarray, ...] = (cur.ids, empty, empty, cur.ids[cur.instance != -1])
        if (
            prev is not None
            and prev.version < version
            and (prev.sh_degree, prev.fractional_bits) == (cur.sh_degree, cur.fractional_bits)
        ):
            delta, parts = delta_bytes(prev, cur)
        self.state = cur
        return SplatDelta(
            version=version,
            base_version=prev.version if delta is not None and prev is not None else None,
            added=parts[0],
            changed=parts[1],
            removed=parts[2],
            relabelled=parts[3],
            snapshot=snapshot_bytes(cur),
            delta=delta,
        )


def checksum(ids: np.ndarray, records: np.ndarray, instance: np.ndarray) -> int:
    """FNV-1a (32-bit) over the resident set sorted by id: per Gaussian its id (u32 LE), its record and
    its object id (i32 LE). The web client computes the same over what it applied."""
    order = np.argsort(ids, kind="stable")
    rows = np.concatenate(
        [
            ids[order].astype("<u4").view(np.uint8).reshape(-1, 4),
            records[order],
            instance[order].astype("<i4").view(np.uint8).reshape(-1, 4),
        ],
        axis=1,
    )
    h = 0x811C9DC5
    for b in rows.tobytes():
        h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return h
