"""An exported policy (``imitcli export --format onnx``) run by onnxruntime, without torch.

:class:`OnnxPolicy` offers what the deploy loop, ``drive`` and ``evaluate`` ask of a policy
(``manifest``, ``features``, ``act_hypervectors``, ``act_batch``, ``act``), as
:class:`~imitcli.learn.policy.Agent` does. The whole graph gives the hypervector; the heads alone
(the part of the same graph from ``hypervector`` to ``steer`` and ``throttle``, cut out with
``onnx.utils.Extractor``) act on given hypervectors. Nothing here imports torch, so the robot needs
only numpy, onnx and onnxruntime (``pip install imitcli[robot]``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.errors import UserError
from imitcli.memory import Recall, stacked

ONNX_FORMAT = "imitcli-policy-onnx/1"
PERCEPTION_FORMAT = "imitcli-perception-onnx/1"  # frames -> hypervector only (the torch-free `deploy --train`)
MANIFEST_KEY = "imitcli_manifest"
HINT = "export one with `imitcli export runs/<run>/policies/pi_N.pt --format onnx`"
PERCEPTION_HINT = "export one with `imitcli export runs/perception_cache/<backbone>-<key>.pt --format onnx`"


def session(model_bytes: bytes, threads: int, spin: bool = True, device: str = "cpu") -> Any:
    """An onnxruntime session on ``threads`` CPU threads (0: its default). ``spin=False``: its idle
    threads sleep instead of spinning, for a session that shares the cores with other processes
    (the world processes that render beside train's CNN). ``device="cuda"``: on onnxruntime's CUDA
    provider where the installed onnxruntime has one (:func:`imitcli.device.onnx_providers`)."""
    import onnxruntime as ort

    from imitcli.device import onnx_providers

    options = ort.SessionOptions()
    if threads > 0:
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
    if not spin:
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(model_bytes, options, providers=onnx_providers(device))


def read_model(path: Path, fmt: str, what: str, hint: str) -> tuple[Any, dict[str, Any]]:
    """(the ONNX model in ``path``, its imitcli manifest), for an imitcli ONNX file of format ``fmt``.

    Raises:
        UserError: onnx or onnxruntime missing, a missing file, a file that is not ONNX, or an ONNX
            model of another kind (``what`` names the kind wanted, ``hint`` how to make one).
    """
    try:
        import onnx
        import onnxruntime  # noqa: F401
    except ModuleNotFoundError as exc:
        raise UserError(f"{what} {path}: running ONNX needs {exc.name}; pip install 'imitcli[robot]'") from None
    if not path.is_file():
        raise UserError(f"{what} {path} not found; {hint}")
    try:
        model = onnx.load(str(path))
    except Exception as exc:  # truncated, not protobuf, not ONNX: one line, whatever onnx raised
        raise UserError(f"cannot read ONNX {what} {path} ({type(exc).__name__}); {hint}") from None
    meta = {p.key: p.value for p in model.metadata_props}
    found = meta.get("imitcli_format")
    if found != fmt or MANIFEST_KEY not in meta:
        kinds = {ONNX_FORMAT: "an imitcli policy", PERCEPTION_FORMAT: "an imitcli perception (hypervector only)"}
        got = f"it is {kinds[found]}" if found in kinds else "no imitcli manifest"
        raise UserError(f"{path} is an ONNX model but not an imitcli {what} ({got}); {hint}")
    return model, json.loads(meta[MANIFEST_KEY])


def check_frames(manifest: dict[str, Any], frames: np.ndarray) -> None:
    """Refuse frames of another size than the file was exported for, or not uint8 ``(N, H, W, 3)``."""
    shape = manifest.get("frame_shape")
    got = list(frames.shape[-3:-1])
    if shape and got != list(shape):
        raise UserError(f"frames are {got[0]}x{got[1]}; this policy was trained on {shape[0]}x{shape[1]}")
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be uint8 (N, H, W, 3), got {frames.dtype} {frames.shape}")


def sessions(
    model: Any, path: Path, hint: str, threads: int, *cuts: tuple[list[str], list[str]], device: str = "cpu"
) -> list[Any]:
    """An onnxruntime session of ``model`` (on ``device``), and one of each sub-graph ``(inputs,
    outputs)`` in ``cuts`` (on the CPU: the heads act on a few rows).

    Raises:
        UserError: onnxruntime refuses the graph (e.g. a damaged initializer).
    """
    import onnx

    try:
        out = [session(model.SerializeToString(), threads, device=device)]
        for inputs, outputs in cuts:
            part = onnx.utils.Extractor(model).extract_model(inputs, outputs)
            out.append(session(part.SerializeToString(), threads))
    except Exception as exc:
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
        raise UserError(f"onnxruntime cannot run ONNX file {path} ({reason}); {hint}") from None
    return out


class OnnxPerception:
    """An ONNX perception (``imitcli export PERCEPTION.pt --format onnx``): uint8 frames -> hypervectors."""

    def __init__(self, path: str | Path, threads: int = 0) -> None:
        """Read and check ``path``; ``threads`` > 0 caps onnxruntime's threads (0: its default).

        Raises:
            UserError: a missing or damaged file, or an ONNX model that is no imitcli perception.
        """
        self.path = Path(path).expanduser()
        self.model, self.manifest = read_model(self.path, PERCEPTION_FORMAT, "perception", PERCEPTION_HINT)
        if [o.name for o in self.model.graph.output] != ["hypervector"]:
            raise UserError(f"ONNX perception {self.path} has outputs other than one hypervector; {PERCEPTION_HINT}")
        (self.session,) = sessions(self.model, self.path, PERCEPTION_HINT, threads)
        self.hypervector_size = int(self.manifest["hypervector_size"])

    def features(self, frames: np.ndarray, batch_size: int = 64) -> np.ndarray:
        """uint8 frames ``(N, H, W, 3)`` -> hypervectors ``(N, D)`` float32."""
        frames = np.asarray(frames)
        check_frames(self.manifest, frames)
        parts = [
            self.session.run(None, {"frames": frames[i : i + batch_size]})[0] for i in range(0, len(frames), batch_size)
        ]
        if not parts:
            return np.zeros((0, self.hypervector_size), np.float32)
        return np.concatenate(parts).astype(np.float32, copy=False)


class OnnxPolicy:
    """An ONNX policy file: uint8 frames -> hypervectors -> (steer, throttle)."""

    def __init__(self, path: str | Path, threads: int = 0, device: str = "cpu") -> None:
        """Read and check ``path``; ``threads`` > 0 caps onnxruntime's threads (0: its default);
        ``device="cuda"``: the graph on onnxruntime's CUDA provider where it has one.

        Raises:
            UserError: a missing file, a file that is not ONNX, or an ONNX model that is no imitcli policy.
        """
        self.path = Path(path)
        self.model, self.manifest = read_model(self.path, ONNX_FORMAT, "policy", HINT)
        self.memory = int(self.manifest.get("head", {}).get("memory", 0))
        self.memory_stride = int(self.manifest.get("head", {}).get("memory_stride", 1))
        inputs = ["frames", "memory"] if self.memory else ["frames"]
        outputs = [o.name for o in self.model.graph.output]
        if outputs != ["steer", "throttle", "hypervector"] or [i.name for i in self.model.graph.input] != inputs:
            raise UserError(f"ONNX policy {self.path} has inputs/outputs other than an imitcli policy's; {HINT}")
        self.session, self.heads_session = sessions(
            self.model, self.path, HINT, threads, (["hypervector", *inputs[1:]], ["steer", "throttle"]), device=device
        )
        self.hypervector_size = int(self.manifest["hypervector_size"])
        self.recall = Recall(self.memory, self.memory_stride)

    def run(
        self, frames: np.ndarray, memory: np.ndarray | None = None, batch_size: int = 64
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """uint8 frames ``(N, H, W, 3)`` (and with memory their ``memory`` rows ``(N, k D)``; zeros when
        None, which leaves the hypervectors right) -> (steer ``(N,)``, throttle ``(N,)``, hypervectors ``(N, D)``)."""
        frames = np.asarray(frames)
        if frames.ndim == 3:
            frames = frames[None]
        check_frames(self.manifest, frames)
        if self.memory and memory is None:
            memory = np.zeros((len(frames), self.memory * self.hypervector_size), np.float32)
        parts = []
        for i in range(0, len(frames), batch_size):
            feed = {"frames": frames[i : i + batch_size]}
            if memory is not None:
                feed["memory"] = np.asarray(memory[i : i + batch_size], dtype=np.float32)
            parts.append(self.session.run(None, feed))
        if not parts:
            return np.zeros(0, np.float32), np.zeros(0, np.float32), np.zeros((0, self.hypervector_size), np.float32)
        s, t, h = (np.concatenate([p[k] for p in parts]).astype(np.float32, copy=False) for k in range(3))
        return s, t, h

    def features(self, frames: np.ndarray) -> np.ndarray:
        """uint8 frames ``(N, H, W, 3)`` -> hypervectors ``(N, D)`` float32."""
        return self.run(frames)[2]

    def act_hypervectors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heads' inputs ``(N, (memory + 1) D)`` -> (steer ``(N,)``, throttle ``(N,)``) float32."""
        X = np.asarray(X, dtype=np.float32)
        feed = {"hypervector": X[:, : self.hypervector_size]}
        if self.memory:
            feed["memory"] = X[:, self.hypervector_size :]
        s, t = self.heads_session.run(None, feed)
        return s.astype(np.float32, copy=False), t.astype(np.float32, copy=False)

    def act_batch(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """uint8 frames ``(N, H, W, 3)`` -> (steer ``(N,)``, throttle ``(N,)``): independent frames, or with
        memory the consecutive frames of one episode from its start."""
        if self.memory:
            return self.act_hypervectors(stacked(self.features(frames), self.memory, self.memory_stride))
        s, t, _ = self.run(frames)
        return s, t

    def reset(self) -> None:
        """Start a new stream of frames for :meth:`act` (an episode)."""
        self.recall.reset()

    def act(self, frame: np.ndarray) -> tuple[float, float]:
        """The next uint8 RGB frame ``(H, W, 3)`` of a stream -> (steer in [-1, 1], throttle in [0, 1])."""
        if self.memory:
            x = self.recall.push(self.features(np.asarray(frame)[None])[0])
            s, t = self.act_hypervectors(x[None])
        else:
            s, t = self.act_batch(np.asarray(frame)[None])
        return float(s[0]), float(t[0])
