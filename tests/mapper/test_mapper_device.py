"""Device selection (``--device``): plans for probed machines, and the fail-fast path on this CPU machine."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mapper import ConfigError, load_preset
from mapper._device import DeviceProbe, probe_devices, select_device

GPU = DeviceProbe(
    torch_version="2.13.0+cu128", torch_cuda_build="12.8", cuda_devices=1, cuda_name="H100",
    gsplat="1.5.3", open3d_cuda=True,
)  # fmt: skip
CPU_WHEEL = DeviceProbe(torch_version="2.13.0+cpu", torch_cuda_build=None, gsplat_error="ModuleNotFoundError")
ROOT = Path(__file__).resolve().parents[2]


def test_cuda_plan_on_a_full_gpu_machine() -> None:
    p = select_device("cuda", GPU)
    assert (p.torch_device, p.rasterizer, p.fusion_device) == ("cuda", "gsplat", "CUDA:0")
    assert p.notes == ()
    cfg = load_preset("icl", p.overrides())
    assert cfg.gaussians.rasterizer == "gsplat" and cfg.fusion.device == "CUDA:0"
    assert select_device("auto", GPU).torch_device == "cuda"


def test_cuda_without_open3d_cuda_fuses_on_the_cpu_and_says_so() -> None:
    p = select_device("cuda", GPU.model_copy(update={"open3d_cuda": False}))
    assert (p.torch_device, p.rasterizer, p.fusion_device) == ("cuda", "gsplat", "CPU:0")
    assert "Open3D" in p.notes[0]


@pytest.mark.parametrize(
    ("probe", "says"),
    [
        (CPU_WHEEL, "CPU build"),
        (GPU.model_copy(update={"cuda_devices": 0}), "sees no CUDA device"),
        (GPU.model_copy(update={"gsplat": None, "gsplat_error": "ImportError: libcudart"}), "libcudart"),
    ],
)
def test_cuda_request_fails_fast_naming_what_is_missing(probe: DeviceProbe, says: str) -> None:
    with pytest.raises(ConfigError, match=says) as e:
        select_device("cuda", probe)
    assert e.value.field == "device"
    auto = select_device("auto", probe)  # auto falls back and says why
    assert (auto.torch_device, auto.rasterizer, auto.fusion_device) == ("cpu", "tiled", "CPU:0")
    assert says in auto.notes[0]


def test_cpu_and_unknown_requests() -> None:
    assert select_device("cpu", GPU).torch_device == "cpu"
    with pytest.raises(ConfigError, match="unknown device"):
        select_device("tpu", GPU)


def test_this_machine_and_the_cli_fail_fast_without_cuda(tmp_path: Path) -> None:
    probe = probe_devices()
    if probe.cuda_devices:
        pytest.skip("this machine has CUDA")
    assert select_device("auto").torch_device == "cpu"
    r = subprocess.run(
        [sys.executable, "-m", "server.cli", "map", "synthetic", "--device", "cuda", "--out", str(tmp_path)],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "cuda requested but no CUDA device" in r.stderr and "bench/gpu.sh" in r.stderr
    assert not (tmp_path / "metrics.json").exists()  # nothing ran


@pytest.mark.parametrize("smi", ["missing", "lists no device"])
def test_gpu_script_stops_before_installing_anything_without_a_gpu(tmp_path: Path, smi: str) -> None:
    """bench/gpu.sh on a machine whose nvidia-smi is absent or lists no GPU: exit 2 with a message, no venv
    made, nothing written to OUT (whatever this machine has: the PATH holds only a fake nvidia-smi)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("bash", "dirname", "mkdir", "date"):
        path = shutil.which(tool)
        assert path is not None
        (bin_dir / tool).symlink_to(path)
    if smi == "lists no device":
        fake = bin_dir / "nvidia-smi"
        fake.write_text("#!/bin/sh\necho 'No devices were found' >&2\nexit 6\n")
        fake.chmod(0o755)
    env = {"PATH": str(bin_dir), "VENV": str(tmp_path / "venv"), "OUT": str(tmp_path / "out")}
    r = subprocess.run(
        ["bash", str(ROOT / "bench" / "gpu.sh")], capture_output=True, text=True, env=env, timeout=60
    )
    assert r.returncode == 2, r.stderr
    assert "no NVIDIA GPU on this machine" in r.stderr and "nothing installed or run" in r.stderr
    assert not (tmp_path / "venv").exists() and not (tmp_path / "out").exists()
