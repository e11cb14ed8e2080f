"""Config errors that need the scene files, checked before a command makes its output folder.

The schema checks a value on its own (a range, a choice); whether ``scene.start=7`` or
``scene.condition=fog`` exists, or whether the conditions named for training and evaluation are
in the scene, only the scene file knows. These used to surface once the run was under way, after
Hydra had made the run folder (and after a perception had been pretrained); every command that
writes a folder calls :func:`check_scene_choices` first. An explicit ``perception.checkpoint``
file is read there too (missing, not a checkpoint, a damaged manifest), as it failed only once
the run folder was made.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from imitcli.errors import ConfigError, SceneError


def check_scene_choices(cfg: Any) -> None:
    """Refuse (one line) a scene, start pose or condition that the scene files do not have.

    Looks at the sections ``cfg`` has: ``scene`` (file, condition, start index), ``perception``
    (its scenes and conditions) and, with ``dagger`` too, the rollout and evaluation conditions.
    An on-robot run (``onrobot.world=robot``) drives no scene, so its scene is not read: with an
    ONNX perception nothing here runs and the robot needs no shapely.

    Raises:
        SceneError: a missing or malformed scene file, an unknown condition or start pose.
        ConfigError: perception or dagger conditions the scenes do not have.
    """
    scene_cfg = getattr(cfg, "scene", None)
    on_robot = getattr(getattr(cfg, "onrobot", None), "world", "sim") != "sim"
    if scene_cfg is not None and not on_robot:
        from imitcli.sim import load_scene

        scene = load_scene(scene_cfg.name)
        scene.condition(scene_cfg.condition)
        n = len(scene.starts)
        if not 0 <= scene_cfg.start < n:
            raise SceneError(
                f"{scene.path}: starts: start pose {scene_cfg.start} does not exist; "
                f"the scene has {n} (scene.start=0..{n - 1})"
            )
    if getattr(cfg, "init", None):
        check_init_policy(cfg)
        if getattr(cfg, "init_data", False):
            from imitcli.learn.blocks import prior_blocks

            prior_blocks(Path(cfg.init))  # the prior's frames, read before any folder is made
    elif getattr(cfg, "init_data", False):
        raise ConfigError("config error: init_data=true needs init=runs/<run>/policies/pi_N.pt, the prior it reads")
    perception = getattr(cfg, "perception", None)
    if perception is None or str(perception.checkpoint or "").lower().endswith(".onnx"):
        return  # an ONNX perception (the torch-free robot) is fixed by its file: no scenes to draw
    if perception.checkpoint:
        check_checkpoint_file(Path(perception.checkpoint).expanduser())
    if scene_cfg is not None and getattr(cfg, "dagger", None) is not None:
        from imitcli.learn.scenes import check_scenes

        check_scenes(cfg)  # each scene of the run, its looks (the perception's too), the order's options
    else:
        from imitcli.sim.looks import resolve_conditions

        resolve_conditions(perception)


def check_device(cfg: Any) -> None:
    """Refuse (one UserError line) ``device=cuda`` where torch sees no GPU, before any folder is made.

    Not part of :func:`check_scene_choices`, which a sweep also runs on every job before it
    launches: a sweep's jobs may run on other machines (a cluster's GPU nodes), which check their
    own device when they start.
    """
    if getattr(cfg, "device", None):
        from imitcli.device import check_requested

        check_requested(cfg.device)


# what must match for a policy's heads to fit the run's, and what a policy saved before a key had
HEAD_LAYOUT = ("hidden", "scale_hidden", "memory", "memory_stride")
OLDER_POLICIES = {"memory": 0, "memory_stride": 1}


def check_init_policy(cfg: Any) -> None:
    """Refuse (one UserError line) an ``init`` policy that is missing, damaged, of another perception
    than the run's (by content key) or of another head layout; reads the file's manifest only."""
    from dataclasses import asdict

    from imitcli.errors import UserError
    from imitcli.learn.policy import POLICY_FORMAT
    from imitcli.perception.checkpoint import read_manifest, read_payload

    path = Path(cfg.init).expanduser()
    hint = "pass init=runs/<run>/policies/pi_N.pt"
    manifest = read_manifest(read_payload(path, POLICY_FORMAT, "init policy", hint), path, "init policy")
    theirs, ours = str(manifest.get("perception_key") or ""), run_perception_key(cfg)
    if theirs != ours:
        raise UserError(
            f"init={path}: its perception is {manifest.get('backbone')}-{theirs[:16] or '?'}, this run's is "
            f"{cfg.backbone.name}-{ours[:16]}; start from a policy trained on this run's perception"
        )
    head, saved = asdict(cfg.head), manifest.get("head", {})
    for key in HEAD_LAYOUT:
        theirs_value = saved.get(key, OLDER_POLICIES.get(key))
        if theirs_value != head[key]:
            raise UserError(
                f"init={path}: its heads have {key}={theirs_value}, this run's head.{key}={head[key]}; "
                f"pass head.{key}={theirs_value} or another policy"
            )


def run_perception_key(cfg: Any) -> str:
    """The content key of the perception a train config runs on (an explicit checkpoint's own key)."""
    from imitcli.perception.checkpoint import CHECKPOINT_FORMAT, content_key, read_manifest, read_payload

    if cfg.perception.checkpoint:
        path = Path(cfg.perception.checkpoint).expanduser()
        payload = read_payload(path, CHECKPOINT_FORMAT, "perception checkpoint", "set perception.checkpoint")
        return str(read_manifest(payload, path, "perception checkpoint").get("perception_key") or "")
    return content_key(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, getattr(cfg, "expert", None))


def check_checkpoint_file(path: Path) -> None:
    """Refuse (one UserError line) a ``perception.checkpoint`` that is missing, is no perception
    checkpoint or has a damaged manifest; reads the file, builds nothing."""
    from imitcli.perception.checkpoint import CHECKPOINT_FORMAT, read_manifest, read_payload

    hint = "set perception.checkpoint=... or null to pretrain"
    read_manifest(read_payload(path, CHECKPOINT_FORMAT, "perception checkpoint", hint), path, "perception checkpoint")
