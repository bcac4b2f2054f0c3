"""`cogreal mcp` over stdio (driven by the SDK's client) and `cogreal serve` settings."""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
from pathlib import Path
from typing import Any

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
