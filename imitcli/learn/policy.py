"""The learning module: two heads on the hypervector, and the Agent (perception + heads).

Only the heads learn online (Algorithm 1 retrains them on the aggregated dataset D); the
perception module is frozen. A saved policy is one file holding the perception weights, the head
weights and a manifest of the input contract (backbone, pooling, input size, normalisation,
hypervector size, perception key); loading refuses a file whose manifest does not match.
"""

from __future__ import annotations

import collections
import io
import json
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from imitcli.config import HeadConfig
from imitcli.errors import UserError
from imitcli.learn.eager import without_dynamo
from imitcli.memory import Recall, stacked
from imitcli.perception.checkpoint import check_manifest, damaged_file, read_manifest, read_payload
from imitcli.perception.model import Perception, perception_from_manifest
from imitcli.storage import write_bytes

__all__ = ["Agent", "HeadTrainStats", "Heads", "check_manifest", "head_weight_image", "train_heads"]

POLICY_FORMAT = "imitcli-policy/1"


def hidden_sizes(head: HeadConfig, hypervector_size: int) -> list[int]:
    """The hidden sizes of ``head`` for this hypervector (given for 1024, scaled when asked)."""
    if not head.scale_hidden:
        return list(head.hidden)
    return [max(1, round(h * hypervector_size / 1024)) for h in head.hidden]


def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Heads(nn.Module):
    """Steering head (tanh, [-1, 1]) and throttle/safety head (sigmoid, [0, 1]) on one hypervector.

    Inputs are centred per feature and divided by one global scale, both fitted on the first
    training and kept for warm starts, so head weights stay comparable across features (Figs. 12-13).
    """

    x_mean: torch.Tensor
    x_scale: torch.Tensor
    fitted: torch.Tensor

    def __init__(self, hypervector_size: int, layout: HeadConfig | None = None, seed: int = 0) -> None:
        super().__init__()
        self.config = layout or HeadConfig()
        self.hypervector_size = int(hypervector_size)
        self.memory, self.memory_stride = int(self.config.memory), int(self.config.memory_stride)
        # With memory k the heads read k + 1 hypervectors side by side (imitcli.memory).
        self.input_size = self.hypervector_size * (self.memory + 1)
        self.hidden = hidden_sizes(self.config, self.hypervector_size)
        sizes = [self.input_size, *self.hidden, 1]
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.steer = _mlp(sizes)
            self.throttle = _mlp(sizes)
        self.register_buffer("x_mean", torch.zeros(self.input_size))
        self.register_buffer("x_scale", torch.ones(()))
        self.register_buffer("fitted", torch.zeros((), dtype=torch.bool))

    @property
    def trainable_parameters(self) -> int:
        """Number of trained weights of both heads (about 2050 for the linear pair on 1024)."""
        return sum(p.numel() for p in self.parameters())

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        """Centre and scale hypervectors as the heads expect."""
        return (x - self.x_mean) / self.x_scale

    def logits(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Pre-activations ``(a, b)``: steer = tanh(a), throttle = sigmoid(b)."""
        z = self.normalise(x)
        return self.steer(z).squeeze(-1), self.throttle(z).squeeze(-1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Heads' inputs ``(N, (memory + 1) D)`` -> steer ``(N,)`` in [-1, 1], throttle ``(N,)`` in [0, 1]."""
        a, b = self.logits(x)
        return torch.tanh(a), torch.sigmoid(b)

    def input_weights(self, which: str = "steer") -> np.ndarray:
        """Per-feature weight of one head, in hypervector units, shape ``(D,)``.

        For the linear layout these are the weights themselves; with hidden layers it is the product
        of the layer matrices (the network with its ReLUs taken as identities). With memory, the
        weights on the current frame's hypervector (the first D inputs).
        """
        head = self.steer if which == "steer" else self.throttle
        mats = [m.weight.detach() for m in _linears(head)]
        w = mats[-1]
        for m in reversed(mats[:-1]):
            w = w @ m
        return (w[0, : self.hypervector_size] / self.x_scale).numpy().astype(np.float32)


@dataclass
class HeadTrainStats:
    """What :func:`train_heads` did."""

    rows: int
    seconds: float
    iterations: int
    loss_steer: float
    loss_throttle: float
    mae_steer: float
    mae_throttle: float


def _linears(head: nn.Sequential) -> list[nn.Linear]:
    return [m for m in head if isinstance(m, nn.Linear)]


def _penalty(head: nn.Sequential) -> torch.Tensor:
    layers = _linears(head)
    return sum((m.weight.pow(2).sum() for m in layers), torch.zeros((), device=layers[0].weight.device))


def _pre_activations(heads: Heads, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pre-activations of both heads on raw hypervectors ``x``."""
    if len(heads.steer) == 1 and len(heads.throttle) == 1:
        # Linear pair: fold the input scaling into the weights and read D once for both heads;
        # the fit is memory-bound, so not materialising normalised rows halves its time.
        steer, throttle = _linears(heads.steer)[0], _linears(heads.throttle)[0]
        w = torch.cat([steer.weight, throttle.weight])
        out = F.linear(x, *_folded(heads, w, torch.cat([steer.bias, throttle.bias])))
        return out[:, 0], out[:, 1]
    z = heads.normalise(x)
    return heads.steer(z).squeeze(-1), heads.throttle(z).squeeze(-1)


def _folded(heads: Heads, w: torch.Tensor, bias: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The linear pair's weights ``(2, D)`` and biases ``(2,)`` on normalised inputs, folded onto raw hypervectors."""
    raw = w / heads.x_scale
    return raw, bias - raw @ heads.x_mean


def _objective(
    heads: Heads, x: torch.Tensor, s01: torch.Tensor, u: torch.Tensor, l2: float, slow: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """(steering loss, throttle loss, steering pre-activation a, throttle pre-activation b); ``slow``:
    the throttle loss's per-row weights (:func:`slow_weights`), None: plain."""
    a, b = _pre_activations(heads, x)
    loss_s = F.binary_cross_entropy_with_logits(2.0 * a, s01) + l2 * _penalty(heads.steer)
    loss_t = F.binary_cross_entropy_with_logits(b, u, weight=slow) + l2 * _penalty(heads.throttle)
    return loss_s, loss_t, a, b


SLOW_SHARE = 0.8  # a throttle label below this share of D's cruise throttle is the expert slowing


def slow_weights(u: torch.Tensor, weight: float) -> torch.Tensor | None:
    """Per-row weights of the throttle head's loss: ``weight`` on the rows whose label is below
    SLOW_SHARE of the cruise throttle (D's 90th percentile of throttle labels, so it follows
    ``expert.cruise_throttle``), 1 on the others. They are the rare frames where the expert evades
    (at its evading throttle) or brakes, which the plain loss lets the cruise frames outvote.
    None for ``weight`` 1: the paper's plain loss, to the bit."""
    if weight == 1.0:
        return None
    cruise = torch.quantile(u, 0.9)
    return torch.where(u < SLOW_SHARE * cruise, weight, 1.0).to(u.dtype)


PRECONDITIONER_ROWS = 1024  # rows of D (evenly spaced) that estimate the whitening of the linear pair


def _lbfgs(params: list[torch.Tensor], max_iter: int) -> torch.optim.LBFGS:
    without_dynamo()  # a fit need not import torch._dynamo (2 s of a process's start)
    return torch.optim.LBFGS(
        params,
        lr=1.0,
        max_iter=max_iter,
        history_size=20,
        tolerance_grad=1e-6,
        tolerance_change=1e-7,
        line_search_fn="strong_wolfe",
    )


def _whitening(z: torch.Tensor, ridge: float) -> torch.Tensor:
    """L^T with L L^T = Cov(z) + ridge I, the whitening of :func:`_fit_linear`.

    The covariance of a few hundred rows of a 2048-wide hypervector has rank far below its size,
    so with a small ``ridge`` (``head.l2`` near 0) float32 round-off can make it indefinite.
    Then the factorisation is redone in float64, with the ridge raised tenfold until it succeeds.
    Where float32 succeeds, nothing else runs, so those fits are unchanged to the bit.
    """
    eye = torch.eye(z.shape[1], device=z.device)
    lower, info = torch.linalg.cholesky_ex(z.T @ z / len(z) + ridge * eye)
    if int(info) == 0:
        return lower.T.contiguous()
    z64, eye64 = z.double(), eye.double()
    cov64 = z64.T @ z64 / len(z)
    for _ in range(12):
        lower, info = torch.linalg.cholesky_ex(cov64 + ridge * eye64)
        if int(info) == 0:
            return lower.T.to(z.dtype).contiguous()
        ridge *= 10.0
    raise ValueError("the hypervectors' covariance cannot be factorised: are they finite?")


def _fit_linear(
    heads: Heads,
    x: torch.Tensor,
    s01: torch.Tensor,
    u: torch.Tensor,
    l2: float,
    max_iter: int,
    slow: torch.Tensor | None = None,
) -> int:
    """L-BFGS on the linear pair in whitened weights: the same objective and optimum, a shorter path.

    The data term's Hessian in a head's weights is about c * Cov(z), with z the normalised
    hypervectors and c the head's mean logistic curvature (4 p (1 - p) for steering's 2a, p (1 - p)
    for throttle). CNN features are strongly correlated, so Cov(z) is ill-conditioned, and plain
    L-BFGS ends at ``max_iter`` short of the optimum (measured at |D| = 10k: 100 iterations, 0.04
    off in steering). With w = L^-T v / sqrt(c), where L L^T = Cov(z) + (2 l2 / c) I is estimated
    on at most PRECONDITIONER_ROWS evenly spaced rows, the Hessian in v is about the identity and a
    warm start converges in a few evaluations. L depends only on this call's D, so a resumed run
    repeats an uninterrupted one exactly.
    """
    steer, throttle = _linears(heads.steer)[0], _linears(heads.throttle)[0]
    with torch.no_grad():
        sample = x[:: max(1, len(x) // PRECONDITIONER_ROWS)]
        z = heads.normalise(sample)
        z = z - z.mean(dim=0)
        a, b = _pre_activations(heads, sample)
        ps, pt = torch.sigmoid(2.0 * a), torch.sigmoid(b)
        curvature = torch.stack([(4.0 * ps * (1.0 - ps)).mean(), (pt * (1.0 - pt)).mean()]).clamp_min(1e-3)
        lower_t = _whitening(z, 2.0 * l2 / float(curvature.mean()) + 1e-6)  # L^T, upper triangular
        root = curvature.sqrt()[None, :]  # (1, 2)
        w0 = torch.cat([steer.weight, throttle.weight]).T  # (D, 2): one column per head
        v = (lower_t @ w0 * root).contiguous()
    v.requires_grad_(True)
    bias = torch.cat([steer.bias, throttle.bias]).detach().clone().requires_grad_(True)

    def weights() -> torch.Tensor:
        """The heads' weights (2, D) from v."""
        return torch.linalg.solve_triangular(lower_t, v / root, upper=True).T

    opt = _lbfgs([v, bias], max_iter)
    calls = [0]

    def closure() -> torch.Tensor:
        opt.zero_grad()
        w = weights()
        out = F.linear(x, *_folded(heads, w, bias))
        loss = (
            F.binary_cross_entropy_with_logits(2.0 * out[:, 0], s01)
            + F.binary_cross_entropy_with_logits(out[:, 1], u, weight=slow)
            + l2 * w.pow(2).sum()
        )
        loss.backward()
        calls[0] += 1
        return loss

    opt.step(closure)
    with torch.no_grad():
        w = weights()
        steer.weight.copy_(w[:1])
        throttle.weight.copy_(w[1:])
        steer.bias.copy_(bias[:1])
        throttle.bias.copy_(bias[1:])
    return calls[0]


def _fit(
    heads: Heads,
    x: torch.Tensor,
    s01: torch.Tensor,
    u: torch.Tensor,
    l2: float,
    max_iter: int,
    slow: torch.Tensor | None = None,
) -> int:
    """Minimise the sum of both (independent) head losses; returns the number of evaluations."""
    if len(heads.steer) == 1 and len(heads.throttle) == 1:
        return _fit_linear(heads, x, s01, u, l2, max_iter, slow)
    return _fit_plain(heads, x, s01, u, l2, max_iter, slow)


def _fit_plain(
    heads: Heads,
    x: torch.Tensor,
    s01: torch.Tensor,
    u: torch.Tensor,
    l2: float,
    max_iter: int,
    slow: torch.Tensor | None = None,
) -> int:
    """L-BFGS on the heads' own parameters (any layout)."""
    opt = _lbfgs(list(heads.parameters()), max_iter)
    calls = [0]

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss_s, loss_t, _, _ = _objective(heads, x, s01, u, l2, slow)
        loss = loss_s + loss_t
        loss.backward()
        calls[0] += 1
        return loss

    opt.step(closure)
    return calls[0]


def train_heads(
    heads: Heads,
    X: np.ndarray,
    steer: np.ndarray,
    throttle: np.ndarray,
    *,
    seed: int = 0,
    max_iter: int | None = None,
    l2: float | None = None,
    warm_start: bool = True,
    device: str = "cpu",
) -> HeadTrainStats:
    """Fit both heads on the dataset D = (hypervectors, expert steer, expert throttle).

    Loss: cross-entropy with soft labels on each head's pre-activation. Throttle = sigmoid(b) is
    scored against the expert throttle in [0, 1]; steer = tanh(a) = 2 sigmoid(2a) - 1, so steering
    is scored as sigmoid(2a) against (steer + 1) / 2. For the paper's linear heads this is an
    L2-regularised logistic regression with soft labels: convex with one optimum, so the answer
    does not depend on the start or on the order of rows, and it does not stall where MSE through a
    saturated tanh/sigmoid has vanishing gradients. Optimiser: full-batch L-BFGS with a strong-Wolfe
    line search. D fits in memory (10k rows x 1024 = 40 MB), full batches are deterministic for a
    seed (no shuffling), and quasi-Newton steps converge in tens of iterations where SGD needs
    hundreds of epochs. Warm start (the previous policy's weights) just shortens the path.

    Args:
        heads: trained in place.
        X: hypervectors ``(N, D)`` float32.
        steer: expert steering ``(N,)`` in [-1, 1].
        throttle: expert throttle ``(N,)`` in [0, 1].
        seed: seeds the re-initialisation when ``warm_start`` is false or the heads are new.
        max_iter: L-BFGS iterations per head (default: the head config's).
        l2: L2 penalty on the weights (default: the head config's).
        warm_start: continue from the current weights (and input scaling) instead of re-initialising.
        device: where the fitting runs (a resolved device); the heads are back on the CPU afterwards.

    Returns:
        Rows, wall time, loss evaluations and the final losses and mean absolute errors.
    """
    t0 = time.perf_counter()
    x = torch.as_tensor(np.asarray(X, dtype=np.float32))
    s = torch.as_tensor(np.asarray(steer, dtype=np.float32)).clamp(-1.0, 1.0)
    u = torch.as_tensor(np.asarray(throttle, dtype=np.float32)).clamp(0.0, 1.0)
    if x.ndim != 2 or x.shape[1] != heads.input_size or len(s) != len(x) or len(u) != len(x):
        shapes = f"X {tuple(x.shape)}, steer {tuple(s.shape)}, throttle {tuple(u.shape)}"
        raise ValueError(f"{shapes} do not fit the heads' input of {heads.input_size}")
    if len(x) == 0:
        raise ValueError("train_heads needs at least one row")
    iters = heads.config.max_iter if max_iter is None else max_iter
    penalty = heads.config.l2 if l2 is None else l2
    if not warm_start or not bool(heads.fitted):
        fresh = Heads(heads.hypervector_size, heads.config, seed)
        heads.steer.load_state_dict(fresh.steer.state_dict())
        heads.throttle.load_state_dict(fresh.throttle.state_dict())
        mean = x.mean(dim=0)
        # RMS of the centred rows without materialising them: E|x|^2 - |mean|^2.
        var = (x.pow(2).sum(dim=1).mean() - mean.pow(2).sum()) / heads.input_size
        heads.x_mean.copy_(mean)
        heads.x_scale.copy_(var.clamp_min(0.0).sqrt().clamp_min(1e-6))
        heads.fitted.fill_(True)
    s01 = (s + 1.0) / 2.0
    x, s, s01, u = (v.to(device) for v in (x, s, s01, u))
    slow = slow_weights(u, heads.config.slow_weight)
    heads.to(device)
    try:
        with torch.enable_grad():
            calls = _fit(heads, x, s01, u, penalty, iters, slow)
        with torch.no_grad():
            loss_s, loss_t, a, b = _objective(heads, x, s01, u, penalty, slow)
            ps, pt = torch.tanh(a), torch.sigmoid(b)
    finally:
        heads.to("cpu")
    return HeadTrainStats(
        rows=len(x),
        seconds=time.perf_counter() - t0,
        iterations=calls,
        loss_steer=float(loss_s),
        loss_throttle=float(loss_t),
        mae_steer=float((ps - s).abs().mean()),
        mae_throttle=float((pt - u).abs().mean()),
    )


class Agent:
    """Preprocessing + perception + heads: one ``act(frame) -> (steer, throttle)`` everywhere."""

    def __init__(self, perception: Perception, heads: Heads, manifest: dict[str, Any] | None = None) -> None:
        if heads.hypervector_size != perception.hypervector_size:
            d_heads, d_perception = heads.hypervector_size, perception.hypervector_size
            raise ValueError(f"heads expect D={d_heads}, perception gives D={d_perception}")
        self.perception = perception.freeze()
        self.heads = heads.eval()
        self.manifest = {**perception.manifest(), "head": asdict(heads.config), **(manifest or {})}
        self.recall = Recall(heads.memory, heads.memory_stride)  # act()'s stream of frames; reset() starts a new one
        self.onnx: Any = None  # an onnxruntime session of the perception's exported graph, when it runs it

    @property
    def memory(self) -> int:
        """How many hypervectors before a frame the heads also see (``head.memory``)."""
        return self.heads.memory

    @property
    def memory_stride(self) -> int:
        """Frames between the hypervectors of the heads' memory (``head.memory_stride``)."""
        return self.heads.memory_stride

    def reset(self) -> None:
        """Start a new stream of frames for :meth:`act` (an episode): its memory forgets the last one."""
        self.recall.reset()

    @torch.no_grad()
    def features(self, frames: np.ndarray) -> np.ndarray:
        """uint8 frames ``(N, H, W, 3)`` -> hypervectors ``(N, D)`` float32."""
        self._check_frames(frames)
        if self.onnx is not None:
            x = np.ascontiguousarray(frames, dtype=np.uint8)
            return np.asarray(self.onnx.run(None, {"frames": x[None] if x.ndim == 3 else x})[0], dtype=np.float32)
        return self.perception.features(frames)

    def to(self, device: str) -> Agent:
        """The frozen perception on ``device`` (a resolved one: ``cpu`` or ``cuda``); the heads stay on
        the CPU, where they act on a few rows (:func:`train_heads` fits them on the device)."""
        self.perception.to(device)
        return self

    def run_perception_in_onnx(self, threads: int, device: str = "cpu") -> None:
        """From now on the frozen perception runs as its exported ONNX graph in onnxruntime (the
        graph ``deploy`` runs: uint8 frames in, hypervectors out), on ``threads`` threads (and on
        onnxruntime's CUDA provider for ``device="cuda"`` where it has one); the heads stay in torch,
        where they train. Needs the ``export`` extra (onnx, onnxruntime)."""
        try:
            from imitcli.deploy.export import perception_onnx
            from imitcli.deploy.onnx_policy import session
        except ImportError as exc:
            raise UserError(
                f"the onnx runtime needs {exc.name or 'onnx'}: pip install 'imitcli[export]', or keep the torch runtime"
            ) from None
        shape = self.manifest.get("frame_shape")
        if not shape:
            raise UserError("the onnx runtime needs the policy's frame shape; this policy has none")
        self.perception.to("cpu")  # exported from the CPU copy; the session runs it where device says
        model = perception_onnx(self.perception, (int(shape[0]), int(shape[1])))
        self.onnx = session(model.SerializeToString(), threads, spin=False, device=device)

    @torch.no_grad()
    def act_hypervectors(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heads' inputs ``(N, (memory + 1) D)`` (hypervectors with memory 0) -> (steer ``(N,)``,
        throttle ``(N,)``) float32."""
        s, t = self.heads(torch.as_tensor(np.asarray(X, dtype=np.float32)))
        return s.numpy(), t.numpy()

    def act_batch(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """uint8 frames ``(N, H, W, 3)`` -> (steer ``(N,)``, throttle ``(N,)``): N independent frames, or
        with memory the N consecutive frames of one episode from its start."""
        return self.act_hypervectors(stacked(self.features(frames), self.memory, self.memory_stride))

    def act(self, frame: np.ndarray) -> tuple[float, float]:
        """The next uint8 RGB frame ``(H, W, 3)`` of a stream -> (steer in [-1, 1], throttle in [0, 1]);
        with memory the heads also see the stream's frames before it (:meth:`reset` starts a new one)."""
        x = self.recall.push(self.features(np.asarray(frame)[None])[0])
        s, t = self.act_hypervectors(x[None])
        return float(s[0]), float(t[0])

    def _check_frames(self, frames: np.ndarray) -> None:
        shape = self.manifest.get("frame_shape")
        got = list(np.asarray(frames).shape[-3:-1])
        if shape and got != list(shape):
            raise UserError(f"frames are {got[0]}x{got[1]}; this policy was trained on {shape[0]}x{shape[1]}")

    def save(self, path: str | Path) -> Path:
        """Write one self-contained file (perception + heads + manifest), loadable with weights_only.

        Serialised in memory, then written atomically (:func:`imitcli.storage.write_bytes`): a full
        disk is a DiskError naming the file with its errno intact, and no temporary is left.
        """
        path = Path(path)
        payload = {
            "format": POLICY_FORMAT,
            "manifest": json.dumps(self.manifest, sort_keys=True),
            "perception": _on_cpu(self.perception.state_dict()),  # the same file from any device
            "heads": _on_cpu(self.heads.state_dict()),
        }
        buffer = io.BytesIO()
        torch.save(payload, buffer)
        write_bytes(path, buffer.getvalue())
        return path

    @classmethod
    def load(cls, path: str | Path, expected: dict[str, Any] | None = None) -> Agent:
        """Read a policy file; refuse one whose manifest differs from ``expected`` (one-line UserError)."""
        path = Path(path)
        payload = read_payload(path, POLICY_FORMAT, "policy", "pass a runs/<run>/policies/pi_N.pt file")
        manifest = read_manifest(payload, path, "policy")
        if expected is not None:
            check_manifest(manifest, expected, f"policy {path}")
        with damaged_file(path, "policy"):
            perception = perception_from_manifest(manifest, f"policy {path}")
            heads = Heads(int(manifest["hypervector_size"]), HeadConfig(**manifest["head"]))
            try:
                perception.load_state_dict(payload["perception"])
                heads.load_state_dict(payload["heads"])
            except RuntimeError as exc:
                raise UserError(f"policy {path} does not fit its manifest: {str(exc).splitlines()[0]}") from None
            return cls(perception, heads, manifest)


def _on_cpu(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A state dict with its tensors on the CPU: itself when they are there already (the file's bytes
    unchanged), else a copy that keeps the modules' version metadata."""
    if all(v.device.type == "cpu" for v in state.values()):
        return state
    out = collections.OrderedDict((k, v.cpu()) for k, v in state.items())
    out._metadata = getattr(state, "_metadata", None)  # type: ignore[attr-defined]
    return out


def head_weight_image(heads: Heads, which: str = "steer") -> np.ndarray:
    """The paper's Figs. 12-13: the steering (or throttle) head's per-feature weights as an image."""
    from imitcli.report.run_plots import weight_image

    if which not in ("steer", "throttle"):
        raise ValueError(f"which={which!r}: steer or throttle")
    return weight_image(heads.input_weights(which))
