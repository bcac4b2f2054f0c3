"""Host-side rendering for remote stereo: both eyes of the operator's newest head pose from the newest
Gaussians in the store (the mapper's ``gaussians`` artefact), with the mapper's CPU tile rasterizer (or
gsplat where CUDA has it), encoded as JPEG.

An eye pose is what a WebXR view gives: the camera-to-map matrix (column-major, a GL camera looking down
-z with y up) and the vertical field of view.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import io
import math
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import torch
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field, model_validator

from mapper import ConfigError, IngestBeacon, background_priority
from mapper.datasets import Intrinsics
from mapper.gaussians import (
    Camera,
    DisplayModel,
    GaussianModel,
    GaussianParams,
    default_rasterizer,
    render_display,
)
from scene_model import SceneStoreAPI, SnapshotValidationError, SplatsHeader

from .._bounds import COORD_LIMIT_M
from .._errors import BadRequestError
from ._mesh_raster import MeshArrays, cluster_mesh, parse_mesh_ply, rasterize_mesh
from ._overlays import Overlays, draw, tint
from ._webrtc_models import StereoSettings

Entry = Annotated[float, Field(allow_inf_nan=False, ge=-COORD_LIMIT_M, le=COORD_LIMIT_M)]
GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])
# With a beacon, the work of an eye is cut into stages that each wait first while the mapper is inside a
# frame; a stage that has begun runs to its end, beside the mapper's next frame if one arrives meanwhile, so
# the stages are kept short (a few milliseconds each on a 2-core CPU; docs/streaming.md):
BEACON_CHUNKS = 4  # an eye's Gaussians are composited in this many rounds
MESH_CHUNK = 16_384  # the mesh: vertices projected and triangles drawn in slices of this many
PROJECT_CHUNK = 16_384  # the Gaussians projected in slices of this many


class EyePose(BaseModel):
    model_config = ConfigDict(extra="forbid")

    matrix: list[Entry] = Field(min_length=16, max_length=16, description="camera -> map, column-major")
    fov_y_deg: float = Field(ge=10.0, le=150.0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _rigid(self) -> EyePose:
        m = np.array(self.matrix, float).reshape(4, 4).T
        r = m[:3, :3]
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-3) or not np.allclose(m[3], [0, 0, 0, 1], atol=1e-6):
            raise ValueError("matrix must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")
        return self

    def T_world_cam(self) -> np.ndarray:
        """The OpenCV camera (x right, y down, z forward) -> map transform."""
        out: np.ndarray = np.array(self.matrix, float).reshape(4, 4).T @ GL_TO_CV
        return out


class PoseMessage(BaseModel):
    """``ctl`` in: the head pose to render from (both eyes) with the client's id and clock."""

    model_config = ConfigDict(extra="forbid")

    type: Literal["pose"]
    id: int = Field(ge=0, le=2**31 - 1)
    t: float = Field(allow_inf_nan=False, ge=0, le=1e13, description="the client's clock, ms")
    eyes: list[EyePose] = Field(min_length=2, max_length=2)
    quality: bool = Field(default=False, description="colour objects by their per-object quality")


class BeaconLink:
    """The reader's side of the live mapper's ``IngestBeacon`` at ``path``, opened on first use and, while
    the mapper has not made it yet (or after it removed it), tried again at most once a second; until then
    the eyes do not wait (a mapper's fault never stops remote stereo; the first failure is said on stderr).
    """

    def __init__(self, path: str, max_wait_s: float) -> None:
        self.path, self.max_wait_s = path, max_wait_s
        self._beacon: IngestBeacon | None = None
        self._tried = -1e9
        self._told = False

    def get(self) -> IngestBeacon | None:
        if self._beacon is None and time.monotonic() - self._tried >= 1.0:
            self._tried = time.monotonic()
            try:
                self._beacon = IngestBeacon.open(self.path)
            except ConfigError as exc:
                if not self._told:
                    self._told = True
                    print(
                        f"remote stereo: ingest_beacon: {exc.reason}; not waiting for the mapper",
                        file=sys.stderr,
                    )
        return self._beacon

    def lit(self) -> bool:
        b = self.get()
        return b is not None and b.lit()

    def wait_dark(self) -> float:
        b = self.get()
        return 0.0 if b is None else b.wait_dark(self.max_wait_s)

    async def dark(self) -> float:
        """``wait_dark`` on an event loop (awaiting, not blocking it)."""
        if not self.lit():
            return 0.0
        t0 = time.monotonic()
        while self.lit() and time.monotonic() - t0 < self.max_wait_s:
            await asyncio.sleep(0.001)
        return time.monotonic() - t0

    def close(self) -> None:
        if self._beacon is not None:
            self._beacon.close()
            self._beacon = None


def beacon_link(settings: StereoSettings) -> BeaconLink | None:
    """``settings.ingest_beacon``'s link (None when unset)."""
    if settings.ingest_beacon is None:
        return None
    return BeaconLink(settings.ingest_beacon, settings.beacon_max_wait_s)


class StereoRenderer:
    """The newest map of the store rendered per eye (thread-safe; one render at a time): the TSDF mesh
    (``mesh`` artefact, z-buffered vertex colours) under the Gaussians (``gaussians``), on CUDA with the
    default rasterizer (gsplat), on the CPU with the display renderer (``render_display``: no gradients, the
    camera-independent part prepared once per model version, early ray termination); then the overlays,
    depth-tested against the mesh's z-buffer.

    Object ids per Gaussian come from the same version's ``splats`` snapshot: the mapper keeps its rows in
    id order and the snapshot is sorted by id, so the two agree row for row when their counts do (else the
    version is drawn without object colours).

    ``executor`` is the one thread that renders (``render_nice`` steps below the server: on a host that
    also maps, the mapper's ingest gets the cores first and the eyes what is left). With ``beacon`` (a link
    to the live mapper's ``IngestBeacon``) each stage of an eye (mesh, Gaussians in rounds, overlays, JPEG)
    first waits while the mapper works on a frame, at most the link's ``max_wait_s``: the eyes render
    between frames."""

    def __init__(
        self,
        store: SceneStoreAPI,
        scene_id: str,
        width: int,
        height: int,
        quality: int = 80,
        render_nice: int = 19,
        beacon: BeaconLink | None = None,
        mesh_cell_m: float | None = None,
    ) -> None:
        self.store = store
        self.mesh_cell_m = mesh_cell_m
        self.beacon = beacon
        self.yielded_s = 0.0  # seconds the render stages waited for the mapper's frames (render thread)
        self.send_waited_s = 0.0  # seconds the sends waited (event loop)
        self.scene_id = scene_id
        self.width, self.height, self.quality = width, height, quality
        self.device = "cuda" if torch.cuda.is_available() else "cpu"
        self.rasterizer = default_rasterizer(self.device) if self.device == "cuda" else None
        self._params: GaussianParams | None = None
        self._display: DisplayModel | None = None
        self._object_ids: np.ndarray | None = None
        self._mesh: MeshArrays | None = None
        self._mesh_sha: str | None = None
        self._sha: str | None = None
        self._checked = 0.0
        self._lock = threading.Lock()
        self.executor = concurrent.futures.ThreadPoolExecutor(
            1, thread_name_prefix="rsis-render", initializer=background_priority, initargs=(render_nice,)
        )
        self.background = torch.full((height, width, 3), 0.08, device=self.device)
        self._background_np = np.full((height, width, 3), 0.08, np.float32)

    def close(self) -> None:
        self.executor.shutdown(wait=False, cancel_futures=True)
        if self.beacon is not None:
            self.beacon.close()

    async def dark(self) -> None:
        """On the event loop: wait while the mapper is inside a frame (``beacon``), at most its
        ``max_wait_s`` (a frame's chunks go out between the mapper's frames too)."""
        if self.beacon is not None:
            self.send_waited_s += await self.beacon.dark()

    def _step(self) -> None:
        """A stage boundary: wait while the mapper is inside a frame (``beacon``)."""
        if self.beacon is not None:
            self.yielded_s += self.beacon.wait_dark()

    def refresh(self, every_s: float = 1.0) -> None:
        now = time.monotonic()
        if now - self._checked < every_s and self._params is not None:
            return
        self._checked = now
        self._refresh_mesh()
        self._step()
        info = self.store.artifact_info("gaussians", None, self.scene_id)
        if info is None or info.sha256 == self._sha:
            return
        art = self.store.get_artifact("gaussians", info.version, self.scene_id)
        if art is None:
            return
        self._step()  # a new version's load is stages too (parse, activate, prepare)
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "g.ply"
            path.write_bytes(art.data)
            model = GaussianModel.load_ply(path, self.device)
        self._step()
        with torch.no_grad():
            self._params = model.activated()
        self._step()
        self._display = DisplayModel.of(self._params) if self.rasterizer is None else None
        self._step()
        self._object_ids = self._objects_of(info.version, len(model))
        self._sha = art.sha256

    def _objects_of(self, version: int, n: int) -> np.ndarray | None:
        snap = self.store.get_artifact("splats", version, self.scene_id)
        if snap is None:
            return None
        try:
            h = SplatsHeader.parse(snap.data)
        except SnapshotValidationError:
            return None
        if h.n != n:
            return None
        return np.frombuffer(snap.data, "<i4", n, offset=len(snap.data) - 4 * n).astype(np.int64)

    def _refresh_mesh(self) -> None:
        info = self.store.artifact_info("mesh", None, self.scene_id)
        if info is None or info.sha256 == self._mesh_sha:
            return
        art = self.store.get_artifact("mesh", info.version, self.scene_id)
        if art is None:
            return
        self._step()
        try:
            mesh = parse_mesh_ply(art.data)
            if self.mesh_cell_m is not None:
                self._step()
                mesh = cluster_mesh(mesh, self.mesh_cell_m)
            self._mesh = mesh
        except BadRequestError:
            self._mesh = None  # a mesh this renderer cannot read: the Gaussians alone
        self._mesh_sha = art.sha256

    def render(self, eye: EyePose, overlays: Overlays | None = None) -> tuple[bytes, float]:
        """(JPEG bytes, render milliseconds: the work, without waits for the mapper) of one eye, with
        ``overlays`` drawn."""
        with self._lock:
            self._step()
            self.refresh()
            t0, y0 = time.perf_counter(), self.yielded_s
            w, h = self.width, self.height
            f = 0.5 * h / math.tan(math.radians(eye.fov_y_deg) / 2)
            K = Intrinsics(width=w, height=h, fx=f, fy=f, cx=(w - 1) / 2, cy=(h - 1) / 2)
            T_np = np.linalg.inv(eye.T_world_cam())
            T_cam_world = torch.from_numpy(T_np.astype(np.float32))
            cam = Camera(K=K, T_cam_world=T_cam_world)
            kv = np.array([K.fx, K.fy, K.cx, K.cy])
            bg, depth = self._background_np, None
            staged = self.beacon is not None  # the work in short stages, a wait for the mapper before each
            between = self._step if staged else None
            if self._mesh is not None:
                chunk = MESH_CHUNK if staged else None
                bg, depth = rasterize_mesh(self._mesh, T_np, kv, w, h, bg, between=between, chunk=chunk)
            self._step()
            if self._params is None or self._params.means.shape[0] == 0:
                img = (bg * 255 + 0.5).astype(np.uint8)
            elif self.rasterizer is None:
                assert self._display is not None
                rgb = self._display.rgb
                if overlays is not None and rgb is not None:
                    rgb = tint(rgb, self._object_ids, overlays)
                img = render_display(
                    self._display, cam, bg, rgb=rgb, between=between, chunks=BEACON_CHUNKS if staged else 1,
                    project_chunk=PROJECT_CHUNK if staged else None,
                )  # fmt: skip
            else:  # CUDA: the object colours are not applied (gsplat takes SH, not per-frame colours)
                with torch.no_grad():
                    out = self.rasterizer.render(self._params, cam, torch.from_numpy(bg).to(self.device))
                img = (out.color.clamp(0, 1) * 255).to(torch.uint8).cpu().numpy()
            if overlays is not None:
                self._step()
                img = draw(np.ascontiguousarray(img), T_np, kv, overlays, depth)  # hidden by the mesh
            ms = (time.perf_counter() - t0 - (self.yielded_s - y0)) * 1000  # the work, not the waits
        self._step()
        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="JPEG", quality=self.quality)
        return buf.getvalue(), ms
