"""Property-based API test: schemathesis generates requests from the OpenAPI spec (bounded
examples) against a real uvicorn; no request may produce a 5xx (the VLM route's 503 'not
configured' is a documented typed answer and is excluded from that check)."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
import uvicorn
from hypothesis import HealthCheck, given, settings
from server_fixture import OPERATOR, free_port, make_app


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory: pytest.TempPathFactory) -> Iterator[schemathesis.BaseSchema]:
    app, ctx = make_app(Path(tmp_path_factory.mktemp("st")))
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    while not server.started:
        time.sleep(0.02)
    try:
        yield schemathesis.openapi.from_url(f"http://127.0.0.1:{port}/openapi.json")
    finally:
        server.should_exit = True
        th.join(10)
        ctx.store.close()


CALLS: list[tuple[str, int]] = []


def _check(case: schemathesis.Case) -> None:
    response = case.call(headers=OPERATOR, timeout=10)
    CALLS.append((case.path, response.status_code))
    if case.path == "/v1/tools/answer_visual_question" and response.status_code == 503:
        assert response.json()["error"] == "vlm_not_configured"
        return
    assert response.status_code < 500, (
        f"{case.method} {case.path} -> {response.status_code}: {response.text[:300]}"
    )
    if response.status_code >= 400:
        body = response.json()
        assert "error" in body and "message" in body, body


def test_no_server_errors(api_schema: schemathesis.BaseSchema) -> None:
    ops = [r.ok() for r in api_schema.get_all_operations()]
    ops = [op for op in ops if op.path != "/v1/events"]  # an endless stream
    assert len(ops) >= 25
    for op in ops:

        @given(case=op.as_strategy())
        @settings(
            max_examples=10,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            derandomize=True,
            database=None,
        )
        def run(case: schemathesis.Case) -> None:
            _check(case)

        run()
    assert len(CALLS) >= 3 * len(ops)
    assert {p for p, _ in CALLS} == {op.path for op in ops}
    assert any(code == 200 for _, code in CALLS) and any(400 <= code < 500 for _, code in CALLS)
