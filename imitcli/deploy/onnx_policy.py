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

ONNX_FORMAT = "imitcli-policy-onnx/1"
MANIFEST_KEY = "imitcli_manifest"
HINT = "export one with `imitcli export runs/<run>/policies/pi_N.pt --format onnx`"


def _session(model_bytes: bytes, threads: int) -> Any:
    import onnxruntime as ort

    options = ort.SessionOptions()
    if threads > 0:
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
    return ort.InferenceSession(model_bytes, options, providers=["CPUExecutionProvider"])


class OnnxPolicy:
    """An ONNX policy file: uint8 frames -> hypervectors -> (steer, throttle)."""

    def __init__(self, path: str | Path, threads: int = 0) -> None:
        """Read and check ``path``; ``threads`` > 0 caps onnxruntime's threads (0: its default).

        Raises:
            UserError: a missing file, a file that is not ONNX, or an ONNX model that is no imitcli policy.
        """
        self.path = Path(path)
        try:
            import onnx
            import onnxruntime  # noqa: F401
        except ModuleNotFoundError as exc:
            raise UserError(
                f"policy {self.path}: running an ONNX policy needs {exc.name}; pip install 'imitcli[robot]'"
            ) from None
        if not self.path.is_file():
            raise UserError(f"policy {self.path} not found; {HINT}")
        try:
            model = onnx.load(str(self.path))
        except Exception as exc:  # truncated, not protobuf, not ONNX: one line, whatever onnx raised
            raise UserError(f"cannot read ONNX policy {self.path} ({type(exc).__name__}); {HINT}") from None
        meta = {p.key: p.value for p in model.metadata_props}
        if meta.get("imitcli_format") != ONNX_FORMAT or MANIFEST_KEY not in meta:
            raise UserError(f"{self.path} is an ONNX model but not an imitcli policy (no imitcli manifest); {HINT}")
        self.manifest: dict[str, Any] = json.loads(meta[MANIFEST_KEY])
        outputs = [o.name for o in model.graph.output]
        if outputs != ["steer", "throttle", "hypervector"] or [i.name for i in model.graph.input] != ["frames"]:
            raise UserError(f"ONNX policy {self.path} has inputs/outputs other than an imitcli policy's; {HINT}")
        try:
            self.session = _session(model.SerializeToString(), threads)
            heads = onnx.utils.Extractor(model).extract_model(["hypervector"], ["steer", "throttle"])
            self.heads_session = _session(heads.SerializeToString(), threads)
        except Exception as exc:  # onnxruntime refuses the graph (e.g. a damaged initializer)
            reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
            raise UserError(f"onnxruntime cannot run ONNX policy {self.path} ({reason}); {HINT}") from None
        self.hypervector_size = int(self.manifest["hypervector_size"])

    def _check_frames(self, frames: np.ndarray) -> None:
        shape = self.manifest.get("frame_shape")
        got = list(frames.shape[-3:-1])
        if shape and got != list(shape):
            raise UserError(f"frames are {got[0]}x{got[1]}; this policy was trained on {shape[0]}x{shape[1]}")
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
            raise ValueError(f"frames must be uint8 (N, H, W, 3), got {frames.dtype} {frames.shape}")

    def run(self, frames: np.ndarray, batch_size: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """uint8 frames ``(N, H, W, 3)`` -> (steer ``(N,)``, throttle ``(N,)``, hypervectors ``(N, D)``)."""
        frames = np.asarray(frames)
        if frames.ndim == 3:
            frames = frames[None]
        self._check_frames(frames)
        parts = [
            self.session.run(None, {"frames": frames[i : i + batch_size]}) for i in range(0, len(frames), batch_size)
        ]
        if not parts:
            return np.zeros(0, np.float32), np.zeros(0, np.float32), np.zeros((0, self.hypervector_size), np.float32)
        s, t, h = (np.concatenate([p[k] for p in parts]).astype(np.float32, copy=False) for k in range(3))
        return s, t, h

    def features(self, frames: np.ndarray) -> np.ndarray:
        """uint8 frames ``(N, H, W, 3)`` -> hypervectors ``(N, D)`` float32."""
        return self.run(frames)[2]

    def act_hypervectors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hypervectors ``(N, D)`` -> (steer ``(N,)``, throttle ``(N,)``) float32."""
        s, t = self.heads_session.run(None, {"hypervector": np.asarray(X, dtype=np.float32)})
        return s.astype(np.float32, copy=False), t.astype(np.float32, copy=False)

    def act_batch(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """uint8 frames ``(N, H, W, 3)`` -> (steer ``(N,)``, throttle ``(N,)``)."""
        s, t, _ = self.run(frames)
        return s, t

    def act(self, frame: np.ndarray) -> tuple[float, float]:
        """One uint8 RGB frame ``(H, W, 3)`` -> (steer in [-1, 1], throttle in [0, 1])."""
        s, t = self.act_batch(np.asarray(frame)[None])
        return float(s[0]), float(t[0])
