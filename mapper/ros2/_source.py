"""``Ros2Source``: the robot's RGB-D and pose over ROS 2 as a stream of mapper ``Frame`` s.

Two rclpy nodes in their own context (its own domain id) subscribe to colour + depth ``sensor_msgs/Image``
and to ``sensor_msgs/CameraInfo`` + a pose topic; each spins its own executor on a daemon thread, so an
image backlog never delays a pose or the camera's intrinsics. Each image is decoded at once (strictly: ``mapper.ros2._decode``) and paired by ``ApproxTimeMatcher``; a pair waits
until the pose stream covers its stamp (``pose_wait_s`` at most), then goes to a bounded queue the mapper
drains with ``frames()``. A bad message is counted (``stats().bad``), logged (rate-limited) and dropped;
an exception in a callback or in an executor never leaves the ROS threads: the executor's failure ends
the stream with ``error`` set, the process goes on.

Frame timestamps are seconds since the first message's stamp (any topic), so pose and image stamps stay
on one clock; ``stats().origin_ns`` is that stamp, and ``capture_time(t)`` turns a frame time back into
its stamp (the published robot pose carries it: tools compare it with their own clock).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Iterator
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from .._errors import MessageError, PoseError, StreamError
from .._poses import ExternalPoses
from ..datasets._frame import F32, U8, Frame, Intrinsics, PoseSample
from ._config import QoSConfig, Ros2IngestConfig
from ._decode import decode_color, decode_depth, distortion_of, intrinsics_of, pose_of, stamp_ns
from ._matcher import COLOR, DEPTH, ApproxTimeMatcher

log = logging.getLogger("mapper.ros2")


class Ros2IngestStats(BaseModel):
    """What the ingest saw: every message received is counted once, in ``frames_out`` (via a pair) or a
    drop counter."""

    model_config = ConfigDict(frozen=True)

    received: dict[str, int] = Field(description="messages per stream: color, depth, info, pose")
    bad: dict[str, int] = Field(description="messages refused, by reason (encoding, size, frame, ...)")
    pairs: int
    unmatched: dict[str, int]
    out_of_order: dict[str, int]
    dropped_queue: dict[str, int] = Field(description="matcher queue full: oldest unpaired dropped")
    dropped_busy: int = Field(description="frames dropped because the mapper fell behind (frame_queue)")
    pose_late: int = Field(description="frames released without a pose covering their stamp")
    frames_out: int
    frames_out_fps: float | None = Field(description="frames handed out per second, first to last")
    distortion_ignored: bool
    callback_errors: int
    origin_ns: int | None
    error: str | None


def qos_profile(c: QoSConfig) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=c.depth,
        reliability=ReliabilityPolicy.RELIABLE
        if c.reliability == "reliable"
        else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if c.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )


class _Pending:
    __slots__ = ("arrived", "color", "depth", "stamp_ns")

    def __init__(self, stamp: int, color: U8, depth: F32, arrived: float) -> None:
        self.stamp_ns, self.color, self.depth, self.arrived = stamp, color, depth, arrived


class Ros2Source:
    """A live ``FrameStream`` (``mapper._stream``) fed by ROS 2 topics."""

    name = "ros2"

    def __init__(self, config: Ros2IngestConfig | None = None) -> None:
        self.config = c = config or Ros2IngestConfig()
        self.intrinsics: Intrinsics | None = None
        self._poses = (
            None
            if c.pose_type == "tracker"
            else ExternalPoses([], time_offset=c.time_offset_s, max_gap=c.max_gap_s)
        )
        self._cv = threading.Condition()
        self._matcher: ApproxTimeMatcher[Any] = ApproxTimeMatcher(round(c.slop_s * 1e9), c.queue_size)
        self._pending: deque[_Pending] = deque()
        self._ready: deque[tuple[Frame, int]] = deque()
        # (index, timestamp, stamp ns, monotonic s) of every frame handed out
        self.delivered: list[tuple[int, float, int, float]] = []
        self._received: Counter[str] = Counter()
        self._bad: Counter[str] = Counter()
        self._dropped_busy = 0
        self._pose_late = 0
        self._frames_out = 0
        self._callback_errors = 0
        self._distortion = False
        self._origin: int | None = None
        self._first_out: float | None = None  # monotonic time of the first / last frame handed out
        self._last_out: float | None = None
        self._index = 0
        self.error: StreamError | None = None
        self._closed = threading.Event()
        self._threads: list[threading.Thread] = []
        self._ctx: Any = None
        self._nodes: list[Any] = []
        self._execs: list[Any] = []

    # -- lifecycle ------------------------------------------------------------------------------
    def start(self) -> None:
        """Create the node and spin it on its own thread; ``StreamError`` when ROS 2 is missing or
        cannot start (nothing is left running then)."""
        c = self.config
        try:
            import rclpy
            from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
            from nav_msgs.msg import Odometry
            from rclpy.context import Context
            from rclpy.executors import SingleThreadedExecutor
            from rclpy.signals import SignalHandlerOptions
            from sensor_msgs.msg import CameraInfo, Image
        except ImportError as exc:
            raise StreamError(f"ROS 2 is not installed ({exc}): pip install -e '.[ros]'") from exc
        try:
            self._ctx = Context()
            rclpy.init(
                context=self._ctx, domain_id=c.domain_id, signal_handler_options=SignalHandlerOptions.NO
            )
            ns = c.namespace or None
            # two nodes, two executors, two threads: CameraInfo and poses (small, cheap) never queue behind a
            # backlog of images (a frame would wait for its pose, or arrive before any camera is known)
            meta = rclpy.create_node(c.node_name, context=self._ctx, namespace=ns)
            images = rclpy.create_node(f"{c.node_name}_images", context=self._ctx, namespace=ns)
            self._nodes = [meta, images]
            meta.create_subscription(
                CameraInfo, c.info_topic, self._guard(self._on_info), qos_profile(c.info_qos)
            )
            if c.pose_type != "tracker":
                kind = {"amcl": PoseWithCovarianceStamped, "odom": Odometry, "pose": PoseStamped}[c.pose_type]
                meta.create_subscription(
                    kind, c.pose_topic, self._guard(self._on_pose), qos_profile(c.pose_qos)
                )
            for topic, cb in ((c.color_topic, self._on_color), (c.depth_topic, self._on_depth)):
                images.create_subscription(Image, topic, self._guard(cb), qos_profile(c.image_qos))
            for node in self._nodes:
                ex = SingleThreadedExecutor(context=self._ctx)
                ex.add_node(node)
                self._execs.append(ex)
        except Exception as exc:
            self.close()
            raise StreamError(f"ROS 2 node could not start: {exc}") from exc
        for ex, name in zip(self._execs, ("ros2-ingest-meta", "ros2-ingest-images"), strict=True):
            t = threading.Thread(target=self._spin, args=(ex,), name=name, daemon=True)
            self._threads.append(t)
            t.start()

    def _spin(self, executor: Any) -> None:
        try:
            while not self._closed.is_set() and self._ctx is not None and self._ctx.ok():
                executor.spin_once(timeout_sec=0.05)
                self._release()
        except Exception as exc:  # the executor died: the stream ends, the process does not
            if self._closed.is_set():
                return
            log.error("ROS 2 executor stopped: %s", exc)
            with self._cv:
                self.error = StreamError(f"ROS 2 executor stopped: {exc}")
                self._cv.notify_all()

    def close(self) -> None:
        """Stop spinning and tear the nodes down; never raises."""
        self._closed.set()
        with self._cv:
            self._cv.notify_all()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        steps: list[tuple[str, Any]] = [("executor", e) for e in self._execs] + [
            ("node", n) for n in self._nodes
        ]
        for what, obj in [*steps, ("context", self._ctx)]:
            if obj is None:
                continue
            try:
                if what == "executor":
                    obj.shutdown(timeout_sec=1.0)
                elif what == "node":
                    obj.destroy_node()
                elif obj.ok():
                    obj.try_shutdown()
            except Exception as exc:  # teardown of a broken context: logged, not raised
                log.warning("ROS 2 teardown (%s): %s", what, exc)
        self._execs, self._nodes, self._threads, self._ctx = [], [], [], None

    # -- FrameStream ----------------------------------------------------------------------------
    def wait_ready(self, stop: threading.Event | None = None) -> Intrinsics:
        """Block until a valid CameraInfo arrived; ``StreamError`` after ``wait_info_s`` or on failure."""
        end = time.monotonic() + self.config.wait_info_s
        with self._cv:
            while self.intrinsics is None:
                if self.error is not None:
                    raise self.error
                if (stop is not None and stop.is_set()) or self._closed.is_set():
                    raise StreamError("stopped before a CameraInfo arrived")
                left = end - time.monotonic()
                if left <= 0:
                    raise StreamError(
                        f"no valid CameraInfo on {self.config.info_topic!r} within {self.config.wait_info_s} s "
                        f"(bad: {dict(self._bad)})"
                    )
                self._cv.wait(min(left, 0.1))
            return self.intrinsics

    def external_poses(self) -> ExternalPoses | None:
        return self._poses

    def reference_trajectory(self) -> None:
        return None

    def frames(self, stop: threading.Event | None = None) -> Iterator[Frame]:
        """The matched frames in time order, as they come; ends on ``stop``, ``max_frames``,
        ``idle_timeout_s`` without a frame, ``close()`` or an executor failure (``error``)."""
        c = self.config
        last = time.monotonic()
        n = 0
        while c.max_frames is None or n < c.max_frames:
            with self._cv:
                while not self._ready:
                    if (
                        (stop is not None and stop.is_set())
                        or self._closed.is_set()
                        or self.error is not None
                    ):
                        return
                    if c.idle_timeout_s is not None and time.monotonic() - last > c.idle_timeout_s:
                        return
                    self._cv.wait(0.05)
                    self._release_locked()
                f, ns = self._ready.popleft()
                self._frames_out += 1
                now = time.monotonic()
                self.delivered.append((f.index, f.timestamp, ns, now))
                self._first_out = now if self._first_out is None else self._first_out
                self._last_out = now
            last = time.monotonic()
            n += 1
            yield f

    def capture_time(self, t: float) -> float | None:
        """Stream time ``t`` (a frame's ``timestamp``) as the message stamp it came with, in seconds on the
        robot's clock (since the epoch for a robot on system time); None before the first message."""
        with self._cv:
            origin = self._origin
        return None if origin is None else origin / 1e9 + t

    def stats(self) -> Ros2IngestStats:
        with self._cv:
            m = self._matcher.stats
            return Ros2IngestStats(
                received=dict(self._received),
                bad=dict(self._bad),
                pairs=m.pairs,
                unmatched={"color": m.unmatched[COLOR], "depth": m.unmatched[DEPTH]},
                out_of_order={"color": m.out_of_order[COLOR], "depth": m.out_of_order[DEPTH]},
                dropped_queue={"color": m.dropped_queue[COLOR], "depth": m.dropped_queue[DEPTH]},
                dropped_busy=self._dropped_busy,
                pose_late=self._pose_late,
                frames_out=self._frames_out,
                frames_out_fps=None
                if self._first_out is None or self._last_out is None or self._frames_out < 2
                else round((self._frames_out - 1) / max(1e-9, self._last_out - self._first_out), 3),
                distortion_ignored=self._distortion,
                callback_errors=self._callback_errors,
                origin_ns=self._origin,
                error=None if self.error is None else str(self.error),
            )

    # -- callbacks (ROS thread) -----------------------------------------------------------------
    def _guard(self, fn: Any) -> Any:
        def cb(msg: Any) -> None:
            try:
                fn(msg)
            except MessageError as exc:
                self._count_bad(exc.kind, f"{exc}")
            except Exception as exc:  # a bug or a broken message type: counted, never raised into rclpy
                with self._cv:
                    self._callback_errors += 1
                    k = self._callback_errors
                if k <= 3 or k % 100 == 0:
                    log.exception("ROS 2 ingest callback failed (%d so far): %s", k, exc)

        return cb

    def _count_bad(self, kind: str, why: str) -> None:
        with self._cv:
            self._bad[kind] += 1
            k = self._bad[kind]
        if k <= 3 or k % 100 == 0:
            log.warning("ROS 2 message dropped (%s, %d so far): %s", kind, k, why)

    def _stamp(self, msg: Any) -> int:
        from ._decode import stamp_of

        stamp_of(msg)  # validates
        ns = stamp_ns(msg)
        with self._cv:
            if self._origin is None:
                self._origin = ns
        return ns

    def _rel(self, ns: int) -> float:
        assert self._origin is not None
        return (ns - self._origin) * 1e-9

    def _on_info(self, msg: Any) -> None:
        with self._cv:
            self._received["info"] += 1
        K = intrinsics_of(msg)
        with self._cv:
            if self.intrinsics is None:
                self.intrinsics = K
                self._distortion = distortion_of(msg)
                if self._distortion:
                    log.warning(
                        "CameraInfo reports distortion %s: the mapper assumes rectified images", list(msg.d)
                    )
                self._cv.notify_all()
            elif K != self.intrinsics:
                raise MessageError(
                    "info_changed", "camera_info", f"{K} differs from the first {self.intrinsics}"
                )

    def _image(self, stream: int, msg: Any) -> None:
        name = "color" if stream == COLOR else "depth"
        with self._cv:
            self._received[name] += 1
            K = self.intrinsics
        if K is None:
            raise MessageError("no_info", name, f"no CameraInfo yet on {self.config.info_topic!r}")
        ns = self._stamp(msg)
        img = decode_color(msg, K, self.config) if stream == COLOR else decode_depth(msg, K, self.config)
        now = time.monotonic()
        with self._cv:
            for c_ns, color, _d_ns, depth in self._matcher.push(stream, ns, img):
                self._pending.append(_Pending(c_ns, color, depth, now))  # the colour stamp: the frame's
            cap = max(self.config.frame_queue, 64)
            while len(self._pending) > cap:
                self._pending.popleft()
                self._dropped_busy += 1
            self._release_locked()

    def _on_color(self, msg: Any) -> None:
        self._image(COLOR, msg)

    def _on_depth(self, msg: Any) -> None:
        self._image(DEPTH, msg)

    def _on_pose(self, msg: Any) -> None:
        with self._cv:
            self._received["pose"] += 1
        assert self._poses is not None
        ns = self._stamp(msg)
        s = pose_of(msg, self.config)
        try:
            self._poses.push(PoseSample(timestamp=self._rel(ns), T=s.T, sigma=s.sigma))
        except PoseError as exc:
            raise MessageError("pose_out_of_order", "pose.header.stamp", str(exc)) from exc
        self._release()

    # -- release: pending pairs -> frames ---------------------------------------------------------
    def _release(self) -> None:
        with self._cv:
            self._release_locked()

    def _release_locked(self) -> None:
        c = self.config
        now = time.monotonic()
        latest = None if self._poses is None else self._poses.latest()
        moved = False
        while self._pending:
            p = self._pending[0]
            t = self._rel(p.stamp_ns)
            covered = self._poses is None or (latest is not None and latest >= t + c.time_offset_s - 1e-9)
            if not covered and now - p.arrived < c.pose_wait_s:
                break
            self._pending.popleft()
            if not covered:
                self._pose_late += 1
            assert self.intrinsics is not None
            f = Frame(
                index=self._index,
                timestamp=t,
                color=p.color,
                depth=p.depth,
                intrinsics=self.intrinsics,
            )
            self._index += 1
            self._ready.append((f, p.stamp_ns))
            while len(self._ready) > c.frame_queue:
                self._ready.popleft()
                self._dropped_busy += 1
            moved = True
        if moved:
            self._cv.notify_all()
