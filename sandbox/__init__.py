"""CognitiveReality: the sandbox: executes router decisions in isolated copies of the scene state
and scores them (tool match, BFCL-style full call, effect, abstention, unsafe proposals), replays
map changes (frozen / latest / causal) and scores referring expressions. ``cogreal bench``."""

from ._agents import AgentReply, OracleAgent, ReplayAgent, RouterAgent
from ._compare import bootstrap_ci, compare, mcnemar_exact
from ._errors import BenchInputError, SandboxError, SandboxRuntimeError
from ._replay import CONDITIONS, EpisodeOutcome, ReferringOutcome, gt_scene_model, run_episode, run_referring
from ._report import aggregate, markdown, write_report
from ._run import (
    CaseOutcome,
    EpisodeItem,
    ItemFailure,
    Outcome,
    ReferringItem,
    WorkItem,
    evaluate_case,
    outcome_row,
    run_cases,
)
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
from ._world import Applied, CachedStore, ReplayStore, SceneBank, World

__all__ = [
    "CONDITIONS",
    "ERROR_TYPES",
    "AgentReply",
    "Applied",
    "BenchInputError",
    "CachedStore",
    "CallScore",
    "CaseOutcome",
    "EpisodeItem",
    "EpisodeOutcome",
    "Goal",
    "ItemFailure",
    "OracleAgent",
    "Outcome",
    "ReferringItem",
    "ReferringOutcome",
    "ReplayAgent",
    "ReplayStore",
    "RouterAgent",
    "SandboxError",
    "SandboxRuntimeError",
    "SceneBank",
    "State",
    "WorkItem",
    "World",
    "aggregate",
    "bootstrap_ci",
    "compare",
    "evaluate_case",
    "gt_scene_model",
    "markdown",
    "mcnemar_exact",
    "normalize",
    "outcome_row",
    "run_cases",
    "run_episode",
    "run_referring",
    "score_decision",
    "score_effect",
    "unsafe_reasons",
    "write_report",
]
