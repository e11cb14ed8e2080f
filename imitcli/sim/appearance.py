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
        surface_kind = surface_texture(scene, cond, surface)
        for i, body in enumerate(bodies):
            colour, kind = surface_colour(scene, cond, surface), surface_kind
            if surface == "objects" and surface not in cond.colours:
                # Roadside objects carry their own colour in the scene file.
                colour = scene.objects[i].colour
            if surface == "obstacles":
                # An obstacle may carry its own colour and texture, which a condition's change overrides.
                ob = scene.obstacles[i]
                if ob.colour is not None and surface not in cond.colours:
                    colour = ob.colour
                kind = ob.texture if ob.texture is not None and surface not in cond.textures else kind
            texture = built.textures[kind]
            p.changeVisualShape(body, -1, rgbaColor=[*colour, 1.0], textureUniqueId=texture, physicsClientId=cid)
