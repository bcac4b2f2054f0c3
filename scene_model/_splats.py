"""Byte layouts of the streamed Gaussians: the ``splats`` artefact (a snapshot) and the ``splat_delta``
artefact (what changed since the previous snapshot), both little-endian.

The mapper writes them (``mapper.gaussians.SplatPublisher``), any server on the store forwards them to
its clients without decoding the Gaussians (``server.streaming``), and the web client applies them. The
quantised per-Gaussian record is the SPZ format's (positions 24-bit fixed point, then alpha, colour,
log-scale, rotation, SH bytes), so a snapshot is a real ``.spz`` file plus the persistent ids.

``splats``: ``SplatsHeader`` (24 B) | the ``.spz`` file (gzip) | ids ``u32[n]`` | object ids ``i32[n]``
(-1 = none), ids in the ``.spz`` file's order.

``splat_delta``: ``DeltaHeader`` (32 B) | ``added`` records | ``changed`` records | removed ids
``u32[n_removed]`` | relabelled ``(id u32, object id i32)[n_relabel]``. A record is ``id u32`` followed
by ``record_bytes`` bytes: position 9, alpha 1, colour 3, scale 3, rotation 3, SH ``3 * ((d + 1)^2 - 1)``.
A delta applies to the snapshot of ``base_version`` and yields the one of ``version``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from ._errors import SnapshotValidationError

SPLATS_MAGIC = b"CRS1"
DELTA_MAGIC = b"CRD1"
SPLATS_TYPE = "application/x-cogreal-splats"
DELTA_TYPE = "application/x-cogreal-splat-delta"
_SPLATS = struct.Struct("<4sIIIII")  # magic, version, n, spz_bytes, sh_degree, fractional_bits
_DELTA = struct.Struct("<4sIIIIIIHBB")  # magic, version, base, added, changed, removed, relabel, rec, d, fb
MAX_SPLATS = 16_000_000


def record_bytes(sh_degree: int) -> int:
    """Bytes of one quantised Gaussian (without its id): 19 at SH degree 0."""
    return 9 + 1 + 3 + 3 + 3 + 3 * ((sh_degree + 1) ** 2 - 1)


@dataclass(frozen=True, slots=True)
class SplatsHeader:
    version: int
    n: int
    spz_bytes: int
    sh_degree: int
    fractional_bits: int

    SIZE = _SPLATS.size

    def pack(self) -> bytes:
        return _SPLATS.pack(
            SPLATS_MAGIC, self.version, self.n, self.spz_bytes, self.sh_degree, self.fractional_bits
        )

    @property
    def total_bytes(self) -> int:
        return self.SIZE + self.spz_bytes + 8 * self.n

    @classmethod
    def parse(cls, data: bytes) -> SplatsHeader:
        if len(data) < cls.SIZE:
            raise SnapshotValidationError(f"splats artefact of {len(data)} bytes has no header", field="data")
        magic, version, n, spz, d, fb = _SPLATS.unpack_from(data)
        if magic != SPLATS_MAGIC:
            raise SnapshotValidationError(
                f"splats artefact magic {magic!r} != {SPLATS_MAGIC!r}", field="data"
            )
        h = cls(version=version, n=n, spz_bytes=spz, sh_degree=d, fractional_bits=fb)
        if n > MAX_SPLATS or d > 3 or len(data) != h.total_bytes:
            raise SnapshotValidationError(
                f"splats artefact of {len(data)} bytes does not match its header ({n} Gaussians, "
                f"{spz} SPZ bytes, SH degree {d})",
                field="data",
            )
        return h

    @staticmethod
    def spz_of(data: bytes) -> bytes:
        """The ``.spz`` file inside a ``splats`` artefact."""
        h = SplatsHeader.parse(data)
        return data[h.SIZE : h.SIZE + h.spz_bytes]


@dataclass(frozen=True, slots=True)
class DeltaHeader:
    version: int
    base_version: int
    n_added: int
    n_changed: int
    n_removed: int
    n_relabel: int
    record_bytes: int
    sh_degree: int
    fractional_bits: int

    SIZE = _DELTA.size

    def pack(self) -> bytes:
        return _DELTA.pack(
            DELTA_MAGIC, self.version, self.base_version, self.n_added, self.n_changed, self.n_removed,
            self.n_relabel, self.record_bytes, self.sh_degree, self.fractional_bits,
        )  # fmt: skip

    @property
    def total_bytes(self) -> int:
        rec = 4 + self.record_bytes
        return self.SIZE + rec * (self.n_added + self.n_changed) + 4 * self.n_removed + 8 * self.n_relabel

    @classmethod
    def parse(cls, data: bytes, *, same_version: bool = False) -> DeltaHeader:
        """The header of a delta (checked against its length). ``same_version``: also accept a delta
        whose base is its own version (a server's change of a client's resident set; never stored)."""
        if len(data) < cls.SIZE:
            raise SnapshotValidationError(f"splat delta of {len(data)} bytes has no header", field="data")
        magic, *rest = _DELTA.unpack_from(data)
        if magic != DELTA_MAGIC:
            raise SnapshotValidationError(f"splat delta magic {magic!r} != {DELTA_MAGIC!r}", field="data")
        h = cls(*rest)
        if h.sh_degree > 3 or h.record_bytes != record_bytes(h.sh_degree) or len(data) != h.total_bytes:
            raise SnapshotValidationError(
                f"splat delta of {len(data)} bytes does not match its header", field="data"
            )
        if h.base_version > h.version or (h.base_version == h.version and not same_version):
            raise SnapshotValidationError(
                f"splat delta base version {h.base_version} is not before {h.version}", field="base_version"
            )
        return h
