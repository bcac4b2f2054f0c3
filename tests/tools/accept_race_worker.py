"""One server worker of the acceptance race: the gate and the dispatcher over a shared store.

``python accept_race_worker.py URL IDS_FILE START_AT OUT_JSON``: waits for the wall-clock instant
``START_AT``, then accepts every proposal id in ``IDS_FILE`` through ``ConfirmationGate.accept``
while a timer thread drains the dispatcher (the server's tick); writes what it saw to ``OUT_JSON``.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path

from router import ConfirmationGate
from scene_model import AgentStateStore, open_store
from tools import Pose2D, ToolConfig, ToolContext, WallClock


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
