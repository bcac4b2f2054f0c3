"""The scene stream's fan-out: one poller per app reads the mapper's ``splats`` / ``splat_delta`` / ``mesh``
artefacts from the store and hands frames to every connected client, each with its own bounded queue.

Backpressure: a client whose queue is full (it reads slower than the mapper publishes) loses its queued
frames and gets the newest snapshot next instead: it skips ahead, the server never buffers without
bound. A client that reports a sequence gap (a frame lost on the way) asks for a resync and gets the same.
While the map fits a client's resident set (``resident_cap``) the hub never decodes Gaussians: snapshots
and deltas are forwarded as the mapper wrote them. A larger map is decoded once per version and each
client gets the subset chosen for it (``_resident``: by distance to its operator's pose and by quality),
as a snapshot and then as deltas from what it holds to each new choice (a new version, or the operator
moved by ``reselect_m``).
"""

from __future__ import annotations

import asyncio
import contextlib
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mapper.gaussians import SplatState
from scene_model import (
    Artifact,
    DeltaHeader,
    SceneStoreAPI,
    SnapshotValidationError,
    SplatsHeader,
    unwatch_artifacts,
    watch_artifacts,
)

from .._errors import BadRequestError
from ._mesh_blocks import MeshBlocks, block_m_of, mesh_frame, split_mesh
from ._mesh_raster import parse_mesh_ply
from ._resident import Ranked, choose, decode_state, subset_delta, subset_snapshot
from ._workers import run_for_clients

# A frame (20 bytes): kind u8, flags u8, reserved u16, seq u32, version u32 (the Scene Model version of the
# artefact), published_at f64 (its store time, Unix seconds); then the artefact's bytes as written.
FRAME = struct.Struct("<BBHIId")
KIND_SNAPSHOT, KIND_DELTA, KIND_MESH = 1, 2, 3
KIND_RESIDENT = 4  # queued only (never on the wire): send the delta to the client's newest choice
STREAMED = frozenset({"splats", "splat_delta", "mesh"})  # the artefact kinds the hub reads


class StreamSettings(BaseModel):
    """Limits and timing of ``/v1/stream`` (data; ``app.state.stream_settings`` overrides the defaults)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    poll_s: float = Field(default=0.1, gt=0, le=10, description="how often the store is read")
    fallback_poll_s: float = Field(
        default=1.0, gt=0, le=60,
        description="how often it is read once a writer in this process announces its artefacts (they "
        "wake the reader at once; this is for a writer elsewhere)",
    )  # fmt: skip
    client_queue: int = Field(default=16, ge=1, le=4096, description="frames queued per client")
    max_clients: int = Field(default=32, ge=1, description="stream connections at once, all tokens")
    max_per_principal: int = Field(default=4, ge=1, description="stream connections per token")
    auth_timeout_s: float = Field(default=5.0, gt=0, description="the auth message must come this soon")
    max_message_bytes: int = Field(default=4096, ge=256, description="largest client message")
    max_chain: int = Field(default=64, ge=1, description="deltas walked back after a late poll")
    tick_s: float = Field(default=1.0, gt=0, le=60, description="idle time before a tick (the newest seq)")
    min_resync_s: float = Field(default=0.05, ge=0, description="resync requests closer than this coalesce")
    resident_cap: int = Field(
        default=200_000, ge=1, le=16_000_000, description="Gaussians a client keeps (the server chooses)"
    )
    reselect_m: float = Field(
        default=0.5, gt=0, le=100, description="operator movement that makes the server choose again"
    )


@dataclass
class ClientStats:
    frames: int = 0
    bytes: int = 0
    snapshots: int = 0
    deltas: int = 0
    meshes: int = 0
    skipped: int = 0  # times its queue overflowed and it skipped to a snapshot
    resyncs: int = 0  # resyncs it asked for
    reselections: int = 0  # deltas sent because its operator moved (capped resident set)


@dataclass(eq=False)  # one per connection, hashed by identity
class StreamClient:
    principal: str
    queue: asyncio.Queue[tuple[int, Artifact | None]]
    version: int | None = None
    seq: int = 0
    snapshot_queued: bool = False
    last_resync: float = 0.0
    stats: ClientStats = field(default_factory=ClientStats)
    position: np.ndarray | None = None  # [3] metres, map frame: the operator's, from its pose messages
    held: SplatState | None = None  # capped: the Gaussians it holds (what it was last sent)
    chose_at: np.ndarray | None = None  # the position ``held`` was chosen from
    mesh_version: int | None = None  # the mesh version it holds (what it was sent)
    markers: set[int] = field(default_factory=set)  # KIND_MESH / KIND_RESIDENT queued

    def want_snapshot(self) -> None:
        """Drop what is queued and send the newest snapshot next (a skip or a resync)."""
        if self.snapshot_queued:
            return
        while not self.queue.empty():
            self.queue.get_nowait()
        mesh = KIND_MESH in self.markers
        self.markers.clear()
        if mesh:
            self._mark(KIND_MESH)
        self.snapshot_queued = True
        self.queue.put_nowait((KIND_SNAPSHOT, None))

    def _mark(self, kind: int) -> bool:
        """Queue the marker ``kind`` once (what it sends is decided when it is sent); False: queue full."""
        if kind in self.markers:
            return True
        try:
            self.queue.put_nowait((kind, None))
        except asyncio.QueueFull:
            return False
        self.markers.add(kind)
        return True

    def offer_mesh(self) -> None:
        """Queue the newest mesh: the blocks changed since the one it holds, or all of it."""
        if not self._mark(KIND_MESH):
            self.stats.skipped += 1
            self.want_snapshot()
            self._mark(KIND_MESH)

    def offer_resident(self) -> None:
        """Queue the delta to its newest choice (a queued snapshot already carries it)."""
        if not self.snapshot_queued and not self._mark(KIND_RESIDENT):
            self.stats.skipped += 1
            self.want_snapshot()

    def offer(self, kind: int, art: Artifact) -> None:
        if self.snapshot_queued and kind == KIND_DELTA:
            return  # the snapshot it waits for is newer
        try:
            self.queue.put_nowait((kind, art))
        except asyncio.QueueFull:
            self.stats.skipped += 1
            self.want_snapshot()


class SplatHub:
    """The newest snapshot and mesh, and the clients; ``run`` polls while anyone is connected."""

    def __init__(self, store: SceneStoreAPI, scene_id: str, settings: StreamSettings) -> None:
        self.store = store
        self.scene_id = scene_id
        self.settings = settings
        self.clients: set[StreamClient] = set()
        self.snapshot: Artifact | None = None
        self.ranked: Ranked | None = None  # the newest snapshot decoded, while it exceeds resident_cap
        self.mesh: Artifact | None = None
        self.mesh_blocks: MeshBlocks | None = None  # the newest mesh cut into TSDF blocks
        self._mesh_prev: MeshBlocks | None = None
        self._mesh_full = b""  # frame bodies: the whole newest mesh, and the blocks changed since _mesh_prev
        self._mesh_delta: bytes | None = None
        self.broken_chains = 0
        self.polls = 0  # store reads (poll_once) so far
        self._task: asyncio.Task[None] | None = None
        self._wake = asyncio.Event()

    # -- clients -------------------------------------------------------------------------------------
    def count(self, principal: str) -> int:
        return sum(1 for c in self.clients if c.principal == principal)

    def join(self, principal: str) -> StreamClient:
        c = StreamClient(principal, asyncio.Queue(self.settings.client_queue))
        self.clients.add(c)
        if self.mesh_blocks is not None:
            c.offer_mesh()
        c.want_snapshot()
        if self._task is None or self._task.done():
            self._task = asyncio.create_task(self.run())
        return c

    def leave(self, c: StreamClient) -> None:
        self.clients.discard(c)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    # -- polling -------------------------------------------------------------------------------------
    async def run(self) -> None:
        """Read the store while anyone is connected: at once when a writer in this process announces one
        of the streamed artefacts (``scene_model.watch_artifacts``: a mapper in the server's process, as
        ``cogreal demo`` runs it), else every ``poll_s``; once such an announcement has come, every
        ``fallback_poll_s`` (a writer in another process). The reads are the server's work for its
        clients, on the host's cores and under the mapper's GIL: 2 queries ten times a second before."""
        loop = asyncio.get_running_loop()
        news = asyncio.Event()
        url = self.store.url

        def on_artifact(u: str, scene_id: str, kind: str, version: int) -> None:
            if u == url and scene_id == self.scene_id and kind in STREAMED:
                loop.call_soon_threadsafe(news.set)

        handle = watch_artifacts(on_artifact)
        heard = False
        try:
            while self.clients:
                news.clear()  # before the read: an announcement while it reads makes the next one
                try:
                    await run_for_clients(self.poll_once)
                    self.polls += 1
                except SnapshotValidationError:
                    self.broken_chains += 1  # a malformed artefact: skip it, keep serving the last good one
                wait = self.settings.fallback_poll_s if heard else self.settings.poll_s
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(news.wait(), max(wait, self.settings.poll_s))
                heard = heard or news.is_set()
        finally:
            unwatch_artifacts(handle)

    def poll_once(self) -> None:
        """Read what is new in the store (in a worker thread) and hand it to the loop."""
        mesh = self.store.artifact_info("mesh", None, self.scene_id)
        if mesh is not None and (self.mesh is None or mesh.sha256 != self.mesh.sha256):
            art = self.store.get_artifact("mesh", mesh.version, self.scene_id)
            if art is not None:
                try:
                    blocks = split_mesh(parse_mesh_ply(art.data), art.version, block_m_of(art.data))
                except BadRequestError:
                    blocks = None
                if blocks is None:  # a mesh this server cannot read: keep the last good one
                    self.broken_chains += 1
                    self.mesh = art
                else:
                    prev = self.mesh_blocks
                    delta = mesh_frame(blocks, prev) if prev is not None else None
                    self._call(self._publish_mesh, art, blocks, mesh_frame(blocks, None), delta)
        info = self.store.artifact_info("splats", None, self.scene_id)
        have = self.snapshot.version if self.snapshot is not None else None
        if info is None or (have is not None and info.version <= have):
            return
        snap = self.store.get_artifact("splats", info.version, self.scene_id)
        if snap is None or snap.version != info.version:
            return  # replaced between the two reads: next poll
        h = SplatsHeader.parse(snap.data)
        ranked = decode_state(snap.data) if h.n > self.settings.resident_cap else None
        chain = self._chain(have, snap.version) if have is not None and ranked is None else None
        self._call(self._publish, snap, chain, ranked)

    def _chain(self, have: int, newest: int) -> list[Artifact] | None:
        """The deltas from ``have`` to ``newest``, oldest first, or None when the store no longer holds
        them all (retention, a mapper restart): then every client gets the snapshot."""
        out: list[Artifact] = []
        v = newest
        while v > have and len(out) < self.settings.max_chain:
            d = self.store.get_artifact("splat_delta", v, self.scene_id)
            if d is None or d.version != v:
                return None
            out.append(d)
            v = DeltaHeader.parse(d.data).base_version
        return out[::-1] if v == have else None

    def _call(self, fn: Callable[..., None], *args: object) -> None:
        self._loop.call_soon_threadsafe(fn, *args)

    @property
    def _loop(self) -> asyncio.AbstractEventLoop:
        if self._task is None:
            raise RuntimeError("the hub polls only from its own task")
        return self._task.get_loop()

    def _publish_mesh(self, art: Artifact, blocks: MeshBlocks, full: bytes, delta: bytes | None) -> None:
        self.mesh, self._mesh_prev, self.mesh_blocks = art, self.mesh_blocks, blocks
        self._mesh_full, self._mesh_delta = full, delta
        for c in self.clients:
            c.offer_mesh()

    def _mesh_body(self, c: StreamClient) -> bytes | None:
        """What takes ``c`` to the newest mesh: the changed blocks when it holds the one before, else all."""
        c.markers.discard(KIND_MESH)
        cur, prev = self.mesh_blocks, self._mesh_prev
        if cur is None or c.mesh_version == cur.version:
            return None
        use_delta = prev is not None and c.mesh_version == prev.version and self._mesh_delta is not None
        body = self._mesh_delta if use_delta else self._mesh_full
        c.mesh_version = cur.version
        return body

    def _publish(self, snap: Artifact, chain: list[Artifact] | None, ranked: Ranked | None = None) -> None:
        self.snapshot, self.ranked = snap, ranked
        for c in list(self.clients):
            if ranked is not None:  # a client holding its choice gets a delta, any other its snapshot
                c.offer_resident() if c.held is not None else c.want_snapshot()
                continue
            if c.held is not None:  # the map fits again: the mapper's own snapshot, then its deltas
                c.held = None
                c.want_snapshot()
                continue
            if chain is None:
                self.broken_chains += 1
                c.want_snapshot()
                continue
            for d in chain:
                c.offer(KIND_DELTA, d)

    # -- sending -------------------------------------------------------------------------------------
    async def frame_for(self, c: StreamClient, kind: int, art: Artifact | None) -> bytes | None:
        """``next_frame``, with a capped client's snapshot or choice made in a worker thread."""
        if kind == KIND_RESIDENT or (kind == KIND_SNAPSHOT and self.ranked is not None):
            return await self._resident_frame(c, kind)
        return self.next_frame(c, kind, art)

    def move(self, c: StreamClient, position: np.ndarray) -> None:
        """The operator is at ``position``: a capped client far enough from its last choice gets a new one."""
        c.position = position
        if c.held is not None and (
            c.chose_at is None or float(np.linalg.norm(position - c.chose_at)) > self.settings.reselect_m
        ):
            c.offer_resident()

    async def _resident_frame(self, c: StreamClient, kind: int) -> bytes | None:
        if kind == KIND_SNAPSHOT:
            c.snapshot_queued = False
        else:
            c.markers.discard(KIND_RESIDENT)
        ranked, snap, pos = self.ranked, self.snapshot, c.position
        held = c.held if kind == KIND_RESIDENT else None
        if ranked is None or snap is None:  # the map fits again: _publish queued its snapshot
            return None
        if kind == KIND_RESIDENT and held is None:
            return None
        cap = self.settings.resident_cap
        chosen, data = await run_for_clients(_resident_bytes, ranked, pos, cap, held)
        if data is None:
            return None
        if kind == KIND_RESIDENT and c.held is not held:
            return None  # a snapshot was sent meanwhile (a resync): it holds that choice
        c.held, c.chose_at, c.version = chosen, pos, chosen.version
        if kind == KIND_SNAPSHOT:
            c.stats.snapshots += 1
        else:
            c.stats.deltas += 1
            c.stats.reselections += int(held is not None and held.version == chosen.version)
        return self._frame(
            c, KIND_SNAPSHOT if held is None else KIND_DELTA, chosen.version, snap.created_at, data
        )

    def _frame(self, c: StreamClient, kind: int, version: int, published: float, data: bytes) -> bytes:
        c.seq += 1
        frame = FRAME.pack(kind, 0, 0, c.seq, version, published) + data
        c.stats.frames += 1
        c.stats.bytes += len(frame)
        return frame

    def next_frame(self, c: StreamClient, kind: int, art: Artifact | None) -> bytes | None:
        """The bytes to send for a dequeued item (None: nothing, e.g. a delta the client already has)."""
        if kind == KIND_SNAPSHOT:
            c.snapshot_queued = False
            art = self.snapshot
            if art is None:
                return None
            c.version = art.version
            c.stats.snapshots += 1
        elif kind == KIND_DELTA:
            assert art is not None
            if c.version is None or art.version <= c.version:
                return None
            if DeltaHeader.parse(art.data).base_version != c.version:
                c.want_snapshot()
                return None
            c.version = art.version
            c.stats.deltas += 1
        else:
            body, mesh = self._mesh_body(c), self.mesh
            if body is None or mesh is None:
                return None
            c.stats.meshes += 1
            return self._frame(c, kind, c.mesh_version or mesh.version, mesh.created_at, body)
        return self._frame(c, kind, art.version, art.created_at, art.data)

    def resync(self, c: StreamClient) -> None:
        now = time.monotonic()
        if now - c.last_resync < self.settings.min_resync_s:
            return
        c.last_resync = now
        c.stats.resyncs += 1
        c.want_snapshot()


def _resident_bytes(
    ranked: Ranked, position: np.ndarray | None, cap: int, held: SplatState | None
) -> tuple[SplatState, bytes | None]:
    """The choice for ``position`` and its bytes: a snapshot (``held`` None), a delta from ``held``, or
    None when the choice is what it holds."""
    chosen = choose(ranked, position, cap)
    if held is None:
        return chosen, subset_snapshot(chosen)
    if held.version == chosen.version and np.array_equal(held.ids, chosen.ids):
        return chosen, None
    return chosen, subset_delta(held, chosen)
