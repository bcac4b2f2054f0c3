"""The TSDF mesh on the scene stream per TSDF block: the mapper's mesh PLY cut into the blocks of its
voxel grid (the PLY's ``comment block_m`` header line: voxel size x block resolution), each block's part
in a canonical byte form, so that a new mesh version is sent as the blocks whose bytes changed and the
keys of the blocks that went away.

A triangle belongs to the block of its centroid. A block's part: its vertices (unique, sorted by their
bytes), their colours, and its triangles as local indices, each rotated so its smallest index comes first
(winding kept) and sorted; two extractions of the same voxels give the same bytes whatever order Open3D
lists them in.

Frame body (little-endian), ``MESH_HEADER`` 24 B: ``"CRM1"``, version u32, base_version u32 (0: the whole
mesh, the client drops what it held), n_blocks u32, n_removed u32, block_m f32; then per block: key i32 x
3, n_vertices u32, n_triangles u32, positions f32 x 3 per vertex, colours u8 x 3 per vertex, triangles u16
x 3 (u32 x 3 when a block has more than 65,535 vertices); then the removed keys, i32 x 3 each.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

from ._mesh_raster import MeshArrays

MESH_HEADER = struct.Struct("<4sIIIIf")
MESH_MAGIC = b"CRM1"
BLOCK_HEAD = struct.Struct("<iiiII")
DEFAULT_BLOCK_M = 0.32  # a PLY without the comment: 8 voxels of 4 cm


@dataclass(frozen=True)
class MeshBlocks:
    """One mesh version cut into blocks: key -> the block's bytes (``BLOCK_HEAD`` and its part)."""

    version: int
    block_m: float
    blocks: dict[tuple[int, int, int], bytes]


def block_m_of(ply: bytes) -> float:
    """The block size the mapper wrote in the PLY header (``comment block_m <metres>``)."""
    end = ply.find(b"end_header\n")
    for line in ply[: max(0, end)].decode("ascii", "replace").splitlines():
        p = line.split()
        if len(p) == 3 and p[:2] == ["comment", "block_m"]:
            try:
                v = float(p[2])
            except ValueError:
                break
            if 0.01 <= v <= 100.0:
                return v
            break
    return DEFAULT_BLOCK_M


def split_mesh(mesh: MeshArrays, version: int, block_m: float) -> MeshBlocks:
    """``mesh`` cut into its blocks (vectorised over triangles, a loop over blocks)."""
    tri = mesh.triangles
    if len(tri) == 0:
        return MeshBlocks(version, block_m, {})
    v = mesh.vertices
    rgb = np.clip(np.round(mesh.colors * 255.0), 0, 255).astype(np.uint8)
    keys = np.floor(v[tri].mean(axis=1) / block_m).astype(np.int32)  # [T, 3]
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    order = np.argsort(inv.reshape(-1), kind="stable")
    bounds = np.searchsorted(inv.reshape(-1)[order], np.arange(len(uniq) + 1))
    vrec = np.empty(len(v), dtype=[("p", "<f4", 3), ("c", "u1", 3)])
    vrec["p"], vrec["c"] = v, rgb
    vbytes = vrec.view(np.dtype((np.void, vrec.dtype.itemsize)))
    out: dict[tuple[int, int, int], bytes] = {}
    for b, key in enumerate(uniq.tolist()):
        t = tri[order[bounds[b] : bounds[b + 1]]]
        used, local = np.unique(vbytes[t.reshape(-1)], return_inverse=True)  # sorted by their bytes
        lt = local.reshape(-1, 3)
        shift = np.argmin(lt, axis=1)
        lt = np.stack([lt[np.arange(len(lt)), (shift + k) % 3] for k in range(3)], axis=1)
        lt = lt[np.lexsort((lt[:, 2], lt[:, 1], lt[:, 0]))]
        recs = used.view(vrec.dtype)
        idx = lt.astype("<u2" if len(used) <= 0xFFFF else "<u4")
        out[(key[0], key[1], key[2])] = (
            BLOCK_HEAD.pack(key[0], key[1], key[2], len(used), len(lt))
            + np.ascontiguousarray(recs["p"], "<f4").tobytes()
            + np.ascontiguousarray(recs["c"]).tobytes()
            + idx.tobytes()
        )
    return MeshBlocks(version, block_m, out)


def mesh_frame(cur: MeshBlocks, held: MeshBlocks | None) -> bytes:
    """The frame body taking a client from ``held`` (None: nothing) to ``cur``."""
    if held is None or held.block_m != cur.block_m:
        changed, removed, base = sorted(cur.blocks), [], 0
    else:
        changed = sorted(k for k, b in cur.blocks.items() if held.blocks.get(k) != b)
        removed, base = sorted(k for k in held.blocks if k not in cur.blocks), held.version
    head = MESH_HEADER.pack(MESH_MAGIC, cur.version, base, len(changed), len(removed), cur.block_m)
    tail = np.asarray(removed, "<i4").reshape(-1, 3).tobytes()
    return head + b"".join(cur.blocks[k] for k in changed) + tail
