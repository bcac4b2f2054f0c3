"""Live scene delivery to the operator client: the Gaussians and the mesh as a snapshot and then deltas
over a WebSocket (``/v1/stream``), and the newest ``.spz`` over HTTP. ``router`` is the app's to include."""

from ._hub import FRAME, KIND_DELTA, KIND_MESH, KIND_SNAPSHOT, SplatHub, StreamSettings
from ._routes import hub_of, router

__all__ = [
    "FRAME",
    "KIND_DELTA",
    "KIND_MESH",
    "KIND_SNAPSHOT",
    "SplatHub",
    "StreamSettings",
    "hub_of",
    "router",
]
