"""Router configuration: nested, documented, plain data. ``RouterConfig.from_env`` is the one place
that reads the environment (``COGREAL_LLM_BASE_URL``, ``COGREAL_LLM_MODEL``, ``COGREAL_LLM_API_KEY``,
``COGREAL_ROUTER_MODE``, ``COGREAL_ASR_URL``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from tools import SafetyConfig

from ._settings import RouterSettings, router_settings


class LLMConfig(BaseModel):
    """An OpenAI-compatible chat-completions endpoint (vLLM, llama.cpp server, Ollama)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    base_url: str = Field(default="http://127.0.0.1:8000/v1", description="ends in /v1")
    model: str = "Qwen/Qwen3-VL-8B-Instruct"
    api_key: str | None = None
    timeout_s: float = Field(default=20.0, gt=0.0)
    max_retries: int = Field(default=1, ge=0, le=5, description="retries after a failed or off-schema answer")
    temperature: float = Field(default=0.0, ge=0.0, le=2.0)
    max_tokens: int = Field(default=384, ge=16, le=8192)
    structured: Literal["json_schema", "tool_choice"] = Field(
        default="json_schema",
        description="json_schema: response_format with the decision schema; tool_choice: a named tool once "
        "the pre-router picked the tool",
    )
    response_format: Literal["json_schema", "json_object"] = Field(
        default="json_schema",
        description="how the decision schema is sent: json_schema: {type: json_schema, json_schema: {schema}} "
        "(OpenAI, vLLM, llama.cpp's llama-server); json_object: {type: json_object, schema} "
        "(llama-cpp-python's server, which refuses json_schema)",
    )
    prompt_version: str = Field(default="v1", description="router/prompts/system_<version>.md")
    context_budget_tokens: int = Field(default=1800, ge=100, description="budget for the scene serialization")
    whole_map: bool = Field(default=False, description="serialize every object (comparison mode)")
    max_context_objects: int = Field(default=40, ge=1)
    history_turns: int = Field(default=4, ge=0)
    send_images: bool = True


class ASRConfig(BaseModel):
    """Speech recognition: the embedded faster-whisper model by default; an OpenAI-compatible
    ``/v1/audio/transcriptions`` endpoint at ``base_url`` (``COGREAL_ASR_URL``) to scale out."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    base_url: str | None = None
    model: str = "whisper-1"
    timeout_s: float = Field(default=30.0, gt=0.0)
    api_key: str | None = None
    embedded: bool = Field(
        default=True, description="without base_url, transcribe in-process (off: audio answers 422)"
    )
    embedded_model: str = Field(default="base", description="whisper-<size> under var/models")
    max_audio_s: float = Field(default=30.0, gt=0.0, le=120.0, description="longer audio gets a 422")
    beam_size: int = Field(default=5, ge=1, le=10, description="embedded: beam width = n-best rescored")
    window_pad_s: float = Field(
        default=5.0, ge=1.0, le=30.0, description="embedded: silence after the clip in the encoder window"
    )
    hotword_bonus: float = Field(
        default=1.0, ge=0.0, le=5.0, description="embedded: nats per hypothesis word in the vocabulary"
    )


class RouterConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    mode: Literal["rules", "llm"] = Field(
        default="rules", description="rules: embedded default; llm: LLM + rules fallback"
    )
    validate_decisions: bool = Field(
        default=True, description="run the post-validator (off only to measure it)"
    )
    history_turns: int = Field(default=8, ge=0, description="turns of history used for references")
    semantic_linking: bool = Field(
        default=False,
        description="link phrases the rules do not know through the tools' find_objects (needs a ToolContext; "
        "with embeddings on, the first use loads MiniLM: seconds)",
    )
    safety: SafetyConfig | None = Field(
        default=None,
        description="the safety margins (tools.SafetyConfig); None: the ToolContext's, else the defaults",
    )
    llm: LLMConfig = LLMConfig()
    asr: ASRConfig = ASRConfig()

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: object) -> RouterConfig:
        """From the router's settings (``router_settings()``, read once; ``env``: parse this mapping
        instead), then ``overrides``."""
        e = router_settings() if env is None else RouterSettings.from_env(env)
        llm: dict[str, object] = {}
        if e.llm_base_url is not None:
            llm["base_url"] = e.llm_base_url
        if e.llm_model is not None:
            llm["model"] = e.llm_model
        if e.llm_api_key is not None:
            llm["api_key"] = e.llm_api_key
        if e.llm_response_format is not None:
            llm["response_format"] = e.llm_response_format  # validated by LLMConfig (a typed error names it)
        asr: dict[str, object] = {}
        if e.asr_url is not None:
            asr["base_url"] = e.asr_url
        if e.asr_embedded is not None:
            asr["embedded"] = e.asr_embedded
        data: dict[str, object] = {"llm": LLMConfig(**llm), "asr": ASRConfig(**asr)}  # type: ignore[arg-type]
        if e.router_mode is not None:
            data["mode"] = e.router_mode
        data.update(overrides)
        return cls.model_validate(data)


PRESETS: dict[str, RouterConfig] = {
    "rules": RouterConfig(mode="rules"),
    "llm-local": RouterConfig(mode="llm", llm=LLMConfig(base_url="http://127.0.0.1:8000/v1")),
    "llm-whole-map": RouterConfig(mode="llm", llm=LLMConfig(whole_map=True)),
}
