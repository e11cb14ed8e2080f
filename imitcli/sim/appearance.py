"""Applying a condition's colour and texture changes to the bodies of a built scene."""

from __future__ import annotations

import pybullet as p

from imitcli.sim.build import Built
from imitcli.sim.scene import RGB, Condition, Scene


def surface_colour(scene: Scene, cond: Condition, surface: str) -> RGB:
    """The colour a surface has under ``cond``: the condition's change, else the scene's colour."""
    return cond.colours.get(surface, scene.colours[surface])


def surface_texture(scene: Scene, cond: Condition, surface: str) -> str:
    """The texture kind of a surface under ``cond`` ('plain' when none is set)."""
    return cond.textures.get(surface, scene.textures.get(surface, "plain"))


def apply_condition(cid: int, built: Built, scene: Scene, cond: Condition) -> None:
    """Recolour and retexture every scene body for ``cond`` (the robot keeps its own colours)."""
    for surface, bodies in built.surfaces.items():
        texture = built.textures[surface_texture(scene, cond, surface)]
        for i, body in enumerate(bodies):
            colour = surface_colour(scene, cond, surface)
            if surface == "objects" and surface not in cond.colours:
                # Roadside objects carry their own colour in the scene file.
                colour = scene.objects[i].colour
            p.changeVisualShape(body, -1, rgbaColor=[*colour, 1.0], textureUniqueId=texture, physicsClientId=cid)
