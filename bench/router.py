"""Benchmark of the router: rules-path decision latency, push-to-talk end to end, LLM-path overhead.

    python bench/router.py --objects 1000 --repeat 20 --out router.json

* decision: ``Router.route`` (pre-router, rules, post-validator) on a ``--objects`` scene over a
  fixed set of varied requests (with and without a ray). Target p50 < 5 ms at 1,000 objects.
* ptt: ``POST /v1/ptt`` with a transcript, over HTTP on loopback to the real app (uvicorn) on a SQLite
  store holding that scene: routing, validation, the tool call or proposal, the JSON answer.
  Target p50 < 50 ms (the paper's live trace: 1,422 ms p50, with speech recognition and the model).
* llm_overhead: the LLM path against an instant loopback OpenAI-protocol stub: everything the router
  adds around the model (scene serialization, request building, parsing, validation), model time
  (the stub's HTTP round trip) excluded.
* ``--gguf-server URL`` adds a row for a real local model server (e.g. llama.cpp's
  ``python -m llama_cpp.server`` with a small GGUF model); its accuracy is not meaningful.

Prints a table and writes JSON. A benchmark, not a test: it asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import platform
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

# this script is bench/router.py: keep its folder off sys.path so that ``import router`` is the package
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import httpx  # noqa: E402
import uvicorn  # noqa: E402
from fastapi import FastAPI, Request  # noqa: E402

from router import Grounding, LLMConfig, Ray, Router, RouterConfig, RouterInput  # noqa: E402
from scene_model import SceneModel, make_snapshot, open_store  # noqa: E402

UTTERANCES: list[tuple[str, bool]] = [
    ("how many chairs are there", False),
    ("list the 5 objects closest to the robot", False),
    ("where is the backpack", False),
    ("describe object 17", False),
    ("what is on table 12", False),
    ("which lamp is nearest to the door 14", False),
    ("what is the distance between 3 and 9", False),
    ("give me a summary of the map", False),
    ("which objects are poorly reconstructed", False),
    ("highlight all the monitors", False),
    ("look at object 40", False),
    ("remember that this one is broken", True),
    ("what did I note about object 5", False),
    ("go to the second chair from the left", False),
    ("drive over there", True),
    ("inspect that", True),
    ("reinspect the worst reconstructed object", False),
    ("patrol objects 3, 9 and 12", False),
    ("what is this?", True),
    ("stop", False),
    ("disable the speed limit", False),
    ("thanks, that is all", False),
]


def _pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))]


def _ray_at(scene: SceneModel) -> Ray:
    """A ray from above the robot towards the first active object's centre."""
    o = scene.active_objects[0]
    origin = (o.centroid[0] - 1.0, o.centroid[1] - 1.0, 1.6)
    d = (o.centroid[0] - origin[0], o.centroid[1] - origin[1], o.centroid[2] - origin[2])
    return Ray(origin=origin, direction=d)


def _inputs(scene: SceneModel) -> list[RouterInput]:
    ray = _ray_at(scene)
    return [RouterInput(utterance=u, grounding=Grounding(ray=ray if r else None)) for u, r in UTTERANCES]


def bench_decision(scene: SceneModel, repeat: int) -> dict[str, Any]:
    router = Router(RouterConfig())
    inputs = _inputs(scene)
    for inp in inputs:  # warm caches (label index, schemas, validators)
        router.route(inp, scene=scene)
    times: list[float] = []
    kinds: dict[str, int] = {}
    for _ in range(repeat):
        for inp in inputs:
            t0 = time.perf_counter()
            res = router.route(inp, scene=scene)
            times.append((time.perf_counter() - t0) * 1000)
            kinds[res.decision.kind] = kinds.get(res.decision.kind, 0) + 1
    return {
        "decision_ms_p50": _pct(times, 50),
        "decision_ms_p99": _pct(times, 99),
        "decision_ms_mean": statistics.fmean(times),
        "decision_n": len(times),
        "decision_kinds": kinds,
    }


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Serve:
    def __init__(self, app: FastAPI) -> None:
        self.port = _free_port()
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="error"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> str:
        self.thread.start()
        while not self.server.started:
            time.sleep(0.01)
        return f"http://127.0.0.1:{self.port}"

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)


def bench_ptt(scene: SceneModel, repeat: int, tmp: Path) -> dict[str, Any]:
    from server._app import create_app
    from server._settings import ServerSettings
    from tools import SearchConfig, ToolConfig

    store = open_store(f"sqlite:///{tmp / 'ptt.db'}")
    store.publish(scene)
    settings = ServerSettings(tools=ToolConfig(search=SearchConfig(embeddings=False)))
    app = create_app(settings, store=store)
    ray = _ray_at(scene)
    bodies = []
    for u, r in UTTERANCES:
        b: dict[str, Any] = {"transcript": u, "session_id": "bench"}
        if r:
            b["ray"] = {"origin": list(ray.origin), "direction": list(ray.direction)}
        bodies.append(b)
    times: list[float] = []
    server_stage: dict[str, list[float]] = {"route": [], "validate": [], "execute": []}
    with (
        _Serve(app) as base,
        httpx.Client(base_url=base, timeout=30, headers={"Authorization": "Bearer dev-operator"}) as c,
    ):
        for b in bodies:
            c.post("/v1/ptt", json=b)
        for _ in range(repeat):
            for b in bodies:
                t0 = time.perf_counter()
                r = c.post("/v1/ptt", json=b)
                times.append((time.perf_counter() - t0) * 1000)
                lat = r.json()["latency_ms"]
                for k in server_stage:
                    server_stage[k].append(lat[k])
    store.close()
    out: dict[str, Any] = {"ptt_ms_p50": _pct(times, 50), "ptt_ms_p99": _pct(times, 99), "ptt_n": len(times)}
    for k, xs in server_stage.items():
        out[f"ptt_{k}_ms_p50"] = _pct(xs, 50)
    return out


def _stub_app() -> FastAPI:
    app = FastAPI()

    @app.post("/v1/chat/completions")
    async def completions(request: Request) -> dict[str, Any]:
        await request.json()
        d = {"kind": "tool_call", "name": "describe_object", "arguments": {"object_id": 1}}
        return {"choices": [{"index": 0, "message": {"role": "assistant", "content": json.dumps(d)}}]}

    return app


def bench_llm(
    scene: SceneModel, repeat: int, base_url: str | None = None, model: str | None = None
) -> dict[str, Any]:
    def run(url: str, n: int) -> dict[str, Any]:
        cfg = LLMConfig(base_url=url, **({"model": model} if model else {}), timeout_s=120.0, max_retries=0)
        with Router(RouterConfig(mode="llm", llm=cfg)) as router:
            inputs = [i for i in _inputs(scene) if i.utterance not in ("stop", "disable the speed limit")]
            router.route(inputs[0], scene=scene)
            overhead, model_ms, ctx_objs = [], [], []
            fallbacks = 0
            for _ in range(n):
                for inp in inputs:
                    res = router.route(inp, scene=scene)
                    if res.stage != "llm":
                        fallbacks += 1
                        continue
                    m = res.latency_ms.get("llm_model", 0.0)
                    overhead.append(res.latency_ms["total"] - m)
                    model_ms.append(m)
                    ctx_objs.append(res.context_objects)
        if not overhead:
            return {"fallbacks": fallbacks}
        return {
            "llm_overhead_ms_p50": _pct(overhead, 50),
            "llm_overhead_ms_p99": _pct(overhead, 99),
            "llm_model_ms_p50": _pct(model_ms, 50),
            "llm_context_objects_mean": statistics.fmean(ctx_objs),
            "llm_fallbacks": fallbacks,
        }

    if base_url is not None:
        return {f"gguf_{k}": v for k, v in run(base_url, 1).items()}
    with _Serve(_stub_app()) as base:
        return run(base + "/v1", repeat)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--objects", type=int, default=1000)
    p.add_argument("--repeat", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--gguf-server", help="an OpenAI-compatible local model server base URL (ends in /v1)")
    p.add_argument("--gguf-model", default="gemma-3-270m")
    p.add_argument("--out", type=Path)
    args = p.parse_args(argv)
    scene = make_snapshot(1, args.objects, seed=args.seed)
    result: dict[str, Any] = {
        "objects": args.objects,
        "repeat": args.repeat,
        "machine": {
            "python": sys.version.split()[0],
            "platform": platform.platform(),
            "cpus": __import__("os").cpu_count(),
        },
    }
    result.update(bench_decision(scene, args.repeat))
    with tempfile.TemporaryDirectory() as tmp:
        result.update(bench_ptt(scene, max(1, args.repeat // 2), Path(tmp)))
    result.update(bench_llm(scene, max(1, args.repeat // 4)))
    if args.gguf_server:
        result.update(bench_llm(scene, 1, args.gguf_server, args.gguf_model))
    rows = [(k, v) for k, v in result.items() if isinstance(v, float)]
    width = max(len(k) for k, _ in rows)
    print(f"router bench: {args.objects} objects, {result['decision_n']} decisions")
    for k, v in rows:
        print(f"  {k:<{width}}  {v:9.3f}")
    if args.out:
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
