"""The robot's pose on ``/v1/events``: a ``robot`` event whenever the pose moved, at most
``ServerSettings.robot_event_hz`` a second, published by the server's tick.

``{"pose": {"x", "y", "yaw"}, "moving", "mission_id"}`` (metres, radians, map frame; rounded to a
millimetre / milliradian). A global event: every token that may open ``/v1/events`` sees it, as every
token may read the scene's robot pose. Samples are not kept for replay (the next one supersedes
them; a reconnecting client gets the next within ``1 / robot_event_hz`` s): they go to the streams
that subscribed here, not through the event log (``ctx.events``, durable across workers), carry no
SSE ``id`` and leave ``Last-Event-ID`` where it was. A pose that is not finite is never sent. The
pose that ends a motion is always sent, one interval late at most.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from tools import Event, Subscribers, ToolContext

_MIN_MOVE_M = 0.005  # below this (and a milliradian of turn) the pose did not move
_MIN_TURN_RAD = 0.001


class RobotPoseFeed:
    """Call ``tick()`` from the server's timer (a worker thread); it publishes what changed."""

    def __init__(self, ctx: ToolContext, max_hz: float) -> None:
        if not (math.isfinite(max_hz) and max_hz > 0):
            raise ValueError(f"max_hz must be a positive number, got {max_hz}")
        self.ctx = ctx
        self.min_interval_s = 1.0 / max_hz
        self._sent: tuple[float, float, float, bool] | None = None
        self._sent_at = -math.inf
        self.published = 0
        self._subscribers = Subscribers()

    def subscribe(self, callback: Callable[[Event], None]) -> int:
        """``callback(event)`` for each sample (``seq`` 0: not an event-log entry); a handle."""
        return self._subscribers.add(callback)

    def unsubscribe(self, handle: int) -> None:
        self._subscribers.remove(handle)

    def tick(self) -> bool:
        """Publish the pose if it changed and the interval has passed; whether it published."""
        state = self.ctx.robot.state()
        pose = state.pose
        if pose is None or not all(math.isfinite(v) for v in (pose.x, pose.y, pose.yaw)):
            return False
        now = self.ctx.clock.now()
        cur = (round(pose.x, 3), round(pose.y, 3), round(pose.yaw, 3), state.moving)
        if self._sent is not None:
            x, y, yaw, moving = self._sent
            turned = abs(math.remainder(cur[2] - yaw, math.tau))
            same = math.hypot(cur[0] - x, cur[1] - y) < _MIN_MOVE_M and turned < _MIN_TURN_RAD
            if same and moving == cur[3]:
                return False
        if now - self._sent_at < self.min_interval_s:
            return False
        data: dict[str, object] = {
            "pose": {"x": cur[0], "y": cur[1], "yaw": cur[2]},
            "moving": cur[3],
            "mission_id": state.mission_id,
        }
        event = Event(seq=0, type="robot", session_id=None, timestamp=now, data=data)
        for callback in self._subscribers.now():
            callback(event)
        self._sent, self._sent_at = cur, now
        self.published += 1
        return True
