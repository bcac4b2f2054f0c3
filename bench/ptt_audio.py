"""Spoken push-to-talk end to end: 30 commands about the demo scene's objects, spoken by espeak-ng
(1.5-4 s each), through ``POST /v1/ptt`` with audio on a real uvicorn server, the embedded
faster-whisper model and the rules router; each compared with the same command typed.

    python bench/ptt_audio.py --out out/bench_ptt_audio.json

JSON: utterances, asr_ms_p50/p90, total_ms_p50/p90 (client round trip), decision_agreement (the
routed decision equals the typed one), word_error_rate (words, case and punctuation ignored), load
average, per-utterance rows. Targets on a 2-core machine: total p50 <= 1,000 ms, p90 <= 1,400 ms,
agreement >= 0.90.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mapper.datasets._synthetic import bundled_layout  # noqa: E402
from router._audio import decode_audio, wav_bytes  # noqa: E402
from scene_model import (  # noqa: E402
    MemoryKind,
    MemoryRecordIn,
    ObjectQuality,
    SceneBounds,
    SceneModel,
    SceneObject,
    open_store,
)

OP = {"Authorization": "Bearer dev-operator"}
TEMPLATES = (
    "find the {label}",
    "send the robot to the {label}",
    "highlight the {label}",
    "what is next to the {label}",
    "describe the {label}",
)
FIXED = (
    "what objects are in the scene",
    "which objects are poorly reconstructed",
    "go to the entrance",
    "drive to the center",
    "how many chairs are there",
)


def commands(labels: list[str], n: int = 30) -> list[str]:
    out = list(FIXED)
    i = 0
    uniq = list(dict.fromkeys(labels))
    while len(out) < n:
        out.append(TEMPLATES[i % len(TEMPLATES)].format(label=uniq[i % len(uniq)]))
        i += 1
    return out[:n]


def demo_scene() -> tuple[SceneModel, list[tuple[str, tuple[float, float, float]]]]:
    lay = bundled_layout()
    objs = tuple(
        SceneObject(
            id=o.id,
            label=o.label,
            label_confidence=0.9,
            centroid=o.center,
            aabb=o.aabb(),
            coverage=0.8,
            quality=ObjectQuality(psnr_db=26.0, views=4, pixels=1000, last_observed=1.0),
            first_seen=0.0,
            last_seen=1.0,
        )
        for o in lay.objects
    )
    scene = SceneModel(version=1, timestamp=1.0, bounds=SceneBounds(aabb=lay.room), objects=objs)
    return scene, [(p.name, p.point) for p in lay.places]


def speak(text: str, d: Path) -> bytes:
    raw = d / "raw.wav"
    subprocess.run(["espeak-ng", "-v", "en-us", "-s", "140", "-w", str(raw), text], check=True)
    s = decode_audio(raw.read_bytes())
    pad = np.zeros(int(0.3 * 16000), np.float32)  # a microphone's quiet before and after the words
    return wav_bytes(np.concatenate([pad, s, pad]))


def words(t: str) -> list[str]:
    return re.sub(r"[^a-z0-9 ]+", " ", t.lower()).split()


def wer(ref: str, hyp: str) -> tuple[int, int]:
    r, h = words(ref), words(hyp)
    d = np.arange(len(h) + 1)
    for i in range(1, len(r) + 1):
        prev, d[0] = d.copy(), i
        for j in range(1, len(h) + 1):
            d[j] = min(prev[j] + 1, d[j - 1] + 1, prev[j - 1] + (r[i - 1] != h[j - 1]))
    return int(d[len(h)]), len(r)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench_ptt_audio.json")
    ap.add_argument("--n", type=int, default=30)
    args = ap.parse_args()
    load_start = os.getloadavg()
    import uvicorn

    from server import ServerSettings, create_app
    from tools import SearchConfig, ToolConfig

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        store = open_store(f"sqlite:///{d / 'bench.db'}")
        scene, places = demo_scene()
        store.publish(scene)
        for name, point in places:
            store.remember(MemoryRecordIn(session_id="bench", kind=MemoryKind.PLACE, text=name, name=name, point=point, scene_version=1))  # fmt: skip
        settings = ServerSettings(tools=ToolConfig(search=SearchConfig(embeddings=False)))
        app = create_app(settings, store=store)
        port = _free_port()
        server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
        th = threading.Thread(target=server.run, daemon=True)
        th.start()
        while not server.started:
            time.sleep(0.05)
        base = f"http://127.0.0.1:{port}"
        rows: list[dict[str, Any]] = []
        try:
            with httpx.Client(base_url=base, headers=OP, timeout=600) as c:
                deadline = time.monotonic() + 120
                while not c.get("/healthz").json()["models_ready"]:
                    assert time.monotonic() < deadline, "models did not load"
                    time.sleep(0.2)
                cmds = commands([o.label for o in scene.objects], args.n)
                audio = [speak(t, d) for t in cmds]
                # one warm-up request (first-call allocations), not counted
                c.post(
                    "/v1/ptt", files={"audio": ("w.wav", audio[0], "audio/wav")}, data={"session_id": "warm"}
                )
                for i, (text, wav) in enumerate(zip(cmds, audio, strict=True)):
                    secs = (len(wav) - 44) / 32000
                    t0 = time.perf_counter()
                    r = c.post(
                        "/v1/ptt", files={"audio": ("c.wav", wav, "audio/wav")}, data={"session_id": f"a{i}"}
                    )
                    total = (time.perf_counter() - t0) * 1000
                    body = r.json()
                    typed = c.post("/v1/ptt", json={"transcript": text, "session_id": f"t{i}"}).json()
                    e, n = wer(text, body.get("transcript", ""))
                    rows.append({
                        "text": text, "heard": body.get("transcript"), "status": r.status_code,
                        "audio_s": round(secs, 2), "asr_ms": body.get("latency_ms", {}).get("asr"),
                        "total_ms": round(total, 1), "server_ms": body.get("latency_ms", {}), "agree": body.get("decision") == typed.get("decision"),
                        "errors": e, "words": n,
                        "decision": body.get("decision"), "typed_decision": typed.get("decision"),
                    })  # fmt: skip
                    print(
                        f"{i:2d} {total:7.0f} ms  agree={rows[-1]['agree']!s:5}  {text!r} -> {body.get('transcript')!r}"
                    )
        finally:
            server.should_exit = True
            th.join(10)
            store.close()
    asr = np.array([r["asr_ms"] or 0.0 for r in rows])
    tot = np.array([r["total_ms"] for r in rows])
    out = {
        "utterances": len(rows),
        "asr_ms_p50": float(np.percentile(asr, 50)),
        "asr_ms_p90": float(np.percentile(asr, 90)),
        "total_ms_p50": float(np.percentile(tot, 50)),
        "total_ms_p90": float(np.percentile(tot, 90)),
        "decision_agreement": float(np.mean([r["agree"] for r in rows])),
        "word_error_rate": float(sum(r["errors"] for r in rows) / max(1, sum(r["words"] for r in rows))),
        "audio_s_range": [min(r["audio_s"] for r in rows), max(r["audio_s"] for r in rows)],
        "server_total_ms_p50": float(np.percentile([r["server_ms"].get("total", 0.0) for r in rows], 50)),
        "load_avg_1m": os.getloadavg()[0],
        "load_avg_start": load_start,
        "cpu_count": os.cpu_count(),
        "rows": rows,
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
