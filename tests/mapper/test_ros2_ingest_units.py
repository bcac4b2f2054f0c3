"""The ROS 2 ingest without ROS: the approximate-time matcher against its slow reference, the strict message
decoding (bad input raises a typed, counted error), and the source's handling of bad messages."""

from __future__ import annotations

import math
import random
from types import SimpleNamespace as NS
from typing import Any

import numpy as np
import pytest

from mapper._errors import MessageError, StreamError
from mapper.datasets import Intrinsics
from mapper.ros2 import (
    ApproxTimeMatcher,
    Ros2IngestConfig,
    Ros2Source,
    decode_color,
    decode_depth,
    intrinsics_of,
    match_reference,
    pose_of,
    stamp_of,
)

K = Intrinsics(width=8, height=6, fx=10.0, fy=10.0, cx=3.5, cy=2.5)
CFG = Ros2IngestConfig()


# -- time matcher -------------------------------------------------------------------------------------
def _stream(r: random.Random, n: int) -> list[int]:
    t, out = r.randint(0, 50), []
    for _ in range(n):
        t += r.choice([1, 2, 3, 5, 8, 13, 33])
        if r.random() > 0.2:
            out.append(t)
    return out


def _online(c: list[int], d: list[int], slop: int, r: random.Random, queue: int = 10_000) -> Any:
    m: ApproxTimeMatcher[int] = ApproxTimeMatcher(slop, queue)
    got: list[tuple[int, int, int, int]] = []
    ci = di = 0
    while ci < len(c) or di < len(d):  # any interleaving that keeps each stream's order
        if di >= len(d) or (ci < len(c) and r.random() < 0.5):
            got += m.push(0, c[ci], c[ci])
            ci += 1
        else:
            got += m.push(1, d[di], d[di])
            di += 1
    got += m.flush()
    return m, got


@pytest.mark.parametrize("seed", range(400))
def test_matcher_equals_reference(seed: int) -> None:
    r = random.Random(seed)
    c, d = _stream(r, r.randint(0, 30)), _stream(r, r.randint(0, 30))
    slop = r.choice([1, 2, 5, 10, 100])
    m, got = _online(c, d, slop, r)
    assert [(a, b) for a, _, b, _ in got] == match_reference(c, d, slop)
    assert all(a == ai and b == bi for a, ai, b, bi in got)  # items travel with their stamps
    s = m.stats
    assert s.pairs + s.unmatched[0] == len(c) and s.pairs + s.unmatched[1] == len(d)


def test_matcher_emits_before_the_end() -> None:
    """A pair is final once the other stream passed it: the camera need not stop for frames to flow."""
    m: ApproxTimeMatcher[str] = ApproxTimeMatcher(5, 10)
    assert m.push(0, 100, "c100") == []
    assert m.push(1, 102, "d102") == []  # colour may still get a nearer stamp to 102
    assert m.push(0, 133, "c133") == [(100, "c100", 102, "d102")]


def test_matcher_slop_out_of_order_and_bounded_queue() -> None:
    m: ApproxTimeMatcher[int] = ApproxTimeMatcher(5, 3)
    m.push(0, 100, 0)
    assert m.push(0, 100, 0) == [] and m.stats.out_of_order[0] == 1  # same stamp twice
    m.push(1, 120, 0)  # 20 > slop: colour 100 has no partner
    assert m.stats.unmatched[0] == 1
    for t in (200, 300, 400, 500, 600):  # no depth after 120: colour piles up, queue of 3
        m.push(0, t, 0)
    assert m.pending()[0] <= 3 and m.stats.dropped_queue[0] >= 1
    with pytest.raises(ValueError, match="stream"):
        m.push(2, 700, 0)
    with pytest.raises(ValueError):
        ApproxTimeMatcher(0, 3)


def test_matcher_fast_path_scales() -> None:
    """30 Hz for an hour: the online path keeps O(queue) state and pairs every frame."""
    m: ApproxTimeMatcher[None] = ApproxTimeMatcher(5_000_000, 10)
    period = 33_333_333
    for i in range(30 * 3600 // 10):
        m.push(0, i * period, None)
        m.push(1, i * period + 2_000_000, None)
    assert m.stats.pairs >= 30 * 3600 // 10 - 1 and max(m.pending()) <= 1


# -- decoding --------------------------------------------------------------------------------------
def _hdr(sec: int = 5, ns: int = 0, frame: str = "cam") -> NS:
    return NS(stamp=NS(sec=sec, nanosec=ns), frame_id=frame)


def _img(arr: np.ndarray, enc: str, step: int | None = None, data: bytes | None = None, **kw: Any) -> NS:
    a = np.ascontiguousarray(arr)
    return NS(
        header=_hdr(**kw),
        height=a.shape[0],
        width=a.shape[1],
        encoding=enc,
        is_bigendian=0,
        step=a.strides[0] if step is None else step,
        data=a.tobytes() if data is None else data,
    )


def test_decode_colour_rgb_and_bgr() -> None:
    rgb = np.random.default_rng(0).integers(0, 255, (6, 8, 3), dtype=np.uint8)
    assert np.array_equal(decode_color(_img(rgb, "rgb8"), K, CFG), rgb)
    assert np.array_equal(decode_color(_img(rgb[:, :, ::-1], "bgr8"), K, CFG), rgb)
    padded = np.zeros((6, 32), np.uint8)  # rows padded to 32 bytes (step > width * 3)
    padded[:, :24] = rgb.reshape(6, 24)
    msg = _img(padded, "rgb8", step=32)
    msg.width = 8
    assert np.array_equal(decode_color(msg, K, CFG), rgb)


def test_decode_depth_units_and_invalid_values() -> None:
    mm = np.full((6, 8), 1500, np.uint16)
    mm[0, 0] = 0
    d = decode_depth(_img(mm, "16UC1"), K, CFG)
    assert d.dtype == np.float32 and d[1, 1] == pytest.approx(1.5) and d[0, 0] == 0
    m = np.full((6, 8), 2.25, np.float32)
    m[0, :4] = [np.nan, np.inf, -1.0, 25.0]  # NaN, inf, negative, beyond depth_max_m: no return
    d = decode_depth(_img(m, "32FC1"), K, CFG)
    assert d[1, 1] == pytest.approx(2.25) and np.all(d[0, :4] == 0) and np.all(np.isfinite(d))


@pytest.mark.parametrize(
    ("msg", "kind", "field"),
    [
        (lambda: _img(np.zeros((6, 8, 4), np.uint8), "rgba8"), "encoding", "color.encoding"),
        (lambda: _img(np.zeros((6, 8, 3), np.uint8), "yuv422"), "encoding", "color.encoding"),
        (lambda: _img(np.zeros((5, 8, 3), np.uint8), "rgb8"), "size", "color.width/height"),
        (lambda: _img(np.zeros((6, 8, 3), np.uint8), "rgb8", data=b"\0" * 100), "size", "color.data"),
        (lambda: _img(np.zeros((6, 8, 3), np.uint8), "rgb8", step=10), "size", "color.step"),
    ],
)
def test_decode_colour_refuses(msg: Any, kind: str, field: str) -> None:
    with pytest.raises(MessageError) as e:
        decode_color(msg(), K, CFG)
    assert e.value.kind == kind and e.value.field == field


def test_decode_depth_refuses_colour_and_wrong_frame() -> None:
    with pytest.raises(MessageError, match="encoding") as e:
        decode_depth(_img(np.zeros((6, 8, 3), np.uint8), "rgb8"), K, CFG)
    assert e.value.kind == "encoding"
    strict = Ros2IngestConfig(camera_frame="camera_color_optical_frame")
    with pytest.raises(MessageError) as e:
        decode_depth(_img(np.zeros((6, 8), np.uint16), "16UC1", frame="other"), K, strict)
    assert e.value.kind == "frame"


def test_camera_info() -> None:
    ok = NS(width=8, height=6, k=[10.0, 0, 3.5, 0, 10.0, 2.5, 0, 0, 1], d=[0.0] * 5)
    assert intrinsics_of(ok) == K
    for bad in (
        NS(width=0, height=6, k=ok.k, d=[]),
        NS(width=8, height=6, k=[math.nan] * 9, d=[]),
        NS(width=8, height=6, k=[0.0, 0, 3.5, 0, 10.0, 2.5, 0, 0, 1], d=[]),
        NS(width=8, height=6, k=[1.0] * 4, d=[]),
    ):
        with pytest.raises(MessageError) as e:
            intrinsics_of(bad)
        assert e.value.kind == "info"


def _pose_msg(x: float = 1.0, q: tuple[float, ...] = (0, 0, 0, 1), frame: str = "map", stamp: int = 5) -> NS:
    p = NS(position=NS(x=x, y=2.0, z=0.5), orientation=NS(x=q[0], y=q[1], z=q[2], w=q[3]))
    return NS(header=_hdr(sec=stamp, frame=frame), pose=NS(pose=p, covariance=[0.01] + [0.0] * 35))


def test_pose_messages() -> None:
    s = pose_of(_pose_msg(), CFG)
    assert s.timestamp == 5.0 and s.T[0, 3] == 1.0 and s.sigma == pytest.approx(0.1)
    odom = Ros2IngestConfig(
        pose_type="odom", T_map_odom=((1, 0, 0, 10), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1))
    )
    assert pose_of(_pose_msg(frame="odom"), odom).T[0, 3] == pytest.approx(11.0)
    for msg, kind in (
        (_pose_msg(x=math.nan), "non_finite"),
        (_pose_msg(q=(0, 0, 0, math.inf)), "non_finite"),
        (_pose_msg(q=(0, 0, 0, 3.0)), "non_finite"),  # not a unit quaternion
        (_pose_msg(x=1e9), "non_finite"),
        (_pose_msg(frame="odom"), "frame"),  # amcl pose must be in map
        (_pose_msg(stamp=0), "stamp"),
    ):
        with pytest.raises(MessageError) as e:
            pose_of(msg, CFG)
        assert e.value.kind == kind
    with pytest.raises(MessageError):
        stamp_of(NS(header=NS(stamp=NS(sec=1, nanosec=2_000_000_000))))


def test_config_refuses_bad_values() -> None:
    with pytest.raises(ValueError, match="rotation"):
        Ros2IngestConfig(T_base_cam=((2, 0, 0, 0), (0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1)))
    with pytest.raises(ValueError, match="unsupported"):
        Ros2IngestConfig(depth_encodings=("mono16",))
    with pytest.raises(ValueError):
        Ros2IngestConfig(slop_s=math.inf)


# -- the source's callbacks, fed directly (no DDS): bad input is counted, never fused -----------------
def test_source_counts_bad_messages_and_fuses_only_good_ones() -> None:
    src = Ros2Source(Ros2IngestConfig(pose_type="pose", pose_wait_s=0.0, frame_queue=100, idle_timeout_s=0.2))
    info = NS(header=_hdr(), width=8, height=6, k=[10.0, 0, 3.5, 0, 10.0, 2.5, 0, 0, 1], d=[0.0] * 5)
    rgb = np.zeros((6, 8, 3), np.uint8)
    mm = np.full((6, 8), 1000, np.uint16)
    color, depth, pose = src._guard(src._on_color), src._guard(src._on_depth), src._guard(src._on_pose)
    color(_img(rgb, "rgb8", sec=5))  # before any CameraInfo: counted no_info
    src._guard(src._on_info)(info)
    pose(
        NS(
            header=_hdr(sec=5, frame="map"),
            pose=NS(position=NS(x=0.0, y=0.0, z=0.0), orientation=NS(x=0, y=0, z=0, w=1)),
        )
    )
    pose(
        NS(
            header=_hdr(sec=6, frame="map"),
            pose=NS(position=NS(x=math.nan, y=0.0, z=0.0), orientation=NS(x=0, y=0, z=0, w=1)),
        )
    )
    color(_img(rgb, "rgb8", sec=5, ns=100))
    depth(_img(mm, "16UC1", sec=5, ns=100))
    color(_img(rgb, "yuv422", sec=5, ns=200))  # wrong encoding
    depth(_img(mm[:5], "16UC1", sec=5, ns=300))  # size mismatch
    depth(NS(header=_hdr(sec=5, ns=400)))  # not an image at all: a callback error, counted
    color(_img(rgb, "rgb8", sec=7))  # moves the matcher on
    depth(_img(mm, "16UC1", sec=7))
    st = src.stats()
    assert st.bad == {"no_info": 1, "non_finite": 1, "encoding": 1, "size": 1}
    assert st.callback_errors == 1 and st.pairs >= 1
    frames = list(src.frames())
    assert st.pose_late == 2  # the only good pose is older than both frames (pose_wait_s = 0)
    assert [f.index for f in frames] == [0, 1] and frames[1].timestamp == pytest.approx(2.0)
    assert frames[0].timestamp == pytest.approx(1e-7) and frames[0].depth[0, 0] == pytest.approx(1.0)
    # frame times start at the first message's stamp (5 s): capture_time gives the stamp back
    assert src.capture_time(frames[1].timestamp) == pytest.approx(7.0)
    src.close()


def test_source_without_camera_info_times_out() -> None:
    src = Ros2Source(Ros2IngestConfig(wait_info_s=0.05))
    assert src.capture_time(1.0) is None  # no message yet: no clock
    with pytest.raises(StreamError, match="CameraInfo"):
        src.wait_ready()
