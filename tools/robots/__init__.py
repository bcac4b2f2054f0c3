"""Robot adapters behind one gateway protocol (``_protocol``): the in-process simulator, ROS 2 /
Nav2 (``tools.robots.ros2``, needs the ``ros`` extra: rclpy wheels) and VDA 5050 over MQTT
(``tools.robots.vda5050``). ``AdapterGateway`` turns any adapter into the ``tools.RobotGateway``
the confirmation gate releases missions to."""

from ._drive import DriveModel
from ._gateway import AdapterGateway, GatewayConfig
from ._protocol import (
    GOAL_STATUS_CODES,
    TERMINAL_STATES,
    AdapterStats,
    CancelResult,
    FramedPose,
    GoalState,
    GoalUpdate,
    NavGoal,
    RobotAdapter,
    SubmitResult,
)
from ._sim import SimAdapter, sim_gateway

__all__ = [
    "GOAL_STATUS_CODES",
    "TERMINAL_STATES",
    "AdapterGateway",
    "AdapterStats",
    "CancelResult",
    "DriveModel",
    "FramedPose",
    "GatewayConfig",
    "GoalState",
    "GoalUpdate",
    "NavGoal",
    "RobotAdapter",
    "SimAdapter",
    "SubmitResult",
    "sim_gateway",
]
