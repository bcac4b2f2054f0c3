"""The LLM router's path against a real local model server: ``cogreal bench agent --router llm``.

    python bench/llm_path.py --limit 50 --out out/llm_path            # start (or resume) the run
    python bench/llm_path.py --summarize --out out/llm_path           # the numbers of what is measured

Starts ``llama_cpp.server`` with the 270M Gemma 3 GGUF (tests/router/llama_server.py; both installed
by ``make setup``), runs the agent benchmark on the main suite against it with the LLM timeout and
retries given here (``--llm-timeout`` / ``--llm-retries`` of ``cogreal bench agent``), and stops the
server. Each case's row is appended to ``OUT/cases.journal.jsonl`` as soon as it is scored: a killed
run keeps what it measured and the next run resumes after it (``--fresh`` starts over).
``OUT/llm_path.json`` is written from the journal at the end (also after a kill by SIGTERM/SIGINT):

- per case, what the path did: ``llm_decided``, ``post_validator_repaired``, ``post_validator_rejected``,
  ``fallback:<cause>`` (the rules answered; cause of the last request: ``timeout``, ``schema_invalid``,
  ``context_overflow``, ``http_error``), ``pre_router`` (no request made);
- per request (each attempt): its outcome (``schema_invalid`` split into cut at ``max_tokens`` and
  off-schema), latency p50 / p90 and the prompt's tokens as the server counted them;
- the load average sampled every 30 s while it ran.

At 270M the routing accuracy means nothing (it is not reported); this measures the path. A benchmark,
not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "router"))

from llama_server import MODEL_ALIAS, available, llama_server  # noqa: E402

JOURNAL = "cases.journal.jsonl"


def _pct(xs: list[float], q: float) -> float | None:
    if not xs:
        return None
    s = sorted(xs)
    return round(s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))], 1)


def summarize(out: Path, meta: dict[str, Any]) -> dict[str, Any]:
    """The path's numbers from the journal (what was measured, even if the run was cut short)."""
    rows: list[dict[str, Any]] = []
    path = out / JOURNAL
    if path.is_file():
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    paths = [r.get("extra", {}).get("llm") or {} for r in rows]
    calls = [c for p in paths for c in p.get("calls", [])]
    classes = Counter(str(p.get("case", "no_llm_record")) for p in paths)
    case_ms = [float(r["latency_ms"]) for r in rows]
    with_call = [float(r["latency_ms"]) for r, p in zip(rows, paths, strict=True) if p.get("calls")]
    return {
        **meta,
        "cases_measured": len(rows),
        "per_case": dict(sorted(classes.items())),
        "fallback_used": sum(n for k, n in classes.items() if k.startswith("fallback:")),
        "context_budget_overflow": sum(bool(p.get("context_budget_overflow")) for p in paths),
        "requests": len(calls),
        "per_request": dict(sorted(Counter(c["outcome"] for c in calls).items())),
        "schema_invalid_kinds": dict(
            Counter(
                "cut_at_max_tokens" if "cut at max_tokens" in c["detail"] else "off_schema"
                for c in calls
                if c["outcome"] == "schema_invalid"
            )
        ),
        "prompt_tokens": {
            "p50": _pct([c["prompt_tokens"] for c in calls if c.get("prompt_tokens") is not None], 50),
            "max": _pct([c["prompt_tokens"] for c in calls if c.get("prompt_tokens") is not None], 100),
        },
        "request_ms": {
            "p50": _pct([c["ms"] for c in calls], 50),
            "p90": _pct([c["ms"] for c in calls], 90),
            "max": _pct([c["ms"] for c in calls], 100),
        },
        "request_ok_ms": {
            "p50": _pct([c["ms"] for c in calls if c["outcome"] == "ok"], 50),
            "p90": _pct([c["ms"] for c in calls if c["outcome"] == "ok"], 90),
        },
        "case_ms": {"p50": _pct(case_ms, 50), "p90": _pct(case_ms, 90)},
        "case_with_request_ms": {"p50": _pct(with_call, 50), "p90": _pct(with_call, 90)},
        "note": "routing accuracy at 270M is meaningless and not reported; these are the path's outcomes "
        "and latency",
    }


class _Load:
    """The 1-minute load average every ``every`` seconds, on a thread."""

    def __init__(self, every: float = 30.0) -> None:
        self.samples: list[float] = [round(os.getloadavg()[0], 1)]
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, args=(every,), daemon=True)
        self._t.start()

    def _run(self, every: float) -> None:
        while not self._stop.wait(every):
            self.samples.append(round(os.getloadavg()[0], 1))

    def stop(self) -> dict[str, Any]:
        self._stop.set()
        self.samples.append(round(os.getloadavg()[0], 1))
        s = self.samples
        return {"start": s[0], "end": s[-1], "min": min(s), "max": max(s), "mean": round(sum(s) / len(s), 1)}


def _stop(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--limit", type=int, default=50, help="main-suite cases (an even sample)")
    ap.add_argument("--llm-timeout", type=float, default=120.0, help="seconds per model request")
    ap.add_argument("--llm-retries", type=int, default=1, help="retries after a failed or off-schema answer")
    ap.add_argument("--llm-max-tokens", type=int, default=384)
    ap.add_argument(
        "--n-ctx",
        type=int,
        default=8192,
        help="the model server's context window (the prompt is ~4k Gemma tokens: at 4096 llama.cpp cuts the "
        "answer to a few tokens)",
    )
    ap.add_argument(
        "--threads",
        type=int,
        default=1,
        help="the model server's threads (on a loaded machine 2 threads on 2 cores wait on each other: "
        "requests of minutes)",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "llm_path")
    ap.add_argument("--fresh", action="store_true", help="delete the journal first (else resume after it)")
    ap.add_argument("--summarize", action="store_true", help="only write llm_path.json from the journal")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    meta: dict[str, Any] = {
        "model": f"gemma3-270m-q4-k-m (llama-cpp-python 0.3.36 server, {args.threads} threads, "
        f"n_ctx {args.n_ctx})",
        "machine": f"{os.cpu_count()} cores",
        "limit": args.limit,
        "llm_timeout_s": args.llm_timeout,
        "llm_retries": args.llm_retries,
        "llm_max_tokens": args.llm_max_tokens,
    }
    if args.summarize:  # keeps the last run's status, wall time and load average
        old = args.out / "llm_path.json"
        last = json.loads(old.read_text()) if old.is_file() else {}
        meta.update({k: last[k] for k in ("status", "wall_s_this_run", "loadavg_1m") if k in last})
        result = summarize(args.out, meta)
        (args.out / "llm_path.json").write_text(json.dumps(result, indent=2) + "\n")
        print(json.dumps(result, indent=2))
        return 0
    why = available()
    if why is not None:
        print(f"skipped: {why}", file=sys.stderr)
        return 2
    if args.fresh:
        (args.out / JOURNAL).unlink(missing_ok=True)
    signal.signal(signal.SIGTERM, _stop)
    load = _Load()
    t0 = time.perf_counter()
    rc, status = 1, "interrupted"
    proc: subprocess.Popen[bytes] | None = None
    try:
        with llama_server(n_ctx=args.n_ctx, threads=args.threads, log=args.out / "llama_server.log") as url:
            env = {
                **os.environ,
                "COGREAL_LLM_BASE_URL": url,
                "COGREAL_LLM_MODEL": MODEL_ALIAS,
                "COGREAL_LLM_RESPONSE_FORMAT": "json_object",  # llama-cpp-python refuses {type: json_schema}
                "PYTHONPATH": str(ROOT),
            }
            cmd = [sys.executable, "-m", "server.cli", "bench", "agent", "--router", "llm",
                   "--limit", str(args.limit), "--suites", "main", "--workers", "1", "--baselines", "none",
                   "--plots", "none", "--no-progress", "--out", str(args.out),
                   "--journal", str(args.out / JOURNAL), "--llm-timeout", str(args.llm_timeout),
                   "--llm-retries", str(args.llm_retries), "--llm-max-tokens", str(args.llm_max_tokens)]  # fmt: skip
            with (args.out / "bench_agent.log").open("ab") as log:
                proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
                try:
                    rc = proc.wait()
                finally:  # the benchmark stops before the server does (else its last cases meet no server)
                    if proc.poll() is None:
                        proc.terminate()
                        proc.wait(60)
            status = "complete" if rc == 0 else f"bench agent exited {rc}"
    except KeyboardInterrupt:
        pass
    finally:
        meta.update(
            status=status,
            wall_s_this_run=round(time.perf_counter() - t0, 1),
            loadavg_1m=load.stop(),
        )
        result = summarize(args.out, meta)
        (args.out / "llm_path.json").write_text(json.dumps(result, indent=2) + "\n")
        print(json.dumps(result, indent=2))
    return rc


if __name__ == "__main__":
    sys.exit(main())
