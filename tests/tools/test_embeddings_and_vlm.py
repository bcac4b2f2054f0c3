"""find_objects with the real MiniLM embeddings; answer_visual_question against a real loopback
HTTP server speaking the OpenAI chat-completions protocol."""

from __future__ import annotations

import base64
from collections.abc import Iterator
from typing import Any

import pytest
from fastapi import FastAPI, Request
from live_http import serve_in_thread

from scene_model import SceneStore
from tools import SearchConfig, ToolConfig, ToolContext, VLMConfig, VLMError, execute
from tools._search import Embedder, SearchIndex, search, search_fast, search_reference


@pytest.mark.slow
def test_embeddings_find_what_words_do_not(room_store: SceneStore) -> None:
    ctx = ToolContext(room_store, ToolConfig(search=SearchConfig(embeddings=True)))
    r = execute(ctx, "find_objects", {"query": "illumination", "limit": 3})
    top = r.matches[0]  # type: ignore[attr-defined]
    assert top.object.label == "lamp"
    assert any("embedding" in w for w in top.why)
    # Fast path (batched, cached label embeddings) == slow reference (one text at a time, cosine).
    import numpy as np

    model = Embedder.model()
    ref_q = model.encode("illumination", normalize_embeddings=True)
    ref_l = model.encode("lamp", normalize_embeddings=True)
    fast = Embedder.encode(["lamp"])[0] @ Embedder.encode(["illumination"])[0]
    assert float(fast) == pytest.approx(
        float(np.dot(ref_q, ref_l)) / float(np.linalg.norm(ref_q) * np.linalg.norm(ref_l)), abs=1e-5
    )
    ranked = search(
        "illumination", ctx.view().active, {}, use_embeddings=False, min_embedding=0.45, min_fuzzy=80
    )
    assert all(o.label != "lamp" for o, _, _ in ranked)  # words alone do not find it


@pytest.mark.slow
@pytest.mark.parametrize("limit", [None, 5])
def test_search_index_with_embeddings_matches_reference(limit: int | None) -> None:
    from scene_model import make_snapshot

    snap = make_snapshot(1, 400, seed=5)
    index = SearchIndex(snap.active_objects)
    notes = {snap.active_objects[2].id: ["somewhere to sit down"]}
    kw: dict[str, Any] = {"use_embeddings": True, "min_embedding": 0.45, "min_fuzzy": 80.0}
    for query in ("something to sit on", "couch", "illumination", "a screen", "keybaord"):
        slow = search_reference(query, snap.active_objects, notes, **kw)
        fast = search_fast(query, index, notes, limit=limit, **kw)
        assert [(o.id, s, w) for o, s, w in fast] == [(o.id, s, w) for o, s, w in slow[:limit]]


@pytest.fixture
def vlm_url() -> Iterator[tuple[str, list[dict[str, Any]]]]:
    seen: list[dict[str, Any]] = []
    app = FastAPI()

    @app.post("/v1/chat/completions")
    async def chat(request: Request) -> dict[str, Any]:
        body = await request.json()
        seen.append(body)
        parts = body["messages"][-1]["content"]
        image = next(p for p in parts if p["type"] == "image_url")["image_url"]["url"]
        raw = base64.b64decode(image.split(",", 1)[1])
        kind = "png" if raw.startswith(b"\x89PNG") else "other"
        return {"choices": [{"message": {"role": "assistant", "content": f"I see a {kind} image."}}]}

    @app.post("/broken/chat/completions")
    async def broken() -> dict[str, Any]:
        return {"nope": True}

    with serve_in_thread(app) as url:
        yield url, seen


def test_visual_question_sends_a_rendered_plan(
    room_store: SceneStore, vlm_url: tuple[str, list[dict[str, Any]]]
) -> None:
    url, seen = vlm_url
    cfg = ToolConfig(search=SearchConfig(embeddings=False), vlm=VLMConfig(url=f"{url}/v1", model="test-vlm"))
    ctx = ToolContext(room_store, cfg)
    r = execute(ctx, "answer_visual_question", {"question": "What colour is the chair?", "object_id": 9})
    assert r.answer == "I see a png image."  # type: ignore[attr-defined]
    assert r.image_source == "rendered_plan" and r.ref.resolved_id == 3  # type: ignore[attr-defined]
    body = seen[0]
    assert body["model"] == "test-vlm" and body["stream"] is False
    assert "object 3 (chair)" in body["messages"][-1]["content"][0]["text"]
    bad = ToolContext(room_store, cfg.model_copy(update={"vlm": VLMConfig(url=f"{url}/broken")}))
    with pytest.raises(VLMError):
        execute(bad, "answer_visual_question", {"question": "what is this?"})
