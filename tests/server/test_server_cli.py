"""`cogreal mcp` over stdio (driven by the SDK's client) and `cogreal serve` settings."""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import mcp_types as mt
import pytest
from mcp import Client, StdioServerParameters
from scene_fixture import publish

from scene_model import open_store
from server import Role, ServerSettings, serve_cli

ROOT = Path(__file__).resolve().parents[2]


def test_cogreal_mcp_stdio(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'stdio.db'}"
    store = open_store(url)
    publish(store, 2)
    store.close()
    params = StdioServerParameters(
        command=sys.executable,
        args=["-m", "server.cli", "mcp", "--db", url, "--role", "viewer", "--no-embeddings"],
        cwd=str(ROOT),
    )

    async def work() -> dict[str, Any]:
        async with Client(params) as c:
            listed = await c.list_tools()
            ok = await c.call_tool("describe_object", {"object_id": 9})
            denied = await c.call_tool("navigate_to", {"object_id": 1})
            return {"names": [t.name for t in listed.tools], "ok": ok, "denied": denied}

    r = asyncio.run(asyncio.wait_for(work(), 60))
    assert "navigate_to" in r["names"] and len(r["names"]) == 16
    assert r["ok"].structured_content["ref"]["resolved_id"] == 3
    assert r["denied"].is_error and json.loads(r["denied"].content[0].text)["error"] == "forbidden"


def test_serve_settings_from_args(monkeypatch: Any) -> None:
    monkeypatch.setenv("COGREAL_TOKENS", "s3cret:operator, look:viewer")
    p = argparse.ArgumentParser()
    serve_cli.add_arguments(p)
    args = p.parse_args(
        ["--db", "sqlite:///x.db", "--port", "9000", "--vlm-url", "http://127.0.0.1:1/v1", "--no-embeddings"]
    )
    s = serve_cli.settings_from_args(args)
    assert isinstance(s, ServerSettings)
    assert (s.db_url, s.port, s.host) == ("sqlite:///x.db", 9000, "127.0.0.1")
    assert s.tokens == {"s3cret": Role.OPERATOR, "look": Role.VIEWER}
    assert s.tools.vlm.url == "http://127.0.0.1:1/v1" and not s.tools.search.embeddings


# -- who a stdio process is (server/_stdio_role.py) ----------------------------------------------------
def test_stdio_operator_is_refused_without_a_configured_operator_token() -> None:
    from server._stdio_role import StdioRoleError, stdio_role

    table = {"COGREAL_TOKENS": "op-s3cret:operator,ag-s3cret:agent,vw-s3cret:viewer"}
    # agent / viewer only propose: the flag is enough
    assert stdio_role(Role.AGENT, {}) == (Role.AGENT, "stdio")
    assert stdio_role(Role.VIEWER, {}) == (Role.VIEWER, "stdio")
    role, principal = stdio_role(Role.OPERATOR, {**table, "COGREAL_MCP_TOKEN": "op-s3cret"})
    assert role is Role.OPERATOR and principal.startswith("tok-") and "s3cret" not in principal
    assert stdio_role(Role.AGENT, {**table, "COGREAL_MCP_TOKEN": "op-s3cret"})[0] is Role.AGENT  # lower: fine
    refused = {
        "no token": (Role.OPERATOR, {**table}),
        "dev token": (Role.OPERATOR, {**table, "COGREAL_MCP_TOKEN": "dev-operator"}),
        "dev token, no table": (Role.OPERATOR, {"COGREAL_MCP_TOKEN": "dev-operator"}),
        "unknown token": (Role.OPERATOR, {**table, "COGREAL_MCP_TOKEN": "guess"}),
        "no table": (Role.OPERATOR, {"COGREAL_MCP_TOKEN": "op-s3cret"}),
        "agent token": (Role.OPERATOR, {**table, "COGREAL_MCP_TOKEN": "ag-s3cret"}),
        "viewer token as agent": (Role.AGENT, {**table, "COGREAL_MCP_TOKEN": "vw-s3cret"}),
        "bad table": (Role.OPERATOR, {"COGREAL_TOKENS": "x:root", "COGREAL_MCP_TOKEN": "x"}),
    }
    fields = {}
    for case, (want, env) in refused.items():
        with pytest.raises(StdioRoleError) as info:
            stdio_role(want, env)
        fields[case] = info.value.field
    assert fields["viewer token as agent"] == "role" and fields["bad table"] == "COGREAL_TOKENS"
    assert fields["no token"] == fields["dev token"] == fields["unknown token"] == "COGREAL_MCP_TOKEN"


def test_cogreal_mcp_operator_without_token_exits_before_opening_the_store(tmp_path: Path) -> None:
    db = tmp_path / "never.db"
    env = {k: v for k, v in os.environ.items() if k not in ("COGREAL_MCP_TOKEN", "COGREAL_TOKENS")}
    r = subprocess.run(
        [sys.executable, "-m", "server.cli", "mcp", "--db", f"sqlite:///{db}", "--role", "operator"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert r.returncode == 2 and "COGREAL_MCP_TOKEN" in r.stderr and "refused" in r.stderr
    assert not db.exists()  # nothing was opened, nothing was served


def test_cogreal_mcp_stdio_operator_with_token_releases_once(tmp_path: Path) -> None:
    """The explicit flag + an operator token from the environment: an accepted elicitation sends one
    mission; a second stdio process with an agent token accepting the same kind of goal is forbidden."""
    url = f"sqlite:///{tmp_path / 'op.db'}"
    store = open_store(url)
    publish(store, 2)
    store.close()
    env = {**os.environ, "COGREAL_TOKENS": "op-s3cret:operator,ag-s3cret:agent"}

    async def accept(context: Any, params: Any) -> mt.ElicitResult:
        return mt.ElicitResult(action="accept", content={"confirm": True})

    async def one(role: str, token: str) -> Any:
        params = StdioServerParameters(
            command=sys.executable, cwd=str(ROOT), env={**env, "COGREAL_MCP_TOKEN": token},
            args=["-m", "server.cli", "mcp", "--db", url, "--role", role, "--no-embeddings"],
        )  # fmt: skip
        async with Client(params, mode="legacy", elicitation_callback=accept) as c:
            return await c.call_tool("navigate_to", {"object_id": 1})

    op = asyncio.run(asyncio.wait_for(one("operator", "op-s3cret"), 90))
    ag = asyncio.run(asyncio.wait_for(one("agent", "ag-s3cret"), 90))
    assert not op.is_error and op.structured_content["proposal"]["status"] == "accepted"
    assert op.structured_content["proposal"]["mission_id"]
    assert ag.is_error and json.loads(ag.content[0].text)["error"] == "forbidden"
