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
