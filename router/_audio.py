"""Push-to-talk audio in: decode any container PyAV reads (WAV, WebM/Opus, Ogg, MP3, FLAC) to 16 kHz
mono float32, and refuse what is not speech-sized before any model sees it.

Limits (documented in docs/client.md): at most ``MAX_AUDIO_S`` = 30 s, at least ``MIN_AUDIO_S`` = 0.2 s,
and not silent (RMS above ``SILENCE_RMS`` in at least one 50 ms window). Each refusal is an
``AudioError`` with ``field="audio"`` and a machine-readable ``code``.
"""

from __future__ import annotations

import io
from typing import Literal

import numpy as np

from ._errors import RouterError

SAMPLE_RATE = 16_000
MAX_AUDIO_S = 30.0
MIN_AUDIO_S = 0.2
# about -50 dBFS: a quiet room through a laptop microphone sits near -60, speech at -30..-15
SILENCE_RMS = 0.003

AudioCode = Literal["empty_audio", "not_audio", "audio_too_long", "audio_too_short", "silent_audio"]


class AudioError(RouterError):
    """The uploaded audio cannot be used; nothing was routed."""

    http_status = 422

    def __init__(self, code: AudioCode, reason: str) -> None:
        self.code: AudioCode = code
        super().__init__(reason, field="audio")


def decode_audio(data: bytes, *, max_s: float = MAX_AUDIO_S) -> np.ndarray:
    """16 kHz mono float32 samples in [-1, 1] of one uploaded file; ``AudioError`` when unusable."""
    if not data:
        raise AudioError("empty_audio", "the audio file is empty")
    import av

    try:
        from faster_whisper.audio import decode_audio as _fw_decode

        samples = np.asarray(_fw_decode(io.BytesIO(data), sampling_rate=SAMPLE_RATE), dtype=np.float32)
    except (av.error.FFmpegError, ValueError, IndexError, StopIteration) as exc:
        raise AudioError(
            "not_audio", "the audio file could not be decoded (send WAV, WebM/Opus, Ogg or MP3)"
        ) from exc
    if samples.size == 0:
        raise AudioError("not_audio", "the audio file holds no samples")
    if not np.all(np.isfinite(samples)):
        raise AudioError("not_audio", "the audio holds non-finite samples")
    seconds = samples.size / SAMPLE_RATE
    if seconds > max_s:
        raise AudioError("audio_too_long", f"the audio lasts {seconds:.1f} s; the limit is {max_s:.0f} s")
    if seconds < MIN_AUDIO_S:
        raise AudioError(
            "audio_too_short",
            f"the audio lasts {seconds * 1000:.0f} ms; at least {MIN_AUDIO_S * 1000:.0f} ms",
        )
    if peak_rms(samples) < SILENCE_RMS:
        raise AudioError("silent_audio", "the audio is silent: nothing was said (check the microphone)")
    return samples


def peak_rms(samples: np.ndarray, window: int = SAMPLE_RATE // 20) -> float:
    """The loudest 50 ms window's RMS (speech is bursty: a whole-file RMS hides a short command)."""
    n = samples.size // window
    if n == 0:
        return float(np.sqrt(np.mean(np.square(samples, dtype=np.float64))))
    frames = samples[: n * window].reshape(n, window).astype(np.float64)
    return float(np.sqrt(np.mean(frames * frames, axis=1)).max())


def wav_bytes(samples: np.ndarray, rate: int = SAMPLE_RATE) -> bytes:
    """16-bit PCM mono WAV of float samples (what the remote ASR endpoint is sent after validation)."""
    import wave

    pcm = (np.clip(samples, -1.0, 1.0) * 32767.0).astype("<i2").tobytes()
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(pcm)
    return buf.getvalue()
