"""A map that is not localized, over real HTTP on loopback: robot tool calls answer a typed 409
``not_localized`` naming the state (REST and MCP), and accepting a proposal staged before the outage is
refused with that policy and reason (409, the proposal declined, no goal sent)."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import httpx2
from mcp import Client
from mcp.client.streamable_http import streamable_http_client
from scene_fixture import scene
from server_fixture import AGENT, OPERATOR, Live

from scene_model import MapperStats


def _lose_localization(live: Live) -> None:
    lost = MapperStats(frames=10, pose_source="none", localized=False, localization_state="not_localized")
    live.ctx.store.publish(scene(3).model_copy(update={"version": 3, "mapper": lost}))


def test_not_localized_is_refused_with_the_reason(live: Live) -> None:
    with live.client(AGENT) as agent, live.client(OPERATOR) as op:
        staged = agent.post("/v1/tools/navigate_to", json={"object_id": 1}).json()
        pid = staged["proposal"]["proposal_id"]
        _lose_localization(live)
        r = agent.post("/v1/tools/navigate_to", json={"object_id": 4})
        body = r.json()
        assert r.status_code == 409 and body["error"] == "not_localized"
        assert "not localized" in body["message"] and "not_localized" in body["message"]
        r = op.post(f"/v1/proposals/{pid}/accept")
        out = r.json()
        assert r.status_code == 409 and out["status"] == "refused" and out["clarify"] is None
        assert out["refuse"]["policy"] == "not_localized" and "not localized" in out["refuse"]["reason"]
        assert agent.get(f"/v1/proposals/{pid}").json()["status"] == "declined"
        assert live.ctx.robot.missions() == []
        assert agent.post("/v1/tools/list_objects", json={}).status_code == 200  # reads still work


def test_mcp_robot_tool_is_refused_while_not_localized(live: Live) -> None:
    _lose_localization(live)

    async def work() -> Any:
        async with httpx2.AsyncClient(headers=AGENT, timeout=20.0) as hc:
            async with Client(streamable_http_client(f"{live.url}/mcp", http_client=hc)) as c:
                return await c.call_tool("navigate_to", {"object_id": 1})

    r = asyncio.run(work())
    body = json.loads(r.content[0].text)
    assert r.is_error and body["error"] == "not_localized" and "not localized" in body["message"]
    assert live.ctx.proposals.list() == [] and live.ctx.robot.missions() == []
