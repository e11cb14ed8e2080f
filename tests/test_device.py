"""device=auto|cpu|cuda: auto is the CPU run where torch sees no GPU; cuda there is one line and exit 2."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from imitcli.device import CPU_PROVIDER, CUDA_PROVIDER, check_requested, onnx_providers, resolve_device
from imitcli.errors import ConfigError, UserError
from imitcli.learn.blocks import load_block
from imitcli.learn.policy import Heads, train_heads
from imitcli.runs import TIMING_COLUMNS

from .conftest import run_cli, smoke_cache

pytestmark = pytest.mark.skipif(torch.cuda.is_available(), reason="these check the machine without a GPU")


def test_auto_is_the_cpu_and_cuda_is_refused_where_torch_sees_no_gpu() -> None:
    assert resolve_device("auto") == resolve_device("cpu") == "cpu"
    with pytest.raises(UserError, match=r"^device=cuda: .*sees no GPU.*; use device=auto or device=cpu$"):
        resolve_device("cuda")
    with pytest.raises(ConfigError, match="device='gpu'"):
        resolve_device("gpu")


def test_the_preflight_checks_device_auto_without_importing_torch() -> None:
    """`imitcli drive` with the autopilot never needs torch, so its device check must not load it
    (2.5 s and 600 MB a call); a bad value is still refused there, and cuda still asks torch."""
    code = (
        "import sys; from imitcli.device import check_requested; check_requested('auto'); check_requested('cpu'); "
        "print('torch' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"
    with pytest.raises(ConfigError, match="device='gpu'"):
        check_requested("gpu")
    with pytest.raises(UserError, match=r"^device=cuda: .*sees no GPU"):
        check_requested("cuda")


def test_onnxruntime_gets_its_cuda_provider_only_where_it_has_one() -> None:
    assert onnx_providers("cpu") == [CPU_PROVIDER]
    has_cuda = CUDA_PROVIDER in ort.get_available_providers()
    assert onnx_providers("cuda") == ([CUDA_PROVIDER, CPU_PROVIDER] if has_cuda else [CPU_PROVIDER])


def test_an_onnx_graph_alone_resolves_by_onnxruntimes_providers() -> None:
    """The torch-free robot: a .onnx policy's device comes from onnxruntime's providers alone."""
    from imitcli.device import resolve_onnx_device

    assert resolve_onnx_device("cpu") == "cpu"
    if CUDA_PROVIDER in ort.get_available_providers():
        assert resolve_onnx_device("auto") == resolve_onnx_device("cuda") == "cuda"
    else:
        assert resolve_onnx_device("auto") == "cpu"
        with pytest.raises(UserError, match=r"^--device cuda: this onnxruntime .* has no CUDA provider; install"):
            resolve_onnx_device("cuda", "--device ")


def test_heads_fitted_through_the_device_path_are_the_cpu_fit_to_the_bit() -> None:
    """train_heads(device="cpu") moves nothing: the same weights as the default call, heads left on the CPU."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(300, 64)).astype(np.float32)
    steer, throttle = np.tanh(X[:, 0]), 1.0 / (1.0 + np.exp(-X[:, 1]))
    fitted = []
    for kwargs in ({}, {"device": "cpu"}):
        heads = Heads(64, seed=3)
        train_heads(heads, X, steer, throttle, seed=3, **kwargs)
        fitted.append(heads.state_dict())
        assert all(t.device.type == "cpu" for t in heads.state_dict().values())
    assert all(torch.equal(fitted[0][k], fitted[1][k]) for k in fitted[0])


@pytest.mark.parametrize("command", ["train", "pretrain", "drive", "evaluate"])
def test_device_cuda_without_a_gpu_is_one_line_exit_2_and_nothing_written(tmp_path: Path, command: str) -> None:
    out, cache, policy = tmp_path / "out", tmp_path / "cache", tmp_path / "pi_1.pt"
    args = {
        "train": ["train", "dagger.iterations=1", f"perception.cache_dir={cache}", f"hydra.run.dir={out}"],
        "pretrain": ["pretrain", f"perception.cache_dir={cache}", f"hydra.run.dir={out}"],
        "drive": ["drive", f"drive.policy={policy}", f"hydra.run.dir={out}"],
        "evaluate": ["evaluate", str(policy), f"evaluate.out={out}"],
    }[command]
    result = run_cli(*args, "device=cuda")
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert lines[0].startswith("error: device=cuda: ") and lines[0].endswith("use device=auto or device=cpu")
    assert not out.exists() and not cache.exists()


def test_device_auto_is_the_device_cpu_run_bit_for_bit(smoke_run: Path, smoke_perception: Path, tmp_path: Path) -> None:
    """The session's smoke run (device=auto) and the same run with device=cpu: the same dataset,
    metrics and policy files."""
    cache = smoke_cache(smoke_perception, tmp_path / "cache")
    cpu = tmp_path / "cpu"
    args = ["+experiment=smoke", f"perception.cache_dir={cache}", f"hydra.run.dir={cpu}", "threads=1", "device=cpu"]
    result = run_cli("train", *args)
    assert result.returncode == 0, result.stderr[-2000:]
    runs = {"auto": smoke_run, "cpu": cpu}
    status = {d: json.loads((runs[d] / "status.json").read_text()) for d in runs}
    assert status["auto"]["device"] == status["cpu"]["device"] == "cpu"
    for i in range(1, 5):
        name = f"policies/pi_{i}.pt"
        assert (runs["auto"] / name).read_bytes() == (runs["cpu"] / name).read_bytes(), name
        a, b = (load_block(runs[d] / "dataset" / f"iter_{i:03d}.npz") for d in ("auto", "cpu"))
        assert np.array_equal(a.hypervectors, b.hypervectors)
    rows = {d: list(csv.DictReader((runs[d] / "metrics.csv").open())) for d in runs}
    assert len(rows["auto"]) == 4
    untimed = [[{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in rows[d]] for d in runs]
    assert untimed[0] == untimed[1]


def test_a_sweep_plans_device_cuda_and_leaves_the_check_to_each_job(tmp_path: Path) -> None:
    """A sweep's jobs may run on a cluster's GPU nodes: planning on this GPU-less machine accepts
    device=cuda (each job checks its own machine when it starts) and writes nothing."""
    from imitcli.commands.sweep import plan

    jobs = plan(["+experiment=smoke", "device=cuda", "seed=0,1", f"hydra.sweep.dir={tmp_path / 'sweep'}"]).jobs
    assert [job.config.device for job in jobs] == ["cuda", "cuda"]
    assert not (tmp_path / "sweep").exists()
