"""Background threads yield to ingest: a lower OS priority for the calling thread only, shorter GIL slices."""

from __future__ import annotations

import os
import sys
import threading

import pytest

from mapper._threads import background_priority, shorter_gil_slices


@pytest.mark.skipif(not hasattr(os, "getpriority"), reason="no per-thread priority on this platform")
def test_background_priority_lowers_only_the_calling_thread() -> None:
    me = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    seen: list[int | None] = []
    t = threading.Thread(target=lambda: seen.append(background_priority(5)))
    t.start()
    t.join(10)
    assert seen == [min(19, me + 5)]
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == me  # this thread untouched
    assert background_priority(0) is None


def test_shorter_gil_slices_never_raises_the_interval() -> None:
    before = sys.getswitchinterval()
    try:
        assert shorter_gil_slices(None) == before
        assert shorter_gil_slices(before * 10) == before
        assert shorter_gil_slices(before / 4) == pytest.approx(before / 4)
    finally:
        sys.setswitchinterval(before)


@pytest.mark.skipif(not hasattr(os, "getpriority"), reason="no per-thread priority on this platform")
def test_the_gaussian_optimiser_thread_yields_to_ingest() -> None:
    """The live optimiser is background work (its steps fill the mapper's idle time): its thread runs
    ``background_nice`` steps below the thread that started it, as the semantic workers do. It ran at the
    ingest thread's priority before, the largest CPU user of the demo's process (bench/streaming.py
    --parts ingest, ``host_threads_cpu_s``)."""
    from mapper import FusionConfig, TSDFFusion
    from mapper._threads import background_nice
    from mapper.datasets import Intrinsics
    from mapper.gaussians import GaussianConfig, GaussianMapper

    me = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    if background_nice() <= 0 or me >= 19:
        pytest.skip("no background nice increment to see")
    K = Intrinsics(width=32, height=24, fx=30, fy=30, cx=15.5, cy=11.5)
    cfg = GaussianConfig(render_width=16, render_height=12)
    gm = GaussianMapper(TSDFFusion(FusionConfig(block_count=64, device="CPU:0")), K, cfg)
    gm.start()
    try:
        thread = gm._thread
        assert thread is not None and thread.native_id is not None
        got = me
        for _ in range(200):  # it lowers its priority first thing; give it the moment to start
            got = os.getpriority(os.PRIO_PROCESS, thread.native_id)
            if got != me:
                break
            threading.Event().wait(0.01)
    finally:
        gm.stop()
    assert got == min(19, me + background_nice())
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == me  # the caller's untouched
