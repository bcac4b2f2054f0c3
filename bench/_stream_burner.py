"""A CPU contender for ``bench/streaming.py --parts ingest --contender alu|mem``: in place of the stand-in
headset, a process that works ``--duty`` of every 20 ms and sleeps the rest, at the nice value it was
started with. ``alu``: arithmetic on a 16 KiB array (stays in the core's L1: it takes only core time);
``mem``: sums over a 64 MiB array (twice the L3: it takes memory bandwidth and evicts the caches too).

Prints ``{"ready": true}``, then on SIGTERM one JSON line: the CPU seconds it used and its work rounds.
"""

from __future__ import annotations

import argparse
import json
import signal
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("kind", choices=["alu", "mem"])
    ap.add_argument("--duty", type=float, default=0.3, help="fraction of each 20 ms period spent working")
    a = ap.parse_args()
    if not 0.0 < a.duty <= 1.0:
        raise SystemExit("--duty: must be in (0, 1]")
    period = 0.02
    x = np.ones(2048 if a.kind == "alu" else 8 * 1024 * 1024)  # float64: 16 KiB or 64 MiB
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    print(json.dumps({"ready": True}), flush=True)
    rounds, c0 = 0, time.process_time()
    while not stop:
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < a.duty * period:
            if a.kind == "alu":
                np.sin(x, out=x)
                np.add(x, 1.0, out=x)
            else:
                x.sum()
            rounds += 1
        rest = period - (time.perf_counter() - t0)
        if rest > 0:
            time.sleep(rest)
    print(
        json.dumps({"contender": a.kind, "duty": a.duty, "cpu_s": time.process_time() - c0, "rounds": rounds})
    )


if __name__ == "__main__":
    main()
