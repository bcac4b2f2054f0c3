"""Answers to an elicitation on the wire (raw JSON-RPC over streamable HTTP, so the test can do what
the SDK's client never does): an answer posted with another principal's token is refused with the
typed 403 and releases nothing; a second answer to the same elicitation (accept twice, or decline
after accept) changes nothing; exactly one mission goes out."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import httpx
from server_fixture import AGENT, OPERATOR, Live

ACCEPT = {"action": "accept", "content": {"confirm": True}}


def _init(elicitation: bool) -> dict[str, Any]:
    caps: dict[str, Any] = {"elicitation": {}} if elicitation else {}
    return {"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {
        "protocolVersion": "2025-11-25", "capabilities": caps, "clientInfo": {"name": "raw", "version": "0"}}}  # fmt: skip


async def _open(c: httpx.AsyncClient, token: dict[str, str]) -> dict[str, str]:
    hdr = {"Accept": "application/json, text/event-stream", **token}
    r = await c.post("/mcp", json=_init(True), headers=hdr)
    assert r.status_code == 200, r.text
    hdr = {**hdr, "mcp-session-id": r.headers["mcp-session-id"], "mcp-protocol-version": "2025-11-25"}
    await c.post("/mcp", json={"jsonrpc": "2.0", "method": "notifications/initialized"}, headers=hdr)
    return hdr


async def _navigate(
    live: Live, answers: list[tuple[dict[str, str] | None, dict[str, Any]]]
) -> tuple[dict[str, Any], list[int], list[Any]]:
    """Call navigate_to as the operator; when the elicitation arrives, post each answer in turn (with
    the operator's session id; ``None`` token: the operator's own). Returns the call's result, the HTTP
    status of each posted answer and its body."""
    statuses: list[int] = []
    bodies: list[Any] = []
    async with httpx.AsyncClient(base_url=live.url, timeout=30) as c:
        hdr = await _open(c, OPERATOR)
        call = {"jsonrpc": "2.0", "id": 2, "method": "tools/call",
                "params": {"name": "navigate_to", "arguments": {"object_id": 1}}}  # fmt: skip
        async with c.stream("POST", "/mcp", json=call, headers=hdr) as resp:
            async for line in resp.aiter_lines():
                if not line.startswith("data:") or not line[5:].strip():
                    continue
                msg = json.loads(line[5:])
                if msg.get("method") == "elicitation/create":
                    for token, result in answers:
                        h = hdr if token is None else {**hdr, **token}
                        reply = {"jsonrpc": "2.0", "id": msg["id"], "result": result}
                        r = await c.post("/mcp", json=reply, headers=h)
                        statuses.append(r.status_code)
                        bodies.append(r.json() if r.content else None)
                elif msg.get("id") == 2:
                    return msg, statuses, bodies
    raise AssertionError("no tools/call result")


def test_an_answer_from_another_principal_is_refused_and_moves_nothing(live: Live) -> None:
    """The agent posts 'accept' into the operator's session: 403 forbidden (the session is the
    operator's), nothing is released; the operator's own decline then decides."""
    decline = {"action": "decline"}
    msg, statuses, bodies = asyncio.run(_navigate(live, [(AGENT, ACCEPT), (None, decline)]))
    assert statuses[0] == 403 and bodies[0]["error"] == "forbidden"
    assert live.ctx.robot.missions() == []
    (p,) = live.ctx.proposals.list()
    assert p.status == "declined" and p.mission_id is None
    assert "Declined" in msg["result"]["content"][1]["text"]


def test_a_second_answer_to_the_same_elicitation_changes_nothing(live: Live) -> None:
    """accept, accept again, then decline: one mission, the proposal stays accepted."""
    msg, statuses, _ = asyncio.run(
        _navigate(live, [(None, ACCEPT), (None, ACCEPT), (None, {"action": "decline"})])
    )
    assert all(s < 400 for s in statuses), statuses  # a JSON-RPC response cannot be answered; it is dropped
    structured = msg["result"]["structuredContent"]
    assert structured["proposal"]["status"] == "accepted"
    (mission,) = live.ctx.robot.missions()
    assert mission.mission_id == structured["proposal"]["mission_id"]
    (p,) = live.ctx.proposals.list()
    assert p.status == "accepted"
