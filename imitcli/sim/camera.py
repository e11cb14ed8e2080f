"""The robot's forward camera: pybullet rendering with a condition's lighting, sky and exposure.

TinyRenderer (CPU) is the default and is deterministic. ``renderer='egl'`` loads pybullet's EGL
plugin for GPU rendering (Mesa's llvmpipe where there is no GPU); where that is not possible a
warning line is printed and TinyRenderer is used. A process that holds an EGL context cannot fork
a child that renders with EGL (the child hangs in the plugin's start-up, in Mesa's state copied
mid-use), so world processes are spawned then (:class:`imitcli.learn.parallel.WorldPool`), and
pretraining renders its images itself rather than in forked processes (:func:`holds_egl`).
"""

from __future__ import annotations

import importlib
import math
import sys

import numpy as np
import pybullet as p

from imitcli.config import CameraConfig
from imitcli.sim.robot import Pose, camera_mount
from imitcli.sim.scene import Condition

_egl_loaded = False  # whether this process has loaded the EGL plugin (its state outlives the world)


def holds_egl() -> bool:
    """Whether this process has loaded the EGL plugin, so that a child forked from it would hang."""
    return _egl_loaded


def load_egl(cid: int) -> bool:
    """Try to load the EGL renderer plugin into client ``cid``; True when it is usable."""
    global _egl_loaded
    try:
        import pkgutil

        loader = pkgutil.get_loader("eglRenderer")
        if loader is None:
            return False
        if "torch" in sys.modules:  # a process that learns, not only renders
            # Mesa's llvmpipe loads its LLVM with the plugin; torch._dynamo, which pretraining's
            # AdamW imports on its first step (the heads' L-BFGS no longer does, see
            # imitcli.learn.eager), then loads triton's, and that import segfaults. In the other
            # order the two live together.
            importlib.import_module("torch._dynamo")
        plugin = p.loadPlugin(loader.get_filename(), "_eglRendererPlugin", physicsClientId=cid)  # type: ignore[attr-defined]
    except (ImportError, AttributeError, p.error):
        return False
    _egl_loaded = _egl_loaded or plugin >= 0
    return plugin >= 0


class Camera:
    """Renders RGB frames from the camera mount of a robot pose."""

    def __init__(self, cid: int, cfg: CameraConfig) -> None:
        self.cid = cid
        self.cfg = cfg
        self.renderer = p.ER_TINY_RENDERER
        if cfg.renderer == "egl":
            if load_egl(cid):
                self.renderer = p.ER_BULLET_HARDWARE_OPENGL
            else:
                print(
                    "warning: camera.renderer=egl: the EGL plugin is not available; using TinyRenderer",
                    file=sys.stderr,
                )
        self.projection = p.computeProjectionMatrixFOV(
            cfg.fov_deg, cfg.width / cfg.height, cfg.near_m, cfg.far_m, physicsClientId=cid
        )

    @property
    def renderer_name(self) -> str:
        """Which renderer draws the frames: ``egl`` (the plugin loaded) or ``tiny`` (TinyRenderer)."""
        return "egl" if self.renderer == p.ER_BULLET_HARDWARE_OPENGL else "tiny"

    def view(self, pose: Pose) -> list[float]:
        """View matrix of the camera on a robot at ``pose`` (pitched by ``pitch_deg``)."""
        eye = camera_mount(pose, self.cfg.mount_height_m)
        pitch = math.radians(self.cfg.pitch_deg)
        forward = (
            math.cos(pitch) * math.cos(pose.yaw),
            math.cos(pitch) * math.sin(pose.yaw),
            math.sin(pitch),
        )
        target = (eye[0] + forward[0], eye[1] + forward[1], eye[2] + forward[2])
        up = (-math.sin(pitch) * math.cos(pose.yaw), -math.sin(pitch) * math.sin(pose.yaw), math.cos(pitch))
        return list(p.computeViewMatrix(eye, target, up, physicsClientId=self.cid))

    def render(self, pose: Pose, cond: Condition) -> np.ndarray:
        """An RGB uint8 frame (height, width, 3) under the lighting of ``cond``."""
        _, _, rgba, depth, _ = p.getCameraImage(
            self.cfg.width,
            self.cfg.height,
            viewMatrix=self.view(pose),
            projectionMatrix=self.projection,
            lightDirection=list(cond.light_direction),
            lightColor=list(cond.light_colour),
            lightDistance=10.0,
            shadow=int(cond.shadow),
            lightAmbientCoeff=cond.ambient,
            lightDiffuseCoeff=cond.diffuse,
            lightSpecularCoeff=cond.specular,
            renderer=self.renderer,
            flags=p.ER_NO_SEGMENTATION_MASK,  # 7% of a frame; the depth buffer already shows the sky
            physicsClientId=self.cid,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(self.cfg.height, self.cfg.width, 4)[:, :, :3]
        mask = np.asarray(depth).reshape(self.cfg.height, self.cfg.width) >= 1.0
        frame = rgb.copy()
        # Where no body was hit (depth at the far plane) the renderer leaves white; paint the sky instead.
        frame[mask] = (np.asarray(cond.sky) * 255).astype(np.uint8)
        if cond.brightness != 1.0:
            frame = np.clip(frame.astype(np.float32) * cond.brightness, 0, 255).astype(np.uint8)
        return frame
