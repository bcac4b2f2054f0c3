"""Property-based API test: schemathesis generates requests from the OpenAPI spec (bounded
examples) against a real uvicorn; no request may produce a 5xx (the VLM route's 503 'not
configured' is a documented typed answer and is excluded from that check)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from live_http import serve_in_thread
from server_fixture import OPERATOR, make_app


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory: pytest.TempPathFactory) -> Iterator[schemathesis.BaseSchema]:
    app, ctx = make_app(Path(tmp_path_factory.mktemp("st")))
    try:
        with serve_in_thread(app) as url:
            yield schemathesis.openapi.from_url(f"{url}/openapi.json")
    finally:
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
