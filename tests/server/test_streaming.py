"""The scene stream over a real WebSocket on a real uvicorn: snapshot then deltas reproduce the mapper's
Gaussians exactly, a resync sends the newest snapshot, a slow client skips ahead, and every refusal
(no token, a bad token, a bad Origin, oversized / binary / unknown messages, too many streams)."""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
from server_fixture import OPERATOR, Live, make_app, serve
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from mapper.gaussians import GaussianArrays, SplatPublisher, checksum, decode_spz
from scene_model import DELTA_TYPE, SPLATS_TYPE, DeltaHeader, SplatsHeader
from server.streaming import FRAME, KIND_DELTA, KIND_SNAPSHOT, SplatHub, StreamSettings, hub_of


@pytest.fixture
def live(tmp_path: Path) -> Iterator[Live]:
    app, ctx = make_app(tmp_path)
    app.state.stream_settings = StreamSettings(poll_s=0.02, auth_timeout_s=0.5, max_per_principal=2)
    yield from serve(app, ctx)


class Mapper:
    """Publishes a changing Gaussian set the way the mapper does (delta first, then the snapshot)."""

    def __init__(self, live: Live, n: int = 400, seed: int = 0) -> None:
        self.store = live.ctx.store
        self.rng = np.random.default_rng(seed)
        self.pub = SplatPublisher()
        self.next_id = n
        self.ids = np.arange(n)
        self.inst = np.where(np.arange(n) < 50, 7, -1)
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
        self.inst[r.choice(len(self.inst), 3, replace=False)] = 9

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

    def apply(self, frame: bytes) -> None:
        kind, _, _, seq, published = FRAME.unpack_from(frame)
        assert seq == self.seq + 1 and published > 0
        self.seq = seq
        self.kinds.append(kind)
        body = frame[FRAME.size :]
        if kind == KIND_SNAPSHOT:
            h = SplatsHeader.parse(body)
            recs = decode_spz(SplatsHeader.spz_of(body)).records
            at = h.SIZE + h.spz_bytes
            ids = np.frombuffer(body, "<u4", h.n, at)
            inst = np.frombuffer(body, "<i4", h.n, at + 4 * h.n)
            self.resident = {int(i): (bytes(recs[k]), int(inst[k])) for k, i in enumerate(ids)}
            self.version = h.version
        elif kind == KIND_DELTA:
            d = DeltaHeader.parse(body)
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

    def checksum(self) -> int:
        ids = np.array(sorted(self.resident), np.uint32)
        recs = np.array([list(self.resident[int(i)][0]) for i in ids], np.uint8).reshape(len(ids), -1)
        inst = np.array([self.resident[int(i)][1] for i in ids], np.int32)
        return checksum(ids, recs, inst)


def _ws(live: Live, **kw: object) -> ClientConnection:
    return connect(live.url.replace("http", "ws") + "/v1/stream", open_timeout=5, **kw)  # type: ignore[arg-type]


def _auth(ws: ClientConnection, token: str = "dev-viewer") -> dict[str, object]:
    ws.send(json.dumps({"type": "auth", "token": token}))
    hello = json.loads(ws.recv(timeout=5))
    assert hello["type"] == "hello"
    return dict(hello)


def _until(ws: ClientConnection, m: Mirror, version: int, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while m.version != version:
        msg = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
        if isinstance(msg, bytes):
            m.apply(msg)


def test_snapshot_then_deltas_equal_the_mappers_set_and_resync(live: Live) -> None:
    mp = Mapper(live)
    mp.publish()
    with _ws(live) as ws:
        assert _auth(ws)["role"] == "viewer"  # any role reads the map
        m = Mirror()
        _until(ws, m, mp.version)
        for _ in range(12):
            mp.evolve()
            mp.publish()
            if mp.version % 4 == 0:
                time.sleep(0.1)  # some polls see one new version, others several (the chain is walked)
        _until(ws, m, mp.version)
        assert m.checksum() == mp.checksum()
        assert m.kinds.count(KIND_DELTA) == 12 and m.kinds.count(KIND_SNAPSHOT) == 1
        ws.send(json.dumps({"type": "resync"}))
        frame = ws.recv(timeout=5)
        assert isinstance(frame, bytes) and FRAME.unpack_from(frame)[0] == KIND_SNAPSHOT
        m.apply(frame)
        assert m.checksum() == mp.checksum()
        ws.send(json.dumps({"type": "stats"}))
        stats = json.loads(ws.recv(timeout=5))
        assert stats["snapshots"] == 2 and stats["deltas"] == 12 and stats["resyncs"] == 1


def test_the_spz_route_serves_the_snapshot_file(live: Live) -> None:
    with live.client(OPERATOR) as c:
        assert c.get("/v1/scene/splats.spz").status_code == 404
        mp = Mapper(live, n=30)
        mp.publish()
        r = c.get("/v1/scene/splats.spz")
        assert r.status_code == 200 and r.headers["X-Scene-Version"] == str(mp.version)
        assert decode_spz(r.content).records.shape == (30, 19)
        assert c.get("/v1/scene/splats.spz", headers={"If-None-Match": r.headers["ETag"]}).status_code == 304
    assert httpx.get(live.url + "/v1/scene/splats.spz").status_code == 401


def _closed(ws: ClientConnection) -> tuple[int, str]:
    with pytest.raises(ConnectionClosed) as exc:
        while True:
            ws.recv(timeout=5)
    rcvd = exc.value.rcvd
    assert rcvd is not None
    return rcvd.code, rcvd.reason


def test_refusals(live: Live) -> None:
    with _ws(live) as ws:  # no auth message at all
        code, reason = _closed(ws)
        assert code == 4401 and "auth" in reason
    with _ws(live) as ws:
        ws.send(json.dumps({"type": "auth", "token": "not-a-token"}))
        assert _closed(ws)[0] == 4401
    with _ws(live) as ws:
        ws.send(json.dumps({"type": "resync"}))  # before authenticating
        assert _closed(ws)[0] == 4401
    with _ws(live, additional_headers={"Authorization": "Bearer wrong"}) as ws:
        assert _closed(ws)[0] == 4401
    with pytest.raises(InvalidStatus) as bad_origin:
        _ws(live, origin="http://evil.example")
    assert bad_origin.value.response.status_code == 403
    with _ws(live, additional_headers=OPERATOR) as ws:  # a header authenticates programs
        json.loads(ws.recv(timeout=5))
        ws.send("x" * 5000)
        code, reason = _closed(ws)
        assert code == 1009 and "exceeds" in reason
    with _ws(live) as ws:
        _auth(ws)
        ws.send(b"\x00\x01")
        assert _closed(ws)[0] == 4400
    with _ws(live) as ws:
        _auth(ws)
        ws.send(json.dumps({"type": "subscribe"}))
        code, reason = _closed(ws)
        assert code == 4400 and reason.startswith("unknown message")


def test_streams_per_token_are_capped(live: Live) -> None:
    with _ws(live) as a, _ws(live) as b, _ws(live) as c:
        _auth(a, "dev-operator")
        _auth(b, "dev-operator")
        c.send(json.dumps({"type": "auth", "token": "dev-operator"}))
        code, reason = _closed(c)
        assert code == 4429 and "at most 2" in reason
        with _ws(live) as d:  # another token still gets in
            _auth(d, "dev-agent")
    assert hub_of(live.app).settings.max_per_principal == 2


def test_a_slow_client_skips_to_the_newest_snapshot(live: Live) -> None:
    """Backpressure without the network: a client whose queue is full loses the queued deltas and gets
    the newest snapshot next, whatever it missed."""
    mp = Mapper(live, n=50)
    hub = SplatHub(live.ctx.store, "default", StreamSettings(client_queue=3))

    async def run() -> list[tuple[int, int]]:
        hub._task = asyncio.current_task()  # type: ignore[assignment]
        c = hub.join("p")
        mp.publish()
        firsts.append(mp.version)
        hub.poll_once()
        await asyncio.sleep(0)
        sent = []
        kind, art = c.queue.get_nowait()
        frame = hub.next_frame(c, kind, art)
        assert frame is not None
        sent.append((FRAME.unpack_from(frame)[0], c.version or 0))
        for _ in range(6):  # the client reads nothing while six versions arrive
            mp.evolve()
            mp.publish()
            hub.poll_once()
            await asyncio.sleep(0)
        assert c.stats.skipped >= 1 and c.queue.qsize() <= 3
        while not c.queue.empty():
            kind, art = c.queue.get_nowait()
            frame = hub.next_frame(c, kind, art)
            if frame is not None:
                sent.append((FRAME.unpack_from(frame)[0], c.version or 0))
        return sent

    firsts: list[int] = []
    sent = asyncio.run(run())
    assert sent[0] == (KIND_SNAPSHOT, firsts[0])
    assert sent[-1][1] == mp.version and (KIND_SNAPSHOT, sent[-1][1]) in sent[1:]
