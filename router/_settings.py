"""What the router reads from the environment: one settings object, read once per process.

``router_settings()`` parses the environment on first use and returns the same frozen
``RouterSettings`` afterwards; ``RouterConfig.from_env()`` builds its LLM / ASR / mode settings from it
and the embedded Whisper model is looked up under its ``models_root``. No other module of the router
reads ``os.environ``. Tests build their own with ``RouterSettings.from_env({...})``.

- ``COGREAL_LLM_BASE_URL``, ``COGREAL_LLM_MODEL``, ``COGREAL_LLM_API_KEY``: the LLM endpoint;
  ``COGREAL_LLM_RESPONSE_FORMAT``: ``json_schema`` (vLLM, default) or ``json_object`` (llama-cpp-python).
- ``COGREAL_ASR_URL``: a transcription endpoint; ``COGREAL_ASR_EMBEDDED=0`` turns the embedded model off.
- ``COGREAL_ROUTER_MODE``: ``rules`` or ``llm``.
- ``COGREAL_MODEL_DIR``: where the Whisper weights are installed (default: the checkout's ``var/models``).
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

_DEFAULT_MODELS = Path(__file__).resolve().parent.parent / "var" / "models"


class RouterSettings(BaseModel):
    """The router's environment, parsed (None: the variable is not set)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    llm_base_url: str | None = None
    llm_model: str | None = None
    llm_api_key: str | None = Field(default=None, repr=False)
    llm_response_format: str | None = None
    asr_url: str | None = None
    asr_embedded: bool | None = None
    router_mode: str | None = None
    model_dir: Path | None = None

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> RouterSettings:
        e = os.environ if env is None else env
        embedded = e.get("COGREAL_ASR_EMBEDDED")
        model_dir = e.get("COGREAL_MODEL_DIR", "").strip()
        return cls(
            llm_base_url=e.get("COGREAL_LLM_BASE_URL"),
            llm_model=e.get("COGREAL_LLM_MODEL"),
            llm_api_key=e.get("COGREAL_LLM_API_KEY"),
            llm_response_format=e.get("COGREAL_LLM_RESPONSE_FORMAT"),
            asr_url=e.get("COGREAL_ASR_URL"),
            asr_embedded=None
            if embedded is None
            else embedded.strip().lower() not in ("0", "false", "no", "off"),
            router_mode=e.get("COGREAL_ROUTER_MODE"),
            model_dir=Path(model_dir) if model_dir else None,
        )

    @property
    def models_root(self) -> Path:
        """``COGREAL_MODEL_DIR`` when set, else the checkout's ``var/models`` (what ``make setup`` fills)."""
        return self.model_dir if self.model_dir is not None else _DEFAULT_MODELS


@functools.cache
def router_settings() -> RouterSettings:
    """The process's settings, read from the environment on first use."""
    return RouterSettings.from_env()
