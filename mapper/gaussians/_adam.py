"""Adam with per-row state for a growing and shrinking set of Gaussians."""

from __future__ import annotations

import torch


class RowAdam:
    """Adam whose moments live per Gaussian row, so adding, splitting or pruning Gaussians keeps the state of
    the others (torch's Adam would have to be rebuilt). Each row has its own step count (bias correction),
    and only rows visible in the current render are updated (the others keep their parameters and state)."""

    def __init__(
        self, beta1: float = 0.9, beta2: float = 0.999, eps: float = 1e-15, device: torch.device | None = None
    ) -> None:
        self.b1, self.b2, self.eps = beta1, beta2, eps
        self.device = device or torch.device("cpu")
        self.m: dict[str, torch.Tensor] = {}
        self.v: dict[str, torch.Tensor] = {}
        self.t = torch.zeros(0, device=self.device)
        self.n = 0

    def extend(self, k: int) -> None:
        self.t = torch.cat([self.t, torch.zeros(k, device=self.device)])
        self.n += k
        for d in (self.m, self.v):
            for f, x in d.items():
                d[f] = torch.cat([x, torch.zeros(k, *x.shape[1:], dtype=x.dtype, device=x.device)])

    def keep(self, mask: torch.Tensor) -> None:
        self.t = self.t[mask]
        self.n = int(self.t.shape[0])
        for d in (self.m, self.v):
            for f in d:
                d[f] = d[f][mask]

    def reset_rows(self, rows: torch.Tensor) -> None:
        self.t[rows] = 0
        for d in (self.m, self.v):
            for x in d.values():
                x[rows] = 0

    @torch.no_grad()
    def step(self, params: dict[str, torch.Tensor], rows: torch.Tensor, lrs: dict[str, float]) -> None:
        idx = torch.nonzero(rows).squeeze(1)
        if len(idx) == 0:
            return
        self.t[idx] += 1
        t = self.t[idx]
        bc1 = 1 - self.b1**t
        bc2 = 1 - self.b2**t
        for f, p in params.items():
            if p.grad is None or p.numel() == 0:
                continue
            if f not in self.m or self.m[f].shape != p.shape:
                self.m[f] = torch.zeros_like(p)
                self.v[f] = torch.zeros_like(p)
            g = p.grad[idx]
            m = self.m[f][idx].mul_(self.b1).add_(g, alpha=1 - self.b1)
            v = self.v[f][idx].mul_(self.b2).addcmul_(g, g, value=1 - self.b2)
            self.m[f][idx] = m
            self.v[f][idx] = v
            shape = (-1,) + (1,) * (p.dim() - 1)
            upd = (m / bc1.view(shape)) / ((v / bc2.view(shape)).sqrt() + self.eps)
            p[idx] -= lrs[f] * upd
