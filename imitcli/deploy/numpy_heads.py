"""The paper's linear heads in numpy: steering tanh(a), throttle sigmoid(b), retrained in closed form.

The torch-free robot (``imitcli deploy --train`` with an ONNX perception) learns with these: the
same input scaling as :class:`~imitcli.learn.policy.Heads` (per-feature mean and one global scale,
fitted on the first training and kept), and the same closed-form ridge of
:mod:`imitcli.learn.ridge_heads` (:class:`~imitcli.learn.ridge_heads.RidgeStats`). In an ONNX
policy file they are a few nodes after the hypervector, with the initializer names torch's export
gives a linear :class:`~imitcli.learn.policy.Heads` (``heads.x_mean``, ``heads.x_scale``,
``heads.steer.0.weight`` ...), so the heads of an exported linear policy read back the same way.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imitcli.errors import UserError
from imitcli.learn.ridge_heads import RidgeStats, normalisation

HEADS = ("steer", "throttle")
FITTED_KEY = "imitcli_heads_fitted"


@dataclass
class NumpyHeads:
    """Two linear heads on a ``size``-long input; untrained: zero weights (steer 0, throttle 0.5).

    With ``memory`` k the input is k + 1 hypervectors side by side (:mod:`imitcli.memory`), and in an
    ONNX graph the k before the frame come in as the graph's ``memory`` input.
    """

    size: int
    memory: int = 0
    memory_stride: int = 1  # frames between the memory's hypervectors (imitcli.memory)
    mean: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    scale: float = 1.0
    weight: np.ndarray = field(default_factory=lambda: np.zeros((2, 0), np.float32))  # (2, D) on normalised rows
    bias: np.ndarray = field(default_factory=lambda: np.zeros(2, np.float32))
    fitted: bool = False
    stats: RidgeStats = field(default_factory=RidgeStats)

    def __post_init__(self) -> None:
        if not len(self.mean):
            self.mean = np.zeros(self.size, np.float32)
        if not self.weight.size:
            self.weight = np.zeros((2, self.size), np.float32)

    def logits(self, X: np.ndarray) -> np.ndarray:
        """Pre-activations ``(N, 2)``: steer = tanh(column 0), throttle = sigmoid(column 1)."""
        z = (np.asarray(X, dtype=np.float32) - self.mean) / np.float32(self.scale)
        return z @ self.weight.T + self.bias

    def act(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hypervectors ``(N, D)`` -> (steer ``(N,)`` in [-1, 1], throttle ``(N,)`` in [0, 1]) float32."""
        out = self.logits(X)
        throttle = 1.0 / (1.0 + np.exp(-out[:, 1]))
        return np.tanh(out[:, 0]).astype(np.float32), throttle.astype(np.float32)

    def fit(self, X: np.ndarray, steer: np.ndarray, throttle: np.ndarray, l2: float) -> None:
        """Retrain both heads on all rows of D by the closed-form ridge (reusing earlier rows' sums)."""
        if not len(X):
            raise ValueError("the heads need at least one row of D")
        if not self.fitted:
            self.mean, self.scale = normalisation(X)
            self.fitted = True
            self.stats.reset()
        W = self.stats.fit(self.mean, self.scale, X, steer, throttle, l2)
        self.weight = W[:-1].T.astype(np.float32)
        self.bias = W[-1].astype(np.float32)

    def input_weights(self, which: str = "steer") -> np.ndarray:
        """Per-feature weight of one head in hypervector units ``(D,)`` (Figs. 12-13)."""
        return (self.weight[HEADS.index(which)] / self.scale).astype(np.float32)

    # ------------------------------------------------------------------------------- in ONNX
    def initializers(self) -> dict[str, np.ndarray]:
        """The heads' tensors under the names torch's export of a linear ``Heads`` gives them."""
        out = {"heads.x_mean": self.mean.astype(np.float32), "heads.x_scale": np.array(self.scale, np.float32)}
        for k, name in enumerate(HEADS):
            out[f"heads.{name}.0.weight"] = self.weight[k : k + 1].astype(np.float32)  # (1, D)
            out[f"heads.{name}.0.bias"] = self.bias[k : k + 1].astype(np.float32)
        return out

    def append_to(self, graph: Any, hypervector: str = "hypervector") -> tuple[str, str]:
        """Add the heads after ``hypervector`` to an ONNX graph (with memory, and the graph input
        ``memory`` beside it); return the names of (steer, throttle)."""
        from onnx import TensorProto, helper, numpy_helper

        for name, value in {**self.initializers(), "heads.squeeze_axes": np.array([1], np.int64)}.items():
            graph.initializer.append(numpy_helper.from_array(value, name))
        nodes = []
        if self.memory:
            width = self.size // (self.memory + 1) * self.memory
            graph.input.append(helper.make_tensor_value_info("memory", TensorProto.FLOAT, ["batch", width]))
            nodes.append(helper.make_node("Concat", [hypervector, "memory"], ["heads.input"], axis=1))
            hypervector = "heads.input"
        nodes += [
            helper.make_node("Sub", [hypervector, "heads.x_mean"], ["heads.centred"]),
            helper.make_node("Div", ["heads.centred", "heads.x_scale"], ["heads.z"]),
        ]
        for name, activation in (("steer", "Tanh"), ("throttle", "Sigmoid")):
            nodes += [
                helper.make_node(
                    "Gemm", ["heads.z", f"heads.{name}.0.weight", f"heads.{name}.0.bias"], [f"heads.{name}.a"], transB=1
                ),
                helper.make_node(activation, [f"heads.{name}.a"], [f"heads.{name}.out"]),
                helper.make_node("Squeeze", [f"heads.{name}.out", "heads.squeeze_axes"], [name]),
            ]
        graph.node.extend(nodes)
        return "steer", "throttle"

    @classmethod
    def from_onnx(cls, model: Any, source: str) -> NumpyHeads:
        """The linear heads of an ONNX policy (written here, or by ``imitcli export`` of a linear policy).

        Raises:
            UserError: heads with hidden layers, or a graph whose head tensors are not named as torch names them.
        """
        from onnx import numpy_helper

        tensors = {t.name: t for t in model.graph.initializer}
        if any(name.startswith(("heads.steer.2.", "heads.throttle.2.")) for name in tensors):
            raise UserError(f"{source} has heads with hidden layers; numpy heads are linear (head=linear)")
        names = ["heads.x_mean", "heads.x_scale", *(f"heads.{h}.0.{p}" for h in HEADS for p in ("weight", "bias"))]
        missing = [n for n in names if n not in tensors]
        if missing:
            raise UserError(f"{source} has no head tensor {missing[0]}; export its .pt again with `imitcli export`")
        arr = {n: numpy_helper.to_array(tensors[n]).astype(np.float32) for n in names}
        meta = {p.key: p.value for p in model.metadata_props}
        mean = arr["heads.x_mean"].reshape(-1)
        head = json.loads(meta.get("imitcli_manifest", "{}")).get("head", {})
        return cls(
            size=len(mean),
            memory=int(head.get("memory", 0)),
            memory_stride=int(head.get("memory_stride", 1)),
            mean=mean,
            scale=float(arr["heads.x_scale"]),
            weight=np.concatenate([arr[f"heads.{h}.0.weight"].reshape(1, -1) for h in HEADS]),
            bias=np.array([float(arr[f"heads.{h}.0.bias"].reshape(-1)[0]) for h in HEADS], np.float32),
            fitted=meta.get(FITTED_KEY, "1") == "1",
        )
