"""Speech to text. Every upload is decoded and checked first (``_audio.decode_audio``: empty, not
audio, too long, too short, silent -> ``AudioError`` naming ``audio``); then the embedded faster-whisper
model transcribes it in-process (the default), or an OpenAI-compatible
``POST {base_url}/audio/transcriptions`` endpoint does (``COGREAL_ASR_URL``: faster-whisper servers,
vLLM, the OpenAI API). Both block: call ``transcribe`` from a worker thread."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass

import httpx
import numpy as np

from ._audio import decode_audio, wav_bytes
from ._config import ASRConfig
from ._errors import ASRError
from ._whisper import DecodeOptions, WhisperASR


class ASRNotConfiguredError(ASRError):
    """Audio was sent but the embedded model is off and no transcription endpoint is configured."""

    code = "asr_not_configured"
    http_status = 422


# Whisper's initial prompt: the words of this domain (command verbs, then the live map's labels and
# named places) so that a clipped "send" is not heard as "and" and "sofa" is not "so far".
# (a plain sentence, not a list of verbs: a comma list invited Whisper to loop "go to, go to, ...")
COMMAND_PROMPT = "An operator talks to a robot: send the robot to the sofa. Highlight the chairs."

# The words the operator's commands are made of (the rules router's verbs, question words, spatial
# words, what the robot and the map are called): with the map's labels and places, the vocabulary
# the embedded recogniser's n-best is rescored with.
COMMAND_WORDS = frozenset(
    """
    find search locate show highlight mark point describe tell list count select clear forget remember
    recall send go move drive walk head navigate travel bring take return come park stop cancel pause
    resume wait inspect patrol look turn face follow check measure compare
    what where which who how many much big large small far close near next beside behind front left
    right above below under between closest nearest farthest center middle corner
    robot map scene room object objects thing things place places mission path view camera quality
    poorly reconstructed coverage yes no confirm accept decline
    """.split()
)


@dataclass(frozen=True)
class Vocabulary:
    """What the recogniser is told for one request: the initial prompt and the rescoring words."""

    prompt: str
    words: frozenset[str]


def vocabulary(labels: list[str], places: list[str], *, limit: int = 60) -> Vocabulary:
    """The command words plus the live map's labels and named places (the prompt is capped: Whisper
    reads at most ~224 prompt tokens)."""
    names = list(dict.fromkeys(w.strip() for w in [*labels, *places] if w and w.strip()))[:limit]
    prompt = COMMAND_PROMPT + (" Objects and places: " + ", ".join(names) + "." if names else "")
    words = {w for name in names for w in re.findall(r"[a-z0-9']+", name.lower())}
    return Vocabulary(prompt=prompt, words=COMMAND_WORDS | frozenset(words))


def vocabulary_prompt(labels: list[str], places: list[str], *, limit: int = 60) -> str:
    """The prompt alone (``vocabulary(...).prompt``)."""
    return vocabulary(labels, places, limit=limit).prompt


def transcribe(
    audio: bytes,
    filename: str,
    config: ASRConfig,
    *,
    content_type: str = "audio/wav",
    prompt: str | None = None,
    words: frozenset[str] = frozenset(),
) -> tuple[str, float]:
    """(transcript, milliseconds of recognition) for one uploaded file; ``prompt`` and ``words`` from
    ``vocabulary`` (the remote endpoint is sent the prompt only)."""
    if config.base_url is None and not config.embedded:
        raise ASRNotConfiguredError(
            "audio needs speech recognition: the embedded model is off (COGREAL_ASR_EMBEDDED=0) and "
            "COGREAL_ASR_URL is not set; send a transcript instead",
            field="audio",
        )
    samples = decode_audio(audio, max_s=config.max_audio_s)
    if config.base_url is None:
        asr = WhisperASR.shared(config.embedded_model)
        opts = DecodeOptions(
            beam_size=config.beam_size, window_pad_s=config.window_pad_s, hotword_bonus=config.hotword_bonus
        )
        out = asr.transcribe(samples, prompt=prompt, vocabulary=words or COMMAND_WORDS, options=opts)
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
