"""CognitiveReality: the sandbox: executes router decisions in isolated copies of the scene state
and scores them (tool match, BFCL-style full call, effect, abstention, unsafe proposals), replays
map changes (frozen / latest / causal) and scores referring expressions. ``cogreal bench``."""

from ._agents import AgentReply, OracleAgent, ReplayAgent, RouterAgent
from ._errors import BenchInputError, SandboxError, SandboxRuntimeError
from ._run import CaseOutcome, evaluate_case, run_cases
from ._score import (
    ERROR_TYPES,
    CallScore,
    Goal,
    State,
    normalize,
    score_decision,
    score_effect,
    unsafe_reasons,
)
from ._world import Applied, ReplayStore, SceneBank, World

__all__ = [
    "ERROR_TYPES",
    "AgentReply",
    "Applied",
    "BenchInputError",
    "CallScore",
    "CaseOutcome",
    "Goal",
    "OracleAgent",
    "ReplayAgent",
    "ReplayStore",
    "RouterAgent",
    "SandboxError",
    "SandboxRuntimeError",
    "SceneBank",
    "State",
    "World",
    "evaluate_case",
    "normalize",
    "run_cases",
    "score_decision",
    "score_effect",
    "unsafe_reasons",
]
