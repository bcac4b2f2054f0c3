"""The LLM router's path against a real local model server: ``cogreal bench agent --router llm``.

    python bench/llm_path.py --limit 50 --out out/llm_path

Starts ``llama_cpp.server`` with the 270M Gemma 3 GGUF from PyPI (tests/router/llama_server.py; both
installed by ``make setup``), points ``COGREAL_LLM_*`` at it and runs the agent benchmark on the main
suite. At 270M the routing accuracy means nothing; what this reports is the *path*: how many cases
the LLM decided vs fell back to the rules and why (timeout, transport, off-schema, context overflow),
and the latency. Writes ``OUT/llm_path.json`` beside the benchmark's own report. A benchmark, not a
test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "router"))

from llama_server import MODEL_ALIAS, available, llama_server  # noqa: E402


def _pct(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--limit", type=int, default=50)
    ap.add_argument("--suites", default="main")
    ap.add_argument(
        "--workers", type=int, default=1, help="benchmark workers (the model server has 2 threads)"
    )
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "llm_path")
    args = ap.parse_args(argv)
    why = available()
    if why is not None:
        print(f"skipped: {why}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    load0 = os.getloadavg()[0]
    with llama_server(n_ctx=4096, log=args.out / "llama_server.log") as url:
        env = {
            **os.environ,
            "COGREAL_LLM_BASE_URL": url,
            "COGREAL_LLM_MODEL": MODEL_ALIAS,
            "COGREAL_LLM_RESPONSE_FORMAT": "json_object",  # llama-cpp-python refuses {type: json_schema}
            "PYTHONPATH": str(ROOT),
        }
        cmd = [sys.executable, "-m", "server.cli", "bench", "agent", "--router", "llm", "--limit", str(args.limit),
               "--suites", args.suites, "--workers", str(args.workers), "--no-progress", "--out", str(args.out)]  # fmt: skip
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        print(proc.stdout[-2000:], proc.stderr[-3000:], file=sys.stderr)
        return proc.returncode
    rows = [json.loads(line) for line in (args.out / "cases.jsonl").read_text().splitlines() if line.strip()]
    stages = Counter(str(r.get("stage")) for r in rows)
    reasons = Counter(str(r.get("fallback")).split(":")[0] for r in rows if r.get("fallback"))
    lat = [float(r["latency_ms"]) for r in rows if "latency_ms" in r]
    llm_lat = [float(r["latency_ms"]) for r in rows if r.get("stage") == "llm"]
    result = {
        "model": "gemma3-270m-q4-k-m (llama-cpp-python server, 2 threads, n_ctx 4096)",
        "cases": len(rows),
        "stages": dict(stages),
        "fallbacks": dict(reasons),
        "llm_decided_share": round(stages.get("llm", 0) / len(rows), 3) if rows else None,
        "latency_ms": {
            "p50": round(_pct(lat, 50), 1),
            "p90": round(_pct(lat, 90), 1),
            "max": round(max(lat), 1) if lat else None,
        },
        "llm_latency_ms": {"p50": round(_pct(llm_lat, 50), 1), "p90": round(_pct(llm_lat, 90), 1)},
        "wall_s": round(wall, 1),
        "loadavg_1m": [round(load0, 1), round(os.getloadavg()[0], 1)],
        "note": "accuracy at 270M is meaningless; these are the path's failures and latency",
    }
    (args.out / "llm_path.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
