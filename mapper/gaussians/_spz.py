"""The SPZ format (Niantic's compressed Gaussian splats, version 2, what Spark and other viewers read):
a gzip'd 16-byte header (magic ``NGSP``, version, count, SH degree, fractional bits, flags) followed by
the per-Gaussian fields, each field for all Gaussians in turn:

- position: 3 x 24-bit signed fixed point (``round(x * 2^fractional_bits)``), 9 bytes
- alpha: ``sigmoid(opacity_logit) * 255``, 1 byte
- colour: the SH DC coefficient ``dc * 0.15 * 255 + 127.5``, 3 bytes
- scale: the log scale ``(log_s + 10) * 16``, 3 bytes
- rotation: the unit quaternion's x, y, z with w >= 0, ``q * 127.5 + 127.5``, 3 bytes
- SH rest (degree >= 1): ``x * 128 + 128`` rounded to 5 bits (degree 1) or 4 bits (higher), coefficient-
  major and channel-minor, 3 bytes per coefficient

``quantise`` is the vectorised fast path, ``quantise_reference`` and ``decode_reference`` the readable
per-Gaussian references the tests pin it to. Rounding is ``floor(x + 0.5)`` (the C library's ``lround``
for the non-negative values every field but the position has). The interleaved ``[N, record_bytes]`` form
of the quantised fields is the record the stream's deltas carry (``scene_model.record_bytes``).
"""

from __future__ import annotations

import gzip
import math
import struct
from dataclasses import dataclass

import numpy as np
import torch

from scene_model import record_bytes

from .._errors import PlyError
from ._model import GaussianModel

SPZ_MAGIC = 0x5053474E  # "NGSP"
SPZ_VERSION = 2
COLOR_SCALE = 0.15
_HEADER = struct.Struct("<IIIBBBB")
F32 = np.float32


@dataclass(frozen=True)
class GaussianArrays:
    """Raw Gaussian parameters in the 3DGS conventions: ``means`` [N,3] metres, ``log_scales`` [N,3],
    ``quats`` [N,4] (w, x, y, z, any norm), ``opacity_logits`` [N], ``sh_dc`` [N,3], ``sh_rest`` [N,K,3]."""

    means: np.ndarray
    log_scales: np.ndarray
    quats: np.ndarray
    opacity_logits: np.ndarray
    sh_dc: np.ndarray
    sh_rest: np.ndarray

    def __post_init__(self) -> None:
        n = self.means.shape[0]
        want = {
            "means": (n, 3),
            "log_scales": (n, 3),
            "quats": (n, 4),
            "opacity_logits": (n,),
            "sh_dc": (n, 3),
        }
        for name, shape in want.items():
            if getattr(self, name).shape != shape:
                raise ValueError(f"{name} has shape {getattr(self, name).shape}, expected {shape}")
        if self.sh_rest.ndim != 3 or self.sh_rest.shape[0] != n or self.sh_rest.shape[2] != 3:
            raise ValueError(f"sh_rest has shape {self.sh_rest.shape}, expected ({n}, K, 3)")

    @property
    def sh_degree(self) -> int:
        return round(math.sqrt(self.sh_rest.shape[1] + 1)) - 1

    def __len__(self) -> int:
        return int(self.means.shape[0])


def _u8(x: np.ndarray) -> np.ndarray:
    out: np.ndarray = np.clip(np.floor(np.nan_to_num(x, nan=0.0) + 0.5), 0, 255).astype(np.uint8)
    return out


def _sh_bucket(degree_index: int) -> int:
    return 1 << (8 - (5 if degree_index == 0 else 4))  # SH degree 1: 5 bits, higher degrees: 4


def quantise(g: GaussianArrays, fractional_bits: int = 12) -> np.ndarray:
    """The quantised records ``[N, record_bytes(d)]`` uint8 (position, alpha, colour, scale, rotation, SH)."""
    n, d = len(g), g.sh_degree
    out = np.empty((n, record_bytes(d)), np.uint8)
    lim = (1 << 23) - 1
    fixed = np.floor(np.nan_to_num(g.means.astype(np.float64)) * (1 << fractional_bits) + 0.5)
    fixed = np.clip(fixed, -lim, lim).astype(np.int64) & 0xFFFFFF
    for k in range(3):
        out[:, 3 * k : 3 * k + 3] = np.stack([(fixed[:, k] >> s) & 0xFF for s in (0, 8, 16)], 1).astype(
            np.uint8
        )
    alpha = 1.0 / (1.0 + np.exp(-np.clip(g.opacity_logits.astype(np.float64), -80, 80)))
    out[:, 9] = _u8(alpha * 255.0)
    out[:, 10:13] = _u8(g.sh_dc.astype(np.float64) * (COLOR_SCALE * 255.0) + 127.5)
    out[:, 13:16] = _u8((g.log_scales.astype(np.float64) + 10.0) * 16.0)
    q = g.quats.astype(np.float64)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    q = np.where(norm > 0, q / np.where(norm > 0, norm, 1.0), np.array([1.0, 0, 0, 0]))
    q = np.where(q[:, :1] < 0, -q, q)
    out[:, 16:19] = _u8(q[:, 1:4] * 127.5 + 127.5)
    if d:
        rest = g.sh_rest.astype(np.float64)  # [N, K, 3]
        cols = []
        for c in range(rest.shape[1]):
            bucket = _sh_bucket(0 if c < 3 else 1)
            v = np.floor(rest[:, c, :] * 128.0 + 128.0 + 0.5)
            v = np.floor((v + bucket / 2) / bucket) * bucket
            cols.append(np.clip(v, 0, 255).astype(np.uint8))
        out[:, 19:] = np.concatenate(cols, axis=1)
    return out


def quantise_reference(g: GaussianArrays, fractional_bits: int = 12) -> np.ndarray:
    """``quantise``, one Gaussian and one field at a time (the oracle of the tests)."""
    n, d = len(g), g.sh_degree
    out = np.zeros((n, record_bytes(d)), np.uint8)

    def u8(x: float) -> int:
        return 0 if math.isnan(x) else int(min(255, max(0, math.floor(x + 0.5))))

    lim = (1 << 23) - 1
    for i in range(n):
        row: list[int] = []
        for k in range(3):
            x = float(g.means[i, k])
            f = 0 if math.isnan(x) else int(min(lim, max(-lim, math.floor(x * (1 << fractional_bits) + 0.5))))
            f &= 0xFFFFFF
            row += [f & 0xFF, (f >> 8) & 0xFF, (f >> 16) & 0xFF]
        lo = min(80.0, max(-80.0, float(g.opacity_logits[i])))
        row.append(u8(255.0 / (1.0 + math.exp(-lo))))
        row += [u8(float(g.sh_dc[i, c]) * COLOR_SCALE * 255.0 + 127.5) for c in range(3)]
        row += [u8((float(g.log_scales[i, c]) + 10.0) * 16.0) for c in range(3)]
        w, x, y, z = (float(v) for v in g.quats[i])
        nq = math.sqrt(w * w + x * x + y * y + z * z)
        w, x, y, z = (w / nq, x / nq, y / nq, z / nq) if nq > 0 else (1.0, 0.0, 0.0, 0.0)
        if w < 0:
            x, y, z = -x, -y, -z
        row += [u8(v * 127.5 + 127.5) for v in (x, y, z)]
        for c in range(g.sh_rest.shape[1]):
            bucket = _sh_bucket(0 if c < 3 else 1)
            for ch in range(3):
                v = math.floor(float(g.sh_rest[i, c, ch]) * 128.0 + 128.0 + 0.5)
                v = math.floor((v + bucket / 2) / bucket) * bucket
                row.append(int(min(255, max(0, v))))
        out[i] = row
    return out


def encode_spz(records: np.ndarray, sh_degree: int, fractional_bits: int = 12) -> bytes:
    """A ``.spz`` file of quantised records (``quantise``'s rows, in the file's order)."""
    n = records.shape[0]
    if records.shape != (n, record_bytes(sh_degree)) or records.dtype != np.uint8:
        raise ValueError(f"records have shape {records.shape} {records.dtype}, expected ({n}, "
                         f"{record_bytes(sh_degree)}) uint8")  # fmt: skip
    header = _HEADER.pack(SPZ_MAGIC, SPZ_VERSION, n, sh_degree, fractional_bits, 0, 0)
    body = b"".join(
        np.ascontiguousarray(records[:, a:b]).tobytes()
        for a, b in ((0, 9), (9, 10), (10, 13), (13, 16), (16, 19), (19, records.shape[1]))
    )
    return gzip.compress(header + body, compresslevel=6, mtime=0)


@dataclass(frozen=True)
class SpzContent:
    """A decoded ``.spz`` file: its header and the quantised records (interleaved, as ``quantise`` gives)."""

    sh_degree: int
    fractional_bits: int
    records: np.ndarray  # [N, record_bytes] uint8


def decode_spz(data: bytes) -> SpzContent:
    """The records of a ``.spz`` file (``PlyError`` naming what is wrong for anything else)."""
    try:
        raw = gzip.decompress(data)
    except (OSError, EOFError) as exc:
        raise PlyError(f"not a gzip'd SPZ file: {exc}") from exc
    if len(raw) < _HEADER.size:
        raise PlyError(f"SPZ file of {len(raw)} bytes has no header")
    magic, version, n, d, fb, _flags, _ = _HEADER.unpack_from(raw)
    if magic != SPZ_MAGIC or version != SPZ_VERSION or d > 3:
        raise PlyError(f"SPZ header magic {magic:#x} version {version} SH degree {d} is not SPZ v2 (0-3)")
    r = record_bytes(d)
    if len(raw) != _HEADER.size + n * r:
        raise PlyError(f"SPZ body of {len(raw) - _HEADER.size} bytes for {n} Gaussians of {r} bytes")
    body = np.frombuffer(raw, np.uint8, offset=_HEADER.size)
    records = np.empty((n, r), np.uint8)
    at = 0
    for a, b in ((0, 9), (9, 10), (10, 13), (13, 16), (16, 19), (19, r)):
        w = b - a
        records[:, a:b] = body[at : at + n * w].reshape(n, w)
        at += n * w
    return SpzContent(sh_degree=d, fractional_bits=fb, records=records)


def decode_reference(records: np.ndarray, sh_degree: int, fractional_bits: int = 12) -> GaussianArrays:
    """Raw parameters back from quantised records, one Gaussian at a time (the format's definition)."""
    n = records.shape[0]
    k = (sh_degree + 1) ** 2 - 1
    means = np.zeros((n, 3), F32)
    log_scales = np.zeros((n, 3), F32)
    quats = np.zeros((n, 4), F32)
    logits = np.zeros(n, F32)
    dc = np.zeros((n, 3), F32)
    rest = np.zeros((n, k, 3), F32)
    for i in range(n):
        r = [int(v) for v in records[i]]
        for c in range(3):
            f = r[3 * c] | (r[3 * c + 1] << 8) | (r[3 * c + 2] << 16)
            if f & 0x800000:
                f -= 1 << 24
            means[i, c] = f / (1 << fractional_bits)
        a = min(max(r[9] / 255.0, 1e-6), 1 - 1e-6)
        logits[i] = math.log(a / (1 - a))
        for c in range(3):
            dc[i, c] = (r[10 + c] / 255.0 - 0.5) / COLOR_SCALE
            log_scales[i, c] = r[13 + c] / 16.0 - 10.0
        xyz = [r[16 + c] / 127.5 - 1.0 for c in range(3)]
        w = math.sqrt(max(0.0, 1.0 - sum(v * v for v in xyz)))
        quats[i] = [w, *xyz]
        for c in range(k):
            for ch in range(3):
                rest[i, c, ch] = (r[19 + 3 * c + ch] - 128.0) / 128.0
    return GaussianArrays(means, log_scales, quats, logits, dc, rest)


def arrays_of(model: GaussianModel) -> GaussianArrays:
    """The ``GaussianArrays`` of a ``GaussianModel`` (detached, on the CPU)."""

    def a(t: torch.Tensor) -> np.ndarray:
        return t.detach().cpu().numpy().astype(F32)

    return GaussianArrays(
        means=a(model.means),
        log_scales=a(model.log_scales),
        quats=a(model.quats),
        opacity_logits=a(model.opacity_logits),
        sh_dc=a(model.sh_dc[:, 0, :]),
        sh_rest=a(model.sh_rest),
    )
