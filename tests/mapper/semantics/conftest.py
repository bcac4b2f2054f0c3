"""Semantics fixtures: a small posed synthetic sequence with instance masks, and a real loopback
segmentation server (stdlib HTTP) that answers the documented protocol with a colour-key segmenter."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from sem_helpers import KEY_COLORS

from mapper.datasets import Intrinsics, OrbitTrajectory, SyntheticDataset
from mapper.semantics import (
    ColorKeySegmenter,
    SegmentInput,
    SegmentRequest,
    decode_png_b64,
    segmentation_response,
)

SEM_K = Intrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5).scaled(128, 96)


@pytest.fixture(scope="session")
def sem_synthetic() -> SyntheticDataset:
    """40 frames at 128x96 along a third of an orbit of the bundled living room (10 fps clock)."""
    return SyntheticDataset(
        intrinsics=SEM_K, trajectory=OrbitTrajectory(frames=40, revolutions=0.35, fps=10.0)
    )


class _Handler(BaseHTTPRequestHandler):
    segmenter = ColorKeySegmenter(KEY_COLORS, tolerance=5, min_pixels=10)
    mode = "ok"

    def log_message(self, format: str, *args: object) -> None:  # quiet
        return

    def do_GET(self) -> None:
        self.send_response(200 if self.path == "/health" else 404)
        self.end_headers()

    def do_POST(self) -> None:
        body = self.rfile.read(int(self.headers.get("Content-Length", "0")))
        if self.path != "/segment":
            self.send_response(404)
            self.end_headers()
            return
        mode = type(self).mode
        if mode == "error":
            self.send_response(500)
            self.end_headers()
            self.wfile.write(b"boom")
            return
        req = SegmentRequest.model_validate_json(body)
        img = decode_png_b64(req.image_png_b64)
        seg = self.segmenter.segment(
            SegmentInput(
                frame_index=req.frame_index,
                timestamp=req.timestamp,
                color=img,
                vocabulary=tuple(req.vocabulary),
            )
        )
        out = segmentation_response(seg).model_dump_json().encode()
        if mode == "garbage":
            out = json.dumps({"masks": [{"label": "x", "score": 2.0, "mask_png_b64": "nope"}]}).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(out)))
        self.end_headers()
        self.wfile.write(out)


@pytest.fixture
def seg_server() -> Iterator[tuple[str, type[_Handler]]]:
    handler = type("Handler", (_Handler,), {"mode": "ok"})
    srv = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}", handler
    finally:
        srv.shutdown()
        srv.server_close()
