"""A small interpreter for TensorFlow.js *graph models* (``model.json`` + ``*.bin`` weight shards).

The learned segmenter's detectors ship as TF.js graph models inside a registry package (see
``_learned.py``). This module runs such a graph with PyTorch (CPU, or CUDA when present) without
TensorFlow: it parses the JSON GraphDef, decodes the weight manifest (float32, float16- and
uint8-quantised, int32), and evaluates only the nodes the requested outputs depend on.

Supported ops are the ones the shipped detectors use (``SUPPORTED_OPS``); a graph with any other op
fails at load time with ``TfjsGraphError``. Tensors keep TensorFlow's layout (NHWC); convolutions and
pooling permute to NCHW for torch and back. ``reference_*`` functions are slow NumPy versions of the
numeric kernels with TensorFlow's padding rules, which the tests compare against.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ._errors import SemanticsError

F32 = npt.NDArray[np.float32]


class TfjsGraphError(SemanticsError):
    """A TF.js graph model that cannot be loaded or run (missing files, bad manifest, unsupported op)."""


_DTYPES: dict[str, Any] = {"float32": np.float32, "int32": np.int32, "bool": np.bool_}


def _attr_list_i(node: Mapping[str, Any], key: str) -> list[int]:
    return [int(v) for v in node.get("attr", {}).get(key, {}).get("list", {}).get("i", [])]


def _attr_s(node: Mapping[str, Any], key: str, default: str = "") -> str:
    raw = node.get("attr", {}).get(key, {}).get("s")
    return base64.b64decode(raw).decode() if raw else default


def _attr_f(node: Mapping[str, Any], key: str, default: float) -> float:
    v = node.get("attr", {}).get(key, {}).get("f")
    return float(v) if v is not None else default


def _attr_b(node: Mapping[str, Any], key: str, default: bool = False) -> bool:
    v = node.get("attr", {}).get(key, {}).get("b")
    return bool(v) if v is not None else default


def _attr_fused(node: Mapping[str, Any]) -> list[str]:
    raw = node.get("attr", {}).get("fused_ops", {}).get("list", {}).get("s", [])
    return [base64.b64decode(s).decode() for s in raw]


def load_weights(model_dir: Path, manifest: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """Decode a TF.js weights manifest into named NumPy arrays."""
    out: dict[str, np.ndarray] = {}
    for group in manifest:
        blob = b"".join((model_dir / p).read_bytes() for p in group["paths"])
        off = 0
        for w in group["weights"]:
            shape = [int(s) for s in w["shape"]]
            n = int(np.prod(shape)) if shape else 1
            q = w.get("quantization")
            item = np.dtype(np.float16 if q and q["dtype"] == "float16" else _DTYPES[w["dtype"]]).itemsize
            if q and q["dtype"] in ("uint8", "uint16"):
                item = 1 if q["dtype"] == "uint8" else 2
            if off + n * item > len(blob):
                raise TfjsGraphError(f"weight {w['name']}: the weight files are too short")
            if q is None:
                dt = np.dtype(_DTYPES[w["dtype"]])
                arr = np.frombuffer(blob, dtype=dt, count=n, offset=off)
                off += n * dt.itemsize
            elif q["dtype"] == "float16":
                arr = np.frombuffer(blob, dtype=np.float16, count=n, offset=off).astype(np.float32)
                off += n * 2
            elif q["dtype"] in ("uint8", "uint16"):
                qdt = np.dtype(np.uint8 if q["dtype"] == "uint8" else np.uint16)
                raw = np.frombuffer(blob, dtype=qdt, count=n, offset=off).astype(np.float32)
                off += n * qdt.itemsize
                arr = raw * float(q["scale"]) + float(q.get("min", 0.0))
                arr = arr.astype(_DTYPES[w["dtype"]])
            else:
                raise TfjsGraphError(f"weight {w['name']}: unsupported quantisation {q['dtype']}")
            out[w["name"]] = np.array(arr.reshape(shape))
        if off != len(blob):
            raise TfjsGraphError(f"weights manifest covers {off} of {len(blob)} bytes")
    return out


# ---------------------------------------------------------------------------------------------
# NumPy references (TensorFlow semantics, slow; the tests compare the torch kernels against them)
# ---------------------------------------------------------------------------------------------


def tf_same_pads(size: int, k: int, stride: int, dilation: int = 1) -> tuple[int, int]:
    """TensorFlow's SAME padding (before, after) for one spatial axis: the extra pixel goes after."""
    eff = (k - 1) * dilation + 1
    out = -(-size // stride)
    total = max((out - 1) * stride + eff - size, 0)
    return total // 2, total - total // 2


def reference_conv2d(
    x: F32, w: F32, stride: int, padding: str, *, depthwise: bool = False, dilation: int = 1
) -> F32:
    """NHWC input, HWIO filter (HW,C,multiplier when depthwise); loops over output pixels."""
    n, h, wd, c = x.shape
    kh, kw = w.shape[:2]
    if padding == "SAME":
        (pt, pb), (pl, pr) = tf_same_pads(h, kh, stride, dilation), tf_same_pads(wd, kw, stride, dilation)
    else:
        pt = pb = pl = pr = 0
    xp = np.pad(x, ((0, 0), (pt, pb), (pl, pr), (0, 0)))
    oh = (xp.shape[1] - ((kh - 1) * dilation + 1)) // stride + 1
    ow = (xp.shape[2] - ((kw - 1) * dilation + 1)) // stride + 1
    co = c * w.shape[3] if depthwise else w.shape[3]
    y = np.zeros((n, oh, ow, co), np.float64)
    for i in range(oh):
        for j in range(ow):
            patch = xp[:, i * stride : i * stride + (kh - 1) * dilation + 1 : dilation]
            patch = patch[:, :, j * stride : j * stride + (kw - 1) * dilation + 1 : dilation]
            if depthwise:
                # out channel = c * multiplier + m
                y[:, i, j] = np.einsum("nhwc,hwcm->ncm", patch, w).reshape(n, co)
            else:
                y[:, i, j] = np.einsum("nhwc,hwco->no", patch, w)
    return y.astype(np.float32)


def reference_maxpool(x: F32, k: int, stride: int, padding: str) -> F32:
    n, h, wd, c = x.shape
    if padding == "SAME":
        (pt, pb), (pl, pr) = tf_same_pads(h, k, stride), tf_same_pads(wd, k, stride)
    else:
        pt = pb = pl = pr = 0
    xp = np.pad(x, ((0, 0), (pt, pb), (pl, pr), (0, 0)), constant_values=-np.inf)
    oh = (xp.shape[1] - k) // stride + 1
    ow = (xp.shape[2] - k) // stride + 1
    y = np.empty((n, oh, ow, c), np.float32)
    for i in range(oh):
        for j in range(ow):
            y[:, i, j] = xp[:, i * stride : i * stride + k, j * stride : j * stride + k].max(axis=(1, 2))
    return y


def reference_resize_bilinear(x: F32, oh: int, ow: int, *, align_corners: bool, half_pixel: bool) -> F32:
    """tf.image.resize_bilinear (the legacy op): source coordinate per output pixel, then lerp."""
    n, h, w, c = x.shape

    def src(o: int, size: int, out: int) -> float:
        if align_corners and out > 1:
            return o * (size - 1) / (out - 1)
        scale = size / out
        return (o + 0.5) * scale - 0.5 if half_pixel else o * scale

    y = np.empty((n, oh, ow, c), np.float64)
    for i in range(oh):
        sy = max(src(i, h, oh), 0.0) if half_pixel else src(i, h, oh)
        y0 = min(int(np.floor(sy)), h - 1)
        y1 = min(y0 + 1, h - 1)
        fy = sy - y0
        for j in range(ow):
            sx = max(src(j, w, ow), 0.0) if half_pixel else src(j, w, ow)
            x0 = min(int(np.floor(sx)), w - 1)
            x1 = min(x0 + 1, w - 1)
            fx = sx - x0
            top = x[:, y0, x0] * (1 - fx) + x[:, y0, x1] * fx
            bot = x[:, y1, x0] * (1 - fx) + x[:, y1, x1] * fx
            y[:, i, j] = top * (1 - fy) + bot * fy
    return y.astype(np.float32)


# ---------------------------------------------------------------------------------------------
# torch kernels
# ---------------------------------------------------------------------------------------------


def _torch() -> Any:
    import torch

    return torch


def _nchw(x: Any) -> Any:
    return x.permute(0, 3, 1, 2)


def _nhwc(x: Any) -> Any:
    return x.permute(0, 2, 3, 1)


def _check_nhwc(node: Mapping[str, Any]) -> None:
    fmt = _attr_s(node, "data_format", "NHWC")
    if fmt != "NHWC":
        raise TfjsGraphError(f"{node['name']}: data_format {fmt} is not supported")


def torch_conv2d(
    x: Any, w: Any, stride: int, padding: str, *, depthwise: bool = False, dilation: int = 1
) -> Any:
    """NHWC x, HWIO (or HW,C,M depthwise) w -> NHWC, with TensorFlow's SAME/VALID padding."""
    torch = _torch()
    f = torch.nn.functional
    xc = _nchw(x)
    kh, kw = int(w.shape[0]), int(w.shape[1])
    if padding == "SAME":
        pt, pb = tf_same_pads(int(xc.shape[2]), kh, stride, dilation)
        pl, pr = tf_same_pads(int(xc.shape[3]), kw, stride, dilation)
        if pt or pb or pl or pr:
            xc = f.pad(xc, (pl, pr, pt, pb))
    if depthwise:
        c, m = int(w.shape[2]), int(w.shape[3])
        wt = w.permute(2, 3, 0, 1).reshape(c * m, 1, kh, kw)
        y = f.conv2d(xc, wt, stride=stride, dilation=dilation, groups=c)
    else:
        y = f.conv2d(xc, w.permute(3, 2, 0, 1), stride=stride, dilation=dilation)
    return _nhwc(y)


def torch_maxpool(x: Any, k: int, stride: int, padding: str) -> Any:
    torch = _torch()
    f = torch.nn.functional
    xc = _nchw(x)
    if padding == "SAME":
        pt, pb = tf_same_pads(int(xc.shape[2]), k, stride)
        pl, pr = tf_same_pads(int(xc.shape[3]), k, stride)
        if pt or pb or pl or pr:
            xc = f.pad(xc, (pl, pr, pt, pb), value=float("-inf"))
    return _nhwc(f.max_pool2d(xc, k, stride))


def torch_resize_bilinear(x: Any, oh: int, ow: int, *, align_corners: bool, half_pixel: bool) -> Any:
    """The legacy TF op. half_pixel = torch's align_corners=False; neither = TF's asymmetric mapping,
    done here by explicit gathers."""
    torch = _torch()
    f = torch.nn.functional
    if align_corners:
        return _nhwc(f.interpolate(_nchw(x), size=(oh, ow), mode="bilinear", align_corners=True))
    if half_pixel:
        return _nhwc(f.interpolate(_nchw(x), size=(oh, ow), mode="bilinear", align_corners=False))
    h, w = int(x.shape[1]), int(x.shape[2])
    sy = torch.arange(oh, dtype=torch.float32, device=x.device) * (h / oh)
    sx = torch.arange(ow, dtype=torch.float32, device=x.device) * (w / ow)
    y0 = sy.floor().long().clamp(max=h - 1)
    x0 = sx.floor().long().clamp(max=w - 1)
    y1 = (y0 + 1).clamp(max=h - 1)
    x1 = (x0 + 1).clamp(max=w - 1)
    fy = (sy - y0.float()).view(1, oh, 1, 1)
    fx = (sx - x0.float()).view(1, 1, ow, 1)
    top = x[:, y0][:, :, x0] * (1 - fx) + x[:, y0][:, :, x1] * fx
    bot = x[:, y1][:, :, x0] * (1 - fx) + x[:, y1][:, :, x1] * fx
    return top * (1 - fy) + bot * fy


# ---------------------------------------------------------------------------------------------
# The graph
# ---------------------------------------------------------------------------------------------

SUPPORTED_OPS = frozenset(
    {
        "Const",
        "Placeholder",
        "Identity",
        "Conv2D",
        "_FusedConv2D",
        "DepthwiseConv2dNative",
        "FusedDepthwiseConv2dNative",
        "Add",
        "AddV2",
        "Sub",
        "Mul",
        "RealDiv",
        "Relu",
        "Relu6",
        "LeakyRelu",
        "Sigmoid",
        "Pad",
        "PadV2",
        "Transpose",
        "MaxPool",
        "ConcatV2",
        "Reshape",
        "ResizeBilinear",
        "SplitV",
        "SparseToDense",
        "Mean",
        "Cast",
    }
)


class TfjsGraph:
    """A loaded TF.js graph model; ``run({input: array}, [outputs])`` -> NumPy arrays."""

    def __init__(self, model_json: str | Path, *, device: str = "cpu") -> None:
        path = Path(model_json)
        if not path.is_file():
            raise TfjsGraphError(f"no TF.js model at {path}")
        try:
            spec = json.loads(path.read_text())
            nodes = spec["modelTopology"]["node"]
            manifest = spec["weightsManifest"]
        except (OSError, ValueError, KeyError) as exc:
            raise TfjsGraphError(f"{path}: not a TF.js graph model ({exc})") from exc
        if spec.get("format") != "graph-model":
            raise TfjsGraphError(f"{path}: format {spec.get('format')!r}, need 'graph-model'")
        unsupported = sorted({n["op"] for n in nodes} - SUPPORTED_OPS)
        self.nodes: dict[str, dict[str, Any]] = {n["name"]: n for n in nodes}
        self._unsupported = set(unsupported)
        try:
            weights = load_weights(path.parent, manifest)
        except (OSError, KeyError, ValueError) as exc:
            raise TfjsGraphError(f"{path}: weights unreadable ({exc!r})") from exc
        self.signature: dict[str, Any] = spec.get("signature", {})
        self.device = device
        torch = _torch()
        self._consts: dict[str, Any] = {}
        for name, arr in weights.items():
            t = torch.from_numpy(np.ascontiguousarray(arr))
            self._consts[name] = t.to(device) if arr.dtype == np.float32 else t
        self._ops: dict[str, Callable[[dict[str, Any], list[Any]], Any]] = {}

    def _needed(self, outputs: Sequence[str]) -> list[str]:
        """Topological order of the nodes the outputs depend on."""
        order: list[str] = []
        seen: set[str] = set()
        stack: list[tuple[str, bool]] = [(o.split(":")[0], False) for o in outputs]
        while stack:
            name, done = stack.pop()
            if done:
                order.append(name)
                continue
            if name in seen:
                continue
            seen.add(name)
            if name not in self.nodes:
                raise TfjsGraphError(f"graph has no node {name!r}")
            stack.append((name, True))
            for inp in self.nodes[name].get("input", []):
                if not inp.startswith("^"):
                    stack.append((inp.split(":")[0], False))
        bad = sorted({self.nodes[n]["op"] for n in order} & self._unsupported)
        if bad:
            raise TfjsGraphError(f"unsupported TF ops on the path to {list(outputs)}: {bad}")
        return order

    def run(self, feeds: Mapping[str, Any], outputs: Sequence[str]) -> list[F32]:
        """Evaluate; ``feeds`` maps placeholder names to arrays (NumPy or torch)."""
        torch = _torch()
        vals: dict[str, list[Any]] = {}
        with torch.inference_mode():
            for name in self._needed(outputs):
                node = self.nodes[name]
                if node["op"] == "Placeholder":
                    if name not in feeds:
                        raise TfjsGraphError(f"no value fed for input {name!r}")
                    v = feeds[name]
                    t = v if isinstance(v, torch.Tensor) else torch.from_numpy(np.asarray(v, np.float32))
                    vals[name] = [t.to(self.device)]
                    continue
                if node["op"] == "Const":
                    if name not in self._consts:
                        raise TfjsGraphError(f"constant {name!r} is not in the weights manifest")
                    vals[name] = [self._consts[name]]
                    continue
                args = []
                for inp in node.get("input", []):
                    if inp.startswith("^"):
                        continue
                    base, _, idx = inp.partition(":")
                    args.append(vals[base][int(idx) if idx else 0])
                res = self._eval(node, args)
                vals[name] = res if isinstance(res, list) else [res]
            out = []
            for o in outputs:
                base, _, idx = o.partition(":")
                out.append(vals[base][int(idx) if idx else 0].float().cpu().numpy())
        return out

    # -- ops -------------------------------------------------------------------------------
    def _eval(self, node: dict[str, Any], a: list[Any]) -> Any:
        torch = _torch()
        f = torch.nn.functional
        op = node["op"]
        if op == "Identity":
            return a[0]
        if op in ("Conv2D", "_FusedConv2D", "DepthwiseConv2dNative", "FusedDepthwiseConv2dNative"):
            _check_nhwc(node)
            strides = _attr_list_i(node, "strides") or [1, 1, 1, 1]
            dil = _attr_list_i(node, "dilations") or [1, 1, 1, 1]
            if strides[1] != strides[2] or dil[1] != dil[2]:
                raise TfjsGraphError(f"{node['name']}: anisotropic stride/dilation")
            pad = _attr_s(node, "padding", "VALID")
            if pad not in ("SAME", "VALID"):
                raise TfjsGraphError(f"{node['name']}: padding {pad} is not supported")
            depthwise = "Depthwise" in op
            y = torch_conv2d(a[0], a[1], strides[1], pad, depthwise=depthwise, dilation=dil[1])
            fused = _attr_fused(node) if op.startswith(("_Fused", "Fused")) else []
            for k, fop in enumerate(fused):
                if fop in ("BiasAdd", "Add"):
                    y = y + a[2]
                elif fop == "Relu":
                    y = torch.relu(y)
                elif fop == "Relu6":
                    y = y.clamp(0.0, 6.0)
                elif fop == "LeakyRelu":
                    y = f.leaky_relu(y, _attr_f(node, "leakyrelu_alpha", 0.2))
                elif fop == "Prelu":
                    alpha = a[2 + k] if len(a) > 2 + k else a[-1]
                    y = torch.where(y >= 0, y, y * alpha)
                else:
                    raise TfjsGraphError(f"{node['name']}: fused op {fop} is not supported")
            return y
        if op in ("Add", "AddV2"):
            return a[0] + a[1]
        if op == "Sub":
            return a[0] - a[1]
        if op == "Mul":
            return a[0] * a[1]
        if op == "RealDiv":
            return a[0] / a[1]
        if op == "Relu":
            return torch.relu(a[0])
        if op == "Relu6":
            return a[0].clamp(0.0, 6.0)
        if op == "LeakyRelu":
            return f.leaky_relu(a[0], _attr_f(node, "alpha", 0.2))
        if op == "Sigmoid":
            return torch.sigmoid(a[0])
        if op in ("Pad", "PadV2"):
            pads = a[1].tolist()
            flat: list[int] = []
            for before, after in reversed(pads):
                flat += [int(before), int(after)]
            value = float(a[2].reshape(-1)[0]) if op == "PadV2" else 0.0
            return f.pad(a[0], flat, value=value)
        if op == "Transpose":
            return a[0].permute(*[int(p) for p in a[1].tolist()]).contiguous()
        if op == "MaxPool":
            _check_nhwc(node)
            ks = _attr_list_i(node, "ksize")
            ss = _attr_list_i(node, "strides")
            if ks[1] != ks[2] or ss[1] != ss[2]:
                raise TfjsGraphError(f"{node['name']}: anisotropic pooling")
            return torch_maxpool(a[0], ks[1], ss[1], _attr_s(node, "padding", "VALID"))
        if op == "ConcatV2":
            axis = int(a[-1].reshape(-1)[0])
            return torch.cat(a[:-1], dim=axis)
        if op == "Reshape":
            return a[0].reshape([int(s) for s in a[1].tolist()])
        if op == "ResizeBilinear":
            oh, ow = (int(s) for s in a[1].tolist())
            return torch_resize_bilinear(
                a[0],
                oh,
                ow,
                align_corners=_attr_b(node, "align_corners"),
                half_pixel=_attr_b(node, "half_pixel_centers"),
            )
        if op == "SplitV":
            sizes = [int(s) for s in a[1].tolist()]
            axis = int(a[2].reshape(-1)[0])
            if -1 in sizes:
                total = int(a[0].shape[axis])
                sizes[sizes.index(-1)] = total - (sum(sizes) + 1)
            return list(torch.split(a[0], sizes, dim=axis))
        if op == "SparseToDense":
            idx, shape, values, default = a
            out = torch.full([int(s) for s in shape.reshape(-1).tolist()], default.reshape(-1)[0].item())
            if idx.numel():
                ii = idx.long().reshape(idx.shape[0], -1)
                out[tuple(ii.t())] = values if values.numel() > 1 else values.reshape(-1)[0]
            return out.to(a[0].dtype)
        if op == "Mean":
            axes = [int(x) for x in a[1].reshape(-1).tolist()]
            return a[0].mean(dim=axes, keepdim=_attr_b(node, "keep_dims"))
        if op == "Cast":
            dst = node.get("attr", {}).get("DstT", {}).get("type", "DT_FLOAT")
            return a[0].float() if dst == "DT_FLOAT" else a[0].long()
        raise TfjsGraphError(f"{node['name']}: op {op} is not supported")
