"""One serving process per SQLite store file: an exclusive ``flock`` on ``FILE.serve-lock``.

SQLite has one writer at a time and ``cogreal serve`` elects no dispatcher on it (the lease is always
granted), so two servers on one file would both send the robot's releases. The lock is an OS file
lock: held for the life of the process, released by the kernel when the process ends however it ends
(``kill -9`` included), so a stale lock file never blocks a restart.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from sqlalchemy.engine import make_url


class SqliteServeLockError(Exception):
    """Another process serves this SQLite store (the message names it)."""


class SqliteServeLock:
    def __init__(self, path: Path, fd: int) -> None:
        self.path = path
        self._fd = fd

    @classmethod
    def take(cls, db_url: str) -> SqliteServeLock | None:
        """The lock of ``db_url``'s file; None for an in-memory database (nothing to share)."""
        db = make_url(db_url).database
        if not db or db == ":memory:":
            return None
        path = Path(db).resolve().with_name(Path(db).name + ".serve-lock")
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise SqliteServeLockError(
                f"another cogreal serve (pid {holder}) already serves the SQLite store {db}; SQLite allows "
                "one serving process: stop it, or use PostgreSQL (--db postgresql+psycopg://...) for several "
                "workers"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        return cls(path, fd)

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)  # closing the descriptor drops the flock
            self._fd = -1

    def __del__(self) -> None:
        self.release()
