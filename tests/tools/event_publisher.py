"""One publishing process of the durable-event race.

``python event_publisher.py URL NAME N START_AT``: at the wall-clock instant ``START_AT`` four threads
each publish ``N`` events ``{"who": "NAME.<thread>", "i": 0..N-1}`` through their own bus.
"""

from __future__ import annotations

import sys
import threading
import time

from scene_model import AgentStateStore
from tools import DurableEventBus, WallClock


def main(url: str, name: str, n: int, start_at: float) -> int:
    state = AgentStateStore(url)
    bus = DurableEventBus(state.event_log(), WallClock())

    def run(t: int) -> None:
        for i in range(n):
            bus.publish("memory", {"who": f"{name}.{t}", "i": i})

    threads = [threading.Thread(target=run, args=(t,)) for t in range(4)]
    time.sleep(max(0.0, start_at - time.time()))
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    bus.close()
    state.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])))
