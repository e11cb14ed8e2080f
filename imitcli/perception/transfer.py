"""Transfer learning of the perception module (the paper's recipe, on scene-state targets).

1. With random weights, re-estimate BatchNorm statistics on scene frames (see :mod:`.batchnorm`).
2. Freeze every layer except the last ``trainable_layers``; run the frozen part once over all
   images and cache its activations, so only the trained layers run per epoch.
3. Train the last layers through the pooling, with dropout on the hypervector, against the
   standardised scene-state targets with a linear read-out (discarded afterwards), AdamW + MSE.
4. Re-estimate the trained layers' BatchNorm statistics for their final weights, freeze all.
5. Report the R^2 of a ridge read-out of the hypervector on held-out conditions, before and after.
"""

from __future__ import annotations

import contextlib
import dataclasses
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from imitcli.config import BackboneConfig, CameraConfig, ExpertConfig, PerceptionConfig, PoolingConfig
from imitcli.errors import ConfigError
from imitcli.perception.backbones import DEFAULT_EPOCHS, DEFAULT_TRAINABLE
from imitcli.perception.batchnorm import batchnorm_layers, reestimate_batchnorm
from imitcli.perception.model import Perception, build_perception
from imitcli.perception.ridge import heldout_r2, select_penalty
from imitcli.perception.rowfile import NoRoom, RowFile, work_folder
from imitcli.perception.scenedata import SceneImages, generate_scene_images
from imitcli.progress import Bar, task, track
from imitcli.sim.looks import resolve_conditions
from imitcli.stopping import raise_if_lost

Log = Callable[[str], None]


@dataclass
class PretrainResult:
    """The transfer-learned (frozen) perception and what happened."""

    perception: Perception
    report: dict[str, Any] = field(default_factory=dict)


class _TrainedPart(nn.Module):
    """The trained layers, pooling, dropout on the hypervector and a linear read-out of K targets."""

    def __init__(self, perception: Perception, start: int, dropout: float, targets: int) -> None:
        super().__init__()
        self.units = nn.ModuleList(perception.trunk.units[start:])
        self.drop = nn.Dropout(dropout)
        self.pool = perception.pool
        self.readout = nn.Linear(perception.hypervector_size, targets)

    def hypervector(self, a: torch.Tensor) -> torch.Tensor:
        """Cached activations -> hypervector."""
        for unit in self.units:
            a = unit(a)
        return self.pool(a)

    def forward(self, a: torch.Tensor) -> torch.Tensor:
        """Cached activations -> predicted standardised targets (dropout on the hypervector in training)."""
        return self.readout(self.drop(self.hypervector(a)))


def trainable_layers(cfg: PerceptionConfig, backbone: str) -> int:
    """``perception.trainable_layers``, or the backbone's default when it is null."""
    return DEFAULT_TRAINABLE[backbone] if cfg.trainable_layers is None else int(cfg.trainable_layers)


def target_weights(cfg: PerceptionConfig, targets: int) -> torch.Tensor:
    """``perception.target_weights`` scaled to mean 1 (equal weights when null): the loss stays an MSE."""
    if cfg.target_weights is None:
        return torch.ones(targets)
    w = torch.as_tensor(cfg.target_weights, dtype=torch.float32)
    if len(w) != targets or not torch.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
        raise ConfigError(
            f"config error: perception.target_weights={list(cfg.target_weights)}: give {targets} finite "
            "weights >= 0, not all 0, or null"
        )
    return w * (targets / w.sum())


def _batches(n: int, size: int) -> list[slice]:
    return [slice(i, min(i + size, n)) for i in range(0, n, size)]


def _input_batches(
    perception: Perception, frames: RowFile | np.ndarray, batch_size: int, what: str
) -> Iterator[torch.Tensor]:
    """Preprocessed batches of ``frames``, with a progress bar (on a terminal) labelled ``what``."""
    total = len(_batches(len(frames), batch_size))
    return track(perception.input_batches(frames, batch_size), what, total, "batches")


class InputsAsCache:
    """The "cache" when every layer trains (``start`` 0) and the disk has no room for the inputs:
    the frames themselves, preprocessed per batch when read.

    Preprocessing a frame does not depend on the batch it is in, so the values are those the
    float16 file holds and the trained weights are the same; it costs 0.8x a training step per batch.
    """

    def __init__(self, perception: Perception, frames: RowFile | np.ndarray) -> None:
        self.perception, self.frames = perception, frames
        n = len(frames)
        probe = perception.preprocess(frames[:1]) if n else None
        self.shape = (n, *probe.shape[1:]) if probe is not None else (0,)
        # The memory layout of the inputs (channels last, as the frames are): the file keeps it,
        # since the convolutions take other code paths, and give other bits, on another layout.
        channels_last = probe is not None and probe.is_contiguous(memory_format=torch.channels_last)
        self.layout = torch.channels_last if channels_last else torch.contiguous_format

    def __len__(self) -> int:
        return len(self.frames)

    @torch.no_grad()
    def __getitem__(self, index: slice | torch.Tensor) -> torch.Tensor:
        rows = index if isinstance(index, slice) else np.asarray(index)
        return self.perception.preprocess(self.frames[rows]).half()


class InputFile:
    """Every preprocessed network input in float16, in a file on disk, read per batch (the cache
    of step 2 when every layer trains): 48,000 NatureCNN inputs at 96 px are 2.7 GB, which no
    process holds. Read back in the inputs' own memory layout, so the weights are those an
    in-memory cache trains."""

    def __init__(self, inputs: InputsAsCache, folder: Path, batch_size: int) -> None:
        self.shape, self.layout = inputs.shape, inputs.layout
        n, c, h, w = self.shape
        self.channels_last = inputs.layout == torch.channels_last
        stored = (n, h, w, c) if self.channels_last else (n, c, h, w)
        self.rows = RowFile(folder / f"inputs-{n}x{c}x{h}x{w}.f16", stored, np.float16)
        slices = _batches(n, batch_size)
        for b in track(slices, "preprocessing the network inputs", len(slices), "batches"):
            x = inputs[b]
            self.rows.write(b.start, (x.permute(0, 2, 3, 1) if self.channels_last else x).numpy())

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, index: slice | torch.Tensor) -> torch.Tensor:
        x = torch.from_numpy(self.rows[index])
        return x.permute(0, 3, 1, 2) if self.channels_last else x


Cache = torch.Tensor | InputFile | InputsAsCache


@torch.no_grad()
def frozen_activations(
    perception: Perception,
    frames: RowFile | np.ndarray,
    start: int,
    batch_size: int,
    folder: Path | None = None,
    log: Log = print,
) -> Cache:
    """Activations at the input of unit ``start`` for every frame (the cache of step 2), in float16:
    half the memory of float32, read back as float32 per batch. With ``start`` 0 nothing is frozen
    and the cache holds the preprocessed network inputs, computed once instead of once per epoch,
    in a file under ``folder`` (None: a temporary folder removed with the cache), or when the disk
    has no room for them the frames stand in for it (:class:`InputsAsCache`, the same values)."""
    perception.eval()
    if start == 0:
        inputs = InputsAsCache(perception, frames)
        if not len(inputs):
            return inputs
        own = folder is None
        where = Path(tempfile.mkdtemp(prefix="imitcli-inputs-")) if folder is None else Path(folder)
        try:
            cache = InputFile(inputs, where, batch_size)
        except NoRoom as exc:
            if own:
                shutil.rmtree(where, ignore_errors=True)
            log(f"{exc}: the frames are preprocessed per batch instead (the same weights, slower)")
            return inputs
        if own:
            cache.rows.remove_with(cache, where)
        return cache
    batches = _input_batches(perception, frames, batch_size, "caching frozen activations")
    out = [perception.trunk.run_units(x, 0, start).half().cpu() for x in batches]
    return torch.cat(out)


@torch.no_grad()
def mirrored_activations(
    perception: Perception, frames: RowFile | np.ndarray, start: int, batch_size: int
) -> torch.Tensor:
    """The cache of :func:`frozen_activations` for every frame flipped left-right (the network input
    flipped: resizing and per-frame normalisation commute with the flip)."""
    perception.eval()
    batches = _input_batches(perception, frames, batch_size, "caching frozen activations, mirrored")
    return torch.cat([perception.trunk.run_units(x.flip(-1), 0, start).half().cpu() for x in batches])


@dataclass
class Mirror:
    """Left-right flips of training rows: each flipped row's input (or cached activations) and targets.

    ``targets`` are the standardised targets of every row's mirror image; ``activations`` the
    mirrored cache, or None when the cache holds the inputs themselves (flipped per batch). The
    flips draw from their own ``generator``, so the order of the rows is that of a run without them.
    """

    share: float
    targets: torch.Tensor
    activations: torch.Tensor | None
    generator: torch.Generator

    def draw(self, groups: int, looks: int) -> torch.Tensor:
        """Which rows of a batch of ``groups`` groups of ``looks`` rows are flipped (a group alike)."""
        return (torch.rand(groups, generator=self.generator) < self.share).repeat_interleave(looks)

    def apply(
        self, x: torch.Tensor, y: torch.Tensor, idx: torch.Tensor, flip: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The batch ``x, y`` of rows ``idx`` with the rows where ``flip`` holds mirrored."""
        if not bool(flip.any()):
            return x, y
        rows = flip.nonzero().squeeze(1)
        x = x.clone()
        x[rows] = x[rows].flip(-1) if self.activations is None else self.activations[idx[rows]].float()
        return x, torch.where(flip[:, None], self.targets[idx], y)


@torch.no_grad()
def hypervectors_from_cache(part: _TrainedPart, cache: Cache, batch_size: int) -> np.ndarray:
    """Hypervectors of cached activations in eval mode (run where ``part`` is, returned from the CPU)."""
    part.eval()
    device = part.readout.weight.device
    batches = _batches(len(cache), batch_size)
    return torch.cat([part.hypervector(cache[b].float().to(device)).cpu() for b in batches]).numpy()


class WeightAverage:
    """The running mean of some parameters over the optimiser steps from ``start`` on (stochastic
    weight averaging, Izmailov et al. 2018; torch's ``AveragedModel`` keeps the mean): a point amid
    the region that the last steps wander over instead of the last step (``perception.swa``; off by
    default: on the default recipe it read the held-out scene better, but the noon-only DAgger runs
    on it collided; docs/records/2026-12-17-weight-averaging.md)."""

    def __init__(self, part: nn.Module, start: int) -> None:
        self.part, self.start = part, start
        self.steps = 0  # optimiser steps seen
        self.mean = torch.optim.swa_utils.AveragedModel(part)

    @property
    def count(self) -> int:
        """Steps averaged so far."""
        return int(self.mean.n_averaged)

    def update(self) -> None:
        """After an optimiser step: count it, and average it in from ``start`` on."""
        self.steps += 1
        if self.steps > self.start:
            self.mean.update_parameters(self.part)

    def apply(self) -> None:
        """Put the averaged values into the trained parameters (nothing when no step was averaged)."""
        if self.count:
            with torch.no_grad():
                for m, p in zip(self.mean.module.parameters(), self.part.parameters(), strict=True):
                    if p.requires_grad:
                        p.copy_(m)


def _train(
    part: _TrainedPart,
    cache: Cache,
    Y: torch.Tensor,
    rows: torch.Tensor,
    cfg: PerceptionConfig,
    epochs: int,
    log: Log,
    mirror: Mirror | None = None,
) -> list[float]:
    """Epochs over ``rows`` of the cache (indexed per batch: no copy of the whole training part).

    With ``cfg.looks_per_pose`` L > 1 the rows come in groups of L (one pose in L looks) and a batch
    holds whole groups; with ``cfg.consistency`` the loss adds that weight times the share of the
    batch's hypervector variance that lies within a pose (0 when a pose looks the same in every look).
    With ``mirror``, each group is flipped left-right with probability ``mirror.share`` (all its looks
    alike), a fresh draw every epoch. With ``cfg.swa`` the trained layers end at the mean of their
    weights over that last share of the steps (the read-out's too; BatchNorm statistics are
    re-estimated afterwards).
    """
    params = [p for p in part.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    generator = torch.Generator().manual_seed(cfg.seed)
    weights = target_weights(cfg, Y.shape[1]).to(part.readout.weight.device)
    looks = cfg.looks_per_pose
    grouped = rows.view(-1, looks)
    losses: list[float] = []
    batches = _batches(len(grouped), max(1, cfg.batch_size // looks))
    steps = epochs * len(batches)
    average = WeightAverage(part, round(steps * (1.0 - cfg.swa))) if cfg.swa > 0 else None
    with task("training", steps, "batches") as bar:
        for epoch in range(epochs):
            bar.update(description=f"training epoch {epoch + 1}/{epochs}")
            losses.append(_epoch(part, opt, cache, Y, grouped, batches, cfg, weights, generator, bar, mirror, average))
            log(f"  epoch {epoch + 1}/{epochs}: train loss {losses[-1]:.4f} (MSE of standardised targets)")
    if average is not None:
        average.apply()
        log(f"  weights averaged over the last {average.count} of {steps} steps (perception.swa={cfg.swa})")
    return losses


def _epoch(
    part: _TrainedPart,
    opt: torch.optim.Optimizer,
    cache: Cache,
    Y: torch.Tensor,
    grouped: torch.Tensor,
    batches: list[slice],
    cfg: PerceptionConfig,
    weights: torch.Tensor,
    generator: torch.Generator,
    bar: Bar,
    mirror: Mirror | None = None,
    average: WeightAverage | None = None,
) -> float:
    """One epoch over the grouped rows in a fresh order; the mean training loss per row."""
    looks = cfg.looks_per_pose
    part.train()
    order = torch.randperm(len(grouped), generator=generator)
    total = 0.0
    for b in batches:
        raise_if_lost()  # a Ctrl-C whose KeyboardInterrupt Python swallowed (imitcli.stopping)
        groups = grouped[order[b]]
        idx = groups.reshape(-1)
        x, y = cache[idx].float(), Y[idx]
        if mirror is not None:
            x, y = mirror.apply(x, y, idx, mirror.draw(len(groups), looks))
        x, y = x.to(weights.device), y.to(weights.device)  # the device the part trains on (as is on the CPU)
        h = part.hypervector(x)
        out = part.readout(part.drop(h))
        loss = nn.functional.mse_loss(out, y) if cfg.target_weights is None else ((out - y) ** 2 * weights).mean()
        if cfg.consistency > 0 and looks > 1:
            hv = h.view(-1, looks, h.shape[1])
            within = ((hv - hv.mean(dim=1, keepdim=True)) ** 2).sum(dim=2).mean() * looks / (looks - 1)
            loss = loss + cfg.consistency * within / (h.var(dim=0).sum() + 1e-6)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if average is not None:
            average.update()
        total += loss.item() * len(idx)
        bar.advance()
    return total / grouped.numel()


def _parameters(perception: Perception) -> dict[str, torch.Tensor]:
    """Copies of the trunk's parameters, on the CPU (to compare before and after, wherever they trained)."""
    return {k: v.detach().cpu().clone() for k, v in perception.trunk.body.named_parameters()}


def transfer_learn(
    perception: Perception,
    images: SceneImages,
    train_mask: np.ndarray,
    cfg: PerceptionConfig,
    log: Log,
    scene_images: SceneImages | None = None,
    folder: Path | None = None,
    device: str = "cpu",
) -> dict[str, Any]:
    """Steps 2-5 on given images: train the last layers in place and report.

    A fifth of the training looks' drives (whole drives, seeded) is kept out of everything that is
    fitted, the trained layers and the ridge read-out alike, so "unseen drives" means unseen.

    Args:
        perception: BatchNorm statistics already re-estimated where needed; changed in place.
        images: frames and scene-state targets.
        train_mask: the training looks' rows; the others are the held-out conditions.
        scene_images: images of held-out scenes to score too (None: none).
        cfg: trainable layers, dropout, epochs, optimiser, ridge penalty, seed.
        log: progress printer.
        folder: where the network inputs' file goes (None: a temporary folder).
        device: where the layers train (:mod:`imitcli.device`); the cache stays on the CPU and is
            moved per batch, and the perception is back on the CPU at the end.

    Returns:
        The report: R^2 per target before and after, losses, timings, which parameters changed.
    """
    units = len(perception.trunk.units)
    layers = trainable_layers(cfg, perception.backbone)
    if layers > units:
        raise ConfigError(
            f"config error: perception.trainable_layers={layers}: {perception.backbone} has {units} layers"
        )
    start = perception.trunk.split_index(layers)
    epochs = DEFAULT_EPOCHS[perception.backbone] if cfg.epochs is None else int(cfg.epochs)
    trained_names = perception.trunk.unit_parameter_names(start)
    before = _parameters(perception)
    t0 = time.perf_counter()
    cache = frozen_activations(perception, images.frames, start, cfg.batch_size, folder, log)
    seconds_cache = time.perf_counter() - t0
    if isinstance(cache, InputsAsCache):
        log(f"every layer trains: the {len(cache)} frames are preprocessed per batch")
    elif start == 0:
        log(f"every layer trains: wrote the preprocessed inputs {tuple(cache.shape)} to disk in {seconds_cache:.1f} s")
    else:
        log(f"cached frozen activations {tuple(cache.shape)} in {seconds_cache:.1f} s")
    Y_np = images.targets
    valid = validation_drives(images.drive, train_mask, cfg.seed)
    fit = train_mask & ~valid
    heldout = ~train_mask
    mean, std = Y_np[fit].mean(axis=0), Y_np[fit].std(axis=0) + 1e-6
    Y = torch.as_tensor((Y_np - mean) / std, dtype=torch.float32)
    mirror = None
    if cfg.mirror > 0 and images.mirrored is not None:
        flipped = None if start == 0 else mirrored_activations(perception, images.frames, start, cfg.batch_size)
        targets = torch.as_tensor((images.mirrored - mean) / std, dtype=torch.float32)
        mirror = Mirror(cfg.mirror, targets, flipped, torch.Generator().manual_seed(cfg.seed + 1))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        part = _TrainedPart(perception, start, cfg.dropout, Y.shape[1])
    part.to(device)
    perception.requires_grad_(False)
    for unit in part.units:
        unit.requires_grad_(True)
    train_rows = torch.as_tensor(np.flatnonzero(fit))
    with task("R^2 before training: ridge read-outs"):
        H = hypervectors_from_cache(part, cache, cfg.batch_size)
        r2_before = _scored(H, Y_np, fit, heldout, _penalty(H, Y_np, fit, images.condition, cfg.ridge))
    t1 = time.perf_counter()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        losses = (
            _train(part, cache, Y, train_rows, cfg, epochs, log, mirror)
            if epochs and start < len(perception.trunk.units)
            else []
        )
    if losses and batchnorm_layers(nn.ModuleList(part.units)):
        # Running statistics that fit the final weights (the frozen part's are untouched).
        chain = nn.Sequential(*part.units)
        slices = _batches(len(train_rows), cfg.batch_size)
        batches = track(
            (cache[train_rows[b]].float().to(device) for b in slices), "re-estimating BatchNorm", len(slices), "batches"
        )
        reestimate_batchnorm(chain, batches)
    seconds_train = time.perf_counter() - t1
    perception.freeze()
    with task("R^2 report: hypervectors and ridge read-outs"):
        H = hypervectors_from_cache(part, cache, cfg.batch_size)
        readout, probe = readout_rows(images.drive, fit, valid, cfg.seed)
        penalty = _penalty(H, Y_np, readout, images.condition, cfg.ridge)
        r2_after = _scored(H, Y_np, readout, heldout, penalty)
        r2_within = _scored(H, Y_np, readout, probe, penalty)
        # The same read-out fitted on the images the layers trained on, as the report did before.
        r2_trained_readout = _scored(H, Y_np, fit, heldout, _penalty(H, Y_np, fit, images.condition, cfg.ridge))
        r2_scene = [float("nan")] * Y_np.shape[1]
        if scene_images is not None:
            Hs = perception.features(np.asarray(scene_images.frames), cfg.batch_size)
            r2_scene = [
                round(float(v), 4) for v in heldout_r2(H[readout], Y_np[readout], Hs, scene_images.targets, penalty)
            ]
    perception.to("cpu")
    after = _parameters(perception)
    changed = sorted(k for k in before if not torch.equal(before[k], after[k]))
    frozen_identical = all(torch.equal(before[k], after[k]) for k in before if k not in trained_names)
    return {
        "trainable_layers": layers,
        "epochs": epochs,
        "trained_parameters": sum(after[k].numel() for k in trained_names),
        "frozen_parameters_identical": frozen_identical,
        "changed_parameters": changed,
        "train_loss": losses,
        "targets": list(images.target_names),
        "r2_heldout_before": dict(zip(images.target_names, r2_before, strict=True)),
        "r2_heldout": dict(zip(images.target_names, r2_after, strict=True)),
        "r2_within": dict(zip(images.target_names, r2_within, strict=True)),
        "r2_heldout_trained_readout": dict(zip(images.target_names, r2_trained_readout, strict=True)),
        "readout_images": int(readout.sum()),
        "r2_heldout_scene": dict(zip(images.target_names, r2_scene, strict=True)) if scene_images is not None else {},
        "validation_images": int(valid.sum()),
        "ridge_penalty": penalty,
        "seconds_cache": seconds_cache,
        "seconds_train": seconds_train,
        "cache_shape": list(cache.shape),
    }


RIDGE_GRID = (1.0, 10.0, 100.0, 1000.0, 10000.0)


def _penalty(H: np.ndarray, Y: np.ndarray, train_mask: np.ndarray, groups: np.ndarray, penalty: float | None) -> float:
    """``penalty``, or when None the one picked by leave-one-condition-out on the training rows."""
    if penalty is not None:
        return float(penalty)
    if not train_mask.any():
        return float(RIDGE_GRID[len(RIDGE_GRID) // 2])
    return select_penalty(H[train_mask], Y[train_mask], groups[train_mask], RIDGE_GRID)


def _scored(H: np.ndarray, Y: np.ndarray, fit: np.ndarray, score: np.ndarray, penalty: float) -> list[float]:
    """R^2 on the ``score`` rows of a ridge read-out fitted on the ``fit`` rows (nan if either is empty)."""
    if not fit.any() or not score.any():
        return [float("nan")] * Y.shape[1]
    return [round(float(v), 4) for v in heldout_r2(H[fit], Y[fit], H[score], Y[score], penalty)]


MIN_READOUT_DRIVES = 10  # fewer validation drives (tiny test runs): the read-out is fitted on the training rows


def readout_rows(drives: np.ndarray, fit: np.ndarray, valid: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(rows the report's ridge read-out is fitted on, rows (a) is scored on).

    The read-out is fitted on four fifths of the validation drives, which the trained layers never
    saw, and (a) is scored on the other fifth, so no reported figure leans on images the layers
    may have memorised (measured on the default: (b) 0.728 / 0.836 this way, 0.740 / 0.843 with the
    read-out fitted on the training images, kept as ``r2_heldout_trained_readout``). With fewer
    than ``MIN_READOUT_DRIVES`` validation drives the read-out is fitted on the training rows.
    """
    if len(np.unique(drives[valid])) < MIN_READOUT_DRIVES:
        return fit, valid
    probe = validation_drives(drives, valid, seed + 1)
    return valid & ~probe, probe


def validation_drives(drives: np.ndarray, train_mask: np.ndarray, seed: int) -> np.ndarray:
    """A fifth of the training rows' drives, whole (a perturbed start and the frames after it), seeded."""
    rows = np.flatnonzero(train_mask)
    ids = np.unique(drives[rows])
    if len(ids) < 2:
        return np.zeros_like(train_mask)
    chosen = np.random.default_rng([seed, 5]).choice(ids, size=max(1, len(ids) // 5), replace=False)
    return train_mask & np.isin(drives, chosen)


def heldout_scene_images(cfg: PerceptionConfig, camera: CameraConfig, expert: ExpertConfig, conditions: list[str]):
    """Images of ``cfg.holdout_scenes`` in their own colours under the training conditions (None: none held out).

    No random look, no sensor jitter and no random layout: these are the unseen scenes as a user's
    scene files would show them.
    """
    if not cfg.holdout_scenes:
        return None
    plain = dataclasses.replace(
        cfg,
        scenes=list(cfg.holdout_scenes),
        random_looks=0.0,
        sensor_jitter=False,
        random_scenes=0,
        holdout_conditions=0,
    )
    per_condition = max(1, cfg.holdout_scene_images // len(conditions))
    return generate_scene_images(
        plain, camera, expert, conditions, per_condition, cfg.seed + 1, "rendering held-out scenes"
    )


def pretrain(
    backbone: BackboneConfig,
    pooling: PoolingConfig,
    cfg: PerceptionConfig,
    camera: CameraConfig,
    expert: ExpertConfig | None = None,
    log: Log = print,
    device: str = "cpu",
) -> PretrainResult:
    """The whole recipe: scene images, BatchNorm re-estimation, transfer learning, held-out report.

    The network runs on ``device`` (a resolved one, :mod:`imitcli.device`), the renders on the CPU;
    the perception returned is on the CPU. The images are ``camera``'s at ``cfg.render_size``
    (:meth:`PerceptionConfig.images_camera`)."""
    from imitcli.sim import SimWorld

    camera = cfg.images_camera(camera)

    target_weights(cfg, len(SimWorld.TARGET_NAMES))  # a bad weight list is refused before any rendering
    t0 = time.perf_counter()
    resolve_conditions(cfg)  # a bad scene or condition is refused before anything is made
    perception = build_perception(backbone, pooling, seed=cfg.seed).to(device)
    folder = work_folder(Path(cfg.cache_dir).expanduser() / WORK_DIR)
    try:
        return _pretrain(perception, backbone, pooling, cfg, camera, expert, log, folder, t0, device)
    finally:
        perception.to("cpu")
        shutil.rmtree(folder, ignore_errors=True)
        with contextlib.suppress(OSError):  # the shared parent too, unless another pretraining uses it
            folder.parent.rmdir()


WORK_DIR = ".work"  # under perception.cache_dir: one folder per running pretraining, for its images on disk


def _pretrain(
    perception: Perception,
    backbone: BackboneConfig,
    pooling: PoolingConfig,
    cfg: PerceptionConfig,
    camera: CameraConfig,
    expert: ExpertConfig | None,
    log: Log,
    folder: Path,
    t0: float,
    device: str = "cpu",
) -> PretrainResult:
    """:func:`pretrain` with its images' files under ``folder``."""
    train_conditions, heldout = resolve_conditions(cfg)
    conditions = train_conditions + heldout
    per_condition = cfg.images_per_condition
    images = generate_scene_images(
        cfg, camera, expert or ExpertConfig(), conditions, per_condition, cfg.seed, folder=folder
    )
    seconds_images = time.perf_counter() - t0
    log(f"rendered {len(images.frames)} scene images ({len(conditions)} conditions) in {seconds_images:.1f} s")
    train_mask = images.condition < len(train_conditions)
    bn_frames = 0
    if cfg.bn_reestimate == "always" or (cfg.bn_reestimate == "auto" and backbone.weights == "random"):
        rng = np.random.default_rng(cfg.seed)
        rows = np.flatnonzero(train_mask)
        rows = np.sort(rng.choice(rows, size=min(cfg.bn_images, len(rows)), replace=False))
        chosen = (perception.preprocess(images.frames[rows[b]]).to(device) for b in _batches(len(rows), cfg.batch_size))
        batches = track(chosen, "re-estimating BatchNorm", len(_batches(len(rows), cfg.batch_size)), "batches")
        bn_frames = reestimate_batchnorm(perception, batches)  # no copy of the chosen frames
        log(
            f"re-estimated BatchNorm statistics on {bn_frames} scene frames"
            if bn_frames
            else f"{backbone.name} has no BatchNorm layers: nothing to re-estimate"
        )
    t1 = time.perf_counter()
    scene_images = heldout_scene_images(cfg, camera, expert or ExpertConfig(), train_conditions)
    if scene_images is not None:
        log(
            f"rendered {len(scene_images.frames)} images of the held-out scenes ({', '.join(cfg.holdout_scenes)}) "
            f"in {time.perf_counter() - t1:.1f} s"
        )
    report = transfer_learn(perception, images, train_mask, cfg, log, scene_images, folder, device)
    report["heldout_scenes"] = list(cfg.holdout_scenes)
    report.update(
        {
            "backbone": backbone.name,
            "weights": perception.weights,
            "input_size": backbone.input_size,
            "pooling": pooling.kind,
            "train_conditions": train_conditions,
            "heldout_conditions": heldout,
            "images": len(images.frames),
            "bn_frames": bn_frames,
            "seconds_images": seconds_images,
            "seconds_total": time.perf_counter() - t0,
        }
    )
    perception.report = report
    return PretrainResult(perception, report)
