"""`cogreal demo` (README's main job) end to end in a subprocess: live mapping publishes versions, the
tool server answers on the live store, and the scripted conversation reaches the robot's arrival only
after the operator's "yes"."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_demo_maps_publishes_serves_and_confirms(tmp_path: Path) -> None:
    db = f"sqlite:///{tmp_path / 'demo.db'}"
    cmd = [sys.executable, "-m", "server.cli", "demo", "--fast", "--frames", "24", "--duration", "60"]
    out = subprocess.run(
        [*cmd, "--port", "0", "--db", db], cwd=ROOT, capture_output=True, text=True, timeout=400, check=False
    )
    log = out.stdout
    assert out.returncode == 0, out.stderr[-3000:]
    assert "first Scene Model version published" in log
    assert re.search(r"tool server: http://127\.0\.0\.1:\d+", log)
    versions = [int(v) for v in re.findall(r"^  v(\d+): \d+ objects", log, re.M)]
    assert len(versions) >= 2 and versions == sorted(versions)
    replies = re.findall(r"^  cr > \[([a-z_]+)(?: ([a-z_]+))?, v\d+", log, re.M)
    assert ("tool_call", "list_objects") in replies
    assert ("tool_call", "navigate_to") in replies
    # the robot moved only after the confirmation, and got there
    assert log.index("you> yes") < log.index("robot: mission")
    assert re.search(r"robot: mission \S+ navigate -> arrived", log)


def test_demo_stops_cleanly_on_sigterm(tmp_path: Path) -> None:
    """Old code: SIGTERM killed `cogreal demo` mid-run (exit -15, mapper and store not closed)."""
    import signal
    import time

    from scene_model import open_store

    db = f"sqlite:///{tmp_path / 'term.db'}"
    cmd = [sys.executable, "-m", "server.cli", "demo", "--fast", "--frames", "24", "--duration", "600"]
    proc = subprocess.Popen(
        [*cmd, "--port", "0", "--db", db],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    try:
        seen = []
        for line in proc.stdout:
            seen.append(line)
            if "tool server: http://" in line:
                break
        assert any("tool server" in x for x in seen), "".join(seen)[-2000:]
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        rest = proc.communicate(timeout=30)[0]
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    assert proc.returncode == 0, "".join(seen)[-1500:] + rest[-1500:]
    assert "cogreal demo: stopped; latest version" in rest
    # it stops by itself (no kill); the 5 s target is met on an idle machine (docs/deploy.md), a loaded
    # one (load average 20 on 2 cores) took 7.3 s: the bound here only catches a hang
    assert took < 30.0, took
    store = open_store(db)  # closed cleanly: opens, and its versions are readable
    try:
        assert store.latest_version() is not None
    finally:
        store.close()
