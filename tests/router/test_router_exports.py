"""Pin the public names of ``router``: adding or removing an export is a visible change."""

import router

ROUTER_EXPORTS = {
    "ASRConfig", "ASRError", "ASRNotConfiguredError", "Agent", "AgentResult", "ClarifyDecision", "ClarifyReason",
    "ConfirmDecision", "ConfirmationGate", "DECISION_KINDS", "Decision", "GateOutcome", "GateStatus",
    "GroundedReference", "Grounding", "HistoryTurn", "LLMCall", "LLMConfig", "LLMError", "LLMOutput",
    "LLMContextOverflowError", "LLMResponseError", "LLMRouter", "LLMTimeoutError", "MISSION_NAMES", "MissionArguments", "MissionDecision",
    "NoCallDecision", "PRESETS", "PostValidator", "Ray", "RayHit", "Redirect", "RefuseDecision", "RouteResult",
    "Router", "RouterConfig", "RouterError", "RouterInput", "RouterInputError", "RouterRuntimeError",
    "SceneContext", "ToolCallDecision", "UnknownProposalError", "ValidationIssue", "ValidationReport", "cast_ray",
    "cast_ray_reference", "decision_json_schema", "ground", "is_robot_directed", "load_prompt", "normalize",
    "parse_decision", "policy_check", "pre_route", "serialize_scene", "transcribe",
    "MAX_AUDIO_S", "ASRModelError", "AudioError", "WhisperASR", "assemble_whisper", "decode_audio",
    "vocabulary_prompt", "whisper_dir", "Vocabulary", "vocabulary", "DecodeOptions", "rescore",
}  # fmt: skip


def test_router_exports() -> None:
    assert set(router.__all__) == ROUTER_EXPORTS
    for name in router.__all__:
        assert hasattr(router, name), name


def test_prompt_is_packaged() -> None:
    text = router.load_prompt("v1")
    assert "{tools}" in text and "tool_call" in text


def test_router_errors_carry_status_and_payload() -> None:
    """Every router error answers with its own status and a body shaped like the tools' errors."""
    cases = {
        router.RouterInputError: (400, "invalid_router_input"),
        router.ASRNotConfiguredError: (422, "asr_not_configured"),
        router.ASRModelError: (503, "asr_unavailable"),
        router.ASRError: (502, "asr_failed"),
        router.LLMTimeoutError: (504, "llm_timeout"),
        router.RouterRuntimeError: (500, "router_runtime_error"),
    }
    for cls, (status, code) in cases.items():
        exc = cls("why", field="f")
        assert (exc.http_status, exc.code) == (status, code), cls
        assert exc.to_payload() == {"error": code, "message": "f: why", "field": "f", "issues": []}
    audio = router.AudioError("silent_audio", "nothing was said")
    assert (audio.http_status, audio.to_payload()["error"], audio.field) == (422, "silent_audio", "audio")
    assert issubclass(router.RouterRuntimeError, RuntimeError)
