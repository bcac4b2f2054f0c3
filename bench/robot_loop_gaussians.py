"""Experiment B of the robot loop's re-observation (docs/robots.md): ``bench/robot_loop.py`` with the live
mapper's Gaussians on and the per-object quality rendered as the paper's map renders, Gaussians composited
over the TSDF raycast colour (``GaussianMapper.render``'s rule), instead of the TSDF raycast alone.

    flock /tmp/bench.lock python bench/robot_loop_gaussians.py --adapter sim --voxel 0.04 --out FILE

A probe, not a product path: it replaces, in this process only, the live hooks' ``render_color`` (the
quality renders and the prediction) and ``snapshot`` (a reinspect mission's baseline then freezes a copy of
the Gaussians' activated parameters beside the TSDF snapshot and renders them over it), and holds out no
frame from the Gaussians (a live robot map has no held-out evaluation). Every other flag is
``robot_loop.py``'s; ``--gaussians`` is implied. The JSON's ``live_map`` gains
``gaussian_quality_renders`` / ``gaussian_quality_render_s`` and ``gaussians_final`` (the model's size at
the end). Measured once (sim, 4 cm, 2026-12-25): 15 of 20 rose, old views median -0.20 dB (docs/robots.md).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(1, str(ROOT / "bench"))

import _live_map  # noqa: E402
import robot_loop  # noqa: E402

import mapper.semantics._live as live  # noqa: E402
from mapper.datasets import Intrinsics  # noqa: E402
from mapper.gaussians._optimizer import camera  # noqa: E402
from mapper.gaussians._rasterize import GaussianParams  # noqa: E402

STATS: dict[str, Any] = {"renders": 0, "s": 0.0, "gaussians": 0}
_FIELDS = ("means", "scales", "quats", "opacities", "sh")


def _intr(K: np.ndarray, w: int, h: int) -> Intrinsics:
    return Intrinsics(width=w, height=h, fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2])


def _over(
    gm: Any, params: GaussianParams | None, base: np.ndarray, T: np.ndarray, K: np.ndarray, w: int, h: int
) -> Any:
    """The Gaussians ``params`` composited over the raycast colour ``base`` [H, W, 3] in [0, 1], as uint8."""
    t0 = time.perf_counter()
    bg = torch.from_numpy(np.ascontiguousarray(base, np.float32))
    if params is None or params.means.shape[0] == 0:
        out = bg
    else:
        with torch.no_grad():
            out = gm.rasterizer.render(params, camera(_intr(K, w, h), T), bg).color
    STATS["renders"] += 1
    STATS["s"] += time.perf_counter() - t0
    return live._to_u8(out.clamp(0, 1).numpy())


def _params(gm: Any, copy: bool) -> GaussianParams | None:
    with gm.lock:
        if not len(gm.model):
            return None
        p: GaussianParams = gm.model.activated()
        if copy:  # the optimiser updates the model in place: a baseline keeps its own tensors
            p = p.model_copy(update={k: getattr(p, k).detach().clone() for k in _FIELDS})
        return p


def _render_color(self: Any, T: Any, K: Any, w: int, h: int, prior: Any = None) -> Any:
    r = self._raycast(T, K, w, h, prior)
    gm = getattr(self.fusion, "_bench_gaussians", None)
    if gm is None:
        return live._to_u8(r.color)
    return _over(gm, _params(gm, copy=False), r.color, T, K, w, h)


class _FrozenWithGaussians:
    """A baseline: the TSDF snapshot with a copy of the Gaussians as they were, rendered over it."""

    def __init__(self, snap: Any, gm: Any, params: GaussianParams | None) -> None:
        self.snap, self.gm, self.params = snap, gm, params

    @property
    def generation(self) -> int:
        return int(self.snap.frames)

    def render_color(self, T: Any, K: Any, w: int, h: int, prior: Any = None) -> Any:
        return _over(self.gm, self.params, self.snap.raycast(_intr(K, w, h), T, prior).color, T, K, w, h)


def _snapshot(self: Any) -> Any:
    gm = getattr(self.fusion, "_bench_gaussians", None)
    snap = self.fusion.snapshot()
    if gm is None:
        return live.FrozenHooks(snap)
    return _FrozenWithGaussians(snap, gm, _params(gm, copy=True))


def main() -> int:
    build = live.build_mapper

    def build_mapper(dataset: Any, config: Any) -> Any:
        m = build(dataset, config)
        m.fusion._bench_gaussians = m.gaussians  # the hooks get the fusion only
        STATS["mapper"] = m
        return m

    live.build_mapper = build_mapper  # type: ignore[assignment]
    live.FusionHooks.render_color = _render_color  # type: ignore[method-assign]
    live.FusionHooks.snapshot = _snapshot  # type: ignore[method-assign,assignment]

    config = _live_map.LiveConfig

    def live_config(**kw: Any) -> Any:
        over = dict(kw.get("mapper_overrides", {}))
        over["eval"] = {"holdout_every": 10**9}  # no frame held out from the Gaussians
        kw["mapper_overrides"] = over
        return config(**kw)

    _live_map.LiveConfig = live_config  # type: ignore[assignment,misc]
    close = _live_map.ProjectMap.close

    def close_and_count(self: Any) -> dict[str, Any]:
        m = STATS.get("mapper")
        if m is not None and m.gaussians is not None:
            STATS["gaussians"] = len(m.gaussians.model)
        out = close(self)
        out["gaussian_quality_renders"] = STATS["renders"]
        out["gaussian_quality_render_s"] = round(STATS["s"], 2)
        out["gaussians_final"] = STATS["gaussians"]
        return out

    _live_map.ProjectMap.close = close_and_count  # type: ignore[method-assign]
    if "--gaussians" not in sys.argv:
        sys.argv.append("--gaussians")
    return robot_loop.main()


if __name__ == "__main__":
    raise SystemExit(main())
