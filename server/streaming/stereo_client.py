"""A Python remote-stereo client (aiortc): what the operator client's remote-stereo mode does, for scripts,
benchmarks and tests. It opens ``POST /v1/webrtc/offer`` with the ``ctl`` and ``frames`` data channels
(non-trickle ICE, ``iceServers: []``), sends head poses, reassembles each eye's JPEG from its chunks and
decodes it.

    frames = asyncio.run(StereoClient(url, token).run(poses, seconds=5.0))

``poses(i)`` gives the ``PoseMessage``-shaped dict of the i-th pose; a pose is sent at ``pose_hz`` (the
newest replaces any the host has not started, as a headset's would) and each frame records the time from
its pose being sent to both eyes being decoded.
"""

from __future__ import annotations

import asyncio
import io
import json
import time
from collections.abc import Callable
from typing import Any

import httpx
import numpy as np
from PIL import Image
from pydantic import BaseModel, ConfigDict

from ._webrtc_models import CHUNK


class StereoFrame(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True)

    frame: int
    pose: int
    latency_ms: float  # pose sent -> both eyes decoded
    eyes: list[np.ndarray]  # [H, W, 3] uint8, left then right
    decoded_bytes: int  # both eyes, RGB


class StereoClientError(RuntimeError):
    pass


class StereoClient:
    def __init__(self, url: str, token: str, timeout_s: float = 30.0) -> None:
        self.url, self.token, self.timeout_s = url.rstrip("/"), token, timeout_s
        self.frames: list[StereoFrame] = []
        self.host_stats: list[dict[str, Any]] = []
        self.errors: list[str] = []
        self._sent: dict[int, float] = {}
        self._parts: dict[tuple[int, int], dict[int, bytes]] = {}
        self._eyes: dict[int, dict[int, np.ndarray]] = {}

    def _on_chunk(self, data: bytes) -> None:
        frame, pose, eye, k, n, _ = CHUNK.unpack_from(data)
        parts = self._parts.setdefault((frame, eye), {})
        parts[k] = data[CHUNK.size :]
        if len(parts) < n:
            return
        jpeg = b"".join(parts[i] for i in range(n))
        del self._parts[(frame, eye)]
        img = np.asarray(Image.open(io.BytesIO(jpeg)).convert("RGB"))
        eyes = self._eyes.setdefault(frame, {})
        eyes[eye] = img
        if len(eyes) == 2:
            del self._eyes[frame]
            sent = self._sent.get(pose)
            lat = (time.perf_counter() - sent) * 1000 if sent is not None else float("nan")
            both = [eyes[0], eyes[1]]
            size = sum(e.nbytes for e in both)
            self.frames.append(
                StereoFrame(frame=frame, pose=pose, latency_ms=lat, eyes=both, decoded_bytes=size)
            )

    async def run(
        self, poses: Callable[[int], dict[str, Any]], seconds: float, pose_hz: float = 60.0
    ) -> list[StereoFrame]:
        from aiortc import RTCConfiguration, RTCPeerConnection, RTCSessionDescription

        pc = RTCPeerConnection(RTCConfiguration(iceServers=[]))
        ctl = pc.createDataChannel("ctl")
        frames = pc.createDataChannel("frames", ordered=False, maxRetransmits=0)
        opened = asyncio.Event()
        ctl.on("open", opened.set)
        frames.on("message", lambda m: self._on_chunk(m) if isinstance(m, bytes) else None)

        def on_ctl(message: object) -> None:
            msg = json.loads(str(message))
            (
                self.errors.append(msg.get("message", ""))
                if msg.get("type") == "error"
                else self.host_stats.append(msg)
            )

        ctl.on("message", on_ctl)
        try:
            await pc.setLocalDescription(await pc.createOffer())
            async with httpx.AsyncClient(timeout=self.timeout_s) as http:
                r = await http.post(
                    self.url + "/v1/webrtc/offer",
                    json={"sdp": pc.localDescription.sdp, "type": "offer"},
                    headers={"Authorization": f"Bearer {self.token}"},
                )
            if r.status_code != 200:
                raise StereoClientError(f"offer refused: {r.status_code} {r.text[:300]}")
            await pc.setRemoteDescription(RTCSessionDescription(sdp=r.json()["sdp"], type="answer"))
            await asyncio.wait_for(opened.wait(), self.timeout_s)
            t_end = time.perf_counter() + seconds
            i = 0
            while time.perf_counter() < t_end and ctl.readyState == "open":
                msg = poses(i)
                self._sent[int(msg["id"])] = time.perf_counter()
                ctl.send(json.dumps(msg))
                i += 1
                await asyncio.sleep(1.0 / pose_hz)
        finally:
            await pc.close()
        return self.frames


def orbit_pose(i: int, centre: tuple[float, float, float] = (4.0, 3.0, 1.2), radius: float = 2.0,
               ipd_m: float = 0.064, fov_y_deg: float = 70.0, deg_per_pose: float = 0.5) -> dict[str, Any]:  # fmt: skip
    """The i-th pose of a head turning on a circle around ``centre`` and looking at it (GL camera: -z
    forward, y up; z up in the map): both eyes, ``ipd_m`` apart."""
    a = np.radians(i * deg_per_pose)
    c = np.asarray(centre, float)
    eye_c = c + radius * np.array([np.cos(a), np.sin(a), 0.0])
    back = (eye_c - c) / np.linalg.norm(eye_c - c)  # GL +z points away from what it looks at
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    up = np.cross(back, right)
    eyes = []
    for side in (-0.5, 0.5):
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2] = right, up, back
        m[:3, 3] = eye_c + side * ipd_m * right
        eyes.append({"matrix": m.T.reshape(-1).tolist(), "fov_y_deg": fov_y_deg})
    return {"type": "pose", "id": i, "t": time.time() * 1000, "eyes": eyes}
