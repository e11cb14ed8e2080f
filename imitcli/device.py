"""Where the networks run: ``device=auto|cpu|cuda``, one rule for every command.

- ``cpu``: the CPU always. Runs repeat bit for bit (the records and the shipped perception are made so).
- ``cuda``: torch's first CUDA GPU; where torch sees none, the command is refused in one line
  before it writes anything.
- ``auto`` (the default): ``cuda`` where torch sees a GPU, else ``cpu``. On a machine without one
  it is ``cpu``, so the run is the one ``device=cpu`` gives.

On the device: pretraining's network (its epochs, the BatchNorm re-estimation, the report's
hypervectors), the frozen CNN of rollouts, evaluation and ``drive``, and the fitting of the heads.
On the CPU wherever the device is: the renders and the world, preprocessing the frames, and the
heads' acting (a handful of rows through 4,114 parameters; moving them would cost more). An exported
graph in onnxruntime runs on its CUDA provider where the installed onnxruntime has one
(``onnxruntime-gpu``), else on its CPU provider.

What a GPU changes: the speed, and the last bits. cuDNN is kept to its deterministic kernels, so a
run repeats on the same GPU, driver and library versions, but other kernels than the CPU's sum in
another order, so its hypervectors, heads and AEF differ from a CPU run's in the last digits. The
perception found by its content key (shipped or cached) is the same file on either device; one
pretrained on a GPU records ``device`` in its provenance (``imitcli describe`` shows it).
"""

from __future__ import annotations

DEVICES = ("auto", "cpu", "cuda")
CUDA_PROVIDER = "CUDAExecutionProvider"
CPU_PROVIDER = "CPUExecutionProvider"


def cuda_available() -> bool:
    """Whether torch is installed and sees a CUDA GPU (False on the torch-free robot install)."""
    try:
        import torch
    except ModuleNotFoundError:
        return False
    return bool(torch.cuda.is_available())


def resolve_device(requested: str = "auto", flag: str = "device=") -> str:
    """``"cpu"`` or ``"cuda"`` for a ``device=`` value (``flag`` spells the option in messages:
    ``"--device "`` for ``deploy``).

    Raises:
        ConfigError: a value that is not one of :data:`DEVICES`.
        UserError: ``cuda`` where torch sees no GPU.
    """
    _check_choice(requested, flag)
    if requested == "cpu":
        return "cpu"
    if cuda_available():
        return "cuda"
    if requested == "cuda":
        _refuse(flag, _why_no_cuda())
    return "cpu"


def check_requested(requested: str, flag: str = "device=") -> None:
    """Refuse a ``device=`` value that cannot run here (not one of :data:`DEVICES`, or ``cuda`` where
    torch sees no GPU), importing torch only for ``cuda``: ``auto`` always runs, on what it finds."""
    if requested == "cuda":
        resolve_device(requested, flag)
    else:
        _check_choice(requested, flag)


def resolve_onnx_device(requested: str = "auto", flag: str = "device=") -> str:
    """:func:`resolve_device` for a graph that onnxruntime runs alone (the torch-free robot): ``cuda``
    where the installed onnxruntime has its CUDA provider; torch is not imported."""
    _check_choice(requested, flag)
    if requested == "cpu":
        return "cpu"
    import onnxruntime as ort

    if CUDA_PROVIDER in ort.get_available_providers():
        return "cuda"
    if requested == "cuda":
        _refuse(flag, f"this onnxruntime ({ort.__version__}) has no CUDA provider; install onnxruntime-gpu")
    return "cpu"


def _check_choice(requested: str, flag: str) -> None:
    from imitcli.errors import ConfigError

    if requested not in DEVICES:
        raise ConfigError(f"config error: {flag}{requested!r}: choose one of {', '.join(DEVICES)}")


def _refuse(flag: str, why: str) -> None:
    from imitcli.errors import UserError

    raise UserError(f"{flag}cuda: {why}; use {flag}auto or {flag}cpu")


def _why_no_cuda() -> str:
    try:
        import torch
    except ModuleNotFoundError:
        return "torch is not installed here, so nothing runs on a GPU"
    if not torch.version.cuda:
        return f"this torch ({torch.__version__}) is built without CUDA; install a CUDA build of torch"
    return f"torch {torch.__version__} (CUDA {torch.version.cuda}) sees no GPU on this machine"


def use_device(requested: str = "auto", flag: str = "device=") -> str:
    """:func:`resolve_device`, and on a GPU cuDNN kept to deterministic kernels; returns the device."""
    device = resolve_device(requested, flag)
    if device == "cuda":
        import torch

        torch.backends.cudnn.deterministic = True
        torch.backends.cudnn.benchmark = False
    return device


def onnx_providers(device: str) -> list[str]:
    """onnxruntime's execution providers for a resolved device: CUDA first where it has one, then the CPU."""
    if device == "cuda":
        import onnxruntime as ort

        if CUDA_PROVIDER in ort.get_available_providers():
            return [CUDA_PROVIDER, CPU_PROVIDER]
    return [CPU_PROVIDER]


def describe_device(device: str) -> str:
    """A short name of a resolved device for logs and status files: ``cpu`` or ``cuda (<GPU name>)``."""
    if device != "cuda":
        return "cpu"
    import torch

    return f"cuda ({torch.cuda.get_device_name(0)})"
