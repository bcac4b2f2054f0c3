"""The TF.js graph interpreter: torch kernels against the NumPy references (TensorFlow's padding and
resize rules), and a small hand-built graph model (quantised weights, fused ops) end to end."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
import pytest

from mapper.semantics._tfjs_graph import (
    TfjsGraph,
    TfjsGraphError,
    reference_conv2d,
    reference_maxpool,
    reference_resize_bilinear,
    tf_same_pads,
    torch_conv2d,
    torch_maxpool,
    torch_resize_bilinear,
)

torch = pytest.importorskip("torch")
RNG = np.random.default_rng(7)


def _t(a: np.ndarray) -> object:
    return torch.from_numpy(np.ascontiguousarray(a))


def test_same_padding_puts_the_extra_pixel_after() -> None:
    assert tf_same_pads(7, 3, 2) == (1, 1)
    assert tf_same_pads(8, 3, 2) == (0, 1)  # TensorFlow: total 1, before 0, after 1
    assert tf_same_pads(8, 1, 1) == (0, 0)
    assert tf_same_pads(5, 5, 1, dilation=2) == (4, 4)


@pytest.mark.parametrize(
    ("h", "w", "k", "stride", "padding"),
    [(7, 9, 3, 1, "SAME"), (8, 10, 3, 2, "SAME"), (9, 6, 5, 2, "VALID"), (6, 6, 1, 2, "SAME")],
)
def test_conv2d_matches_reference(h: int, w: int, k: int, stride: int, padding: str) -> None:
    x = RNG.normal(size=(1, h, w, 3)).astype(np.float32)
    f = RNG.normal(size=(k, k, 3, 5)).astype(np.float32)
    got = torch_conv2d(_t(x), _t(f), stride, padding).numpy()
    want = reference_conv2d(x, f, stride, padding)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, atol=1e-4)


@pytest.mark.parametrize(("stride", "mult"), [(1, 1), (2, 2)])
def test_depthwise_conv_matches_reference(stride: int, mult: int) -> None:
    x = RNG.normal(size=(1, 8, 7, 4)).astype(np.float32)
    f = RNG.normal(size=(3, 3, 4, mult)).astype(np.float32)
    got = torch_conv2d(_t(x), _t(f), stride, "SAME", depthwise=True).numpy()
    want = reference_conv2d(x, f, stride, "SAME", depthwise=True)
    np.testing.assert_allclose(got, want, atol=1e-4)


@pytest.mark.parametrize(("k", "stride", "padding"), [(3, 2, "SAME"), (3, 1, "SAME"), (2, 2, "VALID")])
def test_maxpool_matches_reference(k: int, stride: int, padding: str) -> None:
    x = RNG.normal(size=(1, 8, 9, 3)).astype(np.float32)
    np.testing.assert_allclose(
        torch_maxpool(_t(x), k, stride, padding).numpy(), reference_maxpool(x, k, stride, padding)
    )


@pytest.mark.parametrize(("align", "half"), [(False, False), (False, True), (True, False)])
def test_resize_bilinear_matches_reference(align: bool, half: bool) -> None:
    x = RNG.normal(size=(1, 5, 6, 2)).astype(np.float32)
    got = torch_resize_bilinear(_t(x), 10, 12, align_corners=align, half_pixel=half).numpy()
    want = reference_resize_bilinear(x, 10, 12, align_corners=align, half_pixel=half)
    np.testing.assert_allclose(got, want, atol=1e-5)


# ---------------------------------------------------------------------------------------------
# A hand-built graph model
# ---------------------------------------------------------------------------------------------


def _b64(s: str) -> str:
    return base64.b64encode(s.encode()).decode()


def _conv_attr(stride: int, padding: str, fused: list[str] | None = None) -> dict[str, object]:
    a: dict[str, object] = {
        "strides": {"list": {"i": ["1", str(stride), str(stride), "1"]}},
        "padding": {"s": _b64(padding)},
        "data_format": {"s": _b64("NHWC")},
        "dilations": {"list": {"i": ["1", "1", "1", "1"]}},
    }
    if fused:
        a["fused_ops"] = {"list": {"s": [_b64(op) for op in fused]}}
        a["num_args"] = {"i": "1"}
    return a


def _write_model(
    tmp: Path, consts: dict[str, np.ndarray], nodes: list[dict[str, object]], fp16: set[str]
) -> Path:
    blob = b""
    manifest = []
    all_nodes: list[dict[str, object]] = []
    for name, arr in consts.items():
        entry: dict[str, object] = {"name": name, "shape": list(arr.shape)}
        if arr.dtype == np.int32:
            entry["dtype"] = "int32"
            blob += arr.astype("<i4").tobytes()
        elif name in fp16:
            entry["dtype"] = "float32"
            entry["quantization"] = {"dtype": "float16", "original_dtype": "float32"}
            blob += arr.astype("<f2").tobytes()
        else:
            entry["dtype"] = "float32"
            blob += arr.astype("<f4").tobytes()
        manifest.append(entry)
        all_nodes.append({"name": name, "op": "Const", "attr": {}})
    (tmp / "m.bin").write_bytes(blob)
    spec = {
        "format": "graph-model",
        "modelTopology": {"node": all_nodes + nodes},
        "weightsManifest": [{"paths": ["m.bin"], "weights": manifest}],
    }
    p = tmp / "m.json"
    p.write_text(json.dumps(spec))
    return p


def _small_graph(tmp: Path) -> tuple[Path, dict[str, np.ndarray]]:
    c = {
        "w1": RNG.normal(size=(3, 3, 3, 4)).astype(np.float32),
        "w2": RNG.normal(size=(1, 1, 4, 4)).astype(np.float32),
        "b2": RNG.normal(size=(4,)).astype(np.float32),
        "wd": RNG.normal(size=(3, 3, 4, 1)).astype(np.float32),
        "bd": RNG.normal(size=(4,)).astype(np.float32),
        "axis": np.array(3, np.int32),
        "size": np.array([8, 10], np.int32),
        "perm": np.array([0, 3, 1, 2], np.int32),
        "shape": np.array([1, 8, -1], np.int32),
    }
    nodes: list[dict[str, object]] = [
        {"name": "x", "op": "Placeholder", "attr": {}},
        {"name": "c1", "op": "Conv2D", "input": ["x", "w1"], "attr": _conv_attr(1, "SAME")},
        {
            "name": "c2",
            "op": "_FusedConv2D",
            "input": ["c1", "w2", "b2"],
            "attr": _conv_attr(1, "SAME", ["BiasAdd", "Relu6"]),
        },
        {
            "name": "dw",
            "op": "FusedDepthwiseConv2dNative",
            "input": ["c2", "wd", "bd"],
            "attr": _conv_attr(2, "SAME", ["BiasAdd", "Relu"]),
        },
        {
            "name": "mp",
            "op": "MaxPool",
            "input": ["c2"],
            "attr": {"ksize": {"list": {"i": ["1", "3", "3", "1"]}}, **_conv_attr(2, "SAME")},
        },
        {"name": "cat", "op": "ConcatV2", "input": ["dw", "mp", "axis"], "attr": {}},
        {
            "name": "rs",
            "op": "ResizeBilinear",
            "input": ["cat", "size"],
            "attr": {"half_pixel_centers": {"b": True}},
        },
        {"name": "lr", "op": "LeakyRelu", "input": ["rs"], "attr": {"alpha": {"f": 0.1}}},
        {"name": "tr", "op": "Transpose", "input": ["lr", "perm"], "attr": {}},
        {"name": "re", "op": "Reshape", "input": ["tr", "shape"], "attr": {}},
        {"name": "out", "op": "Sigmoid", "input": ["re"], "attr": {}},
        {"name": "dead", "op": "TopKV2", "input": ["x"], "attr": {}},  # not on the output's path
    ]
    c["w1"] = c["w1"].astype(np.float16).astype(np.float32)  # what float16 quantisation keeps
    return _write_model(tmp, c, nodes, fp16={"w1"}), c


def test_small_graph_matches_composed_references(tmp_path: Path) -> None:
    path, c = _small_graph(tmp_path)
    g = TfjsGraph(path)
    x = RNG.normal(size=(1, 7, 9, 3)).astype(np.float32)
    (got,) = g.run({"x": x}, ["out"])
    c1 = reference_conv2d(x, c["w1"], 1, "SAME")
    c2 = np.clip(reference_conv2d(c1, c["w2"], 1, "SAME") + c["b2"], 0, 6)
    dw = np.maximum(reference_conv2d(c2, c["wd"], 2, "SAME", depthwise=True) + c["bd"], 0)
    mp = reference_maxpool(c2, 3, 2, "SAME")
    rs = reference_resize_bilinear(
        np.concatenate([dw, mp], axis=3), 8, 10, align_corners=False, half_pixel=True
    )
    lr = np.where(rs >= 0, rs, 0.1 * rs)
    want = 1 / (1 + np.exp(-lr.transpose(0, 3, 1, 2).reshape(1, 8, -1)))
    assert got.shape == (1, 8, 80)
    np.testing.assert_allclose(got, want, atol=1e-4)


def test_unsupported_op_on_the_path_is_a_typed_error(tmp_path: Path) -> None:
    path, _ = _small_graph(tmp_path)
    g = TfjsGraph(path)
    with pytest.raises(TfjsGraphError, match="TopKV2"):
        g.run({"x": np.zeros((1, 7, 9, 3), np.float32)}, ["dead"])
    with pytest.raises(TfjsGraphError, match="no node"):
        g.run({"x": np.zeros((1, 7, 9, 3), np.float32)}, ["nope"])
    with pytest.raises(TfjsGraphError, match="no value fed"):
        g.run({}, ["out"])


def test_bad_model_files_are_typed_errors(tmp_path: Path) -> None:
    with pytest.raises(TfjsGraphError, match=r"no TF\.js model"):
        TfjsGraph(tmp_path / "missing.json")
    path, _ = _small_graph(tmp_path)
    (tmp_path / "m.bin").write_bytes((tmp_path / "m.bin").read_bytes()[:-8])
    with pytest.raises(TfjsGraphError, match="too short"):
        TfjsGraph(path)
    (tmp_path / "bad.json").write_text('{"format": "layers-model"}')
    with pytest.raises(TfjsGraphError):
        TfjsGraph(tmp_path / "bad.json")
