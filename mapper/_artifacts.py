"""The map's heavy artefacts as bytes for the store (``SceneStoreAPI.put_artifact``): the TSDF mesh as
a binary little-endian PLY with vertex colours (what three.js ``PLYLoader`` reads) and the Gaussians as
the reference 3DGS PLY (what Spark and other splat viewers read)."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from scene_model import DELTA_TYPE, SPLATS_TYPE, SceneStoreAPI

from .gaussians._spz import arrays_of

MESH_TYPE = "application/x-ply"  # binary mesh: vertices (x, y, z float32, r, g, b uint8), triangles
GAUSSIANS_TYPE = "application/x-ply; format=3dgs"
DELTA_KEEP = 64  # splat deltas kept in the store (a chain of this many versions)


def mesh_ply(
    vertices: np.ndarray,
    triangles: np.ndarray,
    colors: np.ndarray | None = None,
    block_m: float | None = None,
) -> bytes:
    """Binary PLY of a triangle mesh (``colors`` in [0, 1], default grey); ``block_m``: the TSDF block
    side (voxel size x block resolution), written as ``comment block_m`` so the scene stream can send the
    mesh per block."""
    v = np.ascontiguousarray(vertices, dtype="<f4").reshape(-1, 3)
    t = np.ascontiguousarray(triangles, dtype="<i4").reshape(-1, 3)
    c = np.full((len(v), 3), 0.7) if colors is None or len(colors) != len(v) else np.asarray(colors)
    rgb = np.clip(np.round(c * 255.0), 0, 255).astype(np.uint8)
    vert = np.empty(len(v), dtype=[("p", "<f4", 3), ("c", "u1", 3)])
    vert["p"], vert["c"] = v, rgb
    face = np.empty(len(t), dtype=[("n", "u1"), ("i", "<i4", 3)])
    face["n"], face["i"] = 3, t
    comment = "" if block_m is None else f"comment block_m {block_m:.6f}\n"
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        + comment
        + f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        f"element face {len(t)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    return header.encode("ascii") + vert.tobytes() + face.tobytes()


def publish_splats(store: SceneStoreAPI, version: int, gm: Any, scene_id: str = "default") -> list[str]:
    """The scene stream's artefacts of ``version``: the delta against the previous publish first, then the
    snapshot (a reader that sees the snapshot finds its delta too). Deltas are kept longer than snapshots
    so a server that polled late can still walk the chain."""
    with gm.lock:
        g = arrays_of(gm.model)
        ids = gm.model.ids.detach().cpu().numpy()
        inst = gm.model.instance.detach().cpu().numpy()
    if gm.stream.state is not None and gm.stream.state.version >= version:
        return []  # this version was published already
    out = gm.stream.publish(version, g, ids, inst)
    written = []
    if out.delta is not None:
        store.put_artifact(version, "splat_delta", out.delta, DELTA_TYPE, scene_id, keep=DELTA_KEEP)
        written.append("splat_delta")
    store.put_artifact(version, "splats", out.snapshot, SPLATS_TYPE, scene_id)
    return [*written, "splats"]


def publish_artifacts(
    store: SceneStoreAPI, version: int, mapper: Any, scene_id: str = "default"
) -> list[str]:
    """Write the mesh and (when the mapper runs them) the Gaussians of ``version``; the kinds written."""
    written: list[str] = []
    mesh = mapper.fusion.extract_mesh()
    if len(mesh.triangles):
        data = mesh_ply(
            np.asarray(mesh.vertices),
            np.asarray(mesh.triangles),
            np.asarray(mesh.vertex_colors) if mesh.has_vertex_colors() else None,
            mapper.fusion.config.voxel_size * mapper.fusion.config.block_resolution,
        )
        store.put_artifact(version, "mesh", data, MESH_TYPE, scene_id)
        written.append("mesh")
    gm = getattr(mapper, "gaussians", None)
    if gm is not None and len(gm.model):
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "g.ply"
            with gm.lock:
                gm.model.save_ply(path)
            store.put_artifact(version, "gaussians", path.read_bytes(), GAUSSIANS_TYPE, scene_id)
        written.append("gaussians")
        written += publish_splats(store, version, gm, scene_id)
    return written
