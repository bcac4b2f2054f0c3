"""Server configuration (data). ``ServerSettings.from_env()`` is the one place that reads the environment."""

from __future__ import annotations

import os
from enum import StrEnum

from pydantic import BaseModel, ConfigDict, Field

from tools import ToolConfig


class Role(StrEnum):
    VIEWER = "viewer"  # read tools, the scene, events
    AGENT = "agent"  # + session tools + robot tools (which only propose)
    OPERATOR = "operator"  # everything, and the only role that accepts or declines a proposal


# Local-development tokens (documented in docs/tools.md). Override them for any shared deployment.
DEV_TOKENS: dict[str, Role] = {
    "dev-viewer": Role.VIEWER,
    "dev-agent": Role.AGENT,
    "dev-operator": Role.OPERATOR,
}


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
    tick_s: float = Field(default=0.1, gt=0.0, description="robot / expiry / scene-poll timer period")
    tools: ToolConfig = ToolConfig(version_check_s=0.05, memory_cache_s=0.5)

    @classmethod
    def from_env(cls, **overrides: object) -> ServerSettings:
        """Settings from ``COGREAL_*`` variables (``COGREAL_DB_URL``, ``COGREAL_TOKENS`` as
        ``token:role,token:role``, ``COGREAL_INLINE_TOOLS=1``), then ``overrides``."""
        data: dict[str, object] = {}
        if url := os.environ.get("COGREAL_DB_URL"):
            data["db_url"] = url
        if toks := os.environ.get("COGREAL_TOKENS"):
            pairs = [p.split(":", 1) for p in toks.split(",") if p.strip()]
            data["tokens"] = {t.strip(): Role(r.strip()) for t, r in pairs}
        if threads := os.environ.get("COGREAL_TOOL_THREADS"):
            data["tool_threads"] = int(threads)
        if inline := os.environ.get("COGREAL_INLINE_TOOLS"):
            data["inline_tools"] = inline.strip().lower() in ("1", "true", "yes")
        data.update(overrides)
        return cls.model_validate(data)
