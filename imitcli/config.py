"""Config schemas (dataclasses) and their validation.

Hydra composes ``conf/``; :func:`validate` merges the result onto these schemas so that an unknown
key, a wrong type or an out-of-range value becomes one :class:`ConfigError` line naming the key.
Ranges and choices are declared next to each field with :func:`spec`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from imitcli.device import DEVICES
from imitcli.errors import ConfigError
from imitcli.paths import conf_dir


def spec(
    default: Any = dataclasses.MISSING,
    *,
    low: float | None = None,
    high: float | None = None,
    open_low: bool = False,
    open_high: bool = False,
    choices: tuple[Any, ...] | None = None,
    factory: Any = dataclasses.MISSING,
    doc: str = "",
) -> Any:
    """A dataclass field with its allowed range or choices and a one-line description."""
    meta = {
        "low": low,
        "high": high,
        "open_low": open_low,
        "open_high": open_high,
        "choices": choices,
        "doc": doc,
    }
    if factory is not dataclasses.MISSING:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


DEVICE_DOC = "where the networks run: auto (a CUDA GPU where torch sees one, else the CPU), cpu, cuda"
RUNTIMES = ("torch", "onnx")  # what runs a frozen perception: torch, or its exported graph in onnxruntime


# --------------------------------------------------------------------------------------- simulator
@dataclass
class SceneConfig:
    """Which track scene to load and under which lighting condition."""

    name: str = spec("overtake", doc="shipped scene name (scenes/<name>.yaml) or a path to a scene file")
    condition: str = spec("noon", doc="named condition of the scene file (lighting, colours)")
    start: int = spec(0, low=0, doc="index of the start pose in the scene file")


@dataclass
class CameraConfig:
    """The robot's forward camera."""

    width: int = spec(128, low=16, high=1024, doc="image width in pixels")
    height: int = spec(128, low=16, high=1024, doc="image height in pixels")
    fov_deg: float = spec(75.0, low=10.0, high=170.0, doc="vertical field of view")
    rate_hz: float = spec(10.0, low=0.5, high=120.0, open_low=False, doc="frames (control steps) per second")
    mount_height_m: float = spec(0.12, low=0.01, high=1.0, doc="camera height above the ground")
    pitch_deg: float = spec(-20.0, low=-89.0, high=30.0, doc="camera pitch, negative looks down")
    near_m: float = spec(0.02, low=0.001, high=1.0, doc="near clipping plane")
    far_m: float = spec(8.0, low=0.5, high=100.0, doc="far clipping plane")
    renderer: str = spec("tiny", choices=("tiny", "egl"), doc="pybullet TinyRenderer or the EGL plugin")


@dataclass
class ExpertConfig:
    """The autopilot expert (ground-truth pure pursuit on the right lane, passing and braking)."""

    kind: str = spec("autopilot", choices=("autopilot",), doc="which expert labels the frames")
    lookahead_m: float = spec(0.45, low=0.05, high=5.0, doc="pure-pursuit lookahead distance")
    cruise_throttle: float = spec(0.6, low=0.0, high=1.0, doc="throttle on a clear road")
    steer_gain: float = spec(1.0, low=0.0, high=10.0, doc="scale on the pure-pursuit steer command")
    pass_clearance_m: float = spec(
        0.06, low=0.0, high=0.5, doc="lateral gap kept to an obstacle while passing it on its left"
    )
    pass_ahead_m: float = spec(1.2, low=0.1, high=10.0, doc="start moving out this far before an obstacle")
    pass_behind_m: float = spec(0.55, low=0.0, high=10.0, doc="start returning this far after its far face")
    ramp_m: float = spec(0.7, low=0.05, high=5.0, doc="length of the move-out and the return")
    brake_distance_m: float = spec(
        0.25, low=0.02, high=5.0, doc="stop this far before a wall or an obstacle it cannot pass"
    )
    slow_zone_m: float = spec(0.5, low=0.01, high=5.0, doc="throttle ramps down over this distance")
    min_throttle: float = spec(0.08, low=0.0, high=1.0, doc="below this the expert stops outright")
    foresight_m: float = spec(
        0.8, low=0.0, high=5.0, doc="looks this far along its own path for obstacles and objects it would touch; 0: off"
    )
    evade_throttle: float = spec(0.3, low=0.0, high=1.0, doc="throttle at most while it steers away from a touch")

    def check(self, prefix: str = "") -> None:
        """The move-out ramp must fit inside the approach distance."""
        if self.ramp_m > self.pass_ahead_m:
            raise ConfigError(
                f"config error: {prefix}ramp_m={self.ramp_m} exceeds "
                f"{prefix}pass_ahead_m={self.pass_ahead_m}; make the ramp shorter or start earlier"
            )


@dataclass
class DriveConfig:
    """`imitcli drive`: one episode with the autopilot or a saved policy."""

    frames: int = spec(2000, low=1, doc="number of frames (control steps) to drive")
    policy: str | None = spec(None, doc="path to a saved policy (pi_N.pt); null drives the autopilot")
    video: bool = spec(True, doc="write the camera frames as a video")
    video_format: str = spec("avi", choices=("avi", "mp4"), doc="MJPG .avi or mp4v .mp4")
    runtime: str = spec(
        "torch", choices=RUNTIMES, doc="a .pt policy's perception: torch, or its exported graph in onnxruntime"
    )


@dataclass
class DriveApp:
    """Top-level config of `imitcli drive`."""

    seed: int = spec(0, low=0, doc="seed of every random choice")
    run_name: str = spec("drive", doc="name prefix of the run directory")
    threads: int = spec(0, low=0, doc="threads of the policy's CNN; 0 = the cores that are free now")
    device: str = spec("auto", choices=DEVICES, doc=DEVICE_DOC)
    scene: SceneConfig = spec(factory=SceneConfig)
    camera: CameraConfig = spec(factory=CameraConfig)
    expert: ExpertConfig = spec(factory=ExpertConfig)
    drive: DriveConfig = spec(factory=DriveConfig)


# ------------------------------------------------------------------------------------------ DAgger
@dataclass
class DaggerConfig:
    """Algorithm 1: iterations, frames, beta schedule, mixing mode and evaluation."""

    iterations: int = spec(15, low=1, high=1000, doc="N, the number of DAgger iterations")
    frames: int = spec(300, low=1, doc="f, frames sampled per iteration with pi_mix")
    rollouts: int = spec(
        1, low=1, high=32, doc="episodes the f frames come from, each from its own start pose (1: the paper's)"
    )
    beta0: float = spec(0.7, low=0.0, high=1.0, open_low=True, open_high=True, doc="beta = beta0^(i-1)")
    schedule: str = spec("exponential", choices=("exponential", "linear", "constant"), doc="beta schedule")
    mixing: str = spec("blend", choices=("blend", "sample", "gated"), doc="how pi_mix mixes the actions")
    gate_lateral_m: float = spec(0.15, low=0.0, open_low=True, doc="gated: lateral offset envelope")
    gate_heading_deg: float = spec(35.0, low=0.0, high=180.0, open_low=True, doc="gated: heading envelope")
    eval_episodes: int = spec(3, low=1, doc="E, evaluation episodes per iteration (fixed start poses)")
    eval_frames: int = spec(200, low=1, doc="frames of each evaluation episode")
    throttle: str = spec("agent", choices=("agent", "constant"), doc="executed throttle source")
    constant_throttle: float = spec(0.6, low=0.0, high=1.0, doc="the throttle when throttle=constant")
    keep_frames: bool = spec(False, doc="store the RGB frames in the dataset too")
    world_processes: bool = spec(
        True, doc="drive the evaluation and the next training rollout in lock-step, one world process each"
    )
    start_lateral_m: float = spec(0.08, low=0.0, high=1.0, doc="sigma of the start poses' lateral offset")
    start_heading_deg: float = spec(10.0, low=0.0, high=90.0, doc="sigma of the start poses' heading")
    start_near_obstacles: float = spec(
        0.0,
        low=0.0,
        high=1.0,
        doc="share of training start poses 0.25-1 m before an obstacle, where a perturbed robot must evade",
    )
    conditions: Any = spec(
        "random", doc="training rollouts' looks: random (a draw per rollout, never a held-out one), a name or a list"
    )
    eval_conditions: Any = spec(None, doc="evaluation episodes' looks: null (scene.condition), a name or a list")
    scenes: list[str] = spec(
        factory=list, doc="scenes of one run (names or files, imitcli.learn.dagger); empty: the one scene.name"
    )
    scene_order: str = spec(
        "interleaved",
        choices=("interleaved", "sequential"),
        doc="with dagger.scenes: one rollout per scene per iteration, or N iterations per scene in turn",
    )
    anchor: float = spec(
        0.0,
        low=0.0,
        doc="sequential: EWC-style anchor lambda on each finished scene's linear heads (0: plain; head.solver=ridge)",
    )


# ------------------------------------------------------------ perception and learning module
MOBILENET_MEAN_STD = [0.5, 0.5, 0.5]
# How a frame is standardised before the CNN (imitcli.perception.preprocess_frames).
NORMALISATIONS = ("fixed", "per_frame")


@dataclass
class BackboneConfig:
    """The frozen CNN of the perception module (the paper's Section 3.1)."""

    name: str = spec(
        "mobilenet", choices=("mobilenet", "vgg19", "inceptionv3", "nature_cnn"), doc="convolutional backbone"
    )
    weights: str = spec(
        "random",
        doc="'random' (seeded by perception.seed), 'imagenet' (files under TORCH_HOME) or a checkpoint path",
    )
    init: str = spec(
        "delta_orthogonal", choices=("delta_orthogonal", "default"), doc="the random draw of weights=random"
    )
    download: bool = spec(True, doc="with weights=imagenet, try to fetch missing torchvision files")
    input_size: int = spec(96, low=32, high=512, doc="side of the square network input; frames are resized to it")
    mean: list[float] = spec(factory=lambda: list(MOBILENET_MEAN_STD), doc="per-channel mean of [0, 1] pixels")
    std: list[float] = spec(factory=lambda: list(MOBILENET_MEAN_STD), doc="per-channel std of [0, 1] pixels")
    normalisation: str = spec(
        "fixed",
        choices=NORMALISATIONS,
        doc="fixed: (x - mean) / std; per_frame: each frame's own channel mean and std (brightness and "
        "colour-cast invariant; see the perception guide for what it does to training)",
    )

    def check(self, prefix: str) -> None:
        """Three channels, positive std, an input large enough for the backbone."""
        if len(self.mean) != 3 or len(self.std) != 3:
            raise ConfigError(f"config error: {prefix}mean and {prefix}std need 3 values (R, G, B)")
        if min(self.std) <= 0:
            raise ConfigError(f"config error: {prefix}std={self.std} must be positive")
        if self.name == "inceptionv3" and self.input_size < 75:
            raise ConfigError(f"config error: {prefix}input_size={self.input_size}: inceptionv3 needs >= 75")


@dataclass
class PoolingConfig:
    """Pooling of the last feature map into the hypervector."""

    kind: str = spec("avg", choices=("avg", "max"), doc="global average (the paper's choice) or max pooling")


@dataclass
class HeadConfig:
    """The learning module: a steering head (tanh) and a throttle head (sigmoid) on the hypervector."""

    layout: str = spec("linear", doc="name of the layout in reports: linear, 1024-8, 1024-512, 1024-1024")
    hidden: list[int] = spec(factory=list, doc="hidden layer sizes, given for a 1024 hypervector")
    scale_hidden: bool = spec(True, doc="scale hidden sizes by hypervector_size / 1024 for other backbones")
    l2: float = spec(1e-3, low=0.0, doc="L2 penalty on the head weights (per row of D)")
    max_iter: int = spec(100, low=1, high=100000, doc="L-BFGS iterations per training of the heads")
    solver: str = spec(
        "lbfgs",
        choices=("lbfgs", "ridge"),
        doc="lbfgs: cross-entropy by L-BFGS; ridge: closed-form incremental (linear heads, ~10x faster)",
    )
    memory: int = spec(
        0, low=0, high=16, doc="the heads also see the k hypervectors before the frame (imitcli.memory); 0: the paper's"
    )
    memory_stride: int = spec(
        1,
        low=1,
        high=32,
        doc="frames between the hypervectors of the memory: h(t-s), h(t-2s), ..., h(t-ks); 1: the k frames just before",
    )
    slow_weight: float = spec(
        1.0,
        low=1.0,
        high=1000.0,
        doc="weight in the throttle head's loss of the frames whose label slows or stops (the rare frames "
        "where the expert evades or brakes; imitcli.learn.policy.slow_weights); 1: the paper's plain loss",
    )

    def check(self, prefix: str) -> None:
        """Hidden sizes are positive; the closed-form solver has linear heads and the plain loss."""
        if any(h < 1 for h in self.hidden):
            raise ConfigError(f"config error: {prefix}hidden={self.hidden} needs positive sizes")
        if self.solver == "ridge" and self.hidden:
            raise ConfigError(f"config error: {prefix}solver=ridge needs linear heads (use lbfgs)")
        if self.solver == "ridge" and self.slow_weight != 1.0:
            raise ConfigError(
                f"config error: {prefix}slow_weight={self.slow_weight} weighs the cross-entropy that "
                f"{prefix}solver=lbfgs fits; the closed-form ridge has none (use lbfgs, or slow_weight=1)"
            )


@dataclass
class PerceptionConfig:
    """Transfer learning of the perception module (`imitcli pretrain`) and its checkpoint cache."""

    checkpoint: str | None = spec(None, doc="a perception checkpoint to use as is; null = cache lookup/pretrain")
    scenes: list[str] = spec(factory=lambda: ["lane_keep", "obstacle", "brake_wall", "overtake"], doc="scenes drawn")
    conditions: list[str] | None = spec(None, doc="conditions to draw; null = every condition of the first scene")
    holdout_conditions: int = spec(2, low=0, doc="conditions left out of training, for the R^2 report")
    images_per_condition: int = spec(4000, low=1, doc="scene images per condition (the paper: 500 x 10)")
    trainable_layers: int | None = spec(
        None, low=0, doc="last layers (units) trained, the others frozen; null: the backbone's default (see describe)"
    )
    dropout: float = spec(
        0.5, low=0.0, high=1.0, open_high=True, doc="dropout on the hypervector while the last layers train"
    )
    epochs: int | None = spec(
        None, low=0, doc="epochs over the cached activations; 0 = BatchNorm only; null: the backbone's default"
    )
    lr: float = spec(1e-3, low=0.0, open_low=True, doc="Adam learning rate of the trained layers")
    target_weights: list[float] | None = spec(
        factory=lambda: [3.0, 3.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0],
        doc="weight of each scene-state target in the loss (imitcli.sim.targets.TARGET_NAMES order); null: equal",
    )
    weight_decay: float = spec(1e-4, low=0.0, doc="AdamW weight decay of the trained layers")
    batch_size: int = spec(64, low=1, doc="batch size of feature extraction and training")
    bn_reestimate: str = spec("auto", choices=("auto", "always", "never"), doc="auto: only with random weights")
    bn_images: int = spec(1000, low=1, doc="scene images used to re-estimate BatchNorm statistics")
    random_looks: float = spec(
        0.75, low=0.0, high=1.0, doc="fraction of training drives rendered in a random look (imitcli.sim.looks)"
    )
    sensor_jitter: bool = spec(True, doc="a random camera response on every training image (perception.augment)")
    random_scenes: int = spec(
        16, low=0, high=256, doc="random track layouts drawn beside perception.scenes (imitcli.sim.procedural)"
    )
    right_loops: float = spec(
        0.5, low=0.0, high=1.0, doc="share of the random closed loops that turn right (every shipped loop turns left)"
    )
    holdout_scenes: list[str] = spec(
        factory=lambda: ["chicane"], doc="scenes never rendered in training: the R^2 report's unseen layouts"
    )
    holdout_scene_images: int = spec(500, low=1, doc="images of the held-out scenes for the R^2 report")
    lateral_sigma: float = spec(0.08, low=0.0, doc="std of the lateral pose perturbation, metres")
    heading_sigma: float = spec(0.35, low=0.0, doc="std of the heading perturbation, radians")
    left_lane_poses: float = spec(
        0.3, low=0.0, high=1.0, doc="fraction of perturbed poses centred on the left (overtaking) lane"
    )
    drive_steps: int = spec(0, low=0, doc="autopilot steps recorded after each perturbed pose")
    render_processes: int = spec(
        0, low=0, doc="processes that render the images (the same images for any number); 0: one per core"
    )
    looks_per_pose: int = spec(
        1, low=1, high=8, doc="images of each training-condition pose, each in its own look (perception.consistency)"
    )
    consistency: float = spec(
        0.0, low=0.0, doc="weight of the loss that pulls the hypervectors of one pose in its looks together"
    )
    mirror: float = spec(
        0.0,
        low=0.0,
        high=1.0,
        doc="share of training images flipped left-right with their targets (right bends as often as left)",
    )
    swa: float = spec(
        0.0,
        low=0.0,
        high=1.0,
        open_high=True,
        doc="last share of the training steps whose weights are averaged (stochastic weight averaging); 0: off",
    )
    ridge: float | None = spec(None, low=0.0, doc="ridge penalty of the R^2 report; null: leave-one-condition-out")
    runtime: str = spec(
        "torch",
        choices=RUNTIMES,
        doc="what runs the frozen perception in train's rollouts: torch, or its exported ONNX graph in onnxruntime",
    )
    render_size: int | None = spec(
        None,
        low=16,
        high=1024,
        doc="height of the images pretraining renders with the camera's optics and aspect ratio (each resized to "
        "the network's input as a camera frame is); null: the camera's own size",
    )
    seed: int = spec(0, low=0, doc="seed of weight init, image sampling and training")
    cache_dir: str = spec("runs/perception_cache", doc="where perception checkpoints are stored by content key")

    def images_camera(self, camera: CameraConfig) -> CameraConfig:
        """The camera pretraining renders its images with: ``camera``'s optics and aspect ratio,
        ``render_size`` pixels high."""
        if self.render_size is None:
            return camera
        width = max(1, round(self.render_size * camera.width / camera.height))
        return dataclasses.replace(camera, width=width, height=self.render_size)


@dataclass
class PretrainApp:
    """Top-level config of `imitcli pretrain`."""

    seed: int = spec(0, low=0, doc="seed of the run (the perception's own seed is perception.seed)")
    run_name: str = spec("pretrain", doc="name prefix of the run directory")
    threads: int = spec(0, low=0, doc="torch threads; 0 = the cores that are free now")
    device: str = spec("auto", choices=DEVICES, doc=DEVICE_DOC)
    ship: bool = spec(
        False, doc="also copy the checkpoint into the package (imitcli/checkpoints), found before the cache"
    )
    compare_shipped: bool = spec(
        False, doc="pretrain afresh in the run folder and report how far the R^2 read-outs are from the shipped file's"
    )
    backbone: BackboneConfig = spec(factory=BackboneConfig)
    pooling: PoolingConfig = spec(factory=PoolingConfig)
    perception: PerceptionConfig = spec(factory=PerceptionConfig)
    camera: CameraConfig = spec(factory=CameraConfig)
    expert: ExpertConfig = spec(factory=ExpertConfig)


@dataclass
class DescribeApp:
    """Top-level config of `imitcli describe`."""

    seed: int = spec(0, low=0, doc="seed of the run")
    threads: int = spec(0, low=0, doc="torch threads; 0 = the cores that are free now")
    backbone: BackboneConfig = spec(factory=BackboneConfig)
    pooling: PoolingConfig = spec(factory=PoolingConfig)
    head: HeadConfig = spec(factory=HeadConfig)
    perception: PerceptionConfig = spec(factory=PerceptionConfig)
    camera: CameraConfig = spec(factory=CameraConfig)
    expert: ExpertConfig = spec(factory=ExpertConfig)


@dataclass
class AdaptConfig:
    """`imitcli adapt`: AdaBN, the perception's BatchNorm statistics re-estimated on unlabelled frames."""

    video: str | None = spec(None, doc="a video file (read with OpenCV) whose frames show the new look")
    folder: str | None = spec(
        None, doc="a folder of frames: frames.npz of `imitcli deploy --record DIR`, or .png/.jpg files"
    )
    scene: str | None = spec(None, doc="render the frames in the simulator: a shipped scene name or a scene file")
    condition: str | None = spec(None, doc="with adapt.scene: the scene's condition the frames are rendered under")
    frames: int = spec(500, low=1, doc="at most this many frames are used (the first ones of a video or folder)")
    batch_size: int = spec(
        64, low=2, doc="frames per batch of the statistics (near-equal batches; their average is kept)"
    )
    out: str | None = spec(None, doc="the adapted file; null: <source stem>_adapted.pt next to the source")

    def sources(self) -> list[str]:
        """The frame sources that were given, as ``adapt.<key>=<value>``."""
        given = (("video", self.video), ("folder", self.folder), ("scene", self.scene))
        return [f"adapt.{key}={value}" for key, value in given if value]

    def check(self, prefix: str) -> None:
        """Exactly one frame source; a condition goes with a scene and a scene needs one."""
        sources = self.sources()
        if not sources:
            raise ConfigError(
                f"config error: {prefix.rstrip('.')}: no frame source; give one of {prefix}video=FILE, "
                f"{prefix}folder=DIR or {prefix}scene=NAME {prefix}condition=NAME"
            )
        if len(sources) > 1:
            raise ConfigError(
                f"config error: {prefix.rstrip('.')}: {' and '.join(sources)} are {len(sources)} frame sources; "
                "give one"
            )
        if self.condition and not self.scene:
            raise ConfigError(f"config error: {prefix}condition belongs to {prefix}scene=NAME; add it or drop it")
        if self.scene and not self.condition:
            raise ConfigError(
                f"config error: {prefix}scene={self.scene} needs {prefix}condition=NAME, the look to adapt to"
            )


@dataclass
class AdaptApp:
    """Top-level config of `imitcli adapt SOURCE_MODEL`."""

    seed: int = spec(0, low=0, doc="seed of the simulator's poses (adapt.scene)")
    threads: int = spec(0, low=0, doc="torch threads; 0 = the cores that are free now")
    camera: CameraConfig = spec(factory=CameraConfig)
    expert: ExpertConfig = spec(factory=ExpertConfig)
    adapt: AdaptConfig = spec(factory=AdaptConfig)


# ------------------------------------------------------------- end of perception and learning module


# ------------------------------------------------------------------------------------------- train
@dataclass
class TrackingConfig:
    """Where a run is tracked besides its run directory (``tracking=mlflow``; see imitcli.tracking)."""

    kind: str = spec("none", choices=("none", "mlflow"), doc="none, or log each run (and sweep) to MLflow")
    uri: str | None = spec(None, doc="MLflow tracking URI; null: sqlite:///<runs folder>/mlflow.db")
    experiment: str = spec("imitcli", doc="MLflow experiment the runs go to")


@dataclass
class TrainApp:
    """Top-level config of `imitcli train` (and of every job of `imitcli sweep`)."""

    seed: int = spec(0, low=0, doc="seed of every random choice of the run")
    run_name: str = spec("train", doc="name prefix of the run directory")
    resume: str | None = spec(None, doc="a run directory to continue from its last completed iteration")
    init: str | None = spec(
        None, doc="a policy file whose heads the run starts from (a driving prior); it must share the run's perception"
    )
    init_data: bool = spec(
        False, doc="with init: D starts with the dataset of the init policy's run up to its iteration"
    )
    threads: int = spec(
        0, low=0, doc="torch threads of the run's CNN; 0 = the cores less one per world process (at least 1)"
    )
    device: str = spec("auto", choices=DEVICES, doc=DEVICE_DOC)
    scene: SceneConfig = spec(factory=SceneConfig)
    camera: CameraConfig = spec(factory=CameraConfig)
    expert: ExpertConfig = spec(factory=ExpertConfig)
    backbone: BackboneConfig = spec(factory=BackboneConfig)
    pooling: PoolingConfig = spec(factory=PoolingConfig)
    head: HeadConfig = spec(factory=HeadConfig)
    perception: PerceptionConfig = spec(factory=PerceptionConfig)
    dagger: DaggerConfig = spec(factory=DaggerConfig)
    tracking: TrackingConfig = spec(factory=TrackingConfig)


@dataclass
class EvaluateConfig:
    """`imitcli evaluate`: the robustness matrix (policies x scenes x conditions)."""

    scenes: list[str] = spec(factory=lambda: ["overtake"], doc="scene names or files to evaluate in")
    conditions: Any = spec("all", doc="all (every condition of each scene), a name, or a list of names")
    episodes: int = spec(6, low=1, high=64, doc="episodes per cell, one world process each")
    frames: int = spec(300, low=1, doc="frames of each episode")
    seed: int = spec(0, low=0, doc="seed of the fixed start poses (the same for every policy and condition)")
    start_lateral_m: float = spec(0.08, low=0.0, high=1.0, doc="sigma of the start poses' lateral offset")
    start_heading_deg: float = spec(10.0, low=0.0, high=90.0, doc="sigma of the start poses' heading")
    world_processes: bool = spec(True, doc="drive a cell's episodes in lock-step, one world process each")
    runtime: str = spec(
        "torch", choices=RUNTIMES, doc="a .pt policy's perception: torch, or its exported graph in onnxruntime"
    )
    out: str | None = spec(None, doc="output folder; null: <run>/evaluation, <sweep>/evaluation or <policy>_evaluation")


@dataclass
class EvaluateApp:
    """Top-level config of `imitcli evaluate`."""

    threads: int = spec(0, low=0, doc="torch threads; 0 = the cores the world processes leave (at least 1)")
    device: str = spec("auto", choices=DEVICES, doc=DEVICE_DOC)
    camera: CameraConfig = spec(factory=CameraConfig)
    expert: ExpertConfig = spec(factory=ExpertConfig)
    evaluate: EvaluateConfig = spec(factory=EvaluateConfig)


# ------------------------------------------------------------- on-robot training: gamepad expert
@dataclass
class GamepadConfig:
    """Which joystick is the expert and how its axes and buttons map (conf/gamepad/)."""

    name: str = spec("f710", doc="name of the preset, for logs")
    device: str | None = spec(None, doc="use the first joystick whose name contains this; null = the first one")
    steer_axis: int = spec(3, low=0, high=31, doc="axis that steers (-1 full left .. +1 full right)")
    steer_invert: bool = spec(False, doc="flip the steer axis")
    throttle_axis: int = spec(1, low=0, high=31, doc="axis that sets the throttle")
    throttle_invert: bool = spec(True, doc="flip the throttle axis (a stick reads -1 when pushed forward)")
    throttle_range: str = spec(
        "half", choices=("half", "full"), doc="half: stick centre..forward is 0..1; full: the axis' -1..+1 is 0..1"
    )
    deadzone: float = spec(0.05, low=0.0, high=0.5, open_high=True, doc="stick values closer to rest read as rest")
    estop_button: int = spec(1, low=0, high=63, doc="sends ESTOP at once; latched")
    arm_button: int = spec(7, low=0, high=63, doc="clears a latched e-stop (throttle stick at rest)")
    end_button: int = spec(3, low=0, high=63, doc="ends the current iteration early")
    pause_button: int = spec(2, low=0, high=63, doc="pauses / resumes (also starts an iteration that waits)")

    def check(self, prefix: str) -> None:
        """Four distinct buttons and two distinct axes."""
        buttons = [self.estop_button, self.arm_button, self.end_button, self.pause_button]
        if len(set(buttons)) != 4:
            raise ConfigError(f"config error: {prefix}*_button={buttons}: the four buttons must differ")
        if self.steer_axis == self.throttle_axis:
            raise ConfigError(f"config error: {prefix}steer_axis and {prefix}throttle_axis must differ")


@dataclass
class PersonConfig:
    """The scripted person of sim-in-the-loop: the autopilot with a human's noise and reaction delay."""

    delay_s: float = spec(0.25, low=0.0, high=5.0, doc="reaction delay: the stick shows the command of this long ago")
    steer_noise: float = spec(0.08, low=0.0, high=1.0, doc="std of the slow (correlated) steer error")
    throttle_noise: float = spec(0.03, low=0.0, high=1.0, doc="std of the slow throttle error")
    noise_tau_s: float = spec(0.5, low=0.01, high=60.0, doc="correlation time of the hand's error")
    jitter: float = spec(0.02, low=0.0, high=1.0, doc="std of the per-frame stick jitter")
    seed: int = spec(0, low=0, doc="seed of the noise")
    presses: list[str] = spec(
        factory=list, doc="scripted button presses 'TICK:ACTION' (ACTION estop|arm|end|pause; a tick is one poll)"
    )

    def check(self, prefix: str) -> None:
        """Each press is 'TICK:ACTION' with a known action."""
        for press in self.presses:
            tick, _, action = press.partition(":")
            if not tick.isdigit() or action not in ("estop", "arm", "end", "pause"):
                raise ConfigError(
                    f"config error: {prefix}presses: {press!r} is not TICK:ACTION with ACTION estop|arm|end|pause"
                )


@dataclass
class OnRobotConfig:
    """`imitcli deploy --train`: where frames come from, where commands go, labels and AEF."""

    world: str = spec("robot", choices=("robot", "sim"), doc="a real robot (camera + board) or the simulator")
    person: str = spec(
        "gamepad", choices=("gamepad", "scripted"), doc="a person on a gamepad, or the scripted one (sim)"
    )
    camera: str = spec("0", doc="robot: camera index, video file or GStreamer pipeline")
    port: str | None = spec(None, doc="serial port of the board; null: no board (world=sim only, or dry_run)")
    dry_run: bool = spec(False, doc="robot world without a board")
    rate: float = spec(10.0, low=0.0, high=200.0, doc="frames per second of wall time; 0 = as fast as it goes (sim)")
    max_throttle: float = spec(1.0, low=0.0, high=1.0, doc="cap on the throttle sent")
    arm: bool = spec(False, doc="clear a board latched in ESTOP when starting")
    boot_wait: float = spec(1.5, low=0.0, high=10.0, doc="seconds a board needs after the port opens (0: pty)")
    cutoff_hz: float = spec(1.5, low=0.0, open_low=True, high=100.0, doc="low-pass cutoff on the expert's labels")
    reference_policy: str | None = spec(None, doc="a saved policy: AEF Eq. 2 against its steering on the same frames")
    start_policy: str | None = spec(None, doc="a saved policy whose heads are pi_1 (null: untrained heads)")
    start_paused: bool = spec(False, doc="each iteration waits for the pause button before it drives")
    gamepad_wait_s: float = spec(30.0, low=0.0, doc="how long to wait for a gamepad to be plugged in")
    adapt_frames: int = spec(
        0, low=0, doc="before DAgger, re-estimate the perception's BatchNorm statistics on this many camera frames"
    )


@dataclass
class DeployTrainApp:
    """Top-level config of `imitcli deploy --train`: DAgger with a person (or a scripted one) as the expert."""

    seed: int = spec(0, low=0, doc="seed of every random choice of the run")
    run_name: str = spec("onrobot", doc="name prefix of the run directory")
    threads: int = spec(0, low=0, doc="torch threads; 0 = the cores that are free now")
    scene: SceneConfig = spec(factory=SceneConfig)
    camera: CameraConfig = spec(factory=CameraConfig)
    expert: ExpertConfig = spec(factory=ExpertConfig)
    backbone: BackboneConfig = spec(factory=BackboneConfig)
    pooling: PoolingConfig = spec(factory=PoolingConfig)
    head: HeadConfig = spec(factory=HeadConfig)
    perception: PerceptionConfig = spec(factory=PerceptionConfig)
    dagger: DaggerConfig = spec(factory=DaggerConfig)
    gamepad: GamepadConfig = spec(factory=GamepadConfig)
    person: PersonConfig = spec(factory=PersonConfig)
    onrobot: OnRobotConfig = spec(factory=OnRobotConfig)

    def check(self, prefix: str) -> None:
        """Combinations the robot cannot do."""
        o = self.onrobot
        if o.world == "robot" and o.port is None and not o.dry_run:
            raise ConfigError("config error: onrobot.port: a robot run needs --port PORT (or --dry-run)")
        if o.person == "scripted" and o.world != "sim":
            raise ConfigError("config error: onrobot.person=scripted needs the simulator (--sim)")
        if o.person == "scripted" and o.start_paused:
            raise ConfigError(
                "config error: onrobot.start_paused waits for a person's pause button; the scripted person has none"
            )
        if o.world == "robot" and self.dagger.mixing == "gated":
            raise ConfigError(
                "config error: dagger.mixing=gated needs the simulator's ground-truth envelope; use blend or sample"
            )
        checkpoint = str(self.perception.checkpoint or "")
        if checkpoint.lower().endswith(".onnx"):
            if self.head.solver != "ridge" or self.head.hidden:
                raise ConfigError(
                    f"config error: perception.checkpoint={checkpoint}: an ONNX perception retrains numpy heads "
                    "in closed form; add head=linear head.solver=ridge"
                )
            if o.adapt_frames:
                raise ConfigError(
                    "config error: onrobot.adapt_frames re-estimates BatchNorm in torch, not in an ONNX perception; "
                    "adapt the .pt perception, then export it"
                )


# --------------------------------------------------------------------- end of on-robot training


SCHEMAS: dict[str, type] = {
    "drive": DriveApp,
    "pretrain": PretrainApp,
    "describe": DescribeApp,
    "adapt": AdaptApp,
    "train": TrainApp,
    "deploy_train": DeployTrainApp,
    "evaluate": EvaluateApp,
}


# -------------------------------------------------------------------------------------- validation
def _check_finite(value: Any, key: str) -> None:
    """Refuse NaN and +-inf (every comparison with NaN is false, so a range alone lets it through)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"config error: {key}={value} is not a finite number")
    if isinstance(value, list | tuple):
        for i, item in enumerate(value):
            _check_finite(item, f"{key}[{i}]")


def _check_field(value: Any, f: dataclasses.Field[Any], key: str) -> None:
    meta = f.metadata
    if value is None:
        return
    _check_finite(value, key)
    choices = meta.get("choices")
    if choices is not None and value not in choices:
        allowed = ", ".join(str(c) for c in choices)
        raise ConfigError(f"config error: {key}={value!r} is not one of: {allowed}")
    low, high = meta.get("low"), meta.get("high")
    if isinstance(value, bool) or not isinstance(value, int | float):
        return
    if low is not None and (value < low or (meta.get("open_low") and value == low)):
        raise ConfigError(f"config error: {key}={value} is out of range; {_range_text(meta)}")
    if high is not None and (value > high or (meta.get("open_high") and value == high)):
        raise ConfigError(f"config error: {key}={value} is out of range; {_range_text(meta)}")


def _range_text(meta: Any) -> str:
    low, high = meta.get("low"), meta.get("high")
    left = "(" if meta.get("open_low") else "["
    right = ")" if meta.get("open_high") else "]"
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return f"allowed {left}{lo}, {hi}{right}"


def check_ranges(obj: Any, prefix: str = "") -> None:
    """Check every field of a schema instance (recursively) against its declared range/choices."""
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        key = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            check_ranges(value, key + ".")
        else:
            _check_field(value, f, key)
    post = getattr(obj, "check", None)
    if callable(post):
        post(prefix)


def validate(cfg: DictConfig | dict[str, Any], schema: type) -> Any:
    """Merge a composed config onto ``schema`` and return the validated dataclass instance.

    Raises:
        ConfigError: one line naming the key for unknown keys, wrong types and bad values.
    """
    data = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else dict(cfg)
    assert isinstance(data, dict)
    data.pop("hydra", None)
    try:
        merged = OmegaConf.merge(OmegaConf.structured(schema), data)
        obj = OmegaConf.to_object(merged)
    except OmegaConfBaseException as exc:
        key = getattr(exc, "full_key", None) or "?"
        msg = str(exc).splitlines()[0]
        if "Key '" in msg and "not in" in msg:
            msg = f"unknown key (check its spelling; `imitcli {_name(schema)} --cfg job` lists the keys)"
        elif "is not a ListConfig" in msg:
            msg = f'takes a list: write {key}=[...] (quoted in a shell: "{key}=[a,b]")'
        raise ConfigError(f"config error: {key}: {msg}") from None
    check_ranges(obj)
    return obj


def _name(schema: type) -> str:
    for name, sch in SCHEMAS.items():
        if sch is schema:
            return name
    return "train"


def compose(command: str, overrides: list[str]) -> Any:
    """Compose ``conf/<command>.yaml`` with Hydra's compose API and validate it.

    Used for preflight checks before a Hydra app starts, and by tests.
    """
    return validate(composed(command, overrides), SCHEMAS[command])


def composed(command: str, overrides: list[str]) -> DictConfig:
    """``conf/<command>.yaml`` with ``overrides`` as Hydra composes it, not yet validated.

    Raises:
        ConfigError: Hydra refuses an override (one line).
    """
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.errors import HydraException

    try:
        with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3", job_name=command):
            return hydra_compose(config_name=command, overrides=list(overrides))
    except HydraException as exc:
        raise ConfigError(f"config error: {_hydra_message(exc)}") from None


def _hydra_message(exc: Exception) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    text = lines[0] if lines else type(exc).__name__
    if "Available options" in str(exc):
        start = next(i for i, ln in enumerate(lines) if ln.startswith("Available options")) + 1
        end = next((i for i, ln in enumerate(lines) if ln.startswith("Config search path")), len(lines))
        text = f"{text}; available: {', '.join(lines[start:end])}"
    elif text.startswith("Could not override"):
        text = f"{text} It is not a known key; check its spelling (`--cfg job` lists the keys)."
    return text


def resolve_file(value: str, folder: Path, suffix: str = ".yaml") -> Path:
    """A shipped name (looked up in ``folder``) or a path given by the user."""
    path = Path(value).expanduser()
    if path.suffix == suffix or path.exists() or "/" in value:
        return path
    return folder / f"{value}{suffix}"
