"""The serving parts of bench/scale.py: ``cogreal serve --workers N`` throughput, the durable event
bus's cost per publish and its fan-out to an SSE client of another worker (real processes)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import psutil

from scene_model import AgentStateStore, make_snapshot, open_store
from tools import DurableEventBus, EventBus, WallClock

ROOT = Path(__file__).resolve().parents[1]
OP = {"Authorization": "Bearer dev-operator"}
PAYLOAD: dict[str, object] = {
    "proposal_id": "p1",
    "state": "pending",
    "message": "x" * 300,
    "targets": [1, 2, 3],
}


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))] if s else float("nan")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Server:
    def __init__(self, url: str, log: Path, workers: int = 1) -> None:
        self.port = _free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self._log = log.open("ab")
        cmd = [sys.executable, "-m", "server.cli", "serve", "--db", url, "--port", str(self.port)]
        cmd += ["--no-embeddings", "--workers", str(workers)]
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        self.proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=self._log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 300
        while True:
            if self.proc.poll() is not None:
                raise RuntimeError(f"cogreal serve exited: {log.read_text()[-2000:]}")
            try:
                if httpx.get(f"{self.base}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError("cogreal serve did not come up")
            time.sleep(0.2)
        # every worker up and its models (speech) loaded: 3 s of answers, each on a new connection
        # (the kernel spreads them over the workers), all saying models_ready
        ready_since = None
        while ready_since is None or time.monotonic() - ready_since < 3.0:
            if time.monotonic() > deadline:
                raise RuntimeError("cogreal serve's models did not load")
            try:
                ok = httpx.get(f"{self.base}/healthz", timeout=5).json().get("models_ready") is True
            except httpx.HTTPError:
                ok = False
            ready_since = (ready_since or time.monotonic()) if ok else None
            time.sleep(0.1)

    def cpu_s(self) -> float:
        """User + system seconds of the server and its worker processes so far."""
        total = 0.0
        try:
            procs = [psutil.Process(self.proc.pid)]
            procs += procs[0].children(recursive=True)
        except psutil.NoSuchProcess:
            return total
        for p in procs:
            try:
                t = p.cpu_times()
                total += t.user + t.system
            except psutil.NoSuchProcess:
                pass
        return total

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._log.close()


def _ensure_scene(url: str) -> None:
    store = open_store(url)
    try:
        if store.latest_version("default") is None:
            store.publish(make_snapshot(1, 30))
    finally:
        store.close()


def publish_cost(url: str, n: int) -> dict[str, Any]:
    """One ``publish`` on PostgreSQL (insert + NOTIFY, one transaction), on a SQLite file, in memory."""
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as d:
        for name, u in (("", url), ("_sqlite", f"sqlite:///{Path(d) / 'ev.db'}")):
            state = AgentStateStore(u)
            bus = DurableEventBus(state.event_log(), WallClock())
            ts = []
            for i in range(n):
                t = time.perf_counter()
                bus.publish("proposal", {**PAYLOAD, "i": i}, session_id="bench")
                ts.append((time.perf_counter() - t) * 1e3)
            bus.close()
            state.close()
            out[f"publish_ms_p50{name}"] = round(_pct(ts, 50), 3)
            out[f"publish_ms_p99{name}"] = round(_pct(ts, 99), 3)
    mem = EventBus(WallClock())
    ts = []
    for i in range(n):
        t = time.perf_counter()
        mem.publish("proposal", {**PAYLOAD, "i": i}, session_id="bench")
        ts.append((time.perf_counter() - t) * 1e3)
    out["publish_ms_p50_memory"] = round(_pct(ts, 50), 4)
    return out


def _load(base: str, clients: int, seconds: float) -> tuple[list[float], int, float]:
    """(latencies in ms, non-200 answers, wall seconds) of ``clients`` threads for ``seconds``."""
    lat: list[float] = []
    errors = [0]
    lock = threading.Lock()
    stop_at = time.monotonic() + seconds

    def client(k: int) -> None:
        mine: list[float] = []
        bad = 0
        headers = {**OP, "X-Session-Id": f"bench{k}"}
        with httpx.Client(base_url=base, headers=headers, timeout=30) as c:
            while time.monotonic() < stop_at:
                t = time.perf_counter()
                r = c.post("/v1/tools/scene_summary", json={})
                mine.append((time.perf_counter() - t) * 1e3)
                bad += r.status_code != 200
        with lock:
            lat.extend(mine)
            errors[0] += bad

    t0 = time.monotonic()
    threads = [threading.Thread(target=client, args=(k,)) for k in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return lat, errors[0], time.monotonic() - t0


def serve_throughput(url: str, workers: list[int], clients: int, seconds: float, tmp: Path) -> dict[str, Any]:
    """``clients`` threads call ``scene_summary`` over keep-alive connections for ``seconds``."""
    _ensure_scene(url)
    rate: dict[str, float] = {}
    p99: dict[str, float] = {}
    p50: dict[str, float] = {}
    cpu: dict[str, float] = {}
    for n in workers:
        srv = _Server(url, tmp / f"serve{n}.log", workers=n)
        try:
            _load(srv.base, clients, 1.5)  # warm-up: sessions created, connections open
            cpu0 = srv.cpu_s()
            lat, errors, wall = _load(srv.base, clients, seconds)
            used = srv.cpu_s() - cpu0
        finally:
            srv.stop()
        rate[str(n)] = round(len(lat) / wall, 1)
        p50[str(n)] = round(_pct(lat, 50), 1)
        p99[str(n)] = round(_pct(lat, 99), 1)
        cpu[str(n)] = round(used / max(len(lat), 1) * 1e3, 2)
        print(
            f"workers={n}: {rate[str(n)]} calls/s p50 {p50[str(n)]} ms p99 {p99[str(n)]} ms, "
            f"server CPU {cpu[str(n)]} ms/call, errors {errors}",
            flush=True,
        )
    return {
        "throughput_tool": "scene_summary",
        "throughput_clients": clients,
        "calls_per_s_by_workers": rate,
        "p50_ms_by_workers": p50,
        "p99_ms_by_workers": p99,
        "server_cpu_ms_per_call_by_workers": cpu,
    }


def event_fanout(url: str, n: int, tmp: Path) -> dict[str, Any]:
    """A ``remember`` on worker A publishes; the SSE client is on worker B: event timestamp -> arrival."""
    _ensure_scene(url)
    a = _Server(url, tmp / "fan_a.log")
    b = _Server(url, tmp / "fan_b.log")
    arrivals: dict[str, float] = {}
    stamps: dict[str, float] = {}
    ready = threading.Event()

    def reader() -> None:
        with httpx.stream("GET", f"{b.base}/v1/events", params={"limit": n}, headers=OP, timeout=120) as r:
            ready.set()
            for line in r.iter_lines():
                if line.startswith("data:"):
                    now = time.time()
                    ev = json.loads(line[5:])
                    added = ev.get("data", {}).get("added")
                    if ev.get("type") == "memory" and added:
                        arrivals[added["text"]] = now
                        stamps[added["text"]] = float(ev["timestamp"])

    th = threading.Thread(target=reader)
    try:
        th.start()
        ready.wait(30)
        time.sleep(0.5)
        with httpx.Client(base_url=a.base, headers={**OP, "X-Session-Id": "fan"}, timeout=30) as c:
            for i in range(n):
                c.post("/v1/tools/remember", json={"text": f"fan-{i}", "point": [0.5, 0.5, 0.0]})
                time.sleep(0.02)
        th.join(60)
    finally:
        a.stop()
        b.stop()
    ms = [(arrivals[k] - stamps[k]) * 1e3 for k in arrivals]
    return {
        "event_fanout_n": len(ms),
        "event_fanout_ms_p50": round(_pct(ms, 50), 2),
        "event_fanout_ms_p99": round(_pct(ms, 99), 2),
    }


def redis_xadd(redis_url: str, n: int) -> dict[str, Any]:
    """XADD to a capped Redis Stream and XREAD BLOCK of another connection (the alternative bus)."""
    import redis

    w = redis.Redis.from_url(redis_url)
    r = redis.Redis.from_url(redis_url)
    key = f"cogreal:bench:{os.getpid()}"
    got: list[float] = []
    done = threading.Event()

    def reader() -> None:
        last = "$"
        while not done.is_set():
            for _k, entries in r.xread({key: last}, block=500) or []:
                for eid, fields in entries:
                    last = eid
                    got.append((time.perf_counter() - float(fields[b"t"])) * 1e3)

    th = threading.Thread(target=reader)
    th.start()
    time.sleep(0.3)
    ts = []
    for i in range(n):
        t = time.perf_counter()
        w.xadd(key, {"t": repr(time.perf_counter()), "body": json.dumps({**PAYLOAD, "i": i})}, maxlen=10_000)
        ts.append((time.perf_counter() - t) * 1e3)
        time.sleep(0.002)
    time.sleep(0.5)
    done.set()
    th.join()
    w.delete(key)
    return {
        "redis_xadd_ms_p50": round(_pct(ts, 50), 3),
        "redis_xadd_ms_p99": round(_pct(ts, 99), 3),
        "redis_fanout_ms_p50": round(_pct(got, 50), 3),
    }
