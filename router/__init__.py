"""CognitiveReality: the router turns words and rays into typed decisions.

``Router(config).route(RouterInput(...))`` is the one entry point: pre-router, rules or LLM router,
post-validator; robot-directed decisions are staged by the ``ConfirmationGate``.
"""

from tools import UnknownProposalError  # one class: the gate's proposals are the tools'

from ._agent import Agent, AgentResult
from ._asr import ASRNotConfiguredError, Vocabulary, transcribe, vocabulary, vocabulary_prompt
from ._audio import MAX_AUDIO_S, AudioError, decode_audio
from ._config import PRESETS, ASRConfig, LLMConfig, RouterConfig
from ._decisions import (
    DECISION_KINDS,
    MISSION_NAMES,
    ClarifyDecision,
    ClarifyReason,
    ConfirmDecision,
    Decision,
    MissionArguments,
    MissionDecision,
    NoCallDecision,
    RefuseDecision,
    ToolCallDecision,
    decision_json_schema,
    is_robot_directed,
    parse_decision,
)
from ._errors import (
    ASRError,
    LLMContextOverflowError,
    LLMError,
    LLMResponseError,
    LLMTimeoutError,
    RouterError,
    RouterInputError,
    RouterRuntimeError,
)
from ._gate import ConfirmationGate, GateOutcome, GateStatus, Redirect
from ._grounding import GroundedReference, Grounding, Ray, RayHit, cast_ray, cast_ray_reference, ground
from ._inputs import HistoryTurn, RouteResult, RouterInput, ValidationIssue, ValidationReport
from ._lexicon import normalize
from ._llm import LLMCall, LLMOutput, LLMRouter, load_prompt
from ._prerouter import policy_check, pre_route
from ._router import Router
from ._serialize import SceneContext, serialize_scene
from ._validator import PostValidator
from ._whisper import ASRModelError, DecodeOptions, WhisperASR, assemble_whisper, rescore, whisper_dir

__all__ = [
    "DECISION_KINDS",
    "MAX_AUDIO_S",
    "MISSION_NAMES",
    "PRESETS",
    "ASRConfig",
    "ASRError",
    "ASRModelError",
    "ASRNotConfiguredError",
    "Agent",
    "AgentResult",
    "AudioError",
    "ClarifyDecision",
    "ClarifyReason",
    "ConfirmDecision",
    "ConfirmationGate",
    "Decision",
    "DecodeOptions",
    "GateOutcome",
    "GateStatus",
    "GroundedReference",
    "Grounding",
    "HistoryTurn",
    "LLMCall",
    "LLMConfig",
    "LLMContextOverflowError",
    "LLMError",
    "LLMOutput",
    "LLMResponseError",
    "LLMRouter",
    "LLMTimeoutError",
    "MissionArguments",
    "MissionDecision",
    "NoCallDecision",
    "PostValidator",
    "Ray",
    "RayHit",
    "Redirect",
    "RefuseDecision",
    "RouteResult",
    "Router",
    "RouterConfig",
    "RouterError",
    "RouterInput",
    "RouterInputError",
    "RouterRuntimeError",
    "SceneContext",
    "ToolCallDecision",
    "UnknownProposalError",
    "ValidationIssue",
    "ValidationReport",
    "Vocabulary",
    "WhisperASR",
    "assemble_whisper",
    "cast_ray",
    "cast_ray_reference",
    "decision_json_schema",
    "decode_audio",
    "ground",
    "is_robot_directed",
    "load_prompt",
    "normalize",
    "parse_decision",
    "policy_check",
    "pre_route",
    "rescore",
    "serialize_scene",
    "transcribe",
    "vocabulary",
    "vocabulary_prompt",
    "whisper_dir",
]
