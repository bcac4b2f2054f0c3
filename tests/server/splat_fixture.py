"""Helpers for the scene-stream tests: a stand-in mapper that publishes changing Gaussians through the
real ``SplatPublisher`` into the store, and a minimal byte-level stream client."""

from __future__ import annotations

import numpy as np

from mapper.gaussians import GaussianArrays, SplatPublisher, checksum, decode_spz
from scene_model import DELTA_TYPE, SPLATS_TYPE, DeltaHeader, SceneStoreAPI, SplatsHeader
from server.streaming import FRAME, KIND_DELTA, KIND_MESH, KIND_SNAPSHOT
from server.streaming._mesh_blocks import BLOCK_HEAD, MESH_HEADER, MESH_MAGIC


class Mapper:
    """Publishes a changing Gaussian set the way the mapper does (delta first, then the snapshot)."""

    def __init__(
        self, store: SceneStoreAPI, n: int = 400, seed: int = 0, objects: tuple[int, int] = (3, 4)
    ) -> None:
        self.store = store
        self.objects = objects
        self.rng = np.random.default_rng(seed)
        self.pub = SplatPublisher()
        self.next_id = n
        self.ids = np.arange(n)
        self.inst = np.where(np.arange(n) < 50, objects[0], -1)
        r = self.rng
        self.p = {
            "means": r.normal(size=(n, 3)).astype(np.float32),
            "log_scales": np.log(r.uniform(0.01, 0.1, (n, 3))).astype(np.float32),
            "quats": r.normal(size=(n, 4)).astype(np.float32),
            "opacity_logits": r.normal(size=n).astype(np.float32),
            "sh_dc": r.normal(size=(n, 3)).astype(np.float32),
        }
        self.version = 0  # the Scene Model version of the newest publish

    def publish(self) -> None:
        latest = self.store.latest()
        self.version = self.store.publish(latest.model_copy(update={"version": latest.version + 1}))
        n = len(self.ids)
        g = GaussianArrays(**self.p, sh_rest=np.zeros((n, 0, 3), np.float32))
        out = self.pub.publish(self.version, g, self.ids, self.inst)
        if out.delta is not None:
            self.store.put_artifact(self.version, "splat_delta", out.delta, DELTA_TYPE, keep=64)
        self.store.put_artifact(self.version, "splats", out.snapshot, SPLATS_TYPE)

    def evolve(self) -> None:
        """Move some, remove some, add some, relabel some (the optimiser's and densifier's effect)."""
        r, n = self.rng, len(self.ids)
        moved = r.choice(n, 20, replace=False)
        self.p["means"][moved] += r.normal(size=(20, 3)).astype(np.float32) * 0.01
        keep = np.ones(n, bool)
        keep[r.choice(n, 5, replace=False)] = False
        for k in self.p:
            self.p[k] = self.p[k][keep]
        self.ids, self.inst = self.ids[keep], self.inst[keep]
        for k, v in {
            "means": r.normal(size=(6, 3)), "log_scales": np.full((6, 3), -3.0), "quats": r.normal(size=(6, 4)),
            "opacity_logits": r.normal(size=6), "sh_dc": r.normal(size=(6, 3)),
        }.items():  # fmt: skip
            self.p[k] = np.concatenate([self.p[k], v.astype(np.float32)])
        self.ids = np.concatenate([self.ids, np.arange(self.next_id, self.next_id + 6)])
        self.inst = np.concatenate([self.inst, np.full(6, -1)])
        self.next_id += 6
        self.inst[r.choice(len(self.inst), 3, replace=False)] = self.objects[1]

    def checksum(self) -> int:
        s = self.pub.state
        assert s is not None
        return checksum(s.ids, s.records, s.instance)


class Mirror:
    """A minimal stream client: applies snapshots and deltas byte for byte, checks the sequence."""

    def __init__(self) -> None:
        self.resident: dict[int, tuple[bytes, int]] = {}
        self.version: int | None = None
        self.seq = 0
        self.kinds: list[int] = []
        self.blocks: dict[tuple[int, int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self.mesh_version: int | None = None
        self.mesh_bytes: list[int] = []  # each mesh frame's size

    def apply(self, frame: bytes) -> None:
        kind, _, _, seq, version, published = FRAME.unpack_from(frame)
        assert seq == self.seq + 1 and published > 0 and version >= 1
        self.seq = seq
        self.kinds.append(kind)
        body = frame[FRAME.size :]
        if kind == KIND_MESH:
            self._mesh(body)
        elif kind == KIND_SNAPSHOT:
            h = SplatsHeader.parse(body)
            recs = decode_spz(SplatsHeader.spz_of(body)).records
            at = h.SIZE + h.spz_bytes
            ids = np.frombuffer(body, "<u4", h.n, at)
            inst = np.frombuffer(body, "<i4", h.n, at + 4 * h.n)
            self.resident = {int(i): (bytes(recs[k]), int(inst[k])) for k, i in enumerate(ids)}
            self.version = h.version
        elif kind == KIND_DELTA:
            d = DeltaHeader.parse(body, same_version=True)  # a server's change of a capped choice
            assert d.base_version == self.version
            at, rec = d.SIZE, 4 + d.record_bytes
            for _ in range(d.n_added + d.n_changed):
                gid = int.from_bytes(body[at : at + 4], "little")
                self.resident[gid] = (body[at + 4 : at + rec], self.resident.get(gid, (b"", -1))[1])
                at += rec
            for _ in range(d.n_removed):
                del self.resident[int.from_bytes(body[at : at + 4], "little")]
                at += 4
            for _ in range(d.n_relabel):
                gid = int.from_bytes(body[at : at + 4], "little")
                lab = int.from_bytes(body[at + 4 : at + 8], "little", signed=True)
                self.resident[gid] = (self.resident[gid][0], lab)
                at += 8
            self.version = d.version

    def _mesh(self, body: bytes) -> None:
        magic, version, base, n, n_removed, _ = MESH_HEADER.unpack_from(body)
        assert magic == MESH_MAGIC and (base == 0 or base == self.mesh_version)
        self.mesh_bytes.append(len(body))
        if base == 0:
            self.blocks = {}
        at = MESH_HEADER.size
        for _ in range(n):
            x, y, z, nv, nt = BLOCK_HEAD.unpack_from(body, at)
            at += BLOCK_HEAD.size
            pos = np.frombuffer(body, "<f4", 3 * nv, at).reshape(nv, 3)
            at += 12 * nv
            rgb = np.frombuffer(body, np.uint8, 3 * nv, at).reshape(nv, 3)
            at += 3 * nv
            it = "<u2" if nv <= 0xFFFF else "<u4"
            tri = np.frombuffer(body, it, 3 * nt, at).reshape(nt, 3)
            at += tri.nbytes
            self.blocks[(x, y, z)] = (pos, rgb, tri)
        for k in np.frombuffer(body, "<i4", 3 * n_removed, at).reshape(-1, 3).tolist():
            del self.blocks[(k[0], k[1], k[2])]
        self.mesh_version = version

    def triangles(self) -> list[tuple[float, ...]]:
        """Every triangle held, as its three (x, y, z, r, g, b) corners rotated to start at the smallest."""
        out = []
        for pos, rgb, tri in self.blocks.values():
            out += soup(pos, rgb, tri)
        return sorted(out)

    def checksum(self) -> int:
        ids = np.array(sorted(self.resident), np.uint32)
        recs = np.array([list(self.resident[int(i)][0]) for i in ids], np.uint8).reshape(len(ids), -1)
        inst = np.array([self.resident[int(i)][1] for i in ids], np.int32)
        return checksum(ids, recs, inst)


def soup(pos: np.ndarray, rgb: np.ndarray, tri: np.ndarray) -> list[tuple[float, ...]]:
    """Triangles as corner tuples, each rotated (winding kept) to start at its smallest corner."""
    out = []
    for t in tri.tolist():
        c = [(*pos[i].tolist(), *rgb[i].tolist()) for i in t]
        k = c.index(min(c))
        out.append(tuple(x for corner in c[k:] + c[:k] for x in corner))
    return out
