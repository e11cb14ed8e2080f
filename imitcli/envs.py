"""Gymnasium ids for imitcli's scenes: ``imitcli/<Scene>-v0``, one per shipped scene file.

``imitcli/LaneKeep-v0``, ``imitcli/BrakeWall-v0``, ``imitcli/Chicane-v0``, ``imitcli/Obstacle-v0``,
``imitcli/Overtake-v0`` make :class:`imitcli.sim.env.ImitEnv` on that scene; every keyword of the
env passes through ``gym.make`` (``condition="dusk"``, ``camera="small"``, ``scene="my.yaml"`` for
any scene file, ``terminate_on_collision=True``).

How the ids reach gymnasium, with no import of imitcli by the user: gymnasium 0.29 calls
:func:`register_envs` through the wheel's ``gymnasium.envs`` entry point when it is imported.
Gymnasium 1.0 dropped that plugin loading, so the wheel also ships a start-up hook
(:mod:`imitcli.gym_hook`, run by ``imitcli_gym.pth`` in site-packages) that calls it once
``import gymnasium`` has finished. Without the wheel (a bare checkout on ``PYTHONPATH``), import
this module or name it in the id: ``gym.make("imitcli.envs:imitcli/Overtake-v0")``. Registration is
cheap and idempotent: it reads the scene folder's file names and imports nothing heavy (the env
module loads at the first ``make``).
"""

from __future__ import annotations

from imitcli.paths import scenes_dir

NAMESPACE = "imitcli"
ENTRY_POINT = "imitcli.sim.env:ImitEnv"


def env_id(scene: str) -> str:
    """The gymnasium id of a shipped scene: ``lane_keep`` -> ``imitcli/LaneKeep-v0``."""
    return f"{NAMESPACE}/{''.join(part.capitalize() for part in scene.split('_'))}-v0"


def scene_ids() -> dict[str, str]:
    """Gymnasium id -> shipped scene name, in file-name order."""
    return {env_id(path.stem): path.stem for path in sorted(scenes_dir().glob("*.yaml"))}


def register_envs() -> None:
    """Register one id per shipped scene (ids already registered are left as they are)."""
    from gymnasium.envs.registration import register, registry

    for gym_id, scene in scene_ids().items():
        if gym_id not in registry:
            register(id=gym_id, entry_point=ENTRY_POINT, kwargs={"scene": scene})


register_envs()
