"""One mapper process of the two-scene test: publishes ``N`` versions of one scene into the store.

``python scene_writer.py URL SCENE FIRST_ID N GO OUT``: once the file ``GO`` exists (the test
creates it when its readers are connected; both writers start together) it publishes versions 1..N of ``SCENE`` (a synthetic room whose object ids start at ``FIRST_ID``; each
version re-observes some objects and every third adds one) through the mapper's write path
(``SceneStore.publish``), as fast as the store takes them, and writes to ``OUT`` one JSON line per
committed version: ``{"version", "objects": [[id, centroid], ...], "timestamp"}``.
"""

from __future__ import annotations

import json
import os
import sys
import time

from scene_model import SceneModel, evolve_snapshot, make_snapshot, open_store


def digest(scene: SceneModel) -> dict[str, object]:
    """What a reader must get back for this version (ids and positions, in id order)."""
    objs = sorted(scene.objects, key=lambda o: o.id)
    return {
        "version": scene.version,
        "objects": [[o.id, list(o.centroid)] for o in objs],
        "timestamp": scene.timestamp,
    }


def main(url: str, scene_id: str, first_id: int, n: int, go: str, out: str) -> int:
    store = open_store(url)
    snap = make_snapshot(1, 8, seed=first_id, scene_id=scene_id, first_id=first_id)
    deadline = time.monotonic() + 300
    while not os.path.exists(go):
        assert time.monotonic() < deadline, "the test never said go"
        time.sleep(0.01)
    with open(out, "w") as f:
        for v in range(1, n + 1):
            if v > 1:
                snap = evolve_snapshot(snap, changed=3, seed=first_id, added=1 if v % 3 == 0 else 0)
            assert store.publish(snap) == v
            f.write(json.dumps(digest(snap)) + "\n")
            f.flush()
    store.close()
    return 0


if __name__ == "__main__":
    a = sys.argv
    sys.exit(main(a[1], a[2], int(a[3]), int(a[4]), a[5], a[6]))
