"""An OpenAI-compatible chat-completions client for visual questions (vLLM, llama.cpp, Ollama)."""

from __future__ import annotations

import base64
import io
from typing import Any

import httpx
from PIL import Image, ImageDraw
from pydantic import BaseModel, ConfigDict, Field

from ._errors import VLMError, VLMNotConfiguredError


class VLMConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    url: str | None = Field(
        default=None, description="base URL of the endpoint, e.g. http://127.0.0.1:8000/v1"
    )
    model: str = "Qwen/Qwen3-VL-8B-Instruct"
    api_key: str | None = None
    timeout_s: float = Field(default=30.0, gt=0.0)
    max_tokens: int = Field(default=256, ge=1)


class VLMClient:
    """``ask(question, image_data_url, context)`` -> answer text. Non-streaming."""

    def __init__(self, config: VLMConfig, transport: httpx.BaseTransport | None = None) -> None:
        if not config.url:
            raise VLMNotConfiguredError(
                "no VLM endpoint is configured (set vlm.url, e.g. `cogreal serve --vlm-url http://127.0.0.1:8000/v1`)",
                field="vlm.url",
            )
        self.config = config
        headers = {"Authorization": f"Bearer {config.api_key}"} if config.api_key else {}
        self._client = httpx.Client(
            base_url=config.url.rstrip("/"), timeout=config.timeout_s, headers=headers, transport=transport
        )

    def ask(self, question: str, image_data_url: str, context: str) -> str:
        body: dict[str, Any] = {
            "model": self.config.model,
            "max_tokens": self.config.max_tokens,
            "stream": False,
            "messages": [
                {
                    "role": "system",
                    "content": "You answer questions about a robot's 3D map from an image of it. Be brief and factual.",
                },
                {
                    "role": "user",
                    "content": [
                        {"type": "text", "text": f"{context}\n\nQuestion: {question}"},
                        {"type": "image_url", "image_url": {"url": image_data_url}},
                    ],
                },
            ],
        }
        try:
            resp = self._client.post("/chat/completions", json=body)
            resp.raise_for_status()
            data = resp.json()
        except httpx.TimeoutException as exc:
            raise VLMError(f"the VLM endpoint timed out after {self.config.timeout_s} s") from exc
        except httpx.HTTPStatusError as exc:
            raise VLMError(f"the VLM endpoint answered HTTP {exc.response.status_code}") from exc
        except httpx.HTTPError as exc:
            raise VLMError(f"the VLM endpoint could not be reached: {type(exc).__name__}") from exc
        except ValueError as exc:
            raise VLMError("the VLM endpoint answered with something that is not JSON") from exc
        try:
            content = data["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError) as exc:
            raise VLMError("the VLM answer has no choices[0].message.content") from exc
        if not isinstance(content, str) or not content.strip():
            raise VLMError("the VLM returned an empty answer")
        return content.strip()

    def close(self) -> None:
        self._client.close()


def png_data_url(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def normalize_image(image: str) -> str:
    """Accept a data URL or bare base64 PNG/JPEG; return a data URL (``ValueError`` if neither)."""
    if image.startswith("data:image/"):
        head, _, payload = image.partition(",")
        if ";base64" not in head or not payload:
            raise ValueError("image data URL must be base64 encoded")
        raw = base64.b64decode(payload, validate=True)
    else:
        raw = base64.b64decode(image, validate=True)
    if raw.startswith(b"\x89PNG"):
        mime = "image/png"
    elif raw.startswith(b"\xff\xd8"):
        mime = "image/jpeg"
    else:
        raise ValueError("image must be a PNG or JPEG")
    return f"data:{mime};base64," + base64.b64encode(raw).decode("ascii")


def render_plan(
    boxes: list[tuple[int, str, tuple[float, float, float, float]]],
    bounds: tuple[float, float, float, float],
    focus: int | None,
    size: int = 512,
) -> bytes:
    """A top-down plan of the map's boxes (x right, y up), ``focus`` drawn in red; PNG bytes."""
    x0, y0, x1, y1 = bounds
    scale = (size - 20) / max(x1 - x0, y1 - y0, 1e-6)

    def px(x: float, y: float) -> tuple[float, float]:
        return 10 + (x - x0) * scale, size - 10 - (y - y0) * scale

    img = Image.new("RGB", (size, size), (245, 245, 240))
    draw = ImageDraw.Draw(img)
    draw.rectangle([px(x0, y1), px(x1, y0)], outline=(60, 60, 60), width=2)
    for oid, label, (bx0, by0, bx1, by1) in boxes:
        colour = (220, 30, 30) if oid == focus else (70, 110, 180)
        draw.rectangle([px(bx0, by1), px(bx1, by0)], outline=colour, width=3 if oid == focus else 1)
        tx, ty = px(bx0, by1)
        draw.text((tx + 2, ty + 2), f"{oid} {label}", fill=colour)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()
