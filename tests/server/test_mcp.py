"""MCP over streamable HTTP, driven by the official SDK's own client against a real uvicorn."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import httpx
import httpx2
from mcp import Client
from mcp.client.streamable_http import streamable_http_client
from server_fixture import AGENT, VIEWER, Live

import tools


async def _session(url: str, headers: dict[str, str], work: Any) -> Any:
    async with httpx2.AsyncClient(headers=headers, timeout=20.0) as hc:
        async with Client(streamable_http_client(f"{url}/mcp", http_client=hc)) as client:
            return await work(client)


def test_mcp_lists_the_registry_and_calls_tools(live: Live) -> None:
    async def work(c: Client) -> dict[str, Any]:
        listed = await c.list_tools()
        out: dict[str, Any] = {"tools": {t.name: t for t in listed.tools}}
        out["list"] = await c.call_tool("list_objects", {"label": "chair"})
        out["describe"] = await c.call_tool("describe_object", {"object_id": 9})
        out["spatial"] = await c.call_tool("spatial_query", {"relation": "on", "target_id": 1})
        out["nav"] = await c.call_tool("navigate_to", {"object_id": 1})
        out["bad"] = await c.call_tool("describe_object", {"object_id": "x"})
        out["unknown"] = await c.call_tool("describe_object", {"object_id": 99})
        out["outside"] = await c.call_tool("navigate_to", {"point": [50.0, 0.0, 0.0]})
        return out

    r = asyncio.run(_session(live.url, AGENT, work))
    reg = tools.get_registry()
    assert list(r["tools"]) == list(reg)
    nav = r["tools"]["navigate_to"]
    assert nav.input_schema == reg["navigate_to"].input_schema()
    assert nav.output_schema == reg["navigate_to"].output_schema()
    assert nav.annotations.destructive_hint and not nav.annotations.read_only_hint
    assert r["tools"]["list_objects"].annotations.read_only_hint
    assert [o["id"] for o in r["list"].structured_content["objects"]] == [3, 4]
    assert r["describe"].structured_content["ref"]["via_merge"] is True
    assert [h["object"]["id"] for h in r["spatial"].structured_content["results"]] == [2]
    prop = r["nav"].structured_content
    assert not r["nav"].is_error and prop["requires_confirmation"] and prop["proposal"]["status"] == "pending"
    assert live.ctx.robot.missions() == []  # MCP proposes; it cannot accept
    for key, code in (
        ("bad", "invalid_arguments"),
        ("unknown", "unknown_object"),
        ("outside", "out_of_bounds"),
    ):
        assert r[key].is_error, key
        assert json.loads(r[key].content[0].text)["error"] == code


def test_mcp_roles_token_and_origin(live: Live) -> None:
    async def work(c: Client) -> Any:
        return await c.call_tool("remember", {"text": "x", "object_id": 1})

    r = asyncio.run(_session(live.url, VIEWER, work))
    assert r.is_error and json.loads(r.content[0].text)["error"] == "forbidden"
    init = {"jsonrpc": "2.0", "id": 1, "method": "initialize", "params": {}}
    hdr = {"Accept": "application/json, text/event-stream", "Content-Type": "application/json"}
    with httpx.Client(base_url=live.url) as c:
        assert c.post("/mcp", json=init, headers=hdr).status_code == 401
        evil = c.post("/mcp", json=init, headers={**hdr, **AGENT, "Origin": "http://evil.example"})
        assert evil.status_code in (400, 403)
