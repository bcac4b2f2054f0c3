"""The semantic VLM auditor: a fast tracking loop that verifies current masks and a slow discovery
loop, triggered when unlabeled regions appear, that names novel objects. Both feed ``Vocabulary``.

``HttpVLMAuditor`` talks to any OpenAI-compatible ``/v1/chat/completions`` server with the image as
an ``image_url`` content part (a ``data:image/png;base64,...`` URL) and asks for JSON:

- discovery answer: ``{"objects": [{"label": "potted plant", "confidence": 0.8}, ...]}``
- verification answer: ``{"verdicts": [{"index": 0, "correct": true, "label": "chair"}, ...]}``

``LocalAuditor`` is deterministic: it reads the synthetic renderer's instance mask and the layout.
``AuditorLoops`` runs the two loops in background threads at ``tracking_hz`` and ``discovery_hz``.
"""

from __future__ import annotations

import json
import threading
import time
from typing import Protocol

import httpx
import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from scene_model import SceneLayout

from ._errors import AuditorResponseError, AuditorUnavailableError, SemanticsInputError
from ._segmenter import Detection, encode_png_b64
from ._vocabulary import Vocabulary

U8 = npt.NDArray[np.uint8]
I32 = npt.NDArray[np.int32]
F64 = npt.NDArray[np.float64]


class AuditRequest(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True, frozen=True)

    frame_index: int
    timestamp: float
    color: U8  # [H, W, 3] uint8
    detections: tuple[Detection, ...] = ()
    vocabulary: tuple[str, ...] = ()
    T_world_cam: F64 | None = None
    instance: I32 | None = None  # ground truth, synthetic data only (LocalAuditor)

    @property
    def unlabeled(self) -> npt.NDArray[np.bool_]:
        covered = np.zeros(self.color.shape[:2], dtype=bool)
        for d in self.detections:
            covered |= d.mask
        return ~covered


class Proposal(BaseModel):
    model_config = ConfigDict(frozen=True, extra="ignore")
    label: str = Field(min_length=1)
    confidence: float = Field(default=0.5, ge=0, le=1)


class Verdict(BaseModel):
    model_config = ConfigDict(frozen=True, extra="ignore")
    index: int = Field(ge=0)
    correct: bool
    label: str | None = None


class _DiscoveryAnswer(BaseModel):
    objects: list[Proposal] = Field(default_factory=list)


class _VerifyAnswer(BaseModel):
    verdicts: list[Verdict] = Field(default_factory=list)

    @field_validator("verdicts")
    @classmethod
    def _unique(cls, v: list[Verdict]) -> list[Verdict]:
        if len({x.index for x in v}) != len(v):
            raise ValueError("duplicate verdict index")
        return v


class VLMAuditor(Protocol):
    name: str

    def verify(self, request: AuditRequest) -> list[Verdict]: ...

    def discover(self, request: AuditRequest) -> list[Proposal]: ...


DISCOVERY_PROMPT = (
    "You maintain the object vocabulary of a robot's 3D map. List every distinct physical object "
    "visible in the image that is NOT already in the known classes, using short common nouns. "
    'Answer with JSON only: {"objects": [{"label": str, "confidence": number in [0, 1]}]}.'
)
VERIFY_PROMPT = (
    "Each numbered region below was labelled by a segmenter. For each, say whether the label is "
    'correct and give the right label if not. Answer JSON only: {"verdicts": [{"index": int, '
    '"correct": bool, "label": str}]}.'
)


class HttpVLMAuditor:
    """An OpenAI-compatible chat-completions client with image content parts."""

    name = "http-vlm"

    def __init__(
        self,
        base_url: str,
        model: str,
        *,
        api_key: str | None = None,
        timeout_s: float = 20.0,
        client: httpx.Client | None = None,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.model = model
        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self._client = client or httpx.Client(timeout=timeout_s, headers=headers)

    def close(self) -> None:
        self._client.close()

    def _ask(self, system: str, text: str, image: U8) -> str:
        body = {
            "model": self.model,
            "temperature": 0,
            "response_format": {"type": "json_object"},
            "messages": [
                {"role": "system", "content": system},
                {
                    "role": "user",
                    "content": [
                        {"type": "text", "text": text},
                        {
                            "type": "image_url",
                            "image_url": {"url": "data:image/png;base64," + encode_png_b64(image)},
                        },
                    ],
                },
            ],
        }
        url = f"{self.base_url}/v1/chat/completions"
        try:
            r = self._client.post(url, json=body)
        except (httpx.TimeoutException, httpx.TransportError) as exc:
            raise AuditorUnavailableError(f"VLM server {self.base_url}: {exc!r}") from exc
        if r.status_code != 200:
            raise AuditorResponseError(f"VLM server answered HTTP {r.status_code}: {r.text[:200]}")
        try:
            content = r.json()["choices"][0]["message"]["content"]
        except (ValueError, KeyError, IndexError, TypeError) as exc:
            raise AuditorResponseError(f"not a chat-completions answer: {r.text[:200]}") from exc
        if not isinstance(content, str):
            raise AuditorResponseError("message content is not a string")
        return content

    @staticmethod
    def _json(content: str) -> object:
        s = content.strip()
        if s.startswith("```"):
            s = s.strip("`")
            s = s[s.find("{") :]
        try:
            return json.loads(s[s.find("{") : s.rfind("}") + 1] if "{" in s else s)
        except json.JSONDecodeError as exc:
            raise AuditorResponseError(f"VLM answer is not JSON: {content[:200]!r}") from exc

    def discover(self, request: AuditRequest) -> list[Proposal]:
        text = "Known classes: " + (", ".join(request.vocabulary) or "(none)")
        raw = self._json(self._ask(DISCOVERY_PROMPT, text, request.color))
        try:
            return _DiscoveryAnswer.model_validate(raw).objects
        except ValidationError as exc:
            raise AuditorResponseError(f"discovery answer does not match the schema: {exc}") from exc

    def verify(self, request: AuditRequest) -> list[Verdict]:
        lines = []
        for i, d in enumerate(request.detections):
            ys, xs = np.nonzero(d.mask)
            if ys.size:
                lines.append(f"{i}: '{d.label}' at x {xs.min()}-{xs.max()}, y {ys.min()}-{ys.max()}")
        raw = self._json(self._ask(VERIFY_PROMPT, "\n".join(lines) or "(no regions)", request.color))
        try:
            verdicts = _VerifyAnswer.model_validate(raw).verdicts
        except ValidationError as exc:
            raise AuditorResponseError(f"verification answer does not match the schema: {exc}") from exc
        return [v for v in verdicts if v.index < len(request.detections)]


class LocalAuditor:
    """Deterministic auditor for synthetic scenes: the truth is the instance mask + layout."""

    name = "local"

    def __init__(self, layout: SceneLayout, *, min_pixels: int = 30) -> None:
        self._labels = {o.id + 1: o.label for o in layout.objects}
        self._min_pixels = min_pixels

    def _need(self, request: AuditRequest) -> I32:
        if request.instance is None:
            raise SemanticsInputError("instance", "the local auditor needs the ground-truth instance mask")
        return request.instance

    def discover(self, request: AuditRequest) -> list[Proposal]:
        inst = self._need(request)
        vals, counts = np.unique(inst[request.unlabeled], return_counts=True)
        out: list[Proposal] = []
        known = set(request.vocabulary)
        for v, n in sorted(zip(vals.tolist(), counts.tolist(), strict=True), key=lambda x: -x[1]):
            lab = self._labels.get(v)
            if lab is None or n < self._min_pixels or lab in known or any(p.label == lab for p in out):
                continue
            out.append(Proposal(label=lab, confidence=0.9))
        return out

    def verify(self, request: AuditRequest) -> list[Verdict]:
        inst = self._need(request)
        out = []
        for i, d in enumerate(request.detections):
            vals = inst[d.mask]
            vals = vals[vals > 0]
            if vals.size == 0:
                out.append(Verdict(index=i, correct=False, label=None))
                continue
            truth = self._labels.get(int(np.bincount(vals).argmax()))
            out.append(Verdict(index=i, correct=truth == d.label, label=truth))
        return out


class AuditorStats(BaseModel):
    model_config = ConfigDict(frozen=True)
    tracking_runs: int
    discovery_runs: int
    verified: int
    rejected: int
    proposals: int
    errors: int
    last_error: str | None


class AuditorLoops:
    """Two background loops over the latest offered frame: tracking at ``tracking_hz`` (verify the
    current masks) and discovery at ``discovery_hz`` when at least ``trigger_fraction`` of the image
    is unlabeled. ``offer`` never blocks; ``synchronous=True`` runs the due loops inline (tests)."""

    def __init__(
        self,
        auditor: VLMAuditor,
        vocabulary: Vocabulary,
        *,
        tracking_hz: float = 2.0,
        discovery_hz: float = 0.5,
        trigger_fraction: float = 0.2,
        synchronous: bool = False,
    ) -> None:
        if tracking_hz <= 0 or discovery_hz <= 0:
            raise SemanticsInputError("tracking_hz", "loop rates must be > 0")
        self.auditor, self.vocabulary = auditor, vocabulary
        self._periods = {"tracking": 1.0 / tracking_hz, "discovery": 1.0 / discovery_hz}
        self._next: dict[str, float] = {}
        self._trigger = trigger_fraction
        self._sync = synchronous
        self._lock = threading.Condition()
        self._slots: dict[str, AuditRequest | None] = {"tracking": None, "discovery": None}
        self._closed = False
        self._busy: set[str] = set()
        self._counts = {
            "tracking": 0,
            "discovery": 0,
            "verified": 0,
            "rejected": 0,
            "proposals": 0,
            "errors": 0,
        }
        self._last_error: str | None = None
        self._threads = []
        if not synchronous:
            for loop in ("tracking", "discovery"):
                t = threading.Thread(target=self._work, args=(loop,), name=f"auditor-{loop}", daemon=True)
                t.start()
                self._threads.append(t)

    def offer(self, request: AuditRequest) -> list[str]:
        """Offer the newest frame; returns the loops it was handed to."""
        due: list[str] = []
        with self._lock:
            for loop in ("tracking", "discovery"):
                if request.timestamp < self._next.get(loop, -np.inf):
                    continue
                if loop == "discovery" and float(request.unlabeled.mean()) < self._trigger:
                    continue
                self._next[loop] = request.timestamp + self._periods[loop]
                due.append(loop)
                if not self._sync:
                    self._slots[loop] = request  # newest wins
            self._lock.notify_all()
        if self._sync:
            for loop in due:
                self._run(loop, request)
        return due

    def _run(self, loop: str, req: AuditRequest) -> None:
        try:
            if loop == "tracking":
                verdicts = self.auditor.verify(req)
                ok = sum(v.correct for v in verdicts)
                for v in verdicts:
                    if not v.correct and v.label:
                        self.vocabulary.propose(v.label, req.timestamp, req.T_world_cam)
                with self._lock:
                    self._counts["tracking"] += 1
                    self._counts["verified"] += ok
                    self._counts["rejected"] += len(verdicts) - ok
            else:
                props = self.auditor.discover(req)
                for p in props:
                    self.vocabulary.propose(p.label, req.timestamp, req.T_world_cam)
                with self._lock:
                    self._counts["discovery"] += 1
                    self._counts["proposals"] += len(props)
            self.vocabulary.retire(req.timestamp)
        except (AuditorUnavailableError, AuditorResponseError, SemanticsInputError) as exc:
            with self._lock:
                self._counts["errors"] += 1
                self._last_error = f"{type(exc).__name__}: {exc}"

    def _work(self, loop: str) -> None:
        while True:
            with self._lock:
                while self._slots[loop] is None and not self._closed:
                    self._lock.wait()
                if self._closed:
                    return
                req = self._slots[loop]
                self._slots[loop] = None
                self._busy.add(loop)
            assert req is not None
            try:
                self._run(loop, req)
            finally:
                with self._lock:
                    self._busy.discard(loop)
                    self._lock.notify_all()

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout_s
        with self._lock:
            while self._busy or any(v is not None for v in self._slots.values()):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._lock.wait(left)
            return True

    def stats(self) -> AuditorStats:
        with self._lock:
            c = self._counts
            return AuditorStats(
                tracking_runs=c["tracking"],
                discovery_runs=c["discovery"],
                verified=c["verified"],
                rejected=c["rejected"],
                proposals=c["proposals"],
                errors=c["errors"],
                last_error=self._last_error,
            )

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._lock.notify_all()
        for t in self._threads:
            t.join(5)
