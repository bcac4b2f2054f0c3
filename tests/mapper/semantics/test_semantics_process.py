"""``ProcessSegmenter``: any segmenter in a spawned process, same answers, typed errors, restart."""

from __future__ import annotations

import functools
import os
import signal

import numpy as np
import pytest

from mapper.semantics import GroundTruthSegmenter, SemanticsInputError
from mapper.semantics._process import ProcessSegmenter
from mapper.semantics._runner import SegmenterRunner
from mapper.semantics._segmenter import SegmentInput


def _request(f, index: int = 0, **kw):  # type: ignore[no-untyped-def]
    args = {"frame_index": index, "timestamp": f.timestamp, "color": f.color, "instance": f.instance}
    args.update(kw)
    return SegmentInput(**args)


def test_same_answers_as_in_process_and_typed_errors(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    f = ds[3]
    local = GroundTruthSegmenter(ds.layout)
    with ProcessSegmenter(functools.partial(GroundTruthSegmenter, ds.layout)) as seg:
        assert seg.name == "process:ground-truth" and seg.pid not in (None, os.getpid())
        a, b = local.segment(_request(f)), seg.segment(_request(f))
        assert [d.label for d in a.detections] == [d.label for d in b.detections] and a.detections
        for da, db in zip(a.detections, b.detections, strict=True):
            np.testing.assert_array_equal(da.mask, db.mask)
        with pytest.raises(SemanticsInputError) as e:  # raised in the child, typed here
            seg.segment(_request(f, instance=None))
        assert e.value.field == "instance"
        assert seg.segment(_request(f, 1)).frame_index == 1  # the child goes on after an error


def test_construction_error_comes_back_typed(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SemanticsInputError) as e:
        ProcessSegmenter(functools.partial(GroundTruthSegmenter, sem_synthetic.layout, min_pixels=0))
    assert e.value.field == "min_pixels"


def test_a_dead_child_is_restarted_and_the_runner_counts_the_failure(sem_synthetic) -> None:  # type: ignore[no-untyped-def]
    ds = sem_synthetic
    f = ds[0]
    seg = ProcessSegmenter(functools.partial(GroundTruthSegmenter, ds.layout))
    try:
        with SegmenterRunner(seg, rate_hz=100.0, clock="dataset") as runner:
            assert runner.offer(_request(f, 0, timestamp=0.0)) and runner.wait_idle(30)
            pid = seg.pid
            assert pid is not None and seg._proc is not None
            os.kill(pid, signal.SIGKILL)
            seg._proc.wait(10)
            assert runner.offer(_request(f, 1, timestamp=1.0)) and runner.wait_idle(60)
            st = runner.stats()
            assert st.completed == 2 and st.errors == 0 and seg.restarts == 1 and seg.pid != pid
            # a child that dies while the request is out: that request fails, typed and counted
            proc = seg._proc
            assert proc is not None
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
            proc.poll = lambda: None  # type: ignore[method-assign]  # not noticed before the send
            assert runner.offer(_request(f, 2, timestamp=2.0)) and runner.wait_idle(30)
            st = runner.stats()
            assert st.errors == 1 and st.last_error is not None and "SegmenterError" in st.last_error
    finally:
        seg.close()
