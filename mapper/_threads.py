"""Background threads yield to the ingest thread: lower OS priority, shorter GIL slices.

The mapper's contract is that ingest never waits for the background work (segmentation, semantic
integration, the Gaussian optimiser). On a small machine that work still competes for the same cores;
``background_priority()`` raises the calling thread's nice value (Linux: ``setpriority`` on the thread id),
so the scheduler hands the cores to ingest first and the background uses what is left. Raising one's own
nice value needs no privilege. ``COGREAL_BACKGROUND_NICE`` sets the increment (default 10; 0 disables;
read once, in ``mapper._settings``).
"""

from __future__ import annotations

import os
import sys
import threading

from ._settings import mapper_settings


def background_nice() -> int:
    """The configured nice increment (``MapperSettings.background_nice``)."""
    return mapper_settings().background_nice


def background_priority(increment: int | None = None) -> int | None:
    """Lower the calling thread's priority by ``increment`` nice steps; returns the new nice value, or None
    where the platform has no per-thread priority (then nothing changes)."""
    inc = background_nice() if increment is None else increment
    if inc <= 0 or not hasattr(os, "setpriority"):
        return None
    tid = threading.get_native_id()
    try:
        now = os.getpriority(os.PRIO_PROCESS, tid)
        os.setpriority(os.PRIO_PROCESS, tid, min(19, now + inc))
        return os.getpriority(os.PRIO_PROCESS, tid)
    except OSError:
        return None


def shorter_gil_slices(interval_s: float | None) -> float:
    """Lower the interpreter's GIL switch interval to ``interval_s`` (never raise it); returns the interval
    in force. A background thread running Python code keeps the GIL for up to the interval each time the
    ingest thread wants it back (after every NumPy / kernel call that released it): at Python's default
    5 ms that cost the ingest thread up to half its frame rate, measured with semantic integration running."""
    now = sys.getswitchinterval()
    if interval_s is not None and 0 < interval_s < now:
        sys.setswitchinterval(interval_s)
    return sys.getswitchinterval()
