"""Policies load by file type: ``.onnx`` through onnxruntime (no torch), anything else as a torch ``Agent``.

:func:`load_policy` is what ``deploy``, ``drive`` and ``evaluate`` call; torch is imported only for a
torch policy, so ``imitcli deploy --policy pi.onnx`` runs on a robot without it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from imitcli.memory import memory_stride
from imitcli.threads import choose_threads

if TYPE_CHECKING:
    from imitcli.learn.mixed_policy import Action


class Policy(Protocol):
    """What acting needs of a policy (an :class:`~imitcli.learn.policy.Agent` or an ONNX policy)."""

    manifest: dict[str, Any]

    @property
    def memory(self) -> int:
        """Hypervectors before a frame that the heads also see (:mod:`imitcli.memory`)."""
        ...

    def features(self, frames: np.ndarray) -> np.ndarray: ...
    def act_hypervectors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...
    def act(self, frame: np.ndarray) -> tuple[float, float]: ...


def is_onnx(path: str | Path) -> bool:
    """Whether ``path`` names an ONNX policy (by its suffix)."""
    return Path(path).suffix.lower() == ".onnx"


def load_policy(path: str | Path, threads: int = 0, runtime: str = "torch", device: str = "cpu") -> Policy:
    """The policy in ``path``: an :class:`~imitcli.deploy.onnx_policy.OnnxPolicy` for ``.onnx``, else an Agent.

    Its CNN runs on ``threads`` threads (onnxruntime's or torch's), or, with 0, on the cores that are
    free now (:func:`imitcli.threads.choose_threads`). With ``runtime="onnx"`` an Agent's frozen
    perception runs as its exported graph in onnxruntime (the graph ``deploy`` runs), its heads in torch.
    ``device`` is a resolved device (:func:`imitcli.device.resolve_device`): where the CNN runs.

    Raises:
        UserError: a missing, damaged or foreign file, in one line.
    """
    if is_onnx(path):
        from imitcli.deploy.onnx_policy import OnnxPolicy

        return OnnxPolicy(path, threads=choose_threads(threads), device=device)
    from imitcli.learn.policy import Agent
    from imitcli.threads import apply_threads

    apply_threads(threads)
    agent = Agent.load(path)
    if runtime == "onnx":
        agent.run_perception_in_onnx(choose_threads(threads), device)
    else:
        agent.to(device)
    return agent


class PolicyLearner:
    """A fixed policy as the learner of an evaluation rollout (hypervector, then action; no retraining)."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    @property
    def memory(self) -> int:
        """The policy's heads' memory."""
        return int(self.policy.memory)

    @property
    def memory_stride(self) -> int:
        """Frames between the hypervectors of the heads' memory (``head.memory_stride``)."""
        return memory_stride(self.policy)

    def hypervector(self, frame: np.ndarray) -> np.ndarray:
        """One frame -> its hypervector (D,)."""
        return self.policy.features(frame[None])[0]

    def act_hypervector(self, h: np.ndarray) -> Action:
        """A hypervector -> (steer, throttle)."""
        s, t = self.policy.act_hypervectors(h[None])
        return float(s[0]), float(t[0])

    def hypervectors(self, frames: np.ndarray) -> np.ndarray:
        """Frames (N, H, W, 3) -> hypervectors (N, D), one call."""
        return self.policy.features(frames)

    def act_hypervectors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hypervectors (N, D) -> (steer (N,), throttle (N,))."""
        return self.policy.act_hypervectors(X)
