"""Pin the public names of ``tools`` and ``server``: adding or removing one is a visible change."""

import server
import tools

TOOLS_CORE = {
    "REGISTRY", "get_registry", "tool_schemas", "execute", "validate_arguments", "ToolContext", "ToolConfig",
    "SearchConfig", "VLMConfig", "ToolSpec", "ToolKind", "ToolAnnotations", "SessionState", "SceneView",
    "DialogueTurn", "Proposal", "ProposalResult", "MissionInfo", "RobotGateway", "SimulatedRobot", "SimRobotConfig",
    "SimClock", "WallClock", "Event", "EventBus", "ResolvedRef", "Pose2D", "ToolError", "ToolRuntimeError",
    "ToolArgumentError", "UnknownToolError", "UnknownObjectIdError", "UnresolvableObjectError", "OutOfBoundsError",
    "NoFreeGoalError", "ProposalStateError", "UnknownProposalError", "VLMNotConfiguredError", "VLMError",
    "RobotUnavailableError",
}  # fmt: skip
SERVER = {
    "DEV_TOKENS", "AuthenticationError", "BadRequestError", "PayloadTooLargeError", "PermissionDeniedError",
    "RegistryMCPServer", "Role", "ServerError", "ServerSettings", "create_app", "require_role", "require_tool",
    "role_from_header",
}  # fmt: skip


def test_tools_exports() -> None:
    assert set(tools.__all__) >= TOOLS_CORE
    assert len(tools.__all__) == len(set(tools.__all__))
    for name in tools.__all__:
        assert hasattr(tools, name), name


def test_server_exports() -> None:
    assert set(server.__all__) == SERVER
    for name in server.__all__:
        assert hasattr(server, name), name
