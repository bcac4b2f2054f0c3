"""A live frame source (e.g. ``mapper.ros2.Ros2Source``): unlike a ``Dataset`` it has no length and no
random access; its intrinsics are known once ``wait_ready`` returns and its poses arrive as it runs.

A stream may also have ``capture_time(t) -> float | None``: frame time ``t`` on the source's own clock
(``Ros2Source``: the message stamp); the live mapper stamps the published robot pose with it."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from typing import Protocol, runtime_checkable

from ._poses import ExternalPoses
from .datasets._frame import Frame, Intrinsics


@runtime_checkable
class FrameStream(Protocol):
    name: str

    def start(self) -> None:
        """Begin receiving (raises ``StreamError`` when the source cannot start)."""
        ...

    def wait_ready(self, stop: threading.Event | None = None) -> Intrinsics:
        """Block until the camera's intrinsics are known (``StreamError`` on timeout)."""
        ...

    def external_poses(self) -> ExternalPoses | None:
        """The live pose stream the source fills (None: the mapper tracks on its own)."""
        ...

    def frames(self, stop: threading.Event | None = None) -> Iterator[Frame]:
        """Frames in time order as they arrive, until the source ends or ``stop`` is set."""
        ...

    def close(self) -> None: ...
