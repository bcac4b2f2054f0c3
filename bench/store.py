"""Benchmark of the Scene Model store: publish, read latest, read at a version, resolve, bytes/version.

    python bench/store.py --backend sqlite --objects 1000 --versions 500 --changed 0.05 --out store.json

Publishes ``--versions`` snapshots of ``--objects`` objects in which ``--changed`` (a fraction)
of the objects are re-observed per version (and one merge every 10 versions), then measures the
reads. Prints a table and writes JSON. Targets on a 2-core machine: publish p99 < 50 ms at 1,000
objects, reading the latest snapshot < 20 ms, resolve < 1 ms, and bytes per version growing with
the changed count, not the scene size. A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import statistics
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import psycopg
from sqlalchemy import create_engine, text

from scene_model import ObjectStatus, SceneModel, SceneStore, evolve_snapshot, make_snapshot, open_store

PG_ADMIN_DSN = "host=127.0.0.1 port=5432 user=postgres dbname=test connect_timeout=3"
PG_URL_BASE = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))]


def _payload_bytes(url: str) -> int:
    eng = create_engine(url)
    with eng.connect() as conn:
        n = conn.execute(text("SELECT coalesce(sum(length(state_json)), 0) FROM object_state")).scalar()
        n2 = conn.execute(text("SELECT coalesce(sum(length(header_json)), 0) FROM scene_version")).scalar()
    eng.dispose()
    return int(n or 0) + int(n2 or 0)


def run(args: argparse.Namespace) -> dict[str, Any]:
    rng = random.Random(args.seed)
    n_changed = max(0, round(args.changed * args.objects))
    cleanup: list[Any] = []
    if args.url:
        url = args.url
    elif args.backend == "sqlite":
        tmp = tempfile.TemporaryDirectory(prefix="cogreal-bench-")
        cleanup.append(tmp.cleanup)
        url = f"sqlite:///{Path(tmp.name) / 'bench.db'}"
    else:
        schema = f"cr_bench_{uuid.uuid4().hex[:10]}"
        with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as c:
            c.execute(f'CREATE SCHEMA "{schema}"')

        def drop() -> None:
            with psycopg.connect(PG_ADMIN_DSN, autocommit=True) as c:
                c.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')

        cleanup.append(drop)
        url = f"{PG_URL_BASE}?options=-csearch_path%3D{schema}"
    try:
        store = open_store(url)
        try:
            return _measure(store, url, args, rng, n_changed)
        finally:
            store.close()
    finally:
        for f in reversed(cleanup):
            f()


def _measure(
    store: SceneStore, url: str, args: argparse.Namespace, rng: random.Random, n_changed: int
) -> dict[str, Any]:
    snap: SceneModel = make_snapshot(1, args.objects, seed=args.seed)
    publish_ms: list[float] = []
    t0 = time.perf_counter()
    store.publish(snap)
    publish_ms.append((time.perf_counter() - t0) * 1e3)
    reader = open_store(url)
    reader.latest()
    follow_ms: list[float] = []
    publish_cpu_ms: list[float] = []
    follow_cpu_ms: list[float] = []
    bytes_v1 = store.storage_bytes()
    payload_v1 = _payload_bytes(url)
    merges = 0
    for v in range(2, args.versions + 1):
        m: list[tuple[int, int]] = []
        if v % 10 == 0:
            active = [o.id for o in snap.objects if o.status is ObjectStatus.ACTIVE]
            a, s = rng.sample(active, 2)
            m = [(a, s)]
            merges += 1
        snap = evolve_snapshot(snap, changed=n_changed, seed=args.seed, merges=m)
        t0, c0 = time.perf_counter(), time.process_time()
        store.publish(snap)
        publish_ms.append((time.perf_counter() - t0) * 1e3)
        publish_cpu_ms.append((time.process_time() - c0) * 1e3)
        # a reader in another store instance (the tools server) reads the new version once
        t0, c0 = time.perf_counter(), time.process_time()
        reader.latest()
        follow_ms.append((time.perf_counter() - t0) * 1e3)
        follow_cpu_ms.append((time.process_time() - c0) * 1e3)
    reader.close()
    bytes_all = store.storage_bytes()
    payload_all = _payload_bytes(url)
    steady = publish_ms[1:]

    latest_ms: list[float] = []
    for _ in range(args.reads):
        t0 = time.perf_counter()
        store.latest()
        latest_ms.append((time.perf_counter() - t0) * 1e3)

    at_ms: list[float] = []
    at_cold_ms: list[float] = []
    for _ in range(max(3, args.reads // 10)):
        v = rng.randint(1, args.versions - 1)
        t0 = time.perf_counter()
        store.at_version(v)
        at_ms.append((time.perf_counter() - t0) * 1e3)
    cold_ms: list[float] = []
    for _ in range(max(3, args.reads // 20)):
        store.clear_caches()
        t0 = time.perf_counter()
        store.latest()
        cold_ms.append((time.perf_counter() - t0) * 1e3)

    for _ in range(max(3, args.reads // 20)):
        v = rng.randint(1, args.versions - 1)
        store.clear_caches()
        t0 = time.perf_counter()
        store.at_version(v)
        at_cold_ms.append((time.perf_counter() - t0) * 1e3)

    ids = [o.id for o in snap.objects]
    resolve_us: list[float] = []
    store.latest()
    for i in range(args.resolves):
        oid = rng.choice(ids)
        ref = rng.randint(1, args.versions)
        mode = ("causal", "latest", "frozen")[i % 3] if args.all_modes else "causal"
        t0 = time.perf_counter()
        store.resolve(oid, ref, mode)
        resolve_us.append((time.perf_counter() - t0) * 1e6)

    n = args.versions - 1
    return {
        "backend": args.backend,
        "objects": args.objects,
        "versions": args.versions,
        "changed_fraction": args.changed,
        "changed_per_version": n_changed,
        "merges": merges,
        "publish_ms_p50": statistics.median(steady),
        "publish_ms_p99": _pct(steady, 99),
        "publish_ms_max": max(steady),
        "publish_cpu_ms_p50": statistics.median(publish_cpu_ms),
        "publish_cpu_ms_p99": _pct(publish_cpu_ms, 99),
        "publish_first_ms": publish_ms[0],
        "read_latest_ms_p50": statistics.median(latest_ms),
        "read_latest_uncached_ms_p50": statistics.median(cold_ms),
        "read_new_version_ms_p50": statistics.median(follow_ms),
        "read_new_version_ms_p99": _pct(follow_ms, 99),
        "read_new_version_cpu_ms_p50": statistics.median(follow_cpu_ms),
        "read_at_version_ms_p50": statistics.median(at_ms),
        "read_at_version_uncached_ms_p50": statistics.median(at_cold_ms),
        "resolve_us_p50": statistics.median(resolve_us),
        "resolve_us_p99": _pct(resolve_us, 99),
        "bytes_per_version": (bytes_all - bytes_v1) / n,
        "payload_bytes_per_version": (payload_all - payload_v1) / n,
        "bytes_first_version": bytes_v1,
        "machine": {
            "platform": platform.platform(),
            "python": sys.version.split()[0],
            "cpus": os.cpu_count(),
            "load_avg_1m_at_end": os.getloadavg()[0],
        },
    }


TARGETS = {
    "publish_ms_p99": ("< 50 ms at 1,000 objects", 50.0),
    "read_latest_ms_p50": ("< 20 ms", 20.0),
    "resolve_us_p50": ("< 1000 us", 1000.0),
}


def print_table(r: dict[str, Any]) -> None:
    print(
        f"store bench: {r['backend']}, {r['objects']} objects, {r['versions']} versions, "
        f"{r['changed_per_version']} changed/version, {r['merges']} merges"
    )
    print(f"{'metric':<34} {'value':>14}  target")
    for k, v in r.items():
        if isinstance(v, float):
            tgt = TARGETS.get(k, ("", 0.0))[0]
            print(f"{k:<34} {v:>14.3f}  {tgt}")


MD_ROWS = (
    ("publish_ms_p50", "publish p50 (ms)", 1.0),
    ("publish_ms_p99", "publish p99 (ms)", 1.0),
    ("publish_cpu_ms_p50", "publish CPU time of this process p50 (ms)", 1.0),
    ("publish_cpu_ms_p99", "publish CPU time of this process p99 (ms)", 1.0),
    ("read_latest_ms_p50", "read latest, cached version (ms)", 1.0),
    ("read_new_version_ms_p50", "reader: first read of a new version p50 (ms)", 1.0),
    ("read_new_version_ms_p99", "reader: first read of a new version p99 (ms)", 1.0),
    ("read_new_version_cpu_ms_p50", "reader: that read's CPU time p50 (ms)", 1.0),
    ("read_latest_uncached_ms_p50", "read latest, cold process (ms)", 1.0),
    ("read_at_version_ms_p50", "read at a random version (ms)", 1.0),
    ("read_at_version_uncached_ms_p50", "read at a version, cold (ms)", 1.0),
    ("resolve_us_p50", "resolve causal p50 (us)", 1.0),
    ("resolve_us_p99", "resolve causal p99 (us)", 1.0),
    ("bytes_per_version", "bytes/version on disk (KiB)", 1 / 1024),
    ("payload_bytes_per_version", "JSON payload/version (KiB)", 1 / 1024),
)


def markdown_table(results: list[dict[str, Any]]) -> str:
    """A markdown table with one column per result file."""
    head = "| metric | " + " | ".join(
        f"{r['backend']} {r['objects']} obj, {r['changed_per_version']} changed" for r in results
    )
    lines = [head + " |", "|---" * (len(results) + 1) + "|"]
    for key, name, scale in MD_ROWS:
        lines.append(
            f"| {name} | " + " | ".join(f"{r[key] * scale:.2f}" if key in r else "-" for r in results) + " |"
        )
    lines.append(
        "| 1-min load average at the end | "
        + " | ".join(f"{r['machine'].get('load_avg_1m_at_end', float('nan')):.1f}" for r in results)
        + " |"
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    if argv is None:
        argv = sys.argv[1:]
    if argv and argv[0] == "--markdown":  # bench/store.py --markdown A.json B.json ...
        print(markdown_table([json.loads(Path(f).read_text()) for f in argv[1:]]))
        return 0
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--backend", choices=("sqlite", "postgres"), default="sqlite")
    p.add_argument("--url", default=None, help="use this database instead of a temporary one")
    p.add_argument("--objects", type=int, default=1000)
    p.add_argument("--versions", type=int, default=500)
    p.add_argument("--changed", type=float, default=0.05, help="fraction of objects changed per version")
    p.add_argument("--reads", type=int, default=200)
    p.add_argument("--resolves", type=int, default=3000)
    p.add_argument(
        "--all-modes", action="store_true", help="cycle causal/latest/frozen in the resolve timing"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    if args.versions < 2 or args.objects < 2:
        p.error("--versions and --objects must be >= 2")
    r = run(args)
    print_table(r)
    if args.out is not None:
        args.out.write_text(json.dumps(r, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
