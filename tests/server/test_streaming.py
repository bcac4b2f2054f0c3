"""The scene stream over a real WebSocket on a real uvicorn: snapshot then deltas reproduce the mapper's
Gaussians exactly, a resync sends the newest snapshot, a slow client skips ahead, and every refusal
(no token, a bad token, a bad Origin, oversized / binary / unknown messages, too many streams)."""

from __future__ import annotations

import asyncio
import json
import os
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from server_fixture import OPERATOR, Live, make_app, serve
from splat_fixture import Mapper, Mirror
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

from mapper.gaussians import decode_spz
from server.streaming import FRAME, KIND_DELTA, KIND_SNAPSHOT, SplatHub, StreamSettings, hub_of


@pytest.fixture
def live(tmp_path: Path) -> Iterator[Live]:
    app, ctx = make_app(tmp_path)
    app.state.stream_settings = StreamSettings(
        poll_s=0.02, auth_timeout_s=0.5, max_per_principal=2, tick_s=0.3
    )
    yield from serve(app, ctx)


def _ws(live: Live, **kw: object) -> ClientConnection:
    return connect(live.url.replace("http", "ws") + "/v1/stream", open_timeout=5, **kw)  # type: ignore[arg-type]


def _auth(ws: ClientConnection, token: str = "dev-viewer") -> dict[str, object]:
    ws.send(json.dumps({"type": "auth", "token": token}))
    hello = json.loads(ws.recv(timeout=5))
    assert hello["type"] == "hello"
    return dict(hello)


def _until(
    ws: ClientConnection, m: Mirror, version: int, timeout: float = 10.0, attr: str = "version"
) -> None:
    """Apply frames until the mirror's ``attr`` (``version`` or ``mesh_version``) is ``version``."""
    deadline = time.monotonic() + timeout
    while getattr(m, attr) != version:
        msg = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
        if isinstance(msg, bytes):
            m.apply(msg)


def test_snapshot_then_deltas_equal_the_mappers_set_and_resync(live: Live) -> None:
    mp = Mapper(live.ctx.store)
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
        tick = json.loads(ws.recv(timeout=5))  # idle: the newest seq, so a lost last frame shows
        assert tick == {"type": "tick", "seq": m.seq, "version": mp.version}


def test_the_spz_route_serves_the_snapshot_file(live: Live) -> None:
    with live.client(OPERATOR) as c:
        assert c.get("/v1/scene/splats.spz").status_code == 404
        mp = Mapper(live.ctx.store, n=30)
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
        assert code == 4400 and reason.startswith("bad message")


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
    mp = Mapper(live.ctx.store, n=50)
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


@pytest.mark.parametrize("poll_s", [5.0, 0.02])
def test_the_hub_reads_at_once_when_this_process_writes_an_artefact_and_seldom_after(
    tmp_path: Path, poll_s: float
) -> None:
    """A writer in the server's process (the demo's mapper) announces its artefacts: the hub reads them at
    once, whatever ``poll_s``, and from then on polls only every ``fallback_poll_s`` (for writers in other
    processes). Before, it read the store every ``poll_s`` (2 queries, ten times a second by default),
    the server's work for its stream clients under the mapper's GIL."""
    app, ctx = make_app(tmp_path)
    app.state.stream_settings = StreamSettings(poll_s=poll_s, fallback_poll_s=5.0, tick_s=0.3)
    for live in serve(app, ctx):
        mp = Mapper(live.ctx.store)
        mp.publish()
        with _ws(live) as ws:
            _auth(ws)
            m = Mirror()
            _until(ws, m, mp.version, timeout=3.0)  # a client that joins gets a read at once
            for _ in range(3):
                mp.evolve()
                mp.publish()
                t0 = time.monotonic()
                _until(ws, m, mp.version, timeout=2.0)
                assert time.monotonic() - t0 < 1.5
            assert m.checksum() == mp.checksum()
            hub = hub_of(live.app)
            before = hub.polls
            time.sleep(0.6)  # nothing written: no announcement, and the fallback is 5 s away
            assert hub.polls - before <= 1
        break


@pytest.mark.skipif(not hasattr(os, "getpriority"), reason="no per-thread priority on this platform")
def test_the_hubs_store_reads_run_below_the_servers_priority(
    live: Live, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The server's work for its stream clients (here the hub's store reads) yields the cores to a mapper
    in the same process: ``background_nice`` steps below the server's threads (it ran at their priority,
    on AnyIO's default worker threads)."""
    from mapper._threads import background_nice

    me = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    if background_nice() <= 0 or me >= 19:
        pytest.skip("no background nice increment to see")
    seen: list[int] = []
    original = SplatHub.poll_once

    def poll_once(self: SplatHub) -> None:
        seen.append(os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))
        original(self)

    monkeypatch.setattr(SplatHub, "poll_once", poll_once)
    mp = Mapper(live.ctx.store)
    mp.publish()
    with _ws(live) as ws:
        _auth(ws)
        _until(ws, Mirror(), mp.version)
    assert seen and set(seen) == {min(19, me + background_nice())}
