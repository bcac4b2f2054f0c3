"""A rate-limited segmentation runner beside the mapper.

The mapper calls ``offer()`` once per frame; it never waits. A request is *due* when ``1 / rate_hz``
seconds (dataset clock or wall clock) have passed since the previous due request. A due request is
handed to the single background worker when the worker is idle; when the worker is still busy with
the previous request, the due request is *dropped* and counted (``stats().dropped``), exactly the
loss the paper measures at 3 Hz. Results are collected with ``poll()``.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .._threads import background_priority
from ._errors import SegmenterError, SemanticsInputError
from ._segmenter import Segmentation, Segmenter, SegmentInput

Clock = Literal["dataset", "wall"]


class RunnerStats(BaseModel):
    model_config = ConfigDict(frozen=True)

    offered: int = Field(description="frames offered by the mapper")
    requested: int = Field(description="due requests handed to the worker")
    dropped: int = Field(
        description="due requests dropped: the worker was busy, or max_results results were still waiting"
    )
    dropped_backlog: int = Field(default=0, description="of ``dropped``: because results were waiting")
    completed: int
    errors: int
    last_error: str | None = None
    mean_latency_s: float


class SegmenterRunner:
    """Runs ``segmenter`` at ``rate_hz`` in one daemon thread. Use as a context manager or ``close()``."""

    def __init__(
        self,
        segmenter: Segmenter,
        *,
        rate_hz: float = 2.0,
        clock: Clock = "dataset",
        max_results: int = 64,
        background: bool = True,
    ) -> None:
        """``max_results`` bounds the results waiting for ``poll()``: while that many wait, due requests
        are dropped (and counted) instead of queueing more work behind a slow consumer. ``background``:
        the worker lowers its OS priority (``background_priority``) so the mapper's ingest goes first;
        False when the caller waits for every result (a synchronous mapper: the segmentation is then on
        its critical path, and a niced worker on a loaded host made each frame wait for a time slice)."""
        if not rate_hz > 0:
            raise SemanticsInputError("rate_hz", f"must be > 0, got {rate_hz}")
        if clock not in ("dataset", "wall"):
            raise SemanticsInputError("clock", f"must be 'dataset' or 'wall', got {clock!r}")
        self._segmenter = segmenter
        self._period = 1.0 / rate_hz
        self._clock = clock
        self._cv = threading.Condition()
        self._pending: SegmentInput | Callable[[], SegmentInput] | None = None
        self._armed = False  # the pending request may start (False between offer(wake=False) and wake())
        self._busy = False
        self._closed = False
        if max_results < 1:
            raise SemanticsInputError("max_results", f"must be >= 1, got {max_results}")
        self._max_results = max_results
        self._background = background
        self._results: deque[Segmentation] = deque()
        self._next_due: float | None = None
        self._offered = self._requested = self._dropped = self._completed = self._errors = 0
        self._dropped_backlog = 0
        self._latency_sum = 0.0
        self._last_error: str | None = None
        self._thread = threading.Thread(target=self._work, name="segmenter-runner", daemon=True)
        self._thread.start()

    # -- mapper side (never blocks on the segmenter) --------------------------------------------
    def is_due(self, timestamp: float) -> bool:
        """Whether a frame at ``timestamp`` would be due now (no side effect)."""
        now = timestamp if self._clock == "dataset" else time.monotonic()
        with self._cv:
            return not self._closed and (self._next_due is None or now >= self._next_due)

    def skip_if_not_due(self, timestamp: float) -> bool:
        """Count an offer of a frame at ``timestamp`` and return True when it is not due (the caller then
        builds no request: the mapper's thread pays one lock, not a request, on most frames); False when
        it is due (then ``offer()`` it) or the runner is closed."""
        now = timestamp if self._clock == "dataset" else time.monotonic()
        with self._cv:
            if self._closed or self._next_due is None or now >= self._next_due:
                return False
            self._offered += 1
            return True

    def offer(self, request: SegmentInput, *, wake: bool = True) -> bool:
        """Offer one frame; True when it was handed to the worker. ``wake=False`` hands it over without
        starting it: the worker takes it at ``wake()`` (or ``close()``), never before (the mapper's thread
        finishes its frame first, so the worker does not compete with it for the interpreter)."""
        return self.offer_lazy(request.timestamp, request, wake=wake)

    def offer_lazy(
        self, timestamp: float, request: SegmentInput | Callable[[], SegmentInput], *, wake: bool = True
    ) -> bool:
        """``offer()`` for a frame at ``timestamp`` whose request may be a callable building it: the worker
        builds it (its validation then runs off the mapper's thread; an error it raises is counted in
        ``stats().errors``)."""
        now = timestamp if self._clock == "dataset" else time.monotonic()
        with self._cv:
            if self._closed:
                return False
            self._offered += 1
            if self._next_due is not None and now < self._next_due:
                return False
            # schedule the next slot from this one (no catch-up bursts after a stall)
            self._next_due = now + self._period
            if self._busy or self._pending is not None:
                self._dropped += 1
                return False
            if len(self._results) >= self._max_results:
                self._dropped += 1
                self._dropped_backlog += 1
                return False
            self._pending = request
            self._armed = wake
            self._requested += 1
            if wake:
                self._cv.notify()
            return True

    def wake(self) -> None:
        """Start the worker on a request handed over with ``offer(..., wake=False)`` (no-op otherwise)."""
        with self._cv:
            if self._pending is not None:
                self._armed = True
                self._cv.notify()

    def poll(self) -> list[Segmentation]:
        """Every result finished since the last poll, oldest first."""
        with self._cv:
            out = list(self._results)
            self._results.clear()
            return out

    def waiting(self) -> int:
        """Results not yet taken by ``poll()``."""
        with self._cv:
            return len(self._results)

    def wait_results(self, timeout_s: float) -> bool:
        """Block until a result is ready to ``poll`` (True) or ``timeout_s`` passed / closed (False)."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while not self._results and not self._closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(left)
            return bool(self._results)

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Block until the worker has nothing pending (for tests and for the end of a run)."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while self._busy or self._pending is not None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cv.wait(left)
            return True

    def stats(self) -> RunnerStats:
        with self._cv:
            return RunnerStats(
                offered=self._offered,
                requested=self._requested,
                dropped=self._dropped,
                dropped_backlog=self._dropped_backlog,
                completed=self._completed,
                errors=self._errors,
                last_error=self._last_error,
                mean_latency_s=self._latency_sum / self._completed if self._completed else 0.0,
            )

    def close(self, timeout_s: float = 5.0) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout_s)

    def __enter__(self) -> SegmenterRunner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- worker ---------------------------------------------------------------------------
    def _work(self) -> None:
        if self._background:
            background_priority()
        while True:
            with self._cv:
                while not self._closed and (self._pending is None or not self._armed):
                    self._cv.wait()
                if self._closed and self._pending is None:
                    return
                req = self._pending
                self._pending = None
                self._armed = False
                self._busy = True
            assert req is not None
            result: Segmentation | None = None
            error: str | None = None
            t0 = time.perf_counter()
            try:
                result = self._segmenter.segment(req if isinstance(req, SegmentInput) else req())
            except (SegmenterError, SemanticsInputError, ValidationError) as exc:
                error = f"{type(exc).__name__}: {exc}"
            dt = time.perf_counter() - t0
            with self._cv:
                self._busy = False
                if result is not None:
                    self._results.append(result)
                    self._completed += 1
                    self._latency_sum += dt
                else:
                    self._errors += 1
                    self._last_error = error
                self._cv.notify_all()
