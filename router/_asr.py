"""Speech to text through an OpenAI-compatible ``POST {base_url}/audio/transcriptions`` endpoint
(faster-whisper servers, vLLM, the OpenAI API). Not configured -> ``ASRNotConfiguredError``."""

from __future__ import annotations

import time

import httpx

from ._config import ASRConfig
from ._errors import ASRError


class ASRNotConfiguredError(ASRError):
    """Audio was sent but no transcription endpoint is configured."""


def transcribe(
    audio: bytes, filename: str, config: ASRConfig, *, content_type: str = "audio/wav"
) -> tuple[str, float]:
    """(transcript, milliseconds) for one audio file."""
    if config.base_url is None:
        raise ASRNotConfiguredError(
            "audio needs a speech-recognition endpoint: set COGREAL_ASR_URL (an OpenAI-compatible "
            "/v1 base URL) or send a transcript",
            field="audio",
        )
    if not audio:
        raise ASRError("the audio file is empty", field="audio")
    url = config.base_url.rstrip("/") + "/audio/transcriptions"
    headers = {"Authorization": f"Bearer {config.api_key}"} if config.api_key else {}
    t0 = time.perf_counter()
    try:
        r = httpx.post(
            url,
            files={"file": (filename or "audio.wav", audio, content_type)},
            data={"model": config.model, "response_format": "json"},
            headers=headers,
            timeout=config.timeout_s,
        )
        r.raise_for_status()
        text = r.json().get("text")
    except httpx.TimeoutException as exc:
        raise ASRError(
            f"the transcription endpoint timed out after {config.timeout_s} s", field="audio"
        ) from exc
    except httpx.HTTPStatusError as exc:
        raise ASRError(
            f"the transcription endpoint answered HTTP {exc.response.status_code}", field="audio"
        ) from exc
    except (httpx.HTTPError, ValueError) as exc:
        raise ASRError(f"the transcription endpoint failed: {type(exc).__name__}", field="audio") from exc
    if not isinstance(text, str):
        raise ASRError("the transcription endpoint returned no 'text'", field="audio")
    return text.strip(), (time.perf_counter() - t0) * 1000
