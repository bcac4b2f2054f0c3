"""A writer SIGKILLed inside a publish, concurrent readers, and two writers (both backends)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from scene_model import (
    SceneModel,
    SceneStore,
    UnknownVersionError,
    VersionConflictError,
    WriterConflictError,
    canonical_snapshot,
    evolve_snapshot,
    make_snapshot,
    open_store,
)

REPO = Path(__file__).resolve().parents[2]


def _paused_publisher(url: str, snap: SceneModel, tmp_path: Path, pause_s: float) -> subprocess.Popen[str]:
    """Start ``cogreal scene publish`` that pauses inside its transaction; return once it is there."""
    f = tmp_path / f"v{snap.version}.json"
    f.write_text(snap.model_dump_json())
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "scene_model.cli",
            "publish",
            str(f),
            "--db",
            url,
            "--pause-after-rows",
            str(pause_s),
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if line.strip() != "rows-written":
        proc.kill()
        _, err = proc.communicate()
        pytest.fail(f"publisher did not reach the pause: {line!r} {err}")
    return proc


def test_sigkill_inside_publish_keeps_the_previous_version(
    store: SceneStore, store_url: str, tmp_path: Path
) -> None:
    s1 = make_snapshot(1, 40)
    store.publish(s1)
    s2 = evolve_snapshot(s1, changed=10, merges=[(0, 1)], added=5)
    proc = _paused_publisher(store_url, s2, tmp_path, pause_s=60)
    try:
        # a reader during the open transaction sees only the committed version
        reader = open_store(store_url)
        assert reader.latest_version() == 1
        assert reader.latest() == canonical_snapshot(s1)
        reader.close()
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.communicate(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    after = open_store(store_url)
    try:
        assert after.latest_version() == 1
        assert after.latest() == canonical_snapshot(s1)
        assert list(after.merges_since(0)) == []
        with pytest.raises(UnknownVersionError):
            after.at_version(2)
        # the lock died with the writer: the next publish goes through
        assert after.publish(s2) == 2
        assert after.latest() == canonical_snapshot(s2)
    finally:
        after.close()


def test_second_writer_gets_a_clear_error_then_succeeds(
    store: SceneStore, store_url: str, tmp_path: Path
) -> None:
    s1 = make_snapshot(1, 20)
    store.publish(s1)
    s2 = evolve_snapshot(s1, changed=5)
    s3 = evolve_snapshot(s2, changed=5)
    impatient = open_store(store_url, writer_timeout_s=0.3)
    patient = open_store(store_url, writer_timeout_s=30)
    proc = _paused_publisher(store_url, s2, tmp_path, pause_s=4)
    try:
        with pytest.raises(WriterConflictError):
            impatient.publish(s3)
        assert patient.latest_version() == 1
        assert patient.publish(s3) == 3  # waits for the first writer, then goes on top of it
        _out, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert list(patient.versions()) == [1, 2, 3]
        assert patient.at_version(2) == canonical_snapshot(s2)
        assert patient.latest() == canonical_snapshot(s3)
    finally:
        impatient.close()
        patient.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_two_writer_threads_serialize_and_lose_nothing(store_url: str) -> None:
    base = make_snapshot(1, 30)
    setup = open_store(store_url)
    setup.publish(base)
    setup.close()
    published: dict[str, list[int]] = {"a": [], "b": []}
    errors: list[BaseException] = []

    def writer(name: str, seed: int) -> None:
        s = open_store(store_url, writer_timeout_s=30)
        try:
            for _ in range(8):
                while True:
                    prev = s.latest()
                    nxt = evolve_snapshot(prev, changed=3, seed=seed)
                    try:
                        published[name].append(s.publish(nxt))
                        break
                    except VersionConflictError:
                        continue  # the other writer got there first: rebase on its version
        except BaseException as exc:
            errors.append(exc)
        finally:
            s.close()

    threads = [threading.Thread(target=writer, args=(n, i)) for i, n in enumerate(published)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=120)
    assert not errors, errors
    check = open_store(store_url)
    try:
        got = sorted(published["a"] + published["b"])
        assert got == list(range(2, 18))
        assert list(check.versions()) == list(range(1, 18))
        assert check.latest().version == 17
    finally:
        check.close()


_OPENER = """
import sys
from scene_model import open_store
s = open_store(sys.argv[1])
print(s.backend)
"""


def test_concurrent_first_opens_of_a_new_sqlite_file_all_succeed(tmp_path: Path) -> None:
    """Several processes and threads opening a not-yet-existing SQLite file at once: every one
    gets a store (the file's switch to WAL once failed the second opener at once)."""
    for attempt in range(3):
        url = f"sqlite:///{tmp_path / f'new{attempt}.db'}"
        procs = [
            subprocess.Popen(
                [sys.executable, "-c", _OPENER, url],
                cwd=REPO,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            for _ in range(4)
        ]
        errors: list[BaseException] = []

        def open_one(url: str = url, errors: list[BaseException] = errors) -> None:
            try:
                open_store(url).close()
            except BaseException as exc:  # collected and asserted below
                errors.append(exc)

        threads = [threading.Thread(target=open_one) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        for p in procs:
            out, err = p.communicate(timeout=60)
            assert p.returncode == 0, err
            assert out.strip() == "sqlite"
        assert errors == []
