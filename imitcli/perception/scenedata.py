"""Scene images with ground-truth scene-state targets for transfer learning.

Per condition, the images are spread over the scenes; each sample starts at a perturbed pose along
the track (lane, off-lane and obstacle states alike) and follows the autopilot for a few steps, so
the images also hold the recovery states an agent visits. The targets are the simulator's scene
quantities (``SimWorld.TARGET_NAMES``), never the expert's actions: the imitation stays honest and
one perception module serves every task.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from imitcli.config import CameraConfig, ExpertConfig, PerceptionConfig
from imitcli.errors import ConfigError
from imitcli.perception.augment import sensor_jitter


@dataclass
class SceneImages:
    """Frames, their scene-state targets and the condition each was rendered under."""

    frames: np.ndarray  # (N, H, W, 3) uint8
    targets: np.ndarray  # (N, K) float32
    condition: np.ndarray  # (N,) int, index into ``conditions``
    conditions: list[str]
    target_names: tuple[str, ...]
    drive: np.ndarray  # (N,) int, the perturbed start an image's short drive began from
    look: np.ndarray | None = None  # (N,) str, what was rendered: a condition name, or "random"

    def subset(self, mask: np.ndarray) -> SceneImages:
        """The images where ``mask`` holds."""
        return SceneImages(
            self.frames[mask],
            self.targets[mask],
            self.condition[mask],
            self.conditions,
            self.target_names,
            self.drive[mask],
            None if self.look is None else self.look[mask],
        )


def resolve_conditions(cfg: PerceptionConfig) -> tuple[list[str], list[str]]:
    """(training conditions, held-out conditions) of a perception config.

    ``conditions: null`` takes every condition of the first scene; the last ``holdout_conditions``
    of the list are held out for the R^2 report.
    """
    from imitcli.sim import load_scene

    if not cfg.scenes:
        raise ConfigError("config error: perception.scenes is empty; name at least one scene")
    names = list(cfg.conditions) if cfg.conditions else load_scene(cfg.scenes[0]).condition_names
    for scene_name in cfg.scenes:
        missing = sorted(set(names) - set(load_scene(scene_name).condition_names))
        if missing:
            raise ConfigError(f"config error: perception.conditions: scene {scene_name} has no {missing[0]!r}")
    if cfg.holdout_conditions >= len(names):
        raise ConfigError(
            f"config error: perception.holdout_conditions={cfg.holdout_conditions} leaves no training "
            f"condition out of {len(names)}"
        )
    split = len(names) - cfg.holdout_conditions
    return names[:split], names[split:]


def generate_scene_images(
    cfg: PerceptionConfig,
    camera: CameraConfig,
    expert: ExpertConfig,
    conditions: list[str],
    per_condition: int,
    seed: int,
) -> SceneImages:
    """Render ``per_condition`` images under each condition, spread evenly over ``cfg.scenes`` and
    ``cfg.random_scenes`` random layouts (:mod:`imitcli.sim.procedural`, with the first scene's
    named conditions).

    In the training conditions (all but the last ``cfg.holdout_conditions``), a fraction
    ``cfg.random_looks`` of the drives is rendered in a random look instead of the named condition
    (:func:`imitcli.sim.looks.random_look`), and with ``cfg.sensor_jitter`` every training image
    gets a random camera response (:func:`imitcli.perception.augment.sensor_jitter`). The held-out
    conditions are always rendered as they are.

    Args:
        cfg: scenes, pose perturbation, autopilot steps, look and sensor randomisation.
        camera: the robot camera (the frames are at its resolution).
        expert: the autopilot that drives after each perturbed pose.
        conditions: condition names, all present in every scene.
        per_condition: images per condition.
        seed: seeds the poses; the same arguments give the same images.
    """
    from imitcli.sim import Autopilot, SimWorld
    from imitcli.sim.looks import random_look

    rng = np.random.default_rng(seed)
    look_rng = np.random.default_rng([seed, 1])  # its own stream: the poses stay those of random_looks=0
    training = len(conditions) - cfg.holdout_conditions
    autopilot = Autopilot(expert)
    frames: list[np.ndarray] = []
    targets: list[np.ndarray] = []
    labels: list[int] = []
    drives: list[int] = []
    looks: list[str] = []
    from imitcli.sim.procedural import random_scenes

    scenes: list[Any] = [*cfg.scenes, *random_scenes(cfg.random_scenes, seed, cfg.scenes[0])]
    worlds = [SimWorld(scene, camera, condition=conditions[0], seed=seed) for scene in scenes]
    try:
        for index, condition in enumerate(conditions):
            for w in worlds:
                w.set_condition(condition)
            for j in range(per_condition):
                # Round-robin over scenes and a fresh perturbed pose every drive_steps + 1 images.
                world = worlds[(j // (cfg.drive_steps + 1)) % len(worlds)]
                randomised = index < training
                if j % (cfg.drive_steps + 1) == 0:
                    if randomised and cfg.random_looks > 0:
                        if look_rng.random() < cfg.random_looks:
                            world.set_look(random_look(look_rng))
                        else:
                            world.set_condition(condition)
                    pose = world.random_pose(rng, lateral_sigma=cfg.lateral_sigma, heading_sigma=cfg.heading_sigma)
                    frame = world.reset(pose=pose)
                else:
                    steer, throttle = autopilot.act(world)
                    # At least some motion, so a braking autopilot does not repeat the same frame.
                    stepped = world.step(steer, max(throttle, 0.3))
                    frame = stepped if stepped is not None else world.render()
                if randomised and cfg.sensor_jitter:
                    frame = sensor_jitter(frame, look_rng)
                frames.append(frame)
                targets.append(world.scene_targets())
                labels.append(index)
                drives.append(index * per_condition + j // (cfg.drive_steps + 1))
                looks.append(world.condition_name)
        names = tuple(worlds[0].TARGET_NAMES)
    finally:
        for w in worlds:
            w.close()
    return SceneImages(
        np.stack(frames) if frames else np.zeros((0, camera.height, camera.width, 3), np.uint8),
        np.stack(targets).astype(np.float32) if targets else np.zeros((0, 6), np.float32),
        np.asarray(labels, dtype=np.int64),
        list(conditions),
        names,
        np.asarray(drives, dtype=np.int64),
        np.asarray(looks, dtype=str),
    )
