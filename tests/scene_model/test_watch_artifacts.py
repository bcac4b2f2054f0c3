"""A store's ``put_artifact`` tells this process's artefact watchers after the commit, never before, and a
failing watcher fails nothing."""

from __future__ import annotations

from pathlib import Path

import pytest

from scene_model import open_store, unwatch_artifacts, watch_artifacts
from scene_model._synthetic import make_snapshot


def test_put_artifact_announces_after_the_commit(tmp_path: Path) -> None:
    store = open_store(f"sqlite:///{tmp_path / 's.db'}")
    try:
        v = store.publish(make_snapshot(version=1))
        seen: list[tuple[str, str, str, int, bool]] = []

        def watcher(url: str, scene_id: str, kind: str, version: int) -> None:
            seen.append(
                (url, scene_id, kind, version, store.artifact_info(kind, version, scene_id) is not None)
            )

        def broken(*_: object) -> None:
            raise RuntimeError("a watcher's own bug")

        handles = [watch_artifacts(broken), watch_artifacts(watcher)]
        try:
            store.put_artifact(v, "mesh", b"ply\n", "application/octet-stream")
            with pytest.raises(Exception, match="version"):
                store.put_artifact(v + 5, "mesh", b"ply\n", "application/octet-stream")  # refused: no news
        finally:
            for h in handles:
                unwatch_artifacts(h)
        store.put_artifact(v, "mesh", b"ply 2\n", "application/octet-stream")  # unwatched: not seen
        assert seen == [(store.url, "default", "mesh", v, True)]  # readable when announced
    finally:
        store.close()
