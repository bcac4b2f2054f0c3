"""POST /v1/ptt on a real uvicorn server on loopback, with a real loopback ASR endpoint."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
from fastapi import FastAPI, UploadFile
from live_http import serve_in_thread
from router_scenes import room

from router import ASRConfig, RouterConfig
from router._audio import wav_bytes
from scene_model import open_store
from server._app import create_app
from server._settings import ServerSettings
from tools import SearchConfig, ToolConfig

OP = {"Authorization": "Bearer dev-operator"}
VIEWER = {"Authorization": "Bearer dev-viewer"}


def _Server(app: FastAPI) -> contextlib.AbstractContextManager[str]:
    return serve_in_thread(app, lifespan="on")


def asr_app(heard: list[bytes]) -> FastAPI:
    app = FastAPI()

    @app.post("/v1/audio/transcriptions")
    async def transcriptions(file: UploadFile) -> dict[str, str]:
        heard.append(await file.read())
        return {"text": " Drive to the TV. "}

    return app


@pytest.fixture
def asr() -> Iterator[tuple[str, list[bytes]]]:
    heard: list[bytes] = []
    with _Server(asr_app(heard)) as url:
        yield url + "/v1", heard


def _app(tmp_path: Path, asr_url: str | None) -> FastAPI:
    store = open_store(f"sqlite:///{tmp_path / 'ptt.db'}")
    store.publish(room())
    settings = ServerSettings(tools=ToolConfig(search=SearchConfig(embeddings=False)))
    app = create_app(settings, store=store)
    app.state.router_config = RouterConfig(asr=ASRConfig(base_url=asr_url))
    return app


def test_text_ptt_proposes_and_voice_yes_releases(tmp_path: Path) -> None:
    with _Server(_app(tmp_path, None)) as base, httpx.Client(base_url=base, timeout=10) as c:
        r = c.post(
            "/v1/ptt",
            json={
                "transcript": "go over there",
                "session_id": "s1",
                "ray": {"origin": [4.0, 0.5, 1.6], "direction": [2.0, 2.5, -1.15]},
            },
            headers=OP,
        )
        assert r.status_code == 200, r.text
        body = r.json()
        assert body["decision"] == {"kind": "tool_call", "name": "navigate_to", "arguments": {"object_id": 3}}
        assert body["proposal"]["status"] == "pending"
        assert set(body["latency_ms"]) >= {"asr", "route", "validate", "execute", "total"}
        pid = body["proposal"]["proposal_id"]
        # a viewer's "yes" in the operator's session is a 403 (the session is the operator's token's),
        # in its own session a refusal; the operator's releases the goal once
        r = c.post("/v1/ptt", json={"transcript": "yes", "session_id": "s1"}, headers=VIEWER)
        assert r.status_code == 403 and r.json()["field"] == "session_id"
        r = c.post("/v1/ptt", json={"transcript": "yes", "session_id": "v1"}, headers=VIEWER)
        assert r.status_code == 200 and r.json()["decision"]["kind"] == "no_call"  # nothing pending there
        assert c.get(f"/v1/proposals/{pid}", headers=OP).json()["status"] == "pending"
        yes = c.post("/v1/ptt", json={"transcript": "yes", "session_id": "s1"}, headers=OP).json()
        assert yes["decision"]["kind"] == "confirm" and yes["gate"]["status"] == "executed"
        assert c.get(f"/v1/proposals/{pid}", headers=OP).json()["status"] == "accepted"
        # the accept endpoint afterwards is a duplicate, not a second goal
        dup = c.post(f"/v1/proposals/{pid}/accept", headers=OP).json()
        assert dup["status"] == "duplicate"


def test_multipart_text_with_ray_string(tmp_path: Path) -> None:
    with _Server(_app(tmp_path, None)) as base, httpx.Client(base_url=base, timeout=10) as c:
        r = c.post(
            "/v1/ptt", data={"transcript": "what is this?", "ray": "4,0.5,1.6,2,2.5,-1.15"}, headers=OP
        )
        assert r.status_code == 200, r.text
        assert r.json()["decision"] == {
            "kind": "tool_call",
            "name": "describe_object",
            "arguments": {"object_id": 3},
        }
        assert r.json()["effect"]["object"]["id"] == 3


def test_audio_with_asr_off_is_a_clear_422(tmp_path: Path) -> None:
    app = _app(tmp_path, None)
    app.state.router_config = RouterConfig(asr=ASRConfig(embedded=False))
    with _Server(app) as base, httpx.Client(base_url=base, timeout=10) as c:
        r = c.post("/v1/ptt", files={"audio": ("a.wav", _tone(), "audio/wav")}, headers=OP)
        assert r.status_code == 422
        assert r.json()["error"] == "asr_not_configured" and r.json()["field"] == "audio"


def _tone(seconds: float = 1.0) -> bytes:
    """A real (if wordless) WAV: the server decodes and checks audio before any recogniser sees it."""
    t = np.arange(int(16000 * seconds)) / 16000
    return wav_bytes((0.2 * np.sin(2 * np.pi * 220 * t)).astype(np.float32))


def test_audio_goes_to_the_asr_endpoint(tmp_path: Path, asr: tuple[str, list[bytes]]) -> None:
    url, heard = asr
    with _Server(_app(tmp_path, url)) as base, httpx.Client(base_url=base, timeout=10) as c:
        r = c.post(
            "/v1/ptt",
            files={"audio": ("a.wav", _tone(), "audio/wav")},
            data={"session_id": "s2"},
            headers=OP,
        )
        assert r.status_code == 200, r.text
        body = r.json()
        assert len(heard) == 1 and heard[0][:4] == b"RIFF" and len(heard[0]) == 44 + 2 * 16000
        assert body["transcript"] == "Drive to the TV."
        assert body["decision"]["arguments"] == {"object_id": 40}
        assert body["latency_ms"]["asr"] > 0


def test_bad_requests(tmp_path: Path) -> None:
    with _Server(_app(tmp_path, None)) as base, httpx.Client(base_url=base, timeout=10) as c:
        assert c.post("/v1/ptt", json={"transcript": "hi"}).status_code == 401
        r = c.post("/v1/ptt", json={"transcript": ""}, headers=OP)
        assert r.status_code == 422 and r.json()["field"] == "transcript"
        r = c.post("/v1/ptt", data={"transcript": "go there", "ray": "1,2,3"}, headers=OP)
        assert r.status_code == 422
