"""The bounded resident set: with a map larger than ``resident_cap`` the server chooses what a client
keeps (by distance to the operator's pose and by quality) and streams the drops and adds as the operator
moves; the choice is pinned to a per-Gaussian reference."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from server_fixture import Live, make_app, serve
from splat_fixture import Mapper, Mirror
from test_streaming import _auth, _closed, _ws
from websockets.sync.client import ClientConnection

from mapper.gaussians import SplatState, checksum
from server.streaming import StreamSettings
from server.streaming._resident import Ranked, centres_of, choose, weight_of

CAP = 60


def _reference(s: SplatState, position: tuple[float, float, float] | None, cap: int) -> list[int]:
    """The chosen ids, one Gaussian at a time from its record bytes (SPZ v2, 12 fractional bits)."""
    scored = []
    for gid, r in zip(s.ids.tolist(), s.records.tolist(), strict=True):
        xyz = []
        for k in range(3):
            v = r[3 * k] + (r[3 * k + 1] << 8) + (r[3 * k + 2] << 16)
            xyz.append((v - (1 << 24) if v >= 1 << 23 else v) / 4096)
        size = math.exp(max(r[13:16]) / 16 - 10)
        d2 = (
            1.0
            if position is None
            else max(0.01, sum((a - b) ** 2 for a, b in zip(xyz, position, strict=True)))
        )
        scored.append((-(r[9] / 255) * size * size / d2, gid))
    return sorted(gid for _, gid in sorted(scored)[:cap])


def test_the_choice_equals_the_per_gaussian_reference() -> None:
    rng = np.random.default_rng(3)
    n = 500
    rec = rng.integers(0, 256, (n, 19), dtype=np.uint8)
    s = SplatState(1, np.arange(10, 10 + n, dtype=np.uint32) * 3, rec, np.full(n, -1, np.int32), 0, 12)
    ranked = Ranked(s, centres_of(rec, 12), weight_of(rec))
    for pos in (None, (0.0, 0.0, 0.0), (1500.0, -2000.0, 300.0)):
        got = choose(ranked, None if pos is None else np.array(pos), 37)
        assert got.ids.tolist() == _reference(s, pos, 37)
        assert np.array_equal(got.records, rec[np.searchsorted(s.ids, got.ids)])
    assert choose(ranked, None, n) is s  # a map that fits is kept whole


@pytest.fixture
def live(tmp_path: Path) -> Iterator[Live]:
    app, ctx = make_app(tmp_path)
    app.state.stream_settings = StreamSettings(poll_s=0.02, tick_s=0.3, resident_cap=CAP, reselect_m=0.5)
    yield from serve(app, ctx)


def _held(m: Mirror) -> tuple[list[int], int]:
    return sorted(m.resident), m.checksum()


def _expected(mp: Mapper, pos: tuple[float, float, float] | None) -> tuple[list[int], int]:
    s = mp.pub.state
    assert s is not None
    ids = _reference(s, pos, CAP)
    rows = np.searchsorted(s.ids, ids)
    return ids, checksum(s.ids[rows], s.records[rows], s.instance[rows])


def _until_holds(ws: ClientConnection, m: Mirror, want: tuple[list[int], int], timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while m.version is None or _held(m) != want:
        msg = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
        if isinstance(msg, bytes):
            m.apply(msg)
            assert len(m.resident) == CAP  # never more than the cap, never fewer (the map has more)


def _stats(ws: ClientConnection, m: Mirror) -> dict[str, int]:
    ws.send(json.dumps({"type": "stats"}))
    while True:
        msg = ws.recv(timeout=10)
        if isinstance(msg, bytes):
            m.apply(msg)
            continue
        got = json.loads(msg)
        if got["type"] == "stats":
            return dict(got)


def test_a_capped_client_keeps_the_gaussians_near_its_operator(live: Live) -> None:
    mp = Mapper(live.ctx.store, n=400)
    mp.publish()
    here, there = (-1.0, 0.0, 0.0), (1.5, 1.5, 0.5)
    with _ws(live) as ws:
        _auth(ws)
        m = Mirror()
        _until_holds(ws, m, _expected(mp, None))  # no pose yet: opacity and size alone
        ws.send(json.dumps({"type": "pose", "position": list(here)}))
        _until_holds(ws, m, _expected(mp, here))
        for _ in range(5):  # the map changes: deltas from what it holds to the new choice
            mp.evolve()
            mp.publish()
        _until_holds(ws, m, _expected(mp, here))
        assert m.version == mp.version
        near = set(m.resident)
        ws.send(json.dumps({"type": "pose", "position": list(there)}))  # the operator walks 2.9 m
        _until_holds(ws, m, _expected(mp, there))
        assert len(near - set(m.resident)) > CAP // 3  # many dropped, as many added
        s0 = _stats(ws, m)
        assert s0["reselections"] >= 2 and s0["snapshots"] == 1
        ws.send(json.dumps({"type": "pose", "position": [there[0] + 0.2, there[1], there[2]]}))
        s1 = _stats(ws, m)  # a step under reselect_m chooses nothing new
        assert s1["reselections"] == s0["reselections"] and s1["frames"] == s0["frames"]
        ws.send(json.dumps({"type": "resync"}))  # a resync sends the choice as a snapshot
        want = _expected(mp, (there[0] + 0.2, there[1], there[2]))
        _until_holds(ws, m, want)
        assert m.kinds.count(1) == 2


def test_a_bad_pose_is_refused_naming_the_field(live: Live) -> None:
    with _ws(live) as ws:
        _auth(ws)
        ws.send(json.dumps({"type": "pose", "position": [0.0, 1e9, 0.0]}))
        code, reason = _closed(ws)
        assert code == 4400 and reason.startswith("bad message: position.1")
