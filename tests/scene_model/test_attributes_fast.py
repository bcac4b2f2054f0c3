"""The vectorised ``dominant_color`` against its per-sample reference (``dominant_color_reference``)."""

from __future__ import annotations

import random
from collections import deque

import numpy as np
import pytest

from scene_model import COLOR_TABLE, dominant_color
from scene_model._attributes import dominant_color_reference, srgb_to_lab


def _same(fast: object, ref: object) -> None:
    assert (fast is None) == (ref is None)
    if fast is None or ref is None:
        return
    assert fast.name == ref.name  # type: ignore[attr-defined]
    assert fast.samples == ref.samples  # type: ignore[attr-defined]
    assert fast.confidence == pytest.approx(ref.confidence, abs=1e-4)  # type: ignore[attr-defined]
    np.testing.assert_allclose(fast.lab, ref.lab, atol=1e-3)  # type: ignore[attr-defined]
    np.testing.assert_allclose(fast.rgb, ref.rgb, atol=1e-4)  # type: ignore[attr-defined]


@pytest.mark.parametrize("n", [1, 2, 7, 64, 501])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_samples_match_the_reference(n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    rgb = rng.uniform(-0.05, 1.05, size=(n, 3))  # out-of-range values are clipped by both
    _same(dominant_color(rgb), dominant_color_reference(rgb.tolist()))


def test_shaded_table_colours_and_mixtures_match() -> None:
    rng = random.Random(3)
    for rgb in COLOR_TABLE.values():
        shaded = [tuple(min(1.0, c * rng.uniform(0.5, 1.1)) for c in rgb) for _ in range(200)]
        wall = [(0.9, 0.9, 0.85)] * 40
        for s in (shaded, shaded + wall):
            _same(dominant_color(s), dominant_color_reference(s))
            _same(dominant_color(np.asarray(s, np.float32)), dominant_color_reference(s))


def test_samples_on_the_achromatic_boundaries_name_as_the_reference() -> None:
    # greys with a tint whose CIELAB chroma straddles 12 and 24 (where the name rule's penalty switches)
    out = []
    for t in np.linspace(0.0, 0.2, 81):
        s = (0.5 + t, 0.5, 0.5 - t / 2)
        out.append(s)
        one = [s] * 3
        _same(dominant_color(one), dominant_color_reference(one))
    chroma = [float(np.hypot(*srgb_to_lab(s)[1:])) for s in out]
    assert min(chroma) < 12 < 24 < max(chroma)  # the sweep crosses both
    _same(dominant_color(out), dominant_color_reference(out))


def test_inputs_of_every_kind() -> None:
    s = [(0.2, 0.3, 0.7, 1.0), (0.25, 0.3, 0.75, 0.5)]  # RGBA: the alpha is ignored
    _same(dominant_color(s), dominant_color_reference(s))
    d: deque[tuple[float, float, float]] = deque([(0.8, 0.1, 0.1)] * 5, maxlen=8)
    _same(dominant_color(d), dominant_color_reference(d))
    assert dominant_color([]) is None and dominant_color(np.zeros((0, 3))) is None
