"""Push-to-talk with real speech: espeak-ng WAVs through /v1/ptt, the embedded faster-whisper model and
the rules router, on a real uvicorn server. Bad audio is refused with a 422 naming ``audio`` and
nothing is routed; ASR failures never take the server down."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from server_fixture import OPERATOR, Live, start_live

from router import MAX_AUDIO_S, WhisperASR, whisper_dir
from router._audio import wav_bytes

pytestmark = pytest.mark.skipif(
    shutil.which("espeak-ng") is None or not (whisper_dir() / "model.bin").is_file(),
    reason="needs espeak-ng and the assembled Whisper model (make setup)",
)


def speak(text: str, path: Path) -> bytes:
    subprocess.run(["espeak-ng", "-v", "en-us", "-s", "140", "-w", str(path), text], check=True)
    return path.read_bytes()


@pytest.fixture
def live_asr(tmp_path: Path) -> Iterator[Live]:
    yield from start_live(tmp_path, max_body_bytes=2_000_000)


def _history_len(live: Live, session: str) -> int:
    with live.client(OPERATOR) as c:
        r = c.get(f"/v1/sessions/{session}")
        return 0 if r.status_code == 404 else len(r.json()["history"])  # 404: nothing ever opened it


def test_spoken_command_is_transcribed_and_routed(live_asr: Live, tmp_path: Path) -> None:
    audio = speak("highlight the chairs", tmp_path / "c.wav")
    with live_asr.client(OPERATOR) as c:
        c.timeout = 60
        r = c.post("/v1/ptt", files={"audio": ("c.wav", audio, "audio/wav")}, data={"session_id": "a"})
        assert r.status_code == 200, r.text
        body = r.json()
        assert "chair" in body["transcript"].lower()
        assert body["decision"]["kind"] == "tool_call"
        assert body["decision"]["name"] == "highlight_objects"
        assert body["latency_ms"]["asr"] > 0
        health = c.get("/healthz").json()
        assert health["models"]["asr"]["state"] == "ready"


def test_vocabulary_prompt_names_the_maps_labels(live_asr: Live) -> None:
    from server.ptt import _agent, _vocabulary

    class _Req:
        app = live_asr.app

    vocab = _vocabulary(_agent(_Req()))  # type: ignore[arg-type]
    labels = {o.label for o in live_asr.ctx.view().scene.active_objects}
    assert labels and all(lab in vocab.prompt for lab in labels)
    assert labels <= vocab.words and {"send", "highlight", "navigate"} <= vocab.words


# Held out: none of these is one of bench/ptt_audio.py's sentences or templates, the map is the test
# room (table, cup, chairs, sofa, door, box, lamp at version 2), not the bench's; two voices speak them.
HELD_OUT = (
    "send the robot to the door",
    "navigate to the box",
    "where is the cup",
    "take the robot to the lamp",
    "highlight the cup",
    "what is on the table",
)


@pytest.mark.parametrize(("voice", "speed"), [("en-us", 150), ("en-gb", 170)])
def test_held_out_spoken_commands_route_like_typed(
    live_asr: Live, tmp_path: Path, voice: str, speed: int
) -> None:
    agree = []
    with live_asr.client(OPERATOR) as c:
        c.timeout = 120
        for i, text in enumerate(HELD_OUT):
            raw = tmp_path / f"h{i}.wav"
            subprocess.run(["espeak-ng", "-v", voice, "-s", str(speed), "-w", str(raw), text], check=True)
            r = c.post(
                "/v1/ptt",
                files={"audio": ("h.wav", raw.read_bytes(), "audio/wav")},
                data={"session_id": f"s{i}"},
            )
            typed = c.post("/v1/ptt", json={"transcript": text, "session_id": f"t{i}"})
            assert r.status_code == 200 and typed.status_code == 200, r.text
            agree.append((r.json()["decision"] == typed.json()["decision"], text, r.json()["transcript"]))
    # real recognition errs: at most one of six may be misheard into another decision
    assert sum(a for a, _, _ in agree) >= len(HELD_OUT) - 1, agree


def _long_tone(seconds: float) -> bytes:
    """8-bit 3 kHz WAV: long in time, small in bytes (under the test server's 100 kB body limit)."""
    import io
    import wave

    n = int(3000 * seconds)
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(1)
        w.setframerate(3000)
        w.writeframes((128 + 40 * np.sin(np.arange(n) / 2.0)).astype(np.uint8).tobytes())
    return buf.getvalue()


def _silence(seconds: float) -> bytes:
    return wav_bytes(np.zeros(int(16000 * seconds), np.float32))


@pytest.mark.parametrize(
    ("payload", "code"),
    [
        (b"", "empty_audio"),
        (b"this is not audio at all, just text" * 20, "not_audio"),
        (b"RIFF\x00\x00\x00\x00WAVEfmt ", "not_audio"),
        (_silence(1.0), "silent_audio"),
        (_silence(0.05), "audio_too_short"),
        (_long_tone(MAX_AUDIO_S + 1), "audio_too_long"),
    ],
)
def test_bad_audio_is_a_typed_422_and_nothing_is_routed(live_asr: Live, payload: bytes, code: str) -> None:
    before = _history_len(live_asr, "bad")
    with live_asr.client(OPERATOR) as c:
        r = c.post("/v1/ptt", files={"audio": ("x.wav", payload, "audio/wav")}, data={"session_id": "bad"})
    assert r.status_code == 422, r.text
    assert r.json()["field"] == "audio" and r.json()["error"] == code
    assert _history_len(live_asr, "bad") == before


def test_audio_without_words_is_i_did_not_catch_that(live_asr: Live, monkeypatch: pytest.MonkeyPatch) -> None:
    # a loud hum: not silent, so the recogniser runs; it hears no words
    t = np.arange(16000 * 2) / 16000
    hum = wav_bytes((0.3 * np.sign(np.sin(2 * np.pi * 50 * t))).astype(np.float32))
    with live_asr.client(OPERATOR) as c:
        c.timeout = 60
        r = c.post("/v1/ptt", files={"audio": ("h.wav", hum, "audio/wav")}, data={"session_id": "hum"})
        assert r.status_code == 200, r.text
        body = r.json()
        if body["transcript"].strip():  # Whisper may still "hear" words in a hum: then force none
            from router._whisper import Transcript

            monkeypatch.setattr(WhisperASR, "transcribe", lambda self, s, **kw: Transcript(" . ", 1.0, 0.9))
            r = c.post("/v1/ptt", files={"audio": ("h.wav", hum, "audio/wav")}, data={"session_id": "hum"})
            body = r.json()
        assert body["decision"]["kind"] == "clarify"
        assert body["reply"].startswith("I did not catch that")
        assert body["effect"] is None and body["proposal"] is None


def test_asr_failure_never_takes_the_server_down(
    live_asr: Live, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    audio = speak("highlight the chairs", tmp_path / "q.wav")

    def boom(self: WhisperASR, samples: np.ndarray, **kw: object) -> None:
        raise RuntimeError("ctranslate2 exploded")

    with live_asr.client(OPERATOR) as c:
        c.timeout = 60
        with monkeypatch.context() as m:
            m.setattr(WhisperASR, "transcribe", boom)
            r = c.post("/v1/ptt", files={"audio": ("q.wav", audio, "audio/wav")})
            assert r.status_code == 502 and r.json()["field"] == "audio"
        r = c.post("/v1/ptt", files={"audio": ("q.wav", audio, "audio/wav")})
        assert r.status_code == 200, r.text
        assert r.json()["decision"]["name"] == "highlight_objects"


def test_the_remote_endpoint_is_used_when_configured(tmp_path: Path) -> None:
    """COGREAL_ASR_URL stays the scale-out option: an unreachable one is a 502, not a crash."""
    from router import ASRConfig, RouterConfig

    gen = start_live(tmp_path)
    live = next(gen)
    try:
        live.app.state.ptt_agent = None
        live.app.state.router_config = RouterConfig(
            asr=ASRConfig(base_url="http://127.0.0.1:9/v1", timeout_s=2)
        )
        audio = speak("go to the sofa", tmp_path / "s.wav")
        with live.client(OPERATOR) as c:
            r = c.post("/v1/ptt", files={"audio": ("s.wav", audio, "audio/wav")})
            assert r.status_code == 502 and r.json()["error"] == "asr_failed"
            assert c.get("/healthz").status_code == 200
    finally:
        gen.close()
