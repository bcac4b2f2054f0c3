"""Server configuration (data). ``ServerSettings.from_env()`` is the one place that reads the environment."""

from __future__ import annotations

import os

from pydantic import BaseModel, ConfigDict, Field, model_validator

from tools import ToolConfig

from ._exposure import DEV_TOKENS, ExposureError, Role, check_exposure, env_tokens, is_loopback, parse_tokens

__all__ = [
    "DEV_TOKENS",
    "ExposureError",
    "Role",
    "ServerSettings",
    "check_exposure",
    "is_loopback",
    "parse_tokens",
]


class ServerSettings(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    db_url: str = "sqlite:///cogreal.db"
    host: str = Field(default="127.0.0.1", description="bind address; 127.0.0.1 unless you mean to expose it")
    port: int = Field(default=8765, ge=0, le=65535)
    tokens: dict[str, Role] = Field(
        default_factory=lambda: dict(DEV_TOKENS), description="bearer token -> role"
    )
    max_body_bytes: int = Field(default=5_000_000, ge=1024, description="larger request bodies get 413")
    allowed_origins: list[str] = Field(
        default_factory=lambda: ["http://127.0.0.1:*", "http://localhost:*", "http://[::1]:*"],
        description="Origins allowed on /mcp (DNS-rebinding protection)",
    )
    allowed_hosts: list[str] = Field(default_factory=lambda: ["127.0.0.1:*", "localhost:*", "[::1]:*"])
    inline_tools: bool = Field(
        default=False,
        description="run short tool calls on the event loop instead of the thread pool (lower latency at one "
        "client, lower throughput at eight: measured on 2 cores)",
    )
    tool_threads: int = Field(default=4, ge=1, le=64, description="threads that run tool calls")
    preload_models: bool = Field(
        default=True, description="load the embedded ASR and the text embeddings in the background at start"
    )
    tick_s: float = Field(default=0.1, gt=0.0, description="robot / expiry / scene-poll timer period")
    robot_event_hz: float = Field(
        default=5.0, gt=0.0, le=30.0, description="most 'robot' pose events per second on /v1/events"
    )
    version_feed_s: float = Field(
        default=0.01,
        gt=0.0,
        le=10.0,
        description="how often the MCP version feed reads the store's newest version",
    )
    tools: ToolConfig = ToolConfig(version_check_s=0.05, memory_cache_s=0.5)
    # -- resource limits (docs/security.md) --
    max_audio_bytes: int = Field(
        default=25_000_000, ge=1024, description="larger push-to-talk uploads (audio, multipart) get 413"
    )
    max_sessions_per_principal: int = Field(
        default=64, ge=1, description="sessions (X-Session-Id, PTT, MCP) one token may hold at once"
    )
    session_idle_s: float = Field(
        default=3600.0, gt=0.0, description="a session idle this long (and with nothing pending) is dropped"
    )
    retention_s: float = Field(
        default=3600.0, gt=0.0, description="finished proposals and missions older than this are pruned"
    )
    max_sse_per_principal: int = Field(default=4, ge=1, description="concurrent /v1/events streams per token")
    sse_queue_events: int = Field(
        default=256, ge=8, description="events queued for a slow /v1/events client before it is dropped"
    )
    event_replay_bytes: int = Field(
        default=1_000_000, ge=10_000, description="bytes of recent events kept for ?since= replay"
    )
    page_limit: int = Field(default=100, ge=1, le=1000, description="default and largest page of list routes")

    @model_validator(mode="after")
    def _not_exposed(self) -> ServerSettings:
        check_exposure(self.host, self.tokens)
        return self

    @classmethod
    def from_env(cls, **overrides: object) -> ServerSettings:
        """Settings from ``COGREAL_*`` variables (``COGREAL_DB_URL``, ``COGREAL_TOKENS`` as
        ``token:role,token:role``, ``COGREAL_TOKENS_FILE`` with one ``token:role`` a line,
        ``COGREAL_ALLOWED_HOSTS`` / ``COGREAL_ALLOWED_ORIGINS`` comma-separated, ``COGREAL_INLINE_TOOLS=1``),
        then ``overrides``."""
        data: dict[str, object] = {}
        if url := os.environ.get("COGREAL_DB_URL"):
            data["db_url"] = url
        if (tokens := env_tokens()) is not None:
            data["tokens"] = tokens
        for env, key in (
            ("COGREAL_ALLOWED_HOSTS", "allowed_hosts"),
            ("COGREAL_ALLOWED_ORIGINS", "allowed_origins"),
        ):
            if extra := os.environ.get(env):
                data[key] = [h.strip() for h in extra.split(",") if h.strip()]
        if threads := os.environ.get("COGREAL_TOOL_THREADS"):
            data["tool_threads"] = int(threads)
        if inline := os.environ.get("COGREAL_INLINE_TOOLS"):
            data["inline_tools"] = inline.strip().lower() in ("1", "true", "yes")
        data.update(overrides)
        return cls.model_validate(data)
