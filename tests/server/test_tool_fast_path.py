"""The plain-ASGI tool path answers exactly as the FastAPI tool routes it sits in front of."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient
from server_fixture import AGENT, VIEWER, make_app

from server._routes_tools import ToolFastPath

LONG_SESSION = {**AGENT, "X-Session-Id": "s" * 201}
JSON_CT = {"Content-Type": "application/json"}

REQUESTS: list[tuple[str, dict[str, str], Any]] = [
    ("list_objects", AGENT, {"limit": 3, "sort_by": "distance", "reference": "robot"}),
    ("list_objects", AGENT, None),
    ("find_objects", VIEWER, {"query": "chiar", "limit": 2}),
    ("describe_object", AGENT, {"object_id": 3}),
    ("describe_object", AGENT, {"object_id": 10}),  # absorbed / removed: typed error
    ("describe_object", AGENT, {"object_id": 999}),
    ("describe_object", AGENT, {"object_id": "three"}),
    ("list_objects", AGENT, {"limit": 3, "bogus": 1}),
    ("list_objects", {}, {"limit": 3}),
    ("list_objects", {"Authorization": "Bearer nope"}, {}),
    ("list_objects", {"Authorization": "Basic abc"}, {}),
    ("navigate_to", VIEWER, {"object_id": 3}),
    ("navigate_to", AGENT, {"point": [30.0, 1.0, 0.0]}),
    ("list_objects", AGENT, b"{not json"),
    ("list_objects", AGENT, [1, 2]),
    ("list_objects", LONG_SESSION, {}),
    ("remember", AGENT, {"text": "x" * 200_000, "object_id": 1}),
    ("answer_visual_question", AGENT, {"question": "what colour?"}),
    ("mission_status", {**AGENT, "X-Session-Id": "other"}, {}),
]


def _answers(client: TestClient) -> list[tuple[int, Any, str | None, str | None]]:
    out = []
    for name, headers, body in REQUESTS:
        content = body if isinstance(body, bytes) else None if body is None else json.dumps(body).encode()
        r = client.post(f"/v1/tools/{name}", content=content, headers={**headers, **JSON_CT})
        out.append(
            (r.status_code, r.json(), r.headers.get("content-type"), r.headers.get("www-authenticate"))
        )
    return out


def test_fast_path_answers_as_the_routes(tmp_path: Path) -> None:
    (tmp_path / "fast").mkdir()
    (tmp_path / "slow").mkdir()
    fast_app, _ = make_app(tmp_path / "fast")
    slow_app, _ = make_app(tmp_path / "slow")
    assert any(m.cls is ToolFastPath for m in fast_app.user_middleware)
    slow_app.user_middleware = [m for m in slow_app.user_middleware if m.cls is not ToolFastPath]
    base = "http://127.0.0.1:8765"  # an allowed Host
    with TestClient(fast_app, base_url=base) as fast, TestClient(slow_app, base_url=base) as slow:
        got, want = _answers(fast), _answers(slow)
    for req, g, w in zip(REQUESTS, got, want, strict=True):
        assert g == w, req[:2]
    statuses = [s for s, _, _, _ in got]
    assert statuses.count(200) >= 5 and {400, 401, 403, 404, 409, 413, 422, 503} <= set(statuses)
