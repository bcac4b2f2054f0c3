"""Speech to text. Every upload is decoded and checked first (``_audio.decode_audio``: empty, not
audio, too long, too short, silent -> ``AudioError`` naming ``audio``); then the embedded faster-whisper
model transcribes it in-process (the default), or an OpenAI-compatible
``POST {base_url}/audio/transcriptions`` endpoint does (``COGREAL_ASR_URL``: faster-whisper servers,
vLLM, the OpenAI API). Both block: call ``transcribe`` from a worker thread."""

from __future__ import annotations

import time

import httpx
import numpy as np

from ._audio import decode_audio, wav_bytes
from ._config import ASRConfig
from ._errors import ASRError
from ._whisper import WhisperASR


class ASRNotConfiguredError(ASRError):
    """Audio was sent but the embedded model is off and no transcription endpoint is configured."""

    code = "asr_not_configured"
    http_status = 422


# Whisper's initial prompt: the words of this domain (command verbs, then the live map's labels and
# named places) so that a clipped "send" is not heard as "and" and "sofa" is not "so far".
# (a plain sentence, not a list of verbs: a comma list invited Whisper to loop "go to, go to, ...")
COMMAND_PROMPT = "An operator talks to a robot: send the robot to the sofa. Highlight the chairs."


def vocabulary_prompt(labels: list[str], places: list[str], *, limit: int = 60) -> str:
    """The prompt for one request: the command words and the map's labels and named places (capped:
    Whisper reads at most ~224 prompt tokens)."""
    words = list(dict.fromkeys(w.strip() for w in [*labels, *places] if w and w.strip()))[:limit]
    return COMMAND_PROMPT + (" Objects and places: " + ", ".join(words) + "." if words else "")


def transcribe(
    audio: bytes,
    filename: str,
    config: ASRConfig,
    *,
    content_type: str = "audio/wav",
    prompt: str | None = None,
) -> tuple[str, float]:
    """(transcript, milliseconds of recognition) for one uploaded file."""
    if config.base_url is None and not config.embedded:
        raise ASRNotConfiguredError(
            "audio needs speech recognition: the embedded model is off (COGREAL_ASR_EMBEDDED=0) and "
            "COGREAL_ASR_URL is not set; send a transcript instead",
            field="audio",
        )
    samples = decode_audio(audio, max_s=config.max_audio_s)
    if config.base_url is None:
        asr = WhisperASR.shared(config.embedded_model)
        out = asr.transcribe(samples, prompt=prompt)
        return out.text, out.ms
    return _remote(samples, filename, config, prompt)


def _remote(samples: np.ndarray, filename: str, config: ASRConfig, prompt: str | None) -> tuple[str, float]:
    assert config.base_url is not None
    url = config.base_url.rstrip("/") + "/audio/transcriptions"
    headers = {"Authorization": f"Bearer {config.api_key}"} if config.api_key else {}
    data = {"model": config.model, "response_format": "json"}
    if prompt:
        data["prompt"] = prompt
    name = (filename or "audio").rsplit(".", 1)[0] + ".wav"
    t0 = time.perf_counter()
    try:
        r = httpx.post(
            url,
            files={"file": (name, wav_bytes(samples), "audio/wav")},
            data=data,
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
