"""Two mapper processes publish two scenes into one PostgreSQL while three server processes serve
them (two the kitchen, one the living room): every version of each scene is stored once, in order,
with its own scene's content, and each server's event stream announces every version of its scene,
once, in order, and none of the other scene's."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
from served_process import ROOT, Served

from scene_model import open_store

OP = {"Authorization": "Bearer dev-operator"}
N = 15  # versions per scene, published as fast as the store takes them (several between two polls)
SCENES = {"kitchen": 0, "living_room": 1000}  # scene -> its first object id
SERVING = ["kitchen", "kitchen", "living_room"]


class VersionStream:
    """An SSE client of one server that keeps the ``scene_version`` events until it has seen ``last``."""

    def __init__(self, server: Served, last: int) -> None:
        self.url, self.last = server.url, last
        self.versions: list[dict[str, object]] = []
        self.connected = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        try:
            with httpx.stream("GET", f"{self.url}/v1/events", headers=OP, timeout=90) as r:
                assert r.status_code == 200
                event = ""
                for line in r.iter_lines():
                    if line == ": connected":  # subscribed: every later event reaches it
                        self.connected.set()
                    elif line.startswith("event: "):
                        event = line[7:]
                    elif line.startswith("data: ") and event == "scene_version":
                        self.versions.append(json.loads(line[6:])["data"])
                        if self.versions[-1].get("version") == self.last:
                            return
        except BaseException as exc:  # reported by the test thread
            self.error = exc
            self.connected.set()


def _objects(scene: dict[str, object]) -> list[list[object]]:
    objs = sorted(scene["objects"], key=lambda o: o["id"])  # type: ignore[arg-type,index]
    return [[o["id"], list(o["centroid"])] for o in objs]


@pytest.mark.postgres
@pytest.mark.slow
def test_two_mappers_two_scenes_three_servers(pg_url: str, tmp_path: Path) -> None:
    go = tmp_path / "go"
    script = str(ROOT / "tests/server/scene_writer.py")
    writers = {  # started first: their imports overlap the servers' start; they publish at ``go``
        sid: subprocess.Popen(
            [
                sys.executable,
                script,
                pg_url,
                sid,
                str(first),
                str(N),
                str(go),
                str(tmp_path / f"{sid}.jsonl"),
            ],
            cwd=ROOT,
            stderr=subprocess.PIPE,
            text=True,
        )
        for sid, first in SCENES.items()
    }
    servers: list[Served] = []
    try:
        with ThreadPoolExecutor(3) as pool:  # the three start at once
            futures = [
                pool.submit(Served, pg_url, tmp_path / f"s{i}.log", "--scene", sid)
                for i, sid in enumerate(SERVING)
            ]
            servers = [f.result() for f in futures]
        streams = [VersionStream(s, N) for s in servers]
        for st in streams:
            assert st.connected.wait(60) and st.error is None, st.error
        go.touch()
        for sid, w in writers.items():
            _, err = w.communicate(timeout=120)
            assert w.returncode == 0, (sid, err)
        written = {
            sid: [json.loads(x) for x in (tmp_path / f"{sid}.jsonl").read_text().splitlines()]
            for sid in SCENES
        }
        # the store: each scene holds versions 1..N, each with its own scene's content
        store = open_store(pg_url)
        try:
            assert store.scenes() == dict.fromkeys(SCENES, N)
            for sid in SCENES:
                assert [d["version"] for d in written[sid]] == list(range(1, N + 1))
                assert list(store.versions(sid)) == list(range(1, N + 1))
                for d in written[sid]:
                    snap = json.loads(store.at_version(d["version"], sid).model_dump_json())
                    assert (snap["scene_id"], snap["timestamp"]) == (sid, d["timestamp"])
                    assert _objects(snap) == d["objects"], (sid, d["version"])
        finally:
            store.close()
        # every server serves its scene's newest version
        for s, sid in zip(servers, SERVING, strict=True):
            listed = httpx.get(f"{s.url}/v1/scenes", headers=OP, timeout=30).json()
            assert listed["served"] == sid
            assert {x["scene_id"]: x["latest_version"] for x in listed["scenes"]} == dict.fromkeys(SCENES, N)
            got = httpx.get(f"{s.url}/v1/scene", headers=OP, timeout=30).json()
            assert (got["scene_id"], got["version"]) == (sid, N)
            assert _objects(got) == written[sid][-1]["objects"]
        # the events: every version of the server's own scene, once each, in order; no other scene's
        for st, sid in zip(streams, SERVING, strict=True):
            st.thread.join(60)
            assert st.error is None, st.error
            assert [(e.get("scene_id"), e.get("version")) for e in st.versions] == [
                (sid, v) for v in range(1, N + 1)
            ]
    finally:
        for w in writers.values():
            if w.poll() is None:
                w.kill()
                w.wait()
        for s in servers:
            if s.proc.poll() is None:
                s.stop(signal.SIGTERM)
