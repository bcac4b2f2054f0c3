"""Build a robot gateway from a name and options (what ``cogreal serve --robot`` uses)."""

from __future__ import annotations

from typing import Literal

from ._gateway import AdapterGateway, GatewayConfig
from ._protocol import RobotAdapter
from .ros2 import Ros2Adapter, Ros2Config
from .vda5050 import VdaAdapter, VdaConfig

RobotKind = Literal["ros2", "vda5050"]


def make_adapter(
    kind: RobotKind,
    *,
    ros_domain_id: int | None = None,
    ros_namespace: str = "",
    mqtt_host: str = "127.0.0.1",
    mqtt_port: int = 1883,
    vda_manufacturer: str = "cogreal",
    vda_serial: str = "agv-1",
) -> RobotAdapter:
    if kind == "ros2":
        return Ros2Adapter(Ros2Config(domain_id=ros_domain_id, namespace=ros_namespace))
    return VdaAdapter(
        VdaConfig(host=mqtt_host, port=mqtt_port, manufacturer=vda_manufacturer, serial_number=vda_serial)
    )


def make_gateway(adapter: RobotAdapter, config: GatewayConfig | None = None) -> AdapterGateway:
    """Start ``adapter`` and wrap it as the ``tools.RobotGateway`` of a ``ToolContext``."""
    adapter.start()
    return AdapterGateway(adapter, config)
