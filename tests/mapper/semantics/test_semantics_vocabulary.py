"""Vocabulary (closed / open, synonym gate, two-view confirmation, retirement) and the VLM auditor
(HTTP client against a real loopback OpenAI-compatible server, the local auditor, the two loops)."""

from __future__ import annotations

import base64
import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import ClassVar

import numpy as np
import pytest
from sem_helpers import key_image

from mapper.semantics import (
    AuditorLoops,
    AuditorResponseError,
    AuditRequest,
    Detection,
    GroundTruthSegmenter,
    HttpVLMAuditor,
    LocalAuditor,
    SemanticMapper,
    SemanticsConfig,
    SynonymGate,
    Vocabulary,
    VocabularyConfig,
    decode_png_b64,
    string_similarity,
)


def _T(x: float) -> np.ndarray:
    T = np.eye(4)
    T[0, 3] = x
    return T


def test_closed_vocabulary_maps_and_drops() -> None:
    v = Vocabulary(VocabularyConfig(classes=("chair", "TV Monitor"), synonyms={"seat": "chair"}))
    assert v.classes() == ("chair", "tv monitor")
    assert v.canonical("Chair", 0.0) == "chair"
    assert v.canonical("seat", 0.0) == "chair"
    assert v.canonical("chairs", 0.0) == "chair"  # string similarity
    assert v.canonical("elephant", 0.0) is None
    assert v.retire(1e9) == []


def test_string_similarity() -> None:
    assert string_similarity("Coffee_Table", "coffee table") == 1.0
    assert string_similarity("sofa", "couch") < 0.5


def test_embedding_gate_unifies_synonyms_offline() -> None:
    v = Vocabulary(VocabularyConfig(mode="open", classes=("sofa", "television")))
    assert v.canonical("couch", 1.0) == "sofa"  # the MiniLM gate, not the strings
    assert v.canonical("tv", 1.0) == "television"
    assert v.canonical("potted plant", 2.0) == "potted plant"  # new class, no confirmation
    assert "potted plant" in v.classes()
    assert any(e.kind == "unified" and e.into == "sofa" for e in v.events)


def test_two_view_confirmation_and_retirement() -> None:
    emb = {"lamp": [1.0, 0.0], "rug": [0.0, 1.0]}
    gate_embed = lambda labels: np.asarray([emb.get(x, [0.7, 0.7]) for x in labels], np.float32)  # noqa: E731
    cfg = VocabularyConfig(
        mode="open", classes=("rug",), confirm_two_views=True, min_view_baseline_m=0.3, retire_after_s=10
    )
    v = Vocabulary(cfg, embedder=gate_embed)
    assert v.propose("lamp", 1.0, _T(0.0)) is None  # first view: pending
    assert v.propose("lamp", 1.5, _T(0.1)) is None  # too close to be independent
    assert v.propose("lamp", 2.0, _T(0.5)) == "lamp"  # a second independent view confirms
    assert v.classes() == ("rug", "lamp")
    assert v.retire(11.0) == []
    assert v.retire(12.5) == ["lamp"]  # unseen for > 10 s; the seed class stays
    assert v.classes() == ("rug",)
    assert SynonymGate(cfg, gate_embed).match("lamp", ("rug",)) is None


class _VLMHandler(BaseHTTPRequestHandler):
    requests: ClassVar[list[dict[str, object]]] = []
    answer: str = ""

    def log_message(self, format: str, *args: object) -> None:
        return

    def do_POST(self) -> None:
        body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
        type(self).requests.append(body)
        out = json.dumps(
            {"choices": [{"message": {"role": "assistant", "content": type(self).answer}}]}
        ).encode()
        self.send_response(200)
        self.send_header("Content-Length", str(len(out)))
        self.end_headers()
        self.wfile.write(out)


@pytest.fixture
def vlm_server() -> Iterator[tuple[str, type[_VLMHandler]]]:
    handler = type("H", (_VLMHandler,), {"requests": [], "answer": ""})
    srv = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}", handler
    finally:
        srv.shutdown()
        srv.server_close()


def test_http_vlm_auditor(vlm_server) -> None:  # type: ignore[no-untyped-def]
    url, h = vlm_server
    img = key_image()
    aud = HttpVLMAuditor(url, "local-vlm", api_key="k")
    h.answer = '```json\n{"objects": [{"label": "lamp", "confidence": 0.8}]}\n```'
    req = AuditRequest(frame_index=0, timestamp=0.0, color=img, vocabulary=("rug",))
    assert [p.label for p in aud.discover(req)] == ["lamp"]
    sent = h.requests[-1]
    assert sent["model"] == "local-vlm"
    parts = sent["messages"][1]["content"]  # type: ignore[index]
    image_part = next(p for p in parts if p["type"] == "image_url")
    b64 = image_part["image_url"]["url"].split(",", 1)[1]
    assert np.array_equal(decode_png_b64(b64), img)
    assert "rug" in next(p for p in parts if p["type"] == "text")["text"]
    det = Detection(label="chair", score=1.0, mask=img[..., 0] > 150)
    h.answer = (
        '{"verdicts": [{"index": 0, "correct": false, "label": "red box"}, {"index": 5, "correct": true}]}'
    )
    v = aud.verify(AuditRequest(frame_index=0, timestamp=0.0, color=img, detections=(det,)))
    assert [(x.index, x.correct, x.label) for x in v] == [(0, False, "red box")]
    h.answer = "no json here"
    with pytest.raises(AuditorResponseError):
        aud.discover(req)
    h.answer = '{"objects": [{"confidence": 0.3}]}'
    with pytest.raises(AuditorResponseError):
        aud.discover(req)
    aud.close()
    base64.b64decode(b64)


def test_open_vocabulary_grows_through_the_auditor(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    vocab = Vocabulary(VocabularyConfig(mode="open", classes=("rug",), use_embeddings=False))
    loops = AuditorLoops(LocalAuditor(ds.layout), vocab, tracking_hz=2.0, discovery_hz=0.5, synchronous=True)
    sm = SemanticMapper(
        GroundTruthSegmenter(ds.layout),
        SemanticsConfig(rate_hz=2.0, synchronous=True),
        vocabulary=vocab,
        auditor=loops,
    )
    try:
        first = ds[0]
        sm.add(first)
        assert {i.label for i in sm.instances.active()} == {"rug"}  # only the seed class is segmented
        for f in list(ds)[1:]:
            sm.add(f)
        sm.finish()
    finally:
        sm.close()
        loops.close()
    added = [e for e in vocab.events if e.kind == "added"]
    assert len(added) >= 5
    # registered within one discovery period (2 s) of the first frame that showed them
    assert all(e.timestamp <= 2.0 + 1e-9 for e in added[:3])
    labels = {i.label for i in sm.instances.active()}
    assert len(labels) >= 5 and "rug" in labels
    st = loops.stats()
    assert st.discovery_runs >= 1 and st.tracking_runs >= 3 and st.errors == 0 and st.rejected == 0
