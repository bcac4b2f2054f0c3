"""The error tree of ``router``.

Client mistakes (bad router input, unusable audio, speech recognition not configured) are
``RouterError`` subclasses that carry the offending ``field``, a human ``reason``, a machine ``code``
and the ``http_status`` the server answers with (``to_payload()`` is the JSON body, the same shape as
``tools.ToolError``'s). Failures of the LLM backend are ``LLMError`` (they never reach the caller of
``Router.route``: the router falls back to the rules path and reports it). Developer / configuration
faults derive from ``RouterRuntimeError`` (a ``RuntimeError``): the server answers 500 and logs the
trace. An unknown proposal id is the tools' ``UnknownProposalError`` (the gate's proposals are the
tools' proposals). Third-party exceptions (httpx, jsonschema, pydantic) are mapped at the boundary
with ``raise ... from``.
"""

from __future__ import annotations

from typing import Any


class RouterError(Exception):
    """Base of every error raised by ``router``."""

    code: str = "router_error"
    http_status: int = 400

    def __init__(self, reason: str, *, field: str | None = None) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}" if field else reason)

    def to_payload(self) -> dict[str, Any]:
        """The JSON error body the server answers with."""
        return {"error": self.code, "message": str(self), "field": self.field, "issues": []}


class RouterInputError(RouterError):
    """The router input itself is invalid (a ray with a zero direction, an empty utterance)."""

    code = "invalid_router_input"
    http_status = 400


class LLMError(RouterError):
    """The LLM backend failed: unreachable, timed out, HTTP error, or an answer outside the schema."""

    code = "llm_failed"
    http_status = 502


class LLMTimeoutError(LLMError):
    """The LLM backend did not answer within the configured timeout."""

    code = "llm_timeout"
    http_status = 504


class LLMContextOverflowError(LLMError):
    """The request does not fit the model's context window (the server said so); retrying cannot help."""

    code = "llm_context_overflow"


class LLMResponseError(LLMError):
    """The LLM answered, but not with a decision that fits the schema."""

    code = "llm_bad_response"


class ASRError(RouterError):
    """Speech recognition failed (the endpoint or the embedded model)."""

    code = "asr_failed"
    http_status = 502


class RouterRuntimeError(RouterError, RuntimeError):
    """A developer or configuration fault inside the router (the server answers 500)."""

    code = "router_runtime_error"
    http_status = 500


class LLMModelError(RouterRuntimeError):
    """The local model server's weights are missing or do not match their pinned hashes (install time)."""

    code = "llm_model_unavailable"
