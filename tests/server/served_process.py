"""``cogreal serve`` as a real process (tests start, ``kill -9`` and signal it)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
from live_http import free_port

ROOT = Path(__file__).resolve().parents[2]


class Served:
    def __init__(self, db: str, log: Path, *extra: str) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self._log = log.open("ab")
        cmd = [
            sys.executable,
            "-m",
            "server.cli",
            "serve",
            "--db",
            db,
            "--port",
            str(self.port),
            "--no-embeddings",
            *extra,
        ]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=self._log, stderr=subprocess.STDOUT)
        self.log = log
        deadline = time.monotonic() + 90
        while True:
            assert self.proc.poll() is None, log.read_text()[-2000:]
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            assert time.monotonic() < deadline, "cogreal serve did not come up"
            time.sleep(0.2)

    def kill(self) -> None:
        """``kill -9``: no shutdown code runs."""
        self.proc.kill()
        self.proc.wait()
        self._log.close()

    def stop(self, sig: int) -> tuple[int, float]:
        t0 = time.monotonic()
        self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(15)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
            self._log.close()
        return rc, time.monotonic() - t0
