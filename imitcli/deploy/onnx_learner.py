"""The torch-free learner of `imitcli deploy --train`: an ONNX perception and numpy heads.

With ``perception.checkpoint=<perception>.onnx`` (``imitcli export runs/perception_cache/<key>.pt``)
the robot runs Algorithm 1 with numpy, onnxruntime, pyserial, opencv and pygame only: the ONNX
perception turns frames into hypervectors, the :class:`~imitcli.deploy.numpy_heads.NumpyHeads`
act on them and retrain by the closed-form ridge (``head.solver=ridge``). Each policy pi_i is
saved as ``policies/pi_<i>.onnx``: the perception's graph with the heads appended, an imitcli ONNX
policy that ``imitcli deploy --policy``, ``drive`` and ``evaluate`` run as they are.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.config import DeployTrainApp
from imitcli.deploy.numpy_heads import FITTED_KEY, NumpyHeads
from imitcli.deploy.onnx_policy import MANIFEST_KEY, ONNX_FORMAT, OnnxPerception, OnnxPolicy
from imitcli.errors import UserError
from imitcli.learn.mixed_policy import Action
from imitcli.storage import write_bytes

# The perception contract a config states (backbone, pooling, preprocessing); the file must agree.
CONTRACT = ("backbone", "pooling", "input_size", "normalisation", "mean", "std")


def is_onnx_perception(cfg: DeployTrainApp) -> bool:
    """Whether the run's perception is an ONNX file (the torch-free learner)."""
    return bool(cfg.perception.checkpoint) and str(cfg.perception.checkpoint).lower().endswith(".onnx")


def check_contract(manifest: dict[str, Any], cfg: DeployTrainApp, source: str) -> None:
    """Refuse an ONNX perception made for another backbone, pooling, input size or camera, in one line."""
    want = {
        "backbone": cfg.backbone.name,
        "pooling": cfg.pooling.kind,
        "input_size": cfg.backbone.input_size,
        "normalisation": cfg.backbone.normalisation,
        "mean": [float(v) for v in cfg.backbone.mean],
        "std": [float(v) for v in cfg.backbone.std],
    }
    for key in CONTRACT:
        if key in manifest and manifest[key] != want[key]:
            raise UserError(
                f"{source} was made for {key}={manifest[key]!r} but this config has {key}={want[key]!r}; "
                "use the matching config (backbone=..., pooling=...) or export the matching perception"
            )
    shape = [cfg.camera.height, cfg.camera.width]
    if list(manifest.get("frame_shape", shape)) != shape:
        h, w = manifest["frame_shape"]
        raise UserError(
            f"{source} was exported for {h}x{w} frames but the camera gives {shape[0]}x{shape[1]}; "
            f"export it again with --frame-shape {shape[0]}x{shape[1]}"
        )


class NumpyLearner:
    """The learner of Algorithm 1 on the robot without torch: ONNX perception + numpy heads."""

    def __init__(self, perception: OnnxPerception, heads: NumpyHeads, manifest: dict[str, Any], l2: float) -> None:
        self.perception, self.heads, self.manifest, self.l2 = perception, heads, manifest, l2

    @classmethod
    def from_config(cls, cfg: DeployTrainApp) -> NumpyLearner:
        """The run's learner: its ONNX perception (checked against the config), untrained or start-policy heads."""
        if cfg.head.solver != "ridge" or cfg.head.hidden:
            raise UserError(
                f"perception.checkpoint={cfg.perception.checkpoint}: an ONNX perception retrains numpy heads in "
                "closed form; add head=linear head.solver=ridge"
            )
        path = Path(str(cfg.perception.checkpoint)).expanduser()
        perception = OnnxPerception(path, cfg.threads)
        check_contract(perception.manifest, cfg, f"perception {path}")
        manifest = {
            **{k: v for k, v in perception.manifest.items() if k != "frame_shape"},
            "head": {**_head_config(cfg), "solver": "ridge"},
            "frame_shape": [cfg.camera.height, cfg.camera.width],
            "scene": cfg.scene.name,
            "onrobot": True,
        }
        memory, stride = int(cfg.head.memory), int(cfg.head.memory_stride)
        heads = NumpyHeads(perception.hypervector_size * (memory + 1), memory=memory, memory_stride=stride)
        learner = cls(perception, heads, manifest, cfg.head.l2)
        if cfg.onrobot.start_policy:
            learner.load_heads(Path(cfg.onrobot.start_policy))
        return learner

    # --------------------------------------------------------------- what Algorithm 1 asks of it
    @property
    def memory(self) -> int:
        """How many hypervectors before a frame the heads also see (``head.memory``)."""
        return self.heads.memory

    @property
    def memory_stride(self) -> int:
        """Frames between the hypervectors of the heads' memory (``head.memory_stride``)."""
        return self.heads.memory_stride

    def hypervector(self, frame: np.ndarray) -> np.ndarray:
        """One frame -> its hypervector (D,)."""
        return self.perception.features(frame[None])[0]

    def act_hypervector(self, h: np.ndarray) -> Action:
        """A hypervector -> (steer, throttle) of the current heads."""
        s, t = self.heads.act(h[None])
        return float(s[0]), float(t[0])

    def act_hypervectors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hypervectors ``(N, D)`` -> (steer ``(N,)``, throttle ``(N,)``)."""
        return self.heads.act(X)

    def fit(self, X: np.ndarray, steer: np.ndarray, throttle: np.ndarray, seed: int) -> None:
        """Retrain both heads on all of D (closed-form ridge; ``seed`` is unused: nothing is random)."""
        self.heads.fit(X, steer, throttle, self.l2)

    def policy_model(self) -> Any:
        """The current policy as an imitcli ONNX policy: the perception's graph with the heads appended."""
        import onnx

        model = copy.deepcopy(self.perception.model)
        graph = model.graph
        hypervector = next(o for o in graph.output if o.name == "hypervector")
        kept = copy.deepcopy(hypervector)
        self.heads.append_to(graph)
        del graph.output[:]
        for name in ("steer", "throttle"):
            graph.output.append(onnx.helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, ["batch"]))
        graph.output.append(kept)
        del model.metadata_props[:]
        meta = {
            "imitcli_format": ONNX_FORMAT,
            MANIFEST_KEY: json.dumps(self.manifest, sort_keys=True),
            FITTED_KEY: "1" if self.heads.fitted else "0",
        }
        for key, value in meta.items():
            entry = model.metadata_props.add()
            entry.key, entry.value = key, value
        model.doc_string = (
            "imitcli policy (on-robot, numpy heads): uint8 frames (N, H, W, 3) -> steer, throttle, hypervector"
        )
        onnx.checker.check_model(model)
        return model

    def save(self, path: Path) -> None:
        """Write the current policy as ``pi_<i>.onnx`` (atomically)."""
        write_bytes(path, self.policy_model().SerializeToString())

    def load_heads(self, path: Path) -> None:
        """Continue from the heads of an ONNX policy (resume, or ``onrobot.start_policy``).

        Raises:
            UserError: not an ONNX policy, one made on another perception, or heads with hidden layers.
        """
        if path.suffix.lower() != ".onnx":
            raise UserError(f"{path}: with an ONNX perception the start policy is an ONNX policy (imitcli export)")
        policy = OnnxPolicy(path)
        key, mine = policy.manifest.get("perception_key"), self.manifest.get("perception_key")
        if key and mine and key != mine:
            raise UserError(f"policy {path} was made on perception {key[:16]}, this run's is {mine[:16]}")
        heads = NumpyHeads.from_onnx(policy.model, f"policy {path}")
        if heads.size != self.heads.size:
            raise UserError(f"policy {path} has heads for D={heads.size}; this perception gives D={self.heads.size}")
        self.heads = heads


def _head_config(cfg: DeployTrainApp) -> dict[str, Any]:
    import dataclasses

    return dataclasses.asdict(cfg.head)
