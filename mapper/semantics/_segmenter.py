"""Segmenters: anything that turns a colour image into labelled instance masks.

Three implementations of the ``Segmenter`` protocol:

- ``HttpSegmenter``: a client for a segmentation server (the paper deploys SAM3 on a second
  machine). The wire protocol is ``POST {base_url}/segment`` with a ``SegmentRequest`` JSON body and
  a ``SegmentResponse`` JSON answer; masks travel as base64 8-bit PNGs (non-zero = inside), images
  as base64 RGB PNGs. ``GET {base_url}/health`` answers 200 when the server is up.
- ``GroundTruthSegmenter``: reads the synthetic renderer's instance masks (``Frame.instance``:
  0 = background, layout id + 1) and labels them from the ``SceneLayout``. The oracle for tests
  and for evaluating everything downstream of segmentation.
- ``ColorKeySegmenter``: a deterministic image-only segmenter for flat-coloured synthetic scenes
  (pixels within a tolerance of a known colour, split into connected components). It needs no
  instance mask, so it can stand behind a real HTTP server in tests.

No learned CPU segmenter ships here: no PyPI package found with weights inside it (the ones found
download their weights at run time, which this project's machines cannot do). A learned model
plugs in behind ``HttpSegmenter`` through the documented protocol.
"""

from __future__ import annotations

import base64
import io
import time
from collections.abc import Mapping, Sequence
from typing import Any, Protocol, runtime_checkable

import httpx
import numpy as np
import numpy.typing as npt
from PIL import Image
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from scene_model import SceneLayout

from ._errors import (
    SegmenterResponseError,
    SegmenterUnavailableError,
    SemanticsInputError,
)

U8 = npt.NDArray[np.uint8]
I32 = npt.NDArray[np.int32]
BoolArr = npt.NDArray[np.bool_]
F32 = npt.NDArray[np.float32]

# ---------------------------------------------------------------------------------------------
# Wire format (documented in docs/semantics.md; JSON Schema = the pydantic models)
# ---------------------------------------------------------------------------------------------


class SegmentRequest(BaseModel):
    """``POST /segment`` body."""

    model_config = ConfigDict(extra="forbid")

    frame_index: int = Field(ge=0)
    timestamp: float = Field(description="seconds, the frame's dataset clock")
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    image_png_b64: str = Field(description="base64 of an RGB PNG, width x height")
    vocabulary: list[str] = Field(
        default_factory=list, description="class names to look for; empty = the server's own vocabulary"
    )
    min_score: float = Field(default=0.0, ge=0.0, le=1.0)


class WireMask(BaseModel):
    """One detection in a ``SegmentResponse``."""

    model_config = ConfigDict(extra="ignore")

    label: str = Field(min_length=1)
    score: float = Field(ge=0.0, le=1.0)
    mask_png_b64: str = Field(description="base64 of an 8-bit PNG, width x height, non-zero = inside")


class SegmentResponse(BaseModel):
    """``POST /segment`` answer."""

    model_config = ConfigDict(extra="ignore")

    masks: list[WireMask] = Field(default_factory=list)
    latency_s: float | None = Field(default=None, description="server-side inference time")


# ---------------------------------------------------------------------------------------------
# In-process types
# ---------------------------------------------------------------------------------------------


class SegmentInput(BaseModel):
    """What the mapper hands a segmenter for one frame."""

    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)

    frame_index: int = Field(ge=0)
    timestamp: float
    color: U8  # [H, W, 3] uint8 RGB
    instance: I32 | None = None  # [H, W] int32 ground-truth instance mask (synthetic data only)
    vocabulary: tuple[str, ...] = ()
    depth: F32 | None = None  # [H, W] float32 metres, 0 = invalid (RGB-D; learned segmenter masks)

    @field_validator("color")
    @classmethod
    def _color(cls, v: Any) -> U8:
        a = np.asarray(v)
        if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
            raise SemanticsInputError("color", f"must be [H, W, 3] uint8, got {a.shape} {a.dtype}")
        return a


class Detection(BaseModel):
    """One labelled 2D instance mask."""

    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)

    label: str = Field(min_length=1)
    score: float = Field(ge=0.0, le=1.0)
    mask: BoolArr  # [H, W] bool

    @field_validator("mask")
    @classmethod
    def _mask(cls, v: Any) -> BoolArr:
        a = np.asarray(v)
        if a.ndim != 2:
            raise SemanticsInputError("mask", f"must be [H, W], got {a.shape}")
        return a.astype(bool, copy=False)


class Segmentation(BaseModel):
    """A segmenter's answer for one frame."""

    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)

    frame_index: int
    timestamp: float
    detections: tuple[Detection, ...] = ()
    latency_s: float = Field(default=0.0, ge=0.0, description="wall time the segmenter took")


@runtime_checkable
class Segmenter(Protocol):
    name: str

    def segment(self, request: SegmentInput) -> Segmentation:
        """Segment one frame. Raises ``SegmenterError`` subclasses on backend failure."""
        ...


# ---------------------------------------------------------------------------------------------
# PNG helpers
# ---------------------------------------------------------------------------------------------


def encode_png_b64(array: npt.NDArray[Any]) -> str:
    """``[H, W, 3] uint8`` RGB or ``[H, W]`` bool/uint8 -> base64 PNG."""
    a = np.asarray(array)
    if a.dtype == np.bool_:
        a = a.astype(np.uint8) * 255
    if a.dtype != np.uint8 or a.ndim not in (2, 3):
        raise SemanticsInputError("array", f"must be uint8 [H, W] or [H, W, 3], got {a.shape} {a.dtype}")
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def decode_png_b64(data: str, field: str = "png") -> npt.NDArray[np.uint8]:
    """base64 PNG -> uint8 array (``[H, W]`` for grey, ``[H, W, 3]`` for colour)."""
    try:
        raw = base64.b64decode(data, validate=True)
        img: Image.Image = Image.open(io.BytesIO(raw))
        img.load()
    except (ValueError, OSError) as exc:  # binascii.Error is a ValueError; PIL raises OSError
        raise SegmenterResponseError(f"{field}: not a base64 PNG ({exc})") from exc
    if img.mode not in ("L", "RGB", "1", "P", "RGBA", "I;16", "LA"):
        raise SegmenterResponseError(f"{field}: unsupported PNG mode {img.mode}")
    if img.mode in ("RGBA", "P", "LA"):
        img = img.convert("RGB")
    if img.mode in ("1", "I;16"):
        img = img.convert("L")
    return np.asarray(img, dtype=np.uint8)


# ---------------------------------------------------------------------------------------------
# Implementations
# ---------------------------------------------------------------------------------------------


def _allowed(label: str, vocabulary: Sequence[str]) -> bool:
    return not vocabulary or label in vocabulary


class GroundTruthSegmenter:
    """Labels the renderer's instance mask from the layout (``instance == layout id + 1``)."""

    name = "ground-truth"

    def __init__(
        self,
        layout: SceneLayout,
        *,
        min_pixels: int = 20,
        label_map: Mapping[str, str] | None = None,
        latency_s: float = 0.0,
    ) -> None:
        if min_pixels < 1:
            raise SemanticsInputError("min_pixels", f"must be >= 1, got {min_pixels}")
        self._labels = {o.id + 1: o.label for o in layout.objects}
        self._label_map = dict(label_map or {})
        self._min_pixels = min_pixels
        self._latency_s = latency_s  # simulated server time, to exercise the runner's dropping

    def segment(self, request: SegmentInput) -> Segmentation:
        t0 = time.perf_counter()
        if request.instance is None:
            raise SemanticsInputError("instance", "the ground-truth segmenter needs the instance mask")
        inst = request.instance
        if inst.shape != request.color.shape[:2]:
            raise SemanticsInputError("instance", f"shape {inst.shape} differs from the image")
        values, counts = np.unique(inst, return_counts=True)
        dets: list[Detection] = []
        for v, n in zip(values.tolist(), counts.tolist(), strict=True):
            if v == 0 or n < self._min_pixels or v not in self._labels:
                continue
            label = self._label_map.get(self._labels[v], self._labels[v])
            if not _allowed(label, request.vocabulary):
                continue
            dets.append(Detection(label=label, score=1.0, mask=inst == v))
        if self._latency_s > 0:
            time.sleep(self._latency_s)
        return Segmentation(
            frame_index=request.frame_index,
            timestamp=request.timestamp,
            detections=tuple(dets),
            latency_s=time.perf_counter() - t0,
        )


class ColorKeySegmenter:
    """Pixels within ``tolerance`` (0-255 units, max over channels) of a known colour, split into
    4-connected components of at least ``min_pixels``. Deterministic; image only."""

    name = "color-key"

    def __init__(
        self, colors: Mapping[str, tuple[int, int, int]], *, tolerance: int = 12, min_pixels: int = 20
    ) -> None:
        if not colors:
            raise SemanticsInputError("colors", "must name at least one label")
        self._colors = {k: np.asarray(v, dtype=np.int16) for k, v in colors.items()}
        self._tol = tolerance
        self._min_pixels = min_pixels

    @classmethod
    def from_layout(cls, layout: SceneLayout, **kwargs: Any) -> ColorKeySegmenter:
        """Keys = the layout's flat object colours (sRGB-encoded the way an 8-bit image stores them)."""
        colors: dict[str, tuple[int, int, int]] = {}
        for o in layout.objects:
            rgb = tuple(round(255 * c) for c in o.color)
            colors.setdefault(o.label, (rgb[0], rgb[1], rgb[2]))
        return cls(colors, **kwargs)

    def segment(self, request: SegmentInput) -> Segmentation:
        import cv2

        t0 = time.perf_counter()
        img = request.color.astype(np.int16)
        dets: list[Detection] = []
        for label, rgb in self._colors.items():
            if not _allowed(label, request.vocabulary):
                continue
            near = np.max(np.abs(img - rgb[None, None, :]), axis=2) <= self._tol
            n, comp = cv2.connectedComponents(near.astype(np.uint8), connectivity=4)
            for c in range(1, n):
                m = comp == c
                if int(m.sum()) >= self._min_pixels:
                    dets.append(Detection(label=label, score=0.9, mask=m))
        return Segmentation(
            frame_index=request.frame_index,
            timestamp=request.timestamp,
            detections=tuple(dets),
            latency_s=time.perf_counter() - t0,
        )


class HttpSegmenter:
    """Client for a segmentation server speaking ``SegmentRequest`` / ``SegmentResponse``."""

    name = "http"

    def __init__(
        self,
        base_url: str,
        *,
        timeout_s: float = 5.0,
        min_score: float = 0.0,
        client: httpx.Client | None = None,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self._min_score = min_score
        self._client = client or httpx.Client(timeout=timeout_s)

    def close(self) -> None:
        self._client.close()

    def health(self) -> bool:
        try:
            return self._client.get(f"{self.base_url}/health").status_code == 200
        except httpx.HTTPError:
            return False

    def segment(self, request: SegmentInput) -> Segmentation:
        t0 = time.perf_counter()
        h, w = request.color.shape[:2]
        body = SegmentRequest(
            frame_index=request.frame_index,
            timestamp=request.timestamp,
            width=w,
            height=h,
            image_png_b64=encode_png_b64(request.color),
            vocabulary=list(request.vocabulary),
            min_score=self._min_score,
        )
        try:
            resp = self._client.post(f"{self.base_url}/segment", content=body.model_dump_json())
        except (httpx.TimeoutException, httpx.TransportError) as exc:
            raise SegmenterUnavailableError(f"segmentation server {self.base_url}: {exc!r}") from exc
        if resp.status_code != 200:
            raise SegmenterResponseError(
                f"segmentation server answered HTTP {resp.status_code}: {resp.text[:200]}"
            )
        try:
            parsed = SegmentResponse.model_validate_json(resp.content)
        except ValidationError as exc:
            raise SegmenterResponseError(f"response is not a SegmentResponse: {exc}") from exc
        dets = []
        for i, m in enumerate(parsed.masks):
            if m.score < self._min_score:
                continue
            mask = decode_png_b64(m.mask_png_b64, field=f"masks[{i}].mask_png_b64")
            if mask.ndim == 3:
                mask = mask.max(axis=2)
            if mask.shape != (h, w):
                raise SegmenterResponseError(f"masks[{i}]: shape {mask.shape} differs from image {(h, w)}")
            dets.append(Detection(label=m.label, score=m.score, mask=mask > 0))
        return Segmentation(
            frame_index=request.frame_index,
            timestamp=request.timestamp,
            detections=tuple(dets),
            latency_s=time.perf_counter() - t0,
        )


def segmentation_response(seg: Segmentation) -> SegmentResponse:
    """The wire answer for an in-process ``Segmentation`` (what a server built on a local segmenter sends)."""
    return SegmentResponse(
        masks=[
            WireMask(label=d.label, score=d.score, mask_png_b64=encode_png_b64(d.mask))
            for d in seg.detections
        ],
        latency_s=seg.latency_s,
    )
