"""One remote-stereo (RSIS) client and one scene-stream (3SLR) client against a running server, in a
process of their own (a headset is a device of its own), until SIGTERM or ``--seconds``; then one JSON
line of what each received on stdout.

    python bench/_stream_clients.py URL [--token dev-operator] [--centre X,Y,Z] [--seconds 600]

RSIS: ``server.streaming.stereo_client`` with a head orbiting ``--centre`` (60 poses a second), both eyes
decoded. 3SLR: a WebSocket on ``/v1/stream`` reading every frame (snapshots, deltas, meshes) and asking for
a resync on a sequence gap, as the page does; the frames are counted, not applied (applying them is the
headset's work, not the host's).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from websockets.asyncio.client import connect  # noqa: E402

from server.streaming import FRAME, KIND_DELTA, KIND_MESH, KIND_SNAPSHOT  # noqa: E402
from server.streaming.stereo_client import StereoClient, orbit_pose  # noqa: E402


async def _scene_stream(url: str, token: str, stop: asyncio.Event, out: dict[str, Any]) -> None:
    kinds = {KIND_SNAPSHOT: "snapshots", KIND_DELTA: "deltas", KIND_MESH: "meshes"}
    for k in (*kinds.values(), "bytes", "resyncs"):
        out[k] = 0
    async with connect(url.replace("http", "ws", 1) + "/v1/stream", max_size=None) as ws:
        await ws.send(json.dumps({"type": "auth", "token": token}))
        seq = 0
        while not stop.is_set():
            try:
                msg = await asyncio.wait_for(ws.recv(), 0.5)
            except TimeoutError:
                continue
            if not isinstance(msg, bytes):
                continue
            kind, _, _, s, _, _ = FRAME.unpack_from(msg)
            if seq and s != seq + 1:
                out["resyncs"] += 1
                await ws.send(json.dumps({"type": "resync"}))
            seq = s
            out[kinds.get(kind, "other")] = out.get(kinds.get(kind, "other"), 0) + 1
            out["bytes"] += len(msg)


async def _stereo(url: str, token: str, centre: tuple[float, float, float], out: dict[str, Any]) -> None:
    client = StereoClient(url, token, timeout_s=60)
    t0 = time.perf_counter()
    try:
        await client.run(lambda i: orbit_pose(i, centre=centre, radius=1.0), seconds=1e6)
    finally:
        dt = time.perf_counter() - t0
        lat = sorted(f.latency_ms for f in client.frames)
        out.update(frames=len(client.frames), seconds=round(dt, 2), errors=client.errors[:3])
        out["fps"] = round(len(client.frames) / dt, 2) if dt > 0 else 0.0
        out["latency_ms_p50"] = lat[len(lat) // 2] if lat else None


async def _main(args: argparse.Namespace) -> dict[str, Any]:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    loop.add_signal_handler(signal.SIGTERM, stop.set)
    centre = tuple(float(x) for x in args.centre.split(","))
    assert len(centre) == 3
    got: dict[str, Any] = {"rsis": {}, "3slr": {}}
    rsis = asyncio.create_task(_stereo(args.url, args.token, centre, got["rsis"]))  # type: ignore[arg-type]
    slr = asyncio.create_task(_scene_stream(args.url, args.token, stop, got["3slr"]))
    print(json.dumps({"ready": True}), flush=True)
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(stop.wait(), args.seconds)
    stop.set()
    rsis.cancel()
    for t in (rsis, slr):
        with contextlib.suppress(asyncio.CancelledError):
            await t
    return got


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("url")
    ap.add_argument("--token", default="dev-operator")
    ap.add_argument("--centre", default="0,0,1.2", help="x,y,z the head orbits (map frame)")
    ap.add_argument("--seconds", type=float, default=600)
    got = asyncio.run(_main(ap.parse_args()))
    print(json.dumps(got), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
