"""The acceptance race: ``stage`` and ``race`` (used by tests/tools/test_exactly_once.py and
bench/scale.py) and one server worker of it.

``python accept_race_worker.py URL IDS_FILE START_AT OUT_JSON``: waits for the wall-clock instant
``START_AT``, then accepts every proposal id in ``IDS_FILE`` through ``ConfirmationGate.accept``
while a timer thread drains the dispatcher (the server's tick); writes what it saw to ``OUT_JSON``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from router import ConfirmationGate
from scene_model import AgentStateStore, open_store
from tools import Pose2D, ToolConfig, ToolContext, WallClock
from tools._proposals import ProposalBook

ROOT = Path(__file__).resolve().parents[2]


def stage(state: AgentStateStore, n: int, ttl_s: float = 600.0) -> list[str]:
    """``n`` pending proposals, one per session (a new one in a session supersedes the older)."""
    book = ProposalBook(state, time.time, ttl_s, lambda p: None)
    ids = []
    for i in range(n):
        p, _ = book.create(
            session_id=f"s{i}",
            tool="navigate_to",
            arguments={"place": "dock"},
            mission="navigate",
            targets=[],
            waypoints=[{"pose": {"x": 1.0 + i * 1e-3, "y": 0.5, "yaw": 0.0}}],  # type: ignore[list-item]
            scene_version=1,
        )
        ids.append(p.proposal_id)
    return ids


def race(
    url: str, ids: list[str], tmp: Path, *, workers: int = 2, timeout_s: float | None = None
) -> list[dict[str, Any]]:
    """``workers`` processes accept every id at the same instant; what each saw (``statuses``,
    ``errors``, ``starts``: the robot's start calls, ``sent``)."""
    (tmp / "ids.json").write_text(json.dumps(ids))
    start_at = time.time() + 4.0  # all imported and connected by then
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    procs = [
        subprocess.Popen(
            [sys.executable, __file__, url, str(tmp / "ids.json"), str(start_at), str(tmp / f"w{k}.json")],
            env=env,
        )
        for k in range(workers)
    ]
    try:
        for p in procs:
            if p.wait(timeout=timeout_s) != 0:
                raise RuntimeError(f"race worker exited {p.returncode}")
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    return [json.loads((tmp / f"w{k}.json").read_text()) for k in range(workers)]


def main(url: str, ids_file: str, start_at: float, out: str) -> int:
    ids = json.loads(Path(ids_file).read_text())
    store = open_store(url)
    state = AgentStateStore(url)
    ctx = ToolContext(store, ToolConfig(dispatch_wait_s=20.0), clock=WallClock(), state=state)
    ctx.robot.set_pose(Pose2D(x=0.0, y=0.0, yaw=0.0))
    starts: list[str] = []
    real_start = ctx.robot.start

    def counting_start(proposal, now):  # type: ignore[no-untyped-def]
        starts.append(proposal.proposal_id)
        return real_start(proposal, now)

    ctx.robot.start = counting_start  # type: ignore[method-assign]
    gate = ConfirmationGate(ctx, revalidate=False)  # the race is about acceptance, not re-planning
    stop = threading.Event()

    def tick() -> None:
        while not stop.is_set():
            ctx.dispatcher.drain()
            time.sleep(0.002)

    ticker = threading.Thread(target=tick, daemon=True)
    ticker.start()
    time.sleep(max(0.0, start_at - time.time()))
    statuses: dict[str, str] = {}
    errors: list[str] = []
    for pid in ids:
        try:
            statuses[pid] = gate.accept(pid, role="operator").status.value
        except Exception as exc:  # recorded, the test asserts there are none
            errors.append(f"{pid}: {type(exc).__name__}: {exc}")
    # stay up (ticking) until every proposal is sent: a worker that finished its acceptances first and
    # closed would hand the lease to the other, which then sends the rest (right, but not the race's
    # point: on a loaded host one worker can be through all its ids before the other starts)
    deadline = time.time() + 60
    while time.time() < deadline:
        rows = state.outbox_rows()
        if len(rows) >= len(ids) and all(r.state == "sent" for r in rows):
            break
        time.sleep(0.05)
    stop.set()
    ticker.join()
    Path(out).write_text(
        json.dumps({"statuses": statuses, "errors": errors, "starts": starts, "sent": ctx.dispatcher.sent})
    )
    ctx.dispatcher.close()
    state.close()
    store.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]))
