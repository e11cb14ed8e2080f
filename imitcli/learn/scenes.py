"""The scenes and looks of a train run, checked before anything is written.

Which scenes a run drives (``dagger.scenes``, or the one ``scene.name``) and which named conditions
its training rollouts and evaluation episodes take in each. Nothing here imports torch, so a
mistake in a scene or a look is answered at once.
"""

from __future__ import annotations

from typing import Any

from imitcli.sim.scene_file import load_scene


def run_scenes(cfg: Any) -> list[str]:
    """The scenes a train config drives: ``dagger.scenes`` (``procedural:train:N`` spelt out as
    ``layout:<seed>`` names), or the one ``scene.name``."""
    from imitcli.errors import ConfigError
    from imitcli.sim.procedural import expand_scene_names

    if not cfg.dagger.scenes:
        return [cfg.scene.name]
    try:
        return expand_scene_names(list(cfg.dagger.scenes))
    except ValueError as exc:
        raise ConfigError(f"config error: dagger.scenes: {exc}") from None


def check_scenes(cfg: Any) -> list[str]:
    """The names (from the scene files) of the run's scenes, checked before anything is written:
    each loads, none twice, each has the looks asked for, and the scene order's options fit.

    Raises:
        SceneError: a scene that is not shipped and not a file (one line naming it).
        ConfigError: a scene named twice, a look a scene lacks, or an anchor where it cannot work.
    """
    from imitcli.errors import ConfigError

    specs = run_scenes(cfg)
    names = [load_scene(s).name for s in specs]
    twice = [n for n in names if names.count(n) > 1]
    if twice:
        raise ConfigError(f"config error: dagger.scenes names {twice[0]} twice; list each scene once")
    for s in specs:
        run_conditions(cfg, s)
    d = cfg.dagger
    if d.anchor > 0:
        if len(specs) < 2:
            raise ConfigError(
                "config error: dagger.anchor anchors finished scenes: it needs several, dagger.scenes=[a,b,...]"
            )
        if d.scene_order != "sequential":
            raise ConfigError(
                "config error: dagger.anchor anchors finished scenes: it needs dagger.scene_order=sequential"
            )
        if cfg.head.hidden or cfg.head.solver != "ridge":
            raise ConfigError(
                "config error: dagger.anchor needs the closed-form linear heads: head=linear head.solver=ridge"
            )
    return names


def run_conditions(cfg: Any, scene_name: str | None = None) -> tuple[list[str], list[str]]:
    """(training rollout conditions, evaluation conditions) of a train config.

    ``dagger.conditions``: ``random`` (a fresh draw per rollout from the scene's conditions less the
    perception's held-out ones), one condition name, or a list. ``dagger.eval_conditions``: null
    (the scene's condition, ``scene.condition``), a name, or a list that evaluation episode k takes
    in turn. A held-out condition named for training is refused: it must stay unseen. ``scene_name``:
    one scene of ``dagger.scenes`` instead of ``scene.name``.
    """
    from imitcli.errors import ConfigError
    from imitcli.sim.looks import resolve_conditions

    scene = load_scene(scene_name or cfg.scene.name)
    heldout = set(resolve_conditions(cfg.perception)[1])

    def names(key: str, value: Any) -> list[str]:
        listed = [value] if isinstance(value, str) else list(value)
        if not listed or not all(isinstance(v, str) for v in listed):
            raise ConfigError(f"config error: dagger.{key}={value}: give random, a condition name or a list of names")
        for name in listed:
            if name not in scene.conditions:
                raise ConfigError(
                    f"config error: dagger.{key}: scene {scene.name} has no condition {name!r}; "
                    f"pick from {', '.join(scene.condition_names)}"
                )
        return listed

    spec = cfg.dagger.conditions
    if spec == "random":
        training = [c for c in scene.condition_names if c not in heldout]
    else:
        training = names("conditions", spec)
        leaked = [c for c in training if c in heldout]
        if leaked:
            raise ConfigError(
                f"config error: dagger.conditions: {leaked[0]} is held out of training "
                "(perception.holdout_conditions); it may only be evaluated"
            )
    if cfg.dagger.eval_conditions is None and cfg.scene.condition not in scene.conditions:
        raise ConfigError(
            f"config error: scene.condition={cfg.scene.condition}: scene {scene.name} has no such condition; "
            f"pick from {', '.join(scene.condition_names)}"
        )
    evaluation = (
        [cfg.scene.condition]
        if cfg.dagger.eval_conditions is None
        else names("eval_conditions", cfg.dagger.eval_conditions)
    )
    return training, evaluation
