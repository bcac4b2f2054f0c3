"""A segmenter in a process of its own: its Python never runs in the mapper's interpreter.

The learned segmenter executes its detector graph op by op from Python (``_tfjs_graph.py``) for ~0.2-0.5 s
per request; in the mapper's process that thread holds the GIL between ops, and every time the ingest
thread comes back from a GIL-free kernel (fusion, tracking, hash map) it waits up to a switch interval for
it. ``ProcessSegmenter`` runs any segmenter built by a picklable ``factory`` in a child process at nice +10
(``mapper._threads.background_nice``); ``segment`` sends the request over a pipe and waits (GIL released)
for the answer. The child is started in the constructor (its model loads there; a construction error
comes back with its own type) and restarted on the next request if it died (that request raises
``SegmenterError``). ``close()`` (or garbage collection) stops it; a child whose parent died reads
EOF on its pipe and exits.
"""

from __future__ import annotations

import os
import pickle
import select
import subprocess
import sys
import threading
from collections.abc import Callable
from typing import IO, Any

from ._errors import SegmenterError
from ._segmenter import Segmentation, Segmenter, SegmentInput

# The child is ``python -m mapper.semantics._process FD_IN FD_OUT`` with two pipes of its own (not stdout:
# Open3D and torch print there), not ``multiprocessing``: its spawn re-runs the parent's main script,
# which breaks any caller without an ``if __name__ == "__main__"`` guard. Messages are pickles.


def _serve(rf: IO[bytes], wf: IO[bytes]) -> None:
    """The child: read (factory, nice), build the segmenter, answer requests until ``None`` or EOF."""

    def send(msg: tuple[str, Any]) -> None:
        try:
            pickle.dump(msg, wf, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:  # an answer that does not pickle goes as text
            kind, payload = msg
            text = f"{type(payload).__name__}: {payload}" if kind == "error" else f"unpicklable answer: {exc}"
            pickle.dump(("error", SegmenterError(text)), wf, protocol=pickle.HIGHEST_PROTOCOL)
        wf.flush()

    factory, nice = pickle.load(rf)
    if nice > 0:
        try:
            os.nice(nice)
        except OSError:
            pass
    try:
        seg = factory()
    except Exception as exc:  # sent to the parent, which raises it
        send(("error", exc))
        return
    send(("ready", seg.name))
    while True:
        try:
            req = pickle.load(rf)
        except (EOFError, OSError):
            return
        if req is None:
            return
        try:
            send(("ok", seg.segment(req)))
        except Exception as exc:  # the parent re-raises it (typed when it pickles)
            send(("error", exc))


class ProcessSegmenter:
    """``factory()`` (picklable, e.g. ``functools.partial(LearnedSegmenter, config)``) run in a child
    process; the ``Segmenter`` protocol."""

    def __init__(
        self,
        factory: Callable[[], Segmenter],
        *,
        nice: int | None = None,
        start_timeout_s: float = 300.0,
    ) -> None:
        from .._threads import background_nice

        self._factory = factory
        self._nice = background_nice() if nice is None else nice
        self._start_timeout_s = start_timeout_s
        self._lock = threading.Lock()  # one request in flight (the runner has one worker anyway)
        self._proc: subprocess.Popen[bytes] | None = None
        self._w: IO[bytes] | None = None
        self._r: IO[bytes] | None = None
        self.restarts = 0
        self.name = "process"
        self._start()

    def _start(self) -> None:
        to_child_r, to_child_w = os.pipe()
        from_child_r, from_child_w = os.pipe()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p and os.path.isdir(p))
        proc = subprocess.Popen(
            [sys.executable, "-m", "mapper.semantics._process", str(to_child_r), str(from_child_w)],
            pass_fds=(to_child_r, from_child_w),
            stdin=subprocess.DEVNULL,
            env=env,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        w, r = os.fdopen(to_child_w, "wb"), os.fdopen(from_child_r, "rb")
        try:
            pickle.dump((self._factory, self._nice), w, protocol=pickle.HIGHEST_PROTOCOL)
            w.flush()
            ready, _, _ = select.select([r], [], [], self._start_timeout_s)
            if not ready:
                raise SegmenterError(f"the segmenter process did not start in {self._start_timeout_s:.0f} s")
            kind, payload = pickle.load(r)
        except (EOFError, OSError, pickle.UnpicklingError) as exc:
            self._kill(proc, w, r)
            raise SegmenterError(f"the segmenter process exited while starting (code {proc.poll()})") from exc
        except SegmenterError:
            self._kill(proc, w, r)
            raise
        if kind != "ready":
            self._kill(proc, w, r)
            raise payload
        self._proc, self._w, self._r = proc, w, r
        self.name = f"process:{payload}"

    @staticmethod
    def _kill(proc: subprocess.Popen[bytes], *files: IO[bytes]) -> None:
        for f in files:
            try:
                f.close()
            except OSError:
                pass
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)

    def segment(self, request: SegmentInput) -> Segmentation:
        with self._lock:
            if self._proc is None or self._proc.poll() is not None:
                if self._proc is not None:
                    self._kill(self._proc, *(f for f in (self._w, self._r) if f is not None))
                self.restarts += 1
                self._start()
            assert self._w is not None and self._r is not None
            try:
                pickle.dump(request, self._w, protocol=pickle.HIGHEST_PROTOCOL)
                self._w.flush()
                kind, payload = pickle.load(self._r)
            except (EOFError, OSError, pickle.UnpicklingError) as exc:
                raise SegmenterError(f"the segmenter process died: {exc!r}") from exc
        if kind == "error":
            raise payload
        result: Segmentation = payload
        return result

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else int(self._proc.pid)

    def close(self, timeout_s: float = 5.0) -> None:
        with self._lock:
            proc, w, r = self._proc, self._w, self._r
            self._proc = self._w = self._r = None
        if proc is None:
            return
        try:
            if w is not None:
                pickle.dump(None, w)
                w.flush()
        except OSError:
            pass
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            pass
        self._kill(proc, *(f for f in (w, r) if f is not None))

    def __enter__(self) -> ProcessSegmenter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close(0.5)
        except Exception:  # interpreter shutdown: nothing left to stop
            pass


if __name__ == "__main__":
    _serve(os.fdopen(int(sys.argv[1]), "rb"), os.fdopen(int(sys.argv[2]), "wb"))
