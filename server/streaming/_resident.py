"""The bounded resident set of a scene-stream client: when the map holds more Gaussians than a client
keeps (``StreamSettings.resident_cap``), the server chooses which ones it keeps, by distance to the
operator and by quality, and streams what to drop and add as the operator moves.

The choice ranks every Gaussian by its expected share of the operator's view, ``alpha * (s / d)^2``: its
opacity (quality: a faint Gaussian adds little), its largest scale ``s`` over its distance ``d`` to the
operator (``d`` at least ``min_distance_m``) squared, i.e. the solid angle it covers. Without a pose ``d``
is 1 for all (opacity and size alone). Ties go to the lower id, so the choice is deterministic.

What a capped client gets is in the same layouts as the mapper's artefacts (``scene_model._splats``): a
snapshot of the chosen Gaussians, and deltas from what it holds to the new choice (``added``: newly
chosen, ``removed``: dropped or pruned, ``changed``: kept and changed). A delta made because the operator
moved has ``version == base_version`` (the map did not change, the choice did).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mapper.gaussians import SplatState, decode_spz, delta_bytes, snapshot_bytes
from scene_model import SplatsHeader

F64 = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Ranked:
    """A decoded snapshot with what the ranking needs, per Gaussian (the snapshot's id order)."""

    state: SplatState
    centres: F64  # [N, 3] metres, map frame
    weight: F64  # [N] alpha * largest scale^2


def decode_state(data: bytes) -> Ranked:
    """The ``splats`` artefact ``data`` as a ``SplatState`` and its ranking inputs."""
    h = SplatsHeader.parse(data)
    spz = decode_spz(SplatsHeader.spz_of(data))
    at = SplatsHeader.SIZE + h.spz_bytes
    ids = np.frombuffer(data, "<u4", h.n, at).astype(np.uint32)
    inst = np.frombuffer(data, "<i4", h.n, at + 4 * h.n).astype(np.int32)
    order = np.argsort(ids, kind="stable")  # the mapper writes them sorted; a state must be
    rec = spz.records[order]
    state = SplatState(h.version, ids[order], rec, inst[order], spz.sh_degree, spz.fractional_bits)
    return Ranked(state, centres_of(rec, spz.fractional_bits), weight_of(rec))


def centres_of(records: np.ndarray, fractional_bits: int) -> F64:
    """[N, 3] positions of SPZ records (24-bit signed fixed point, little-endian, bytes 0-8)."""
    b = records[:, :9].reshape(-1, 3, 3).astype(np.int32)
    v = b[..., 0] | (b[..., 1] << 8) | (b[..., 2] << 16)
    v = np.where(v >= 1 << 23, v - (1 << 24), v)
    out: F64 = v.astype(np.float64) / float(1 << fractional_bits)
    return out


def weight_of(records: np.ndarray) -> F64:
    """[N] alpha (byte 9 / 255) times the largest scale squared (bytes 13-15: ``(ln s + 10) * 16``)."""
    alpha = records[:, 9].astype(np.float64) / 255.0
    s = np.exp(records[:, 13:16].max(axis=1).astype(np.float64) / 16.0 - 10.0)
    out: F64 = alpha * s * s
    return out


def choose(r: Ranked, position: F64 | None, cap: int, min_distance_m: float = 0.1) -> SplatState:
    """The ``cap`` Gaussians of ``r`` with the largest ``alpha * (s / d)^2`` from ``position`` (all of
    them when there are at most ``cap``), as a state sorted by id."""
    s = r.state
    n = len(s.ids)
    if n <= cap:
        return s
    if position is None:
        score = r.weight
    else:
        d2 = np.maximum(((r.centres - position) ** 2).sum(axis=1), min_distance_m**2)
        score = r.weight / d2
    keep = np.sort(np.lexsort((s.ids, -score))[:cap])  # best first, ties by id; then back in id order
    return SplatState(
        s.version, s.ids[keep], s.records[keep], s.instance[keep], s.sh_degree, s.fractional_bits
    )


def subset_snapshot(s: SplatState) -> bytes:
    """The ``splats`` layout of the chosen Gaussians."""
    return snapshot_bytes(s)


def subset_delta(held: SplatState, chosen: SplatState) -> bytes:
    """The delta from what the client holds to the new choice (same version when only the choice moved)."""
    return delta_bytes(held, chosen, same_version=chosen.version == held.version)[0]
