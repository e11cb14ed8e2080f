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


def resolve_device(requested: str = "auto") -> str:
    """``"cpu"`` or ``"cuda"`` for a ``device=`` value.

    Raises:
        ConfigError: a value that is not one of :data:`DEVICES`.
        UserError: ``cuda`` where torch sees no GPU.
    """
    from imitcli.errors import ConfigError, UserError

    if requested not in DEVICES:
        raise ConfigError(f"config error: device={requested!r}: choose one of {', '.join(DEVICES)}")
    if requested == "cpu":
        return "cpu"
    if cuda_available():
        return "cuda"
    if requested == "cuda":
        raise UserError(f"device=cuda: {_why_no_cuda()}; use device=auto or device=cpu")
    return "cpu"


def _why_no_cuda() -> str:
    try:
        import torch
    except ModuleNotFoundError:
        return "torch is not installed here, so nothing runs on a GPU"
    if not torch.version.cuda:
        return f"this torch ({torch.__version__}) is built without CUDA; install a CUDA build of torch"
    return f"torch {torch.__version__} (CUDA {torch.version.cuda}) sees no GPU on this machine"


def use_device(requested: str = "auto") -> str:
    """:func:`resolve_device`, and on a GPU cuDNN kept to deterministic kernels; returns the device."""
    device = resolve_device(requested)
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
