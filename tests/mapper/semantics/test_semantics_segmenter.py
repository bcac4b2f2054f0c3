"""Segmenters (ground truth, colour key, HTTP client against a real loopback server) and the runner."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from sem_helpers import KEY_COLORS, key_image

from mapper.semantics import (
    ColorKeySegmenter,
    GroundTruthSegmenter,
    HttpSegmenter,
    Segmentation,
    SegmenterResponseError,
    SegmenterRunner,
    SegmenterUnavailableError,
    SegmentInput,
    SemanticsInputError,
    decode_png_b64,
    encode_png_b64,
)


def test_png_roundtrip() -> None:
    img = key_image()
    assert np.array_equal(decode_png_b64(encode_png_b64(img)), img)
    m = img[..., 0] > 150
    assert np.array_equal(decode_png_b64(encode_png_b64(m)) > 0, m)
    with pytest.raises(SegmenterResponseError):
        decode_png_b64("not base64!!")


def test_ground_truth_segmenter_labels_from_layout(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    f = sem_synthetic[5]
    seg = GroundTruthSegmenter(sem_synthetic.layout).segment(
        SegmentInput(frame_index=5, timestamp=f.timestamp, color=f.color, instance=f.instance)
    )
    labels = {o.id + 1: o.label for o in sem_synthetic.layout.objects}
    assert seg.detections
    for d in seg.detections:
        values = np.unique(f.instance[d.mask])
        assert values.size == 1 and labels[int(values[0])] == d.label
    # a closed vocabulary filters
    one = seg.detections[0].label
    seg2 = GroundTruthSegmenter(sem_synthetic.layout).segment(
        SegmentInput(frame_index=5, timestamp=0, color=f.color, instance=f.instance, vocabulary=(one,))
    )
    assert {d.label for d in seg2.detections} == {one}
    with pytest.raises(SemanticsInputError):
        GroundTruthSegmenter(sem_synthetic.layout).segment(
            SegmentInput(frame_index=0, timestamp=0, color=f.color)
        )


def test_color_key_segmenter_components() -> None:
    seg = ColorKeySegmenter(KEY_COLORS, tolerance=5, min_pixels=10).segment(
        SegmentInput(frame_index=0, timestamp=0.0, color=key_image())
    )
    assert sorted(d.label for d in seg.detections) == ["blue box", "red box", "red box"]
    assert sorted(int(d.mask.sum()) for d in seg.detections) == [100, 300, 600]


def test_http_segmenter_against_real_server(seg_server) -> None:  # type: ignore[no-untyped-def]
    url, handler = seg_server
    client = HttpSegmenter(url, timeout_s=5)
    try:
        assert client.health()
        req = SegmentInput(frame_index=3, timestamp=0.3, color=key_image(), vocabulary=("blue box",))
        seg = client.segment(req)
        local = ColorKeySegmenter(KEY_COLORS, tolerance=5, min_pixels=10).segment(req)
        assert seg.frame_index == 3 and [d.label for d in seg.detections] == ["blue box"]
        assert np.array_equal(seg.detections[0].mask, local.detections[0].mask)
        handler.mode = "error"
        with pytest.raises(SegmenterResponseError, match="HTTP 500"):
            client.segment(req)
        handler.mode = "garbage"
        with pytest.raises(SegmenterResponseError):
            client.segment(req)
    finally:
        client.close()


def test_http_segmenter_unreachable() -> None:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    client = HttpSegmenter(f"http://127.0.0.1:{port}", timeout_s=1)
    assert not client.health()
    with pytest.raises(SegmenterUnavailableError):
        client.segment(SegmentInput(frame_index=0, timestamp=0.0, color=key_image()))
    client.close()


class _Slow:
    name = "slow"

    def __init__(self, latency: float) -> None:
        self.latency = latency
        self.calls: list[int] = []
        self.release = threading.Event()

    def segment(self, request: SegmentInput) -> Segmentation:
        self.calls.append(request.frame_index)
        self.release.wait(self.latency)
        return Segmentation(frame_index=request.frame_index, timestamp=request.timestamp)


def test_runner_rate_limits_and_counts_drops() -> None:
    slow = _Slow(latency=10.0)  # held until released: the worker stays busy
    img = key_image()
    with SegmenterRunner(slow, rate_hz=2.0, clock="dataset") as runner:
        t0 = time.perf_counter()
        sent = [runner.offer(SegmentInput(frame_index=i, timestamp=i * 0.05, color=img)) for i in range(40)]
        offer_time = time.perf_counter() - t0
        assert offer_time < 2.0  # the mapper never waited on the 10 s segmenter
        # due at t = 0, 0.5, 1.0, 1.5 (frames 0, 10, 20, 30): the first runs, the others are dropped
        assert sent[0] and sum(sent) == 1
        st = runner.stats()
        assert (st.offered, st.requested, st.dropped) == (40, 1, 3)
        slow.release.set()
        assert runner.wait_idle(5)
        assert [s.frame_index for s in runner.poll()] == [0]
        # worker idle again: the next due frame goes through
        assert runner.offer(SegmentInput(frame_index=40, timestamp=2.0, color=img))
        assert runner.wait_idle(5)
        assert runner.stats().completed == 2


def test_runner_without_drops_when_fast() -> None:
    seg = _Slow(latency=0.0)
    seg.release.set()
    img = key_image()
    with SegmenterRunner(seg, rate_hz=2.0) as runner:
        for i in range(40):
            runner.offer(SegmentInput(frame_index=i, timestamp=i * 0.05, color=img))
            runner.wait_idle(5)
        assert seg.calls == [0, 10, 20, 30]
        assert runner.stats().dropped == 0
    with pytest.raises(SemanticsInputError):
        SegmenterRunner(seg, rate_hz=0)


def test_documented_wire_examples_validate() -> None:
    import re
    from pathlib import Path

    from mapper.semantics import SegmentRequest, SegmentResponse

    doc = (Path(__file__).resolve().parents[3] / "docs" / "semantics.md").read_text()
    blocks = dict(re.findall(r"```json (segment-\w+)\n(.*?)```", doc, flags=re.S))
    req = SegmentRequest.model_validate_json(blocks["segment-request"])
    resp = SegmentResponse.model_validate_json(blocks["segment-response"])
    assert req.vocabulary == ["chair", "sofa"] and resp.masks[0].label == "chair"


def test_runner_deferred_wake_and_lazy_requests() -> None:
    seg = _Slow(latency=0.0)
    seg.release.set()
    img = key_image()
    with SegmenterRunner(seg, rate_hz=2.0, clock="dataset") as runner:
        assert not runner.skip_if_not_due(0.0)  # nothing requested yet: due
        built: list[int] = []

        def build() -> SegmentInput:
            built.append(threading.get_native_id())
            return SegmentInput(frame_index=0, timestamp=0.0, color=img)

        assert runner.offer_lazy(0.0, build, wake=False)
        # handed over, not started: the worker takes a deferred request at wake() only, even when its
        # condition is notified for another reason (poked here as any other notify would)
        with runner._cv:
            runner._cv.notify_all()
        assert not runner.wait_idle(0.3)  # still pending
        assert seg.calls == [] and built == []
        runner.wake()
        assert runner.wait_idle(5) and seg.calls == [0]
        assert built and built[0] != threading.get_native_id()  # built in the worker's thread
        # not due until t = 0.5: counted as offered, nothing else
        assert runner.skip_if_not_due(0.2) and runner.skip_if_not_due(0.4)
        assert not runner.skip_if_not_due(0.5)
        st = runner.stats()
        assert (st.offered, st.requested, st.dropped) == (3, 1, 0)

        def bad() -> SegmentInput:  # a request that fails validation in the worker is an error, counted
            return SegmentInput(frame_index=1, timestamp=0.5, color=np.zeros((4, 4), np.uint8))

        assert runner.offer_lazy(0.5, bad)
        assert runner.wait_idle(5)
        st = runner.stats()
        assert st.errors == 1 and st.last_error is not None and "color" in st.last_error
