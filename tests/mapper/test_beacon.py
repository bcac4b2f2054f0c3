"""The ingest beacon: one writer lights it per frame, readers in any process wait while it is lit."""

from __future__ import annotations

import multiprocessing as mp
import struct
import threading
import time
from pathlib import Path

import pytest

from mapper import ConfigError, IngestBeacon


def test_a_frame_lights_the_beacon_for_every_reader(tmp_path: Path) -> None:
    w = IngestBeacon.create(tmp_path / "b")
    r = IngestBeacon.open(tmp_path / "b")
    assert not r.lit() and r.frames() == 0
    with w.frame():
        assert r.lit()
        with w.frame():  # nested: still one frame
            assert r.lit()
        assert r.lit()
    assert not r.lit() and r.frames() == 1
    with pytest.raises(ConfigError) as e:
        with r.frame():
            pass
    assert e.value.field == "beacon"
    w.close()
    assert not (tmp_path / "b").exists()  # the writer removes its file
    assert r.frames() == 1  # a reader's map outlives the file
    r.close()


def test_wait_dark_returns_when_the_frame_ends_and_is_bounded(tmp_path: Path) -> None:
    w = IngestBeacon.create(tmp_path / "b")
    r = IngestBeacon.open(tmp_path / "b")
    assert r.wait_dark(1.0) == 0.0  # dark: no wait
    lit = threading.Event()

    def frame(s: float) -> None:
        with w.frame():
            lit.set()
            time.sleep(s)

    t = threading.Thread(target=frame, args=(0.2,))
    t.start()
    lit.wait(2)
    waited = r.wait_dark(5.0)
    t.join()
    assert 0.1 < waited < 1.0 and r.waits == 1
    lit.clear()
    t = threading.Thread(target=frame, args=(0.6,))
    t.start()
    lit.wait(2)
    waited = r.wait_dark(0.1)  # the mapper never leaves its frame: the reader goes on after 0.1 s
    assert 0.09 < waited < 0.4 and r.lit()
    t.join()
    with pytest.raises(ConfigError) as e:
        r.wait_dark(float("nan"))
    assert e.value.field == "max_wait_s"
    w.close()
    r.close()


def test_a_writer_that_died_lit_is_ignored_after_stale_s(tmp_path: Path) -> None:
    p = tmp_path / "b"
    w = IngestBeacon.create(p)
    p.write_bytes(b"")  # nothing: a reader refuses it
    with pytest.raises(ConfigError):
        IngestBeacon.open(p)
    w.close()
    # a beacon left lit, its last change 10 s ago (a mapper killed inside a frame)
    p.write_bytes(struct.pack("<QQd", 0x434F475245414C31, 7, time.monotonic() - 10.0))
    r = IngestBeacon.open(p, stale_s=2.0)
    assert not r.lit() and r.wait_dark(1.0) == 0.0
    r.close()
    p.write_bytes(struct.pack("<QQd", 0x1234, 0, 0.0))
    with pytest.raises(ConfigError, match="magic"):
        IngestBeacon.open(p)
    with pytest.raises(ConfigError):
        IngestBeacon.open(tmp_path / "missing")
    with pytest.raises(ConfigError):
        IngestBeacon.create(tmp_path / "b", stale_s=0.0)


def _reader(path: str, q: mp.Queue[object]) -> None:  # type: ignore[type-arg]
    r = IngestBeacon.open(path)
    q.put("open")
    t0 = time.monotonic()
    while not r.lit() and time.monotonic() - t0 < 20:
        time.sleep(0.001)
    seen = r.lit()
    q.put((seen, r.wait_dark(20.0)))


def test_another_process_sees_the_frames() -> None:
    w = IngestBeacon.create()  # /dev/shm (or the temp directory)
    ctx = mp.get_context("spawn")
    q: mp.Queue[object] = ctx.Queue()  # type: ignore[type-arg]
    p = ctx.Process(target=_reader, args=(str(w.path), q))
    p.start()
    assert q.get(timeout=120) == "open"
    with w.frame():
        time.sleep(1.0)
    got = q.get(timeout=30)
    p.join(10)
    w.close()
    assert isinstance(got, tuple)
    seen, waited = got
    assert seen and waited > 0.05


def test_live_mapping_lights_the_beacon_for_each_frame_it_maps(tmp_path: Path) -> None:
    from mapper.semantics import LiveConfig, PublishConfig, run_live_mapping

    cfg = LiveConfig(
        synthetic_size=(160, 120),
        synthetic_frames=12,
        pace=None,
        fusion_voxel=0.08,
        gaussians=False,
        publish=PublishConfig(interval_s=0.5),
    )
    w = IngestBeacon.create(tmp_path / "b")
    r = IngestBeacon.open(tmp_path / "b")
    stop, lit_seen = threading.Event(), []
    dark_at_publish: list[bool] = []

    def watch() -> None:
        while not stop.is_set():
            lit_seen.append(r.lit())
            time.sleep(0.0002)

    t = threading.Thread(target=watch)
    t.start()
    try:
        res = run_live_mapping(
            None,
            f"sqlite:///{tmp_path / 'm.db'}",
            threading.Event(),
            cfg,
            on_version=lambda v: dark_at_publish.append(not r.lit()),
            beacon=w,
        )
    finally:
        stop.set()
        t.join()
    assert res.frames == 12 and r.frames() == 12  # one frame each, all finished
    assert any(lit_seen) and not r.lit()
    assert dark_at_publish and all(dark_at_publish)  # publishing is outside the frames
    w.close()
    r.close()
