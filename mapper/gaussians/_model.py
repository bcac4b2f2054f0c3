"""The Gaussian set (raw, optimisable parameters) and standard 3DGS PLY export/import."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from .._errors import PlyError
from ._rasterize import GaussianParams
from ._sh import sh_coeffs


class GaussianModel:
    """Raw parameters: ``means`` [N,3], ``log_scales`` [N,3], ``quats`` [N,4] (w,x,y,z), ``opacity_logits``
    [N], ``sh_dc`` [N,1,3], ``sh_rest`` [N,(d+1)^2-1,3]. ``ids`` [N] int64 persistent Gaussian ids and
    ``instance`` [N] int64 (-1 = none) ride along for the semantic layer."""

    FIELDS = ("means", "log_scales", "quats", "opacity_logits", "sh_dc", "sh_rest")

    def __init__(self, sh_degree: int = 0, device: str = "cpu") -> None:
        self.sh_degree = sh_degree
        self.device = torch.device(device)
        k = sh_coeffs(sh_degree) - 1

        def z(*s: int) -> torch.Tensor:
            return torch.zeros(*s, dtype=torch.float32, device=self.device)

        self.means = z(0, 3)
        self.log_scales = z(0, 3)
        self.quats = z(0, 4)
        self.opacity_logits = z(0)
        self.sh_dc = z(0, 1, 3)
        self.sh_rest = z(0, k, 3)
        self.ids = torch.zeros(0, dtype=torch.long, device=self.device)
        self.instance = torch.zeros(0, dtype=torch.long, device=self.device)
        self._next_id = 0

    def __len__(self) -> int:
        return int(self.means.shape[0])

    def tensors(self) -> dict[str, torch.Tensor]:
        return {f: getattr(self, f) for f in self.FIELDS}

    def activated(self) -> GaussianParams:
        return GaussianParams(
            means=self.means,
            scales=torch.exp(self.log_scales),
            quats=torch.nn.functional.normalize(self.quats, dim=1),
            opacities=torch.sigmoid(self.opacity_logits),
            sh=torch.cat([self.sh_dc, self.sh_rest], dim=1),
            sh_degree=self.sh_degree,
        )

    def append(
        self,
        means: torch.Tensor,
        scales: torch.Tensor,
        rgb: torch.Tensor,
        opacity: float,
        instance: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Add Gaussians (isotropic scales [M] or [M,3] metres, colours [M,3] in [0,1]); returns their ids."""
        m = means.shape[0]
        dev = self.device
        s = scales if scales.ndim == 2 else scales[:, None].expand(m, 3)
        q = torch.zeros(m, 4, device=dev)
        q[:, 0] = 1
        from ._sh import rgb_to_dc

        new = {
            "means": means.float().to(dev),
            "log_scales": torch.log(s.float().to(dev).clamp(min=1e-6)),
            "quats": q,
            "opacity_logits": torch.full((m,), float(np.log(opacity / (1 - opacity))), device=dev),
            "sh_dc": rgb_to_dc(rgb.float().to(dev))[:, None, :],
            "sh_rest": torch.zeros(m, self.sh_rest.shape[1], 3, device=dev),
        }
        for f in self.FIELDS:
            setattr(self, f, torch.cat([getattr(self, f).detach(), new[f]], 0))
        ids = torch.arange(self._next_id, self._next_id + m, device=dev)
        self._next_id += m
        self.ids = torch.cat([self.ids, ids])
        inst = (
            torch.full((m,), -1, dtype=torch.long, device=dev)
            if instance is None
            else instance.to(dev).long()
        )
        self.instance = torch.cat([self.instance, inst])
        return ids

    def append_raw(self, rows: dict[str, torch.Tensor], instance: torch.Tensor | None = None) -> torch.Tensor:
        """Add rows given as raw parameters (``FIELDS`` -> tensors, e.g. clones or split children)."""
        m = rows["means"].shape[0]
        dev = self.device
        for f in self.FIELDS:
            setattr(self, f, torch.cat([getattr(self, f).detach(), rows[f].detach().float().to(dev)], 0))
        ids = torch.arange(self._next_id, self._next_id + m, device=dev)
        self._next_id += m
        self.ids = torch.cat([self.ids, ids])
        inst = torch.full((m,), -1, dtype=torch.long, device=dev) if instance is None else instance.to(dev)
        self.instance = torch.cat([self.instance, inst.long()])
        return ids

    def keep(self, mask: torch.Tensor) -> None:
        for f in (*self.FIELDS, "ids", "instance"):
            setattr(self, f, getattr(self, f).detach()[mask])

    # ---- PLY -------------------------------------------------------------------------------------------
    def ply_fields(self) -> list[str]:
        k = self.sh_rest.shape[1]
        return [
            "x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2",
            *[f"f_rest_{i}" for i in range(3 * k)],
            "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3",
        ]  # fmt: skip

    def save_ply(self, path: str | Path) -> None:
        """Binary little-endian 3DGS PLY: opacity as logit, scales as log, rot as (w, x, y, z), f_rest
        channel-major (``f_rest_{c*K + k}``), as the reference implementation and common viewers expect."""
        n = len(self)
        k = self.sh_rest.shape[1]
        with torch.no_grad():
            cols = [
                self.means.cpu().numpy(),
                np.zeros((n, 3), np.float32),
                self.sh_dc[:, 0, :].cpu().numpy(),
                self.sh_rest.transpose(1, 2).reshape(n, 3 * k).cpu().numpy(),
                self.opacity_logits[:, None].cpu().numpy(),
                self.log_scales.cpu().numpy(),
                self.quats.cpu().numpy(),
            ]
        data = np.concatenate(cols, axis=1).astype("<f4")
        names = self.ply_fields()
        header = "ply\nformat binary_little_endian 1.0\n"
        header += f"element vertex {n}\n" + "".join(f"property float {nm}\n" for nm in names)
        header += "end_header\n"
        with open(path, "wb") as fh:
            fh.write(header.encode("ascii"))
            fh.write(np.ascontiguousarray(data).tobytes())

    @classmethod
    def load_ply(cls, path: str | Path, device: str = "cpu") -> GaussianModel:
        raw = Path(path).read_bytes()
        end = raw.find(b"end_header\n")
        if not raw.startswith(b"ply\n") or end < 0:
            raise PlyError(f"{path}: not a PLY file (missing 'ply' magic or 'end_header')")
        lines = raw[:end].decode("ascii", errors="replace").splitlines()
        if "format binary_little_endian 1.0" not in lines:
            raise PlyError(f"{path}: only binary_little_endian PLY is supported")
        n, names = 0, []
        for ln in lines:
            parts = ln.split()
            if parts[:2] == ["element", "vertex"]:
                n = int(parts[2])
            elif parts[:1] == ["property"]:
                if parts[1] != "float":
                    raise PlyError(f"{path}: property {parts[-1]} is {parts[1]}, expected float")
                names.append(parts[2])
        body = np.frombuffer(raw[end + len(b"end_header\n") :], dtype="<f4")
        if body.size != n * len(names):
            raise PlyError(f"{path}: {body.size} floats for {n} vertices x {len(names)} properties")
        arr = body.reshape(n, len(names))
        col = {nm: arr[:, i] for i, nm in enumerate(names)}
        n_rest = sum(1 for nm in names if nm.startswith("f_rest_"))
        if n_rest % 3:
            raise PlyError(f"{path}: {n_rest} f_rest properties is not a multiple of 3")
        degree = round(np.sqrt(n_rest // 3 + 1)) - 1
        for need in ("x", "y", "z", "f_dc_0", "opacity", "scale_0", "rot_0"):
            if need not in col:
                raise PlyError(f"{path}: missing property {need}")
        m = cls(sh_degree=degree, device=device)

        def t(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)).to(m.device)

        m.means = t(np.stack([col["x"], col["y"], col["z"]], 1))
        m.sh_dc = t(np.stack([col[f"f_dc_{i}"] for i in range(3)], 1)[:, None, :])
        k = n_rest // 3
        rest = np.stack([col[f"f_rest_{i}"] for i in range(n_rest)], 1) if k else np.zeros((n, 0))
        m.sh_rest = t(rest.reshape(n, 3, k).transpose(0, 2, 1).astype(np.float32))
        m.opacity_logits = t(col["opacity"])
        m.log_scales = t(np.stack([col[f"scale_{i}"] for i in range(3)], 1))
        m.quats = t(np.stack([col[f"rot_{i}"] for i in range(4)], 1))
        m.ids = torch.arange(n, device=m.device)
        m.instance = torch.full((n,), -1, dtype=torch.long, device=m.device)
        m._next_id = n
        return m
