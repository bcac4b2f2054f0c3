"""The official MCP conformance suite (npm ``@modelcontextprotocol/conformance`` 0.1.10, pinned in
tests/server/conformance/package-lock.json, installed by ``make setup``) against a live ``cogreal serve``.

The suite's client sends no bearer token, so it talks to a loopback proxy (tests/server/mcp_proxy.py)
that adds one and maps the suite's fixture names onto the server's real ones; the server itself keeps
every check. The scenarios that need the suite's own fixture tools, resources or prompts are listed in
``NOT_APPLICABLE`` (and in docs/tools.md with the reason); every other one must pass."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
from live_http import free_port, serve_in_thread
from mcp_proxy import make_proxy
from scene_fixture import publish

from scene_model import open_store

ROOT = Path(__file__).parents[2]
SUITE = Path(__file__).parent / "conformance" / "node_modules" / ".bin" / "conformance"
REQUIRED = {
    "server-initialize", "ping", "tools-list", "tools-call-simple-text", "tools-call-error",
    "server-sse-multiple-streams", "resources-list", "resources-subscribe", "resources-unsubscribe",
    "prompts-list", "logging-set-level", "completion-complete",
}  # fmt: skip
# scenario -> the suite fixture it needs (a domain server does not have it)
NOT_APPLICABLE = {
    "tools-call-image": "fixture tool test_image_content",
    "tools-call-audio": "fixture tool test_audio_content",
    "tools-call-embedded-resource": "fixture tool test_embedded_resource",
    "tools-call-mixed-content": "fixture tool test_multiple_content_types",
    "tools-call-with-progress": "fixture tool test_tool_with_progress",
    "tools-call-sampling": "fixture tool test_sampling",
    "resources-read-text": "fixture resource test://static-text",
    "resources-read-binary": "fixture resource test://static-binary",
    "resources-templates-read": "fixture template test://template/{id}/data",
    "prompts-get-simple": "fixture prompt test_simple_prompt",
    "prompts-get-with-args": "fixture prompt test_prompt_with_arguments",
    "prompts-get-embedded-resource": "fixture prompt test_prompt_with_embedded_resource",
    "prompts-get-with-image": "fixture prompt test_prompt_with_image",
}


@pytest.fixture
def served(tmp_path: Path) -> Iterator[str]:
    """``cogreal serve`` on a fixture store, behind the token-adding proxy; yields the proxy's /mcp URL."""
    db = f"sqlite:///{tmp_path / 'conf.db'}"
    store = open_store(db)
    publish(store, 2)
    store.close()
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "server.cli", "serve", "--db", db, "--port", str(port), "--no-embeddings"]
    log = (tmp_path / "serve.log").open("wb")
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    proxy = serve_in_thread(make_proxy(f"http://127.0.0.1:{port}", "dev-agent"), loop="asyncio")
    try:
        deadline = time.monotonic() + 60
        while True:
            assert proc.poll() is None, (tmp_path / "serve.log").read_text()[-2000:]
            try:
                if httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "cogreal serve did not come up"
            time.sleep(0.2)
        with proxy as proxy_url:
            yield f"{proxy_url}/mcp"
    finally:
        proc.terminate()
        proc.wait(10)
        log.close()


def run_suite(url: str, out: Path) -> dict[str, list[dict[str, object]]]:
    """Run the whole active server suite; scenario -> its checks."""
    proc = subprocess.run([str(SUITE), "server", "--url", url, "-o", str(out)],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    results: dict[str, list[dict[str, object]]] = {}
    for d in out.iterdir():
        name = re.split(r"-\d{4}-\d{2}-\d{2}T", d.name.removeprefix("server-"))[0]
        results[name] = json.loads((d / "checks.json").read_text())
    assert results, proc.stdout[-3000:] + proc.stderr[-3000:]
    return results


@pytest.mark.skipif(
    shutil.which("node") is None, reason="Node.js is not installed (the suite runs on Node 20)"
)
def test_official_conformance_suite(served: str, tmp_path: Path) -> None:
    assert SUITE.exists(), "the conformance suite is not installed: run `make setup`"
    results = run_suite(served, tmp_path / "out")
    status = {n: {str(c["status"]) for c in checks} for n, checks in results.items()}
    passed = {n for n, s in status.items() if s and s <= {"SUCCESS", "INFO", "WARNING"} and "SUCCESS" in s}
    assert REQUIRED <= passed, {n: results.get(n) for n in REQUIRED - passed}
    # every scenario that applies to a domain server passes; the rest are listed with their reason
    assert set(results) - passed <= set(NOT_APPLICABLE), sorted(set(results) - passed - set(NOT_APPLICABLE))
    assert set(results) >= REQUIRED | set(NOT_APPLICABLE)
