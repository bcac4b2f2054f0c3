"""The ingest beacon: a few shared bytes through which the live mapper says, across processes, that it is
working on a frame, so that lower-priority work of the same host (the remote-stereo render process of the
tool server) steps aside while it does and takes the CPU between frames instead.

Nice values and SCHED_IDLE only rank threads that want a core at the same moment; on a 2-core host the
mapper's ingest still ran beside a renderer that had started a stage just before the frame arrived (and
shared caches and memory bandwidth with it): the ingest kept 0.65-0.86 of its capacity with the eyes
rendering (docs/streaming.md). With the beacon the renderer waits at its stage boundaries while the mapper
is inside a frame, so the two overlap at most for one stage.

Layout (little-endian, 24 bytes, ``mmap`` of a file, ``/dev/shm`` by default): magic ``u64``, a sequence
number ``u64`` (odd while the mapper is inside a frame: a seqlock), and the ``CLOCK_MONOTONIC`` time of its
last change (``f64``: the same clock for every process of one host). One writer (``IngestBeacon.create``),
any number of readers (``IngestBeacon.open``). A writer that died while lit leaves a stale beacon, which
readers ignore after ``stale_s``; every wait is bounded by its caller's ``max_wait_s`` too.
"""

from __future__ import annotations

import contextlib
import math
import mmap
import os
import struct
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from ._errors import ConfigError

MAGIC = 0x434F475245414C31  # "COGREAL1"
_FMT = struct.Struct("<QQd")
SIZE = _FMT.size
POLL_S = 0.0005  # a reader's sleep between looks while the beacon is lit


class IngestBeacon:
    """One side of a beacon file: the writer marks frames (``frame()``), readers ``wait_dark``."""

    def __init__(self, path: Path, mm: mmap.mmap, writer: bool, stale_s: float) -> None:
        self.path, self._mm, self.writer, self.stale_s = path, mm, writer, stale_s
        self._seq = _FMT.unpack_from(mm, 0)[1]
        self.waits = 0  # readers: waits that found the beacon lit
        self.waited_s = 0.0  # readers: seconds spent waiting

    # -- opening ------------------------------------------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path | None = None, stale_s: float = 2.0) -> IngestBeacon:
        """The writer's side: a new beacon file at ``path`` (None: a fresh one in ``/dev/shm`` or the temp
        directory; the writer removes it on ``close``)."""
        _check_stale(stale_s)
        if path is None:
            base = "/dev/shm" if os.path.isdir("/dev/shm") else None
            fd, name = tempfile.mkstemp(prefix="cogreal-ingest-", suffix=".beacon", dir=base)
            p = Path(name)
        else:
            p = Path(path)
            try:
                fd = os.open(p, os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
            except OSError as exc:
                raise ConfigError("beacon", f"cannot create {p}: {exc.strerror}") from exc
        try:
            os.write(fd, _FMT.pack(MAGIC, 0, time.monotonic()))
            mm = mmap.mmap(fd, SIZE)
        finally:
            os.close(fd)
        return cls(p, mm, True, stale_s)

    @classmethod
    def open(cls, path: str | Path, stale_s: float = 2.0) -> IngestBeacon:
        """A reader's side of the beacon file at ``path`` (read only)."""
        _check_stale(stale_s)
        p = Path(path)
        try:
            fd = os.open(p, os.O_RDONLY)
        except OSError as exc:
            raise ConfigError("beacon", f"cannot open {p}: {exc.strerror}") from exc
        try:
            if os.fstat(fd).st_size != SIZE:
                raise ConfigError(
                    "beacon", f"{p} is not an ingest beacon ({os.fstat(fd).st_size} bytes, not {SIZE})"
                )
            mm = mmap.mmap(fd, SIZE, access=mmap.ACCESS_READ)
        finally:
            os.close(fd)
        if _FMT.unpack_from(mm, 0)[0] != MAGIC:
            mm.close()
            raise ConfigError("beacon", f"{p} is not an ingest beacon (wrong magic)")
        return cls(p, mm, False, stale_s)

    def close(self) -> None:
        if self._mm.closed:
            return
        if self.writer:
            if self._seq % 2:
                self._write(self._seq + 1)
            with contextlib.suppress(OSError):
                self.path.unlink()
        self._mm.close()

    # -- the writer ---------------------------------------------------------------------------------------
    def _write(self, seq: int) -> None:
        if not self.writer:
            raise ConfigError("beacon", "a reader's beacon cannot be lit")
        self._seq = seq
        struct.pack_into("<d", self._mm, 16, time.monotonic())
        struct.pack_into("<Q", self._mm, 8, seq)  # the sequence last: a reader seeing it sees the time

    @contextlib.contextmanager
    def frame(self) -> Iterator[None]:
        """Lit for the block (the mapper's work on one frame); nested use is one frame."""
        if self._seq % 2:
            yield
            return
        self._write(self._seq + 1)
        try:
            yield
        finally:
            self._write(self._seq + 1)

    # -- readers ------------------------------------------------------------------------------------------
    def state(self) -> tuple[int, float]:
        """(sequence, time of its last change), read consistently."""
        while True:
            a = struct.unpack_from("<Q", self._mm, 8)[0]
            t = struct.unpack_from("<d", self._mm, 16)[0]
            if struct.unpack_from("<Q", self._mm, 8)[0] == a:
                return a, t

    def lit(self) -> bool:
        """The mapper is inside a frame (and the beacon is not stale)."""
        seq, t = self.state()
        return bool(seq % 2) and time.monotonic() - t <= self.stale_s

    def frames(self) -> int:
        """Frames the writer finished so far."""
        return self.state()[0] // 2

    def wait_dark(self, max_wait_s: float) -> float:
        """Block while the beacon is lit, at most ``max_wait_s``; returns the seconds waited."""
        if not math.isfinite(max_wait_s) or max_wait_s < 0:
            raise ConfigError("max_wait_s", f"must be finite and >= 0, got {max_wait_s}")
        if not self.lit():
            return 0.0
        t0 = time.monotonic()
        while self.lit() and time.monotonic() - t0 < max_wait_s:
            time.sleep(POLL_S)
        waited = time.monotonic() - t0
        self.waits += 1
        self.waited_s += waited
        return waited


def _check_stale(stale_s: float) -> None:
    if not math.isfinite(stale_s) or stale_s <= 0:
        raise ConfigError("stale_s", f"must be finite and > 0, got {stale_s}")
