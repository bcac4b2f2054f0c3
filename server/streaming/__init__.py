"""Live scene delivery to the operator client: the Gaussians and the mesh as a snapshot and then deltas
over a WebSocket (``/v1/stream``), the newest ``.spz`` over HTTP, and remote stereo over WebRTC
(``POST /v1/webrtc/offer``). ``router`` is the app's to include."""

from ._hub import FRAME, KIND_DELTA, KIND_MESH, KIND_SNAPSHOT, SplatHub, StreamSettings
from ._routes import hub_of, router
from ._webrtc import close_stereo_sessions
from ._webrtc import router as _webrtc_router
from ._webrtc_models import CHUNK, StereoSettings

router.include_router(_webrtc_router)

__all__ = [
    "CHUNK",
    "FRAME",
    "KIND_DELTA",
    "KIND_MESH",
    "KIND_SNAPSHOT",
    "SplatHub",
    "StereoSettings",
    "StreamSettings",
    "close_stereo_sessions",
    "hub_of",
    "router",
]
