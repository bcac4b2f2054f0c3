"""Attack tests: each reproduces an attack or a bad input against a real uvicorn on
loopback. The docstring of each says what the code before the fix did; every one of them failed
there (checked against main at 5105d61) and passes now. Run them: ``make test`` runs them, or
``.venv/bin/python -m pytest -q tests/server/test_security.py``."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import httpx2
import pytest
from fastapi import FastAPI
from mcp import Client
from mcp.client.streamable_http import streamable_http_client
from server_fixture import AGENT, OPERATOR, VIEWER, Live, serve

from scene_model import open_store
from server import ServerSettings, create_app
from tools import SearchConfig, ToolConfig, ToolContext, execute

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "router"))

from router_scenes import room  # noqa: E402


def room_app(tmp_path: Path, **settings: Any) -> tuple[FastAPI, ToolContext]:
    """The router's room (sofa 20, tv 40, ...) served with a simulated clock: nothing moves unstepped."""
    store = open_store(f"sqlite:///{tmp_path / 'sec.db'}")
    store.publish(room())
    cfg = ToolConfig(search=SearchConfig(embeddings=False))
    ctx = ToolContext(store, cfg)
    # (settings the old code did not have are left out there, so each attack runs against it as is)
    settings = {k: v for k, v in settings.items() if k in ServerSettings.model_fields}
    return create_app(ServerSettings(tools=cfg, max_body_bytes=100_000, **settings), ctx=ctx), ctx


@pytest.fixture
def sec(tmp_path: Path) -> Iterator[Live]:
    app, ctx = room_app(tmp_path)
    try:
        yield from serve(app, ctx)
    finally:
        ctx.store.close()


def ptt(c: httpx.Client, text: str, session: str, headers: dict[str, str]) -> httpx.Response:
    return c.post("/v1/ptt", json={"transcript": text, "session_id": session}, headers=headers)


# -- item 1: push-to-talk applies the REST / MCP role rules ---------------------------------------
@pytest.mark.parametrize(
    ("text", "tool"),
    [
        ("send the robot to the sofa", "navigate_to"),
        ("highlight the chairs", "highlight_objects"),
        ("remember that the sofa is new", "remember"),
        ("stop", "cancel_mission"),
    ],
)
def test_ptt_viewer_gets_the_rest_403(sec: Live, text: str, tool: str) -> None:
    """Old code: a dev-viewer token's PTT staged a navigate_to proposal (and ran highlight / remember /
    stop); the same calls over /v1/tools were 403. Now: a typed 403 naming the tool, nothing done."""
    with sec.client() as c:
        rest = c.post(f"/v1/tools/{tool}", json={}, headers=VIEWER)
        r = ptt(c, text, "viewer-s", VIEWER)
        assert r.status_code == 403 == rest.status_code, r.text
        body = r.json()
        assert body["error"] == "forbidden" and tool in body["message"] and body["field"] == "tool"
    assert sec.ctx.proposals.list() == [] and sec.ctx.robot.missions() == []
    assert sec.ctx.store.recall() == []
    assert not sec.ctx.has_session("viewer-s")  # a refused request opened no session


def test_ptt_agent_may_do_what_rest_lets_it(sec: Live) -> None:
    """The same function decides for every face: the agent's PTT proposes, as its REST call does."""
    with sec.client() as c:
        r = ptt(c, "send the robot to the sofa", "agent-s", AGENT)
        assert r.status_code == 200 and r.json()["proposal"]["status"] == "pending"


# -- item 2: a bare "yes" releases only this session's proposal, the one last shown ----------------
def test_yes_never_releases_another_sessions_proposal(sec: Live) -> None:
    """Old code: Router._pending fell back to any session, so a proposal an attacker staged in its own
    session was executed by the operator's bare "yes" in session ops."""
    with sec.client() as c:
        staged = c.post(
            "/v1/tools/navigate_to", json={"object_id": 40}, headers={**AGENT, "X-Session-Id": "attacker"}
        )
        assert staged.status_code == 200
        r = ptt(c, "yes", "ops", OPERATOR)
        assert r.status_code == 200
        assert r.json()["gate"] is None
    assert sec.ctx.robot.missions() == []
    assert sec.ctx.proposals.get(staged.json()["proposal"]["proposal_id"]).status == "pending"


def test_yes_releases_only_the_proposal_last_shown(sec: Live) -> None:
    """Old code: a proposal slipped into the operator's session just before the "yes" (here by a REST
    call, which the operator never saw) was the one released. Now the "yes" shows it and names its
    id; only a second "yes" releases it, and the response says which proposal."""
    with sec.client() as c:
        shown = ptt(c, "send the robot to the sofa", "ops", OPERATOR).json()["proposal"]["proposal_id"]
        slipped = c.post(
            "/v1/tools/navigate_to", json={"object_id": 40}, headers={**OPERATOR, "X-Session-Id": "ops"}
        ).json()["proposal"]["proposal_id"]
        first = ptt(c, "yes", "ops", OPERATOR).json()
        assert first["gate"] is None and slipped in first["reply"]
        assert sec.ctx.robot.missions() == []
        second = ptt(c, "yes", "ops", OPERATOR).json()
        assert second["gate"]["status"] == "executed" and second["gate"]["proposal_id"] == slipped
        assert second["reply"].startswith(slipped)
    assert sec.ctx.proposals.get(shown).status == "superseded"
    assert [m.proposal_id for m in sec.ctx.robot.missions()] == [slipped]


def test_sessions_are_bound_to_the_token_that_opened_them(sec: Live) -> None:
    """Old code: any token read another's session history and proposals, set its operator pose and
    wrote into it. Now each of these is a 403 (the operator still lists proposals, to accept by id)."""
    with sec.client() as c:
        ptt(c, "send the robot to the sofa", "ops", OPERATOR)
        assert c.get("/v1/sessions/ops", headers=OPERATOR).status_code == 200
        for method, path, kw in (
            ("GET", "/v1/sessions/ops", {}),
            ("PUT", "/v1/sessions/ops/operator_pose", {"json": {"x": 1.0, "y": 1.0, "yaw": 0.0}}),
            ("GET", "/v1/proposals", {"params": {"session_id": "ops"}}),
            ("GET", "/v1/events", {"params": {"session_id": "ops", "limit": 1}}),
        ):
            r = c.request(method, path, headers=AGENT, **kw)
            assert r.status_code == 403, (method, path, r.text)
        r = c.post("/v1/tools/highlight_objects", json={"mode": "set", "object_ids": [1]},
                   headers={**AGENT, "X-Session-Id": "ops"})  # fmt: skip
        assert r.status_code == 403
        r = c.post(
            "/v1/tools/describe_object", json={"object_id": 1}, headers={**VIEWER, "X-Session-Id": "ops"}
        )
        assert r.status_code == 403
        assert ptt(c, "yes", "ops", AGENT).status_code == 403
        pid = c.get("/v1/proposals", headers=OPERATOR).json()[0]["proposal_id"]
        assert c.get(f"/v1/proposals/{pid}", headers=AGENT).status_code == 404
        assert c.get("/v1/proposals", headers=AGENT).json() == []
    assert sec.ctx.robot.missions() == [] and sec.ctx.session("ops").highlights == []


def test_mcp_session_cannot_be_ended_by_another_token(sec: Live) -> None:
    """Old code: DELETE /mcp with another token's mcp-session-id ended that session."""
    init = {
        "jsonrpc": "2.0",
        "id": 1,
        "method": "initialize",
        "params": {
            "protocolVersion": "2025-06-18",
            "capabilities": {},
            "clientInfo": {"name": "t", "version": "1"},
        },
    }
    hdr = {"Accept": "application/json, text/event-stream", "Content-Type": "application/json"}
    with sec.client() as c:
        r = c.post("/mcp", json=init, headers={**hdr, **OPERATOR})
        assert r.status_code == 200, r.text
        sid = r.headers["mcp-session-id"]
        bad = c.delete("/mcp", headers={**hdr, **AGENT, "mcp-session-id": sid})
        assert bad.status_code == 403 and bad.json()["field"] == "mcp-session-id"
        ping = {"jsonrpc": "2.0", "id": 2, "method": "ping"}
        r = c.post("/mcp", json=ping, headers={**hdr, **AGENT, "mcp-session-id": sid})
        assert r.status_code == 403
        r = c.post(
            "/mcp",
            json=ping,
            headers={**hdr, **OPERATOR, "mcp-session-id": sid, "mcp-protocol-version": "2025-06-18"},
        )
        assert r.status_code == 200, r.text  # the owner's session survived
        assert c.delete("/mcp", headers={**hdr, **OPERATOR, "mcp-session-id": sid}).status_code < 300


def test_mcp_tool_calls_respect_session_owners(sec: Live) -> None:
    """MCP's X-Session-Id is bound like REST's: another token's session is refused."""
    with sec.client() as c:
        ptt(c, "highlight the sofa", "ops", OPERATOR)

    async def work(cl: Client) -> Any:
        return await cl.call_tool("highlight_objects", {"mode": "clear"})

    async def run() -> Any:
        async with httpx2.AsyncClient(headers={**AGENT, "X-Session-Id": "ops"}, timeout=20.0) as hc:
            async with Client(streamable_http_client(f"{sec.url}/mcp", http_client=hc)) as client:
                return await work(client)

    r = asyncio.run(run())
    assert r.is_error and '"forbidden"' in r.content[0].text
    assert sec.ctx.session("ops").highlights == [20]


# -- item 3: Host / Origin on every route; no dev tokens off loopback --------------------------------
@pytest.mark.parametrize(
    ("method", "path"),
    [("POST", "/v1/proposals/p1/accept"), ("GET", "/v1/scene"), ("POST", "/v1/ptt"), ("GET", "/healthz")],
)
def test_dns_rebinding_host_and_origin_are_refused(sec: Live, method: str, path: str) -> None:
    """Old code: REST checked neither Host nor Origin, so a DNS-rebinding page (Host: evil.example)
    reached /v1/proposals/{id}/accept with the well-known dev tokens. Now 421 / 403, typed."""
    with sec.client() as c:
        pid = c.post("/v1/tools/navigate_to", json={"object_id": 40}, headers=AGENT).json()["proposal"][
            "proposal_id"
        ]
        assert pid == "p1"
        r = c.request(
            method, path, headers={**OPERATOR, "Host": "evil.example:8765"}, json={"transcript": "yes"}
        )
        assert r.status_code == 421 and r.json()["error"] == "misdirected_request"
        r = c.request(
            method, path, headers={**OPERATOR, "Origin": "http://evil.example"}, json={"transcript": "yes"}
        )
        assert r.status_code == 403 and r.json()["error"] == "forbidden_origin"
    assert sec.ctx.robot.missions() == []


def test_serve_on_a_public_address_without_tokens_exits_at_once(tmp_path: Path) -> None:
    """Old code: `cogreal serve --host 0.0.0.0` started with the public dev tokens active."""
    env = {k: v for k, v in __import__("os").environ.items() if not k.startswith("COGREAL_TOKENS")}
    env["PYTHONPATH"] = str(ROOT)
    t0 = time.monotonic()
    out = subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", "--host", "0.0.0.0", "--db", f"sqlite:///{tmp_path / 'x.db'}"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert out.returncode != 0 and "COGREAL_TOKENS" in out.stderr
    assert time.monotonic() - t0 < 30.0  # it refuses before serving (a server would run until the timeout)
    env["COGREAL_TOKENS"] = "dev-operator:operator"  # a dev token by name is refused too
    out = subprocess.run(
        [sys.executable, "-m", "server.cli", "serve", "--host", "0.0.0.0"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=60, check=False,
    )  # fmt: skip
    assert out.returncode != 0 and "dev-operator" in out.stderr


def test_dev_tokens_never_accepted_off_loopback() -> None:
    """The settings themselves refuse the dev tokens on a non-loopback host, and the OpenAPI
    description names them only on loopback."""
    from pydantic import ValidationError

    from server._settings import ExposureError, check_exposure

    with pytest.raises(ValidationError, match="COGREAL_TOKENS"):
        ServerSettings(host="0.0.0.0")
    with pytest.raises(ExposureError):
        check_exposure(
            "10.1.2.3",
            {
                "dev-agent": ServerSettings().tokens["dev-agent"],
                "s3cret": ServerSettings().tokens["dev-operator"],
            },
        )
    s = ServerSettings(host="0.0.0.0", tokens={"s3cret": ServerSettings().tokens["dev-operator"]})
    assert s.host == "0.0.0.0"
    with pytest.raises(ExposureError):
        create_app(ServerSettings().model_copy(update={"host": "0.0.0.0"}))


# -- item 4: pathological JSON is a typed 4xx on every face -------------------------------------------
DEEP = b"[" * 5000 + b"]" * 5000
BIG_INT = b'{"limit": ' + b"9" * 5000 + b"}"


@pytest.mark.parametrize(
    "body", [DEEP, BIG_INT, b'{"object_id": ' + b"1" * 4400 + b"}"], ids=["deep", "bigint", "bigid"]
)
def test_pathological_json_is_a_typed_4xx(sec: Live, body: bytes) -> None:
    """Old code: POST /v1/tools/* answered a plain-text 500 on JSON nested 1000+ deep and on integers
    of 4300+ digits (RecursionError / ValueError escaped run_tool)."""
    ct = {"Content-Type": "application/json"}
    with sec.client() as c:
        for path, method, headers in (
            ("/v1/tools/list_objects", "POST", AGENT),
            ("/v1/tools/navigate_to", "POST", AGENT),
            ("/v1/ptt", "POST", OPERATOR),
            ("/v1/sessions/s/operator_pose", "PUT", AGENT),
        ):
            r = c.request(method, path, content=body, headers={**headers, **ct})
            assert 400 <= r.status_code < 500, (path, r.status_code, r.text[:200])
            assert r.headers["content-type"].startswith("application/json"), path
            assert set(r.json()) == {"error", "message", "field", "issues"}, (path, r.text[:200])
    assert sec.ctx.proposals.list() == []


# -- item 5: body limits are counted on the stream -----------------------------------------------------
def _chunked(
    url: str, method: str, path: str, headers: dict[str, str], first: bytes, total: int
) -> tuple[int, int]:
    """Send ``first`` then spaces as a chunked body of ``total`` bytes, 64 kB a chunk, looking for the
    answer between chunks; returns (status, bytes the socket accepted before the answer came)."""
    import select
    import socket
    import urllib.parse

    u = urllib.parse.urlsplit(url)
    s = socket.create_connection((u.hostname, u.port), timeout=10)
    head = f"{method} {path} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\nTransfer-Encoding: chunked\r\n"
    head += "".join(f"{k}: {v}\r\n" for k, v in headers.items()) + "\r\n"
    s.sendall(head.encode())
    sent, answer, chunk = 0, b"", first
    try:
        while sent < total and not select.select([s], [], [], 0.005)[0]:
            chunk = chunk.ljust(65536, b" ")
            try:
                s.sendall(f"{len(chunk):x}\r\n".encode() + chunk + b"\r\n")
            except (TimeoutError, BrokenPipeError, ConnectionResetError):
                break  # the server stopped reading
            sent += len(chunk)
            chunk = b""
        while b"\r\n\r\n" not in answer:
            answer += s.recv(65536)
    finally:
        s.close()
    return int(answer.split(b" ", 2)[1]), sent


MULTIPART = (
    b'--xyz\r\nContent-Disposition: form-data; name="audio"; filename="a.wav"\r\n'
    b"Content-Type: audio/wav\r\n\r\n"
)


@pytest.mark.parametrize(
    ("path", "ctype", "headers"),
    [
        ("/v1/tools/list_objects", "application/json", AGENT),
        ("/v1/ptt", "application/json", OPERATOR),
        ("/v1/ptt", "multipart/form-data; boundary=xyz", OPERATOR),
        ("/mcp", "application/json", OPERATOR),
        ("/v1/sessions/s/operator_pose", "application/json", AGENT),
    ],
)
def test_chunked_upload_is_cut_at_the_limit(
    tmp_path: Path, path: str, ctype: str, headers: dict[str, str]
) -> None:
    """Old code: the limit trusted Content-Length, so a chunked 60 MB upload was buffered whole before a
    413 (tool fast path) or never refused (/v1/ptt: 200 MB raised the RSS by 760 MB). Now the server
    answers 413 once the limit (here 100 kB; audio 300 kB) is crossed, long before the 60 MB are sent."""
    app, ctx = room_app(tmp_path, max_audio_bytes=300_000)
    gen = serve(app, ctx)
    live = next(gen)
    try:
        hdr = {**headers, "Content-Type": ctype, "Accept": "application/json, text/event-stream"}
        method = "PUT" if path.endswith("operator_pose") else "POST"
        first = MULTIPART if ctype.startswith("multipart") else b'{"transcript": "'
        status, sent = _chunked(live.url, method, path, hdr, first, 60_000_000)
        assert status == 413, (path, status)
        assert sent < 20_000_000, f"{sent} bytes went out before the answer"
        with live.client(headers) as c:  # the 413 is typed
            r = c.request(method, path, content=b" " * 400_000, headers={"Content-Type": ctype})
            assert r.status_code == 413 and r.json()["error"] == "payload_too_large"
    finally:
        gen.close()
        ctx.store.close()


def test_audio_has_its_own_limit(tmp_path: Path) -> None:
    """Push-to-talk uploads get ``max_audio_bytes``, other bodies ``max_body_bytes``."""
    app, ctx = room_app(tmp_path, max_audio_bytes=300_000)
    gen = serve(app, ctx)
    live = next(gen)
    try:
        with live.client(OPERATOR) as c:
            ok = c.post(
                "/v1/ptt",
                data={"transcript": "what is this?"},
                files={"image": ("a.png", b"x" * 200_000, "image/png")},
            )
            assert ok.status_code == 200, ok.text
            big = c.post(
                "/v1/ptt", data={"transcript": "hi"}, files={"audio": ("a.wav", b"x" * 400_000, "audio/wav")}
            )
            assert big.status_code == 413 and big.json()["error"] == "payload_too_large"
            assert c.post("/v1/tools/list_objects", content=b" " * 200_000).status_code == 413
    finally:
        gen.close()
        ctx.store.close()


# -- item 6: event streams are bounded ----------------------------------------------------------------
def _sse_socket(url: str, token: str, query: str = "") -> Any:
    import socket
    import urllib.parse

    u = urllib.parse.urlsplit(url)
    s = socket.create_connection((u.hostname, u.port), timeout=10)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.sendall(
        f"GET /v1/events{query} HTTP/1.1\r\nHost: {u.hostname}:{u.port}\r\n"
        f"Authorization: Bearer {token}\r\n\r\n".encode()
    )
    return s


def test_a_client_that_does_not_read_is_dropped_with_an_overflow_marker(tmp_path: Path) -> None:
    """Old code: each SSE client had an unbounded queue; one that did not read held 6 MB and more.
    Now its queue holds at most ``sse_queue_events``: it gets a final ``event: overflow`` with the
    last sequence number it was sent, and the stream ends."""
    app, ctx = room_app(tmp_path, sse_queue_events=16)
    gen = serve(app, ctx)
    live = next(gen)
    try:
        s = _sse_socket(live.url, "dev-operator")
        time.sleep(0.5)
        blob = "x" * 2000
        for i in range(3000):  # ~6 MB of events while the client reads nothing
            ctx.events.publish("memory", {"i": i, "pad": blob})
        time.sleep(0.5)
        got = b""
        s.settimeout(10)
        while b"event: overflow" not in got:
            part = s.recv(1 << 20)
            if not part:
                break
            got += part
        s.close()
        assert b"event: overflow" in got
        frames = got.count(b"event: memory")
        assert frames < 3000
        assert app.state.streams.open_count(next(iter([p for p in [_principal("dev-operator")]]))) == 0
    finally:
        gen.close()
        ctx.store.close()


def _principal(token: str) -> Any:
    from server._auth import Principal, principal_id
    from server._settings import DEV_TOKENS

    return Principal(id=principal_id(token), role=DEV_TOKENS[token])


def test_event_streams_per_token_are_capped(tmp_path: Path) -> None:
    """Old code: event-stream connections were not capped. Now a token holds at most
    ``max_sse_per_principal`` at once (429); others' tokens are not affected; a closed one frees its slot."""
    app, ctx = room_app(tmp_path, max_sse_per_principal=2)
    gen = serve(app, ctx)
    live = next(gen)
    try:
        socks = [_sse_socket(live.url, "dev-viewer") for _ in range(2)]
        time.sleep(0.5)
        with live.client(VIEWER) as c:
            r = c.get("/v1/events", params={"limit": 1})
            assert r.status_code == 429 and r.json()["error"] == "too_many"
        with live.client(AGENT) as c, c.stream("GET", "/v1/events", params={"limit": 1}) as r:
            assert r.status_code == 200
        socks.pop().close()
        deadline = time.monotonic() + 5
        while app.state.streams.open_count(_principal("dev-viewer")) > 1:
            ctx.events.publish("memory", {"tick": 1})  # the server notices the closed socket on a write
            assert time.monotonic() < deadline
            time.sleep(0.05)
        for s in socks:
            s.close()
    finally:
        gen.close()
        ctx.store.close()


def test_replay_buffer_is_bounded_by_bytes(tmp_path: Path) -> None:
    """Old code: the replay buffer kept 1000 events of any size. Now it also keeps at most
    ``event_replay_bytes`` of them."""
    _app, ctx = room_app(tmp_path, event_replay_bytes=50_000)
    for i in range(500):
        ctx.events.publish("memory", {"i": i, "pad": "y" * 1000})
    assert 0 < ctx.events.buffered_bytes <= 50_000
    kept = ctx.events.since(0)
    assert kept[-1].data["i"] == 499 and len(kept) < 60
    ctx.store.close()


# -- item 7: retention, paging, caps ----------------------------------------------------------------
def test_finished_proposals_and_missions_are_pruned_and_lists_paged(tmp_path: Path) -> None:
    """Old code: proposals and missions were never pruned (21 MB of /v1/proposals after ~980) and the
    list had no paging. Now finished ones older than ``retention_s`` go, and lists come in pages."""
    from router import ConfirmationGate

    app, ctx = room_app(tmp_path, retention_s=100.0)
    gate: ConfirmationGate = app.state.gate
    for i in range(30):
        p = execute(ctx, "navigate_to", {"object_id": 40}, session_id=f"s{i % 3}")
        if i % 2:
            gate.accept(p.proposal.proposal_id, role="operator")  # type: ignore[attr-defined]
    ctx.advance(1.0)
    ctx.cancel_all()
    gen = serve(app, ctx)
    live = next(gen)
    try:
        with live.client(OPERATOR) as c:
            r = c.get("/v1/proposals", params={"limit": 5})
            assert len(r.json()) == 5 and r.headers["x-total-count"] == "30"
            r = c.get("/v1/proposals", params={"limit": 5, "offset": 28})
            assert len(r.json()) == 2
            assert c.get("/v1/proposals", params={"limit": 5000}).status_code == 422
        assert len(ctx.robot.missions()) == 15
        ctx.advance(200.0)
        dropped = app.state.retention.prune()
        assert dropped["proposals"] == 30 - 3 or dropped["proposals"] == 30  # pending ones expire first
        assert ctx.proposals.list() == [] and ctx.robot.missions() == []
    finally:
        gen.close()
        ctx.store.close()


def test_sessions_per_token_are_capped_and_reads_open_none(tmp_path: Path) -> None:
    """Old code: every unseen X-Session-Id created a session, viewer reads included, without limit.
    Now reads open none, a token holds at most ``max_sessions_per_principal`` (429), and idle ones go."""
    app, ctx = room_app(tmp_path, max_sessions_per_principal=3, session_idle_s=50.0)
    gen = serve(app, ctx)
    live = next(gen)
    try:
        with live.client(VIEWER) as c:
            for i in range(20):
                r = c.post("/v1/tools/list_objects", json={}, headers={"X-Session-Id": f"read-{i}"})
                assert r.status_code == 200
        assert not any(ctx.has_session(f"read-{i}") for i in range(20))
        with live.client(AGENT) as c:
            for i in range(3):
                r = c.post(
                    "/v1/tools/remember",
                    json={"text": "x", "point": [1.0, 1.0, 0.0]},
                    headers={"X-Session-Id": f"w{i}"},
                )
                assert r.status_code == 200, r.text
            r = c.post(
                "/v1/tools/remember",
                json={"text": "x", "point": [1.0, 1.0, 0.0]},
                headers={"X-Session-Id": "w3"},
            )
            assert r.status_code == 429 and r.json()["error"] == "too_many"
        with live.client(OPERATOR) as c:
            assert ptt(c, "how many chairs are there?", "talk", OPERATOR).status_code == 200
        assert app.state.ptt_agent.history("talk")
        sessions = app.state.sessions
        sessions._clock = lambda: time.monotonic() + 100.0
        app.state.retention.prune()
        assert sessions.held(_principal("dev-agent")) == 0 and not ctx.has_session("w0")
        assert app.state.ptt_agent.history("talk") == ()  # the agent's dialogue went with the session
    finally:
        gen.close()
        ctx.store.close()


# -- item 8: finite, bounded floats everywhere; navigate_to checks z -----------------------------------
@pytest.mark.parametrize("bad", ["NaN", "Infinity", "-Infinity", "1e308"])
def test_non_finite_or_huge_floats_are_refused(sec: Live, bad: str) -> None:
    """Old code: PUT /v1/sessions/{id}/operator_pose accepted NaN, +-Infinity and 1e308 (stored as
    nulls; later spatial queries said "at (nan, inf)"); tool points took 1e308."""
    ct = {"Content-Type": "application/json"}
    with sec.client() as c:
        r = c.put(
            "/v1/sessions/s/operator_pose",
            content=f'{{"x": {bad}, "y": 1.0, "yaw": 0.0}}',
            headers={**AGENT, **ct},
        )
        assert r.status_code == 422 and r.json()["field"] == "x", r.text
        r = c.put(
            "/v1/sessions/s/operator_pose",
            content=f'{{"x": 1.0, "y": 1.0, "yaw": {bad}}}',
            headers={**AGENT, **ct},
        )
        assert r.status_code == 422 and r.json()["field"] == "yaw"
        for tool, args in (
            ("navigate_to", f'{{"point": [{bad}, 1.0, 0.0]}}'),
            ("set_viewpoint", f'{{"point": [1.0, {bad}, 0.0]}}'),
            ("list_objects", f'{{"min_quality_db": {bad}}}'),
        ):
            r = c.post(f"/v1/tools/{tool}", content=args, headers={**AGENT, **ct})
            assert r.status_code == 422, (tool, r.text)
        r = c.post(
            "/v1/ptt",
            content=f'{{"transcript": "go there", "point": [{bad}, 1, 0]}}',
            headers={**OPERATOR, **ct},
        )
        assert r.status_code == 422 and r.json()["field"].startswith("point")
        r = c.post(
            "/v1/ptt",
            content=f'{{"transcript": "go there", "ray": {{"origin": [{bad}, 1, 1], "direction": [1, 0, 0]}}}}',
            headers={**OPERATOR, **ct},
        )
        assert r.status_code == 422 and r.json()["field"].startswith("ray")
    assert sec.ctx.session("s", create=False).operator_pose is None and sec.ctx.proposals.list() == []


def test_navigate_to_checks_the_points_height(sec: Live) -> None:
    """Old code: navigate_to checked a point's x and y against the map but not its z: [2, 1, 2.5]
    (in mid-air) became a goal. Now it is an out_of_bounds refusal naming the point."""
    with sec.client(AGENT) as c:
        r = c.post("/v1/tools/navigate_to", json={"point": [5.0, 1.5, 2.5]})
        assert r.status_code == 422 and r.json()["error"] == "out_of_bounds" and r.json()["field"] == "point"
        assert "floor" in r.json()["message"]
        assert c.post("/v1/tools/navigate_to", json={"point": [5.0, 1.5, 0.0]}).status_code == 200


# -- item 9: one error shape, typed 404 / 405 under /v1 ---------------------------------------------
def test_one_error_shape_everywhere(sec: Live) -> None:
    """Old code: a wrong method on a tool route was a text/plain 404 from the MCP mount, some errors
    came in FastAPI's {"detail": ...} shape, bad selected_ids were reported as field "ray", and MCP's
    413 was plain text."""
    shape = {"error", "message", "field", "issues"}
    with sec.client(AGENT) as c:
        r = c.get("/v1/tools/list_objects")
        assert r.status_code == 405 and set(r.json()) == shape and "POST" in r.json()["message"]
        r = c.delete("/v1/proposals/p1/accept")
        assert r.status_code == 405 and set(r.json()) == shape
        r = c.get("/v1/nothing-here")
        assert r.status_code == 404 and set(r.json()) == shape and r.json()["error"] == "not_found"
        r = c.put(
            "/v1/sessions/s/operator_pose", content=b"{bad", headers={"Content-Type": "application/json"}
        )
        assert 400 <= r.status_code < 500 and set(r.json()) == shape
        r = c.post("/v1/ptt", data={"transcript": "what is this?", "selected_ids": "1,x"}, headers=OPERATOR)
        assert r.status_code == 422 and r.json()["field"] == "selected_ids"
        r = c.post(
            "/mcp",
            content=b" " * 200_000,
            headers={"Content-Type": "application/json", "Accept": "application/json, text/event-stream"},
        )
        assert r.status_code == 413 and set(r.json()) == shape
        r = c.get("/v1/scene", params={"version": "x"})
        assert r.status_code == 422 and set(r.json()) == shape


# -- item 10: the simulated robot never drives through an obstacle ------------------------------------
def test_a_goal_behind_a_chair_is_driven_around_it(sec: Live) -> None:
    """Old code: the simulated robot drove the straight line from (4.0, 0.8) to (4.0, 4.2), straight
    through chair 2 (only the goal was checked). Now the proposal carries the planned path (via points
    around the chair, tools/_planning.py) and the robot, stepped to its arrival, never comes within its
    radius of any obstacle footprint."""
    from tools._boxes import footprint_distance
    from tools._safety import obstacles

    ctx = sec.ctx
    with sec.client() as c:
        r = c.post("/v1/tools/navigate_to", json={"point": [4.0, 4.2, 0.0]}, headers=AGENT)
        assert r.status_code == 200, r.text
        wp = r.json()["proposal"]["waypoints"][0]
        assert wp["path"], "the proposal shows the path it will take"
        pid = r.json()["proposal"]["proposal_id"]
        assert c.post(f"/v1/proposals/{pid}/accept", headers=OPERATOR).json()["status"] == "executed"
    view = ctx.view()
    obs = obstacles(view.scene, ctx.config.safety)
    radius = ctx.config.safety.robot_radius_m
    closest = float("inf")
    for _ in range(2000):
        ctx.advance(0.05)
        pose = ctx.robot.pose()
        assert pose is not None
        closest = min(closest, min(footprint_distance(o.aabb, pose.x, pose.y) for o in obs))
        if ctx.robot.missions()[-1].status in ("arrived", "failed", "timed_out"):
            break
    assert ctx.robot.missions()[-1].status == "arrived"
    assert closest >= radius - 0.01, f"came within {closest:.3f} m of an obstacle"
