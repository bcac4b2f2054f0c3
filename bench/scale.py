"""Scale-out benchmark on PostgreSQL: acceptance latency, the two-process acceptance race, the
dispatcher's failover after ``kill -9``, ``cogreal serve --workers N`` throughput and the durable
event bus (cost per publish, fan-out to an SSE client on another worker).

    python bench/scale.py --db postgresql+psycopg://postgres@127.0.0.1:5432/test --workers 1,2,4 \
        --proposals 1000 --out out/scale.json

Runs in a fresh schema of its own (dropped afterwards). Keys: ``accept_ms_p50`` / ``accept_ms_p99``
(one process, ``ConfirmationGate.accept`` with the release, re-validation off; ``_durable``: with the
server's event bus, the events written in the changes' transactions), ``accept_race_releases``,
``accept_race_duplicates``, ``accept_race_lost`` and ``accept_race_s`` (two worker processes accept
every proposal at the same instant), ``failover_s`` (``kill -9`` of the lease holder until another
process holds the robot's dispatcher lease); ``calls_per_s_by_workers`` / ``p99_ms_by_workers`` /
``server_cpu_ms_per_call_by_workers`` (``cogreal serve --workers N`` on one port, ``--clients``
concurrent HTTP clients calling ``scene_summary`` for ``--seconds``; CPU is the server processes'
user + system time over the calls), ``publish_ms_p50`` / ``publish_ms_p99`` (one
``DurableEventBus.publish``: the insert + NOTIFY transaction) and ``event_fanout_ms_p50`` / ``_p99``
(an event published by a tool call on worker A -> the SSE frame at a client of worker B: event
timestamp to arrival, one clock). ``--redis`` adds ``redis_xadd_ms_p50`` (an XADD to a Redis Stream,
the alternative weighed in docs/deploy.md). A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

# bench/router.py sits beside this script: keep the folder off sys.path so ``import router`` is the package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import psycopg  # noqa: E402
from sqlalchemy.engine import make_url  # noqa: E402

# after the packages (bench/router.py must not shadow ``router``): this folder and the race harness
sys.path += [
    str(Path(__file__).resolve().parent),
    str(Path(__file__).resolve().parents[1] / "tests" / "tools"),
]
from accept_race_worker import race, stage  # noqa: E402
from scale_serve import event_fanout, publish_cost, redis_xadd, serve_throughput  # noqa: E402

from router import ConfirmationGate  # noqa: E402
from scene_model import AgentStateStore, open_store  # noqa: E402
from tools import DurableEventBus, Pose2D, ToolConfig, ToolContext, WallClock  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HOLDER = """
import sys, time
from scene_model import AgentStateStore
lease = AgentStateStore(sys.argv[1]).lease("robot")
assert lease.try_acquire()
print("held", flush=True)
time.sleep(600)
"""


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))]


def accept_latency(url: str, n: int, *, durable: bool = False) -> list[float]:
    """``durable``: the server's event bus (the store's log), so each acceptance and release also
    writes its proposal and mission events in its own transactions."""
    state = AgentStateStore(url)
    ids = stage(state, n, ttl_s=3600.0)
    clock = WallClock()
    bus = DurableEventBus(state.event_log(), clock) if durable else None
    ctx = ToolContext(open_store(url), ToolConfig(), clock=clock, state=state, events=bus)
    ctx.robot.set_pose(Pose2D(x=0.0, y=0.0, yaw=0.0))
    gate = ConfirmationGate(ctx, revalidate=False)
    out = []
    for pid in ids:
        t = time.perf_counter()
        gate.accept(pid, role="operator")
        out.append((time.perf_counter() - t) * 1e3)
    ctx.close_state()
    return out


def race_keys(url: str, n: int, tmp: Path) -> dict[str, Any]:
    state = AgentStateStore(url)
    ids = stage(state, n, ttl_s=3600.0)
    t0 = time.time()
    outs = race(url, ids, tmp)
    t_end = time.time()
    statuses = [s for o in outs for s in o["statuses"].values()]
    starts = [s for o in outs for s in o["starts"]]
    sent_once = {r.proposal_id for r in state.outbox_rows() if r.state == "sent"}
    state.close()
    return {
        "accept_race_proposals": n,
        "accept_race_releases": len(starts),
        "accept_race_distinct_releases": len(set(starts)),
        "accept_race_duplicates": statuses.count("duplicate"),
        "accept_race_lost": len(set(ids) - sent_once),
        "accept_race_errors": sum(len(o["errors"]) for o in outs),
        "accept_race_s": round(t_end - t0 - 4.0, 2),  # from the common start instant
    }


def failover(url: str) -> float:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, url], env=env, stdout=subprocess.PIPE, text=True)
    state = AgentStateStore(url)
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        lease = state.lease("robot")
        holder.kill()
        t0 = time.monotonic()
        holder.wait()
        while not lease.try_acquire():
            time.sleep(0.01)
        took = time.monotonic() - t0
        lease.release()
        return took
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
        if holder.stdout is not None:
            holder.stdout.close()
        state.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default="postgresql+psycopg://postgres@127.0.0.1:5432/test")
    ap.add_argument("--workers", default="1,2,4", help="comma-separated worker counts for the throughput run")
    ap.add_argument("--clients", type=int, default=8, help="concurrent HTTP clients of the throughput run")
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each throughput run")
    ap.add_argument("--events", type=int, default=300, help="publishes timed (cost per publish, fan-out)")
    ap.add_argument("--redis", default=None, help="redis://HOST:PORT: also time XADD to a Redis Stream")
    ap.add_argument("--skip-race", action="store_true", help="skip the acceptance latency and race")
    ap.add_argument("--proposals", type=int, default=1000)
    ap.add_argument("--latency-n", type=int, default=200)
    ap.add_argument("--out", type=Path, default=Path("out/scale.json"))
    args = ap.parse_args()
    u = make_url(args.db)
    if u.get_backend_name() != "postgresql":
        print("bench/scale.py needs a postgresql+psycopg:// URL", file=sys.stderr)
        return 2
    schema = f"cr_bench_{uuid.uuid4().hex[:10]}"
    dsn = f"host={u.host} port={u.port or 5432} user={u.username} dbname={u.database}"
    with psycopg.connect(dsn, autocommit=True) as c:
        c.execute(f'CREATE SCHEMA "{schema}"')
    url = f"{args.db}?options=-csearch_path%3D{schema}"
    try:
        load0 = os.getloadavg()
        res: dict[str, Any] = {
            "machine": f"{platform.node()} {os.cpu_count()} cpus",
            "load_avg_before": [round(x, 2) for x in load0],
        }
        if not args.skip_race:
            lat = accept_latency(url, args.latency_n)
            dur = accept_latency(url, args.latency_n, durable=True)
            with tempfile.TemporaryDirectory() as d:
                r = race_keys(url, args.proposals, Path(d))
            res |= {"accept_ms_p50": round(_pct(lat, 50), 2), "accept_ms_p99": round(_pct(lat, 99), 2), **r}
            res |= {
                "accept_ms_p50_durable": round(_pct(dur, 50), 2),
                "accept_ms_p99_durable": round(_pct(dur, 99), 2),
            }
        res["failover_s"] = round(failover(url), 3)
        res |= publish_cost(url, args.events)
        with tempfile.TemporaryDirectory() as d:
            workers = [int(w) for w in args.workers.split(",") if w.strip()]
            res |= serve_throughput(url, workers, args.clients, args.seconds, Path(d))
            res |= event_fanout(url, args.events // 3, Path(d))
        if args.redis:
            res |= redis_xadd(args.redis, args.events)
        res["load_avg_after"] = [round(x, 2) for x in os.getloadavg()]
    finally:
        with psycopg.connect(dsn, autocommit=True) as c:
            c.execute("SET lock_timeout = '20s'")
            c.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(res, indent=2))
    for k, v in res.items():
        print(f"{k:32s} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
