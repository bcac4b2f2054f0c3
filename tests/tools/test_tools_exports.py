"""Pin the public names of ``tools``: adding or removing one is a visible change."""

import tools

TOOLS_EXPORTS = {
    "Dispatcher", "agent_state_for", "DurableEventBus", "EventSource", "server_context",
    "AnswerVisualQuestionArgs", "ArgsModel", "Box", "CallScope", "CancelMissionArgs", "CancelResult", "Clock",
    "DescribeObjectArgs", "DescribeObjectResult", "DialogueTurn", "Event", "EventBus", "FieldIssue",
    "FindObjectsArgs", "FindObjectsResult", "ForgetArgs", "ForgetResult", "HighlightObjectsArgs",
    "HighlightResult", "JSON_SCHEMA_DIALECT", "ListObjectsArgs", "ListObjectsResult", "MissionInfo",
    "MissionStatusArgs", "MissionStatusResult", "NavigateToArgs", "NoFreeGoalError", "NoPathError",
    "NotLocalizedError", "ObjectBrief", "OutOfBoundsError", "PathPoint", "PlannerConfig", "Pose2D",
    "Proposal", "ProposalError", "ProposalResult", "ProposalStateError", "QualityReportArgs",
    "QualityReportResult", "REGISTRY", "RecallArgs", "RecallResult", "RememberArgs", "RememberResult",
    "ResolvedRef", "ResultModel", "RobotGateway", "RobotState", "RobotUnavailableError", "SafetyConfig", "SceneEmptyError",
    "SceneSummaryArgs", "SceneSummaryResult", "SceneView", "SearchConfig", "SessionState",
    "SetViewpointArgs", "SimClock", "SimRobotConfig", "SpatialQueryArgs",
    "SpatialQueryResult", "StartMissionArgs", "StoreFailureError", "Subscribers", "ToolAnnotations", "ToolArgumentError",
    "ToolConfig", "ToolContext", "ToolError", "ToolKind", "ToolRuntimeError", "ToolSpec",
    "UnknownMemoryError", "UnknownMissionError", "UnknownObjectIdError", "UnknownPlaceError",
    "UnknownProposalError", "UnknownSceneVersionError", "UnknownToolError", "UnresolvableObjectError",
    "VLMClient", "VLMConfig", "VLMError", "VLMNotConfiguredError", "ViewpointResult",
    "ViewpointUnavailableError", "VisualAnswer", "WallClock", "Waypoint", "execute", "get_registry",
    "point_problem", "revalidate_proposal", "run_validated", "tool_schemas", "validate_arguments"
}  # fmt: skip


def test_tools_exports() -> None:
    assert set(tools.__all__) == TOOLS_EXPORTS
    assert len(tools.__all__) == len(set(tools.__all__))
    for name in tools.__all__:
        assert hasattr(tools, name), name
