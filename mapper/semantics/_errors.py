"""The error tree of ``mapper.semantics``.

``SemanticsError`` (a ``mapper.MapperError``)
 - ``SemanticsInputError`` (``ValueError``): an array with the wrong shape/dtype, a bad config value;
   ``field`` names what, ``reason`` says why -> client mistake, nothing was changed.
 - ``SegmenterError`` (``RuntimeError``): the segmentation backend failed.
   - ``SegmenterUnavailableError``: the server could not be reached / timed out.
   - ``SegmenterResponseError``: the server answered something that is not the documented response.
   - ``LearnedModelMissingError``: the learned segmenter's weights are not installed.
   - ``LearnedBackendMissingError``: PyTorch (which runs the learned segmenter's graph) is missing.
   - ``ModelFetchError``: installing the weights failed (npm missing, registry refused, bad hash).
 - ``AuditorError`` (``RuntimeError``): the VLM auditor failed.
   - ``AuditorUnavailableError`` / ``AuditorResponseError``: as for the segmenter.
 - ``EmbeddingError`` (``RuntimeError``): the offline text-embedding model could not be loaded.

httpx, PIL, sentence-transformers and JSON exceptions are mapped here with ``raise ... from exc``.
Store errors (``scene_model.SceneModelError``) pass through unchanged: they are already typed.
"""

from __future__ import annotations

from .._errors import MapperError


class SemanticsError(MapperError):
    """Root of every error raised by ``mapper.semantics`` (a branch of the mapper's tree)."""


class SemanticsInputError(SemanticsError, ValueError):
    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason

    def __reduce__(self) -> tuple[type[SemanticsInputError], tuple[str, str]]:
        return (type(self), (self.field, self.reason))  # pickles (a segmenter process sends it back)


class SegmenterError(SemanticsError, RuntimeError):
    """The segmentation backend failed."""


class SegmenterUnavailableError(SegmenterError):
    """The segmentation server could not be reached or did not answer in time."""


class SegmenterResponseError(SegmenterError):
    """The segmentation server's answer is not the documented ``SegmentResponse``."""


class LearnedModelMissingError(SegmenterError):
    """The detector's weight files are not in the model directory (fetch them at install time)."""


class LearnedBackendMissingError(SegmenterError):
    """PyTorch (the runtime that executes the graph) is not installed."""


class ModelFetchError(SegmenterError):
    """``fetch_model`` could not get or verify the package (npm missing, registry refused, bad hash)."""


class AuditorError(SemanticsError, RuntimeError):
    """The VLM auditor failed."""


class AuditorUnavailableError(AuditorError):
    """The VLM server could not be reached or did not answer in time."""


class AuditorResponseError(AuditorError):
    """The VLM's answer could not be parsed into the documented JSON."""


class EmbeddingError(SemanticsError, RuntimeError):
    """The offline text-embedding model could not be loaded or run."""
