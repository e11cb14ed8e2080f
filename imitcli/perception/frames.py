"""Unlabelled frames from outside the simulator's labels: a video, a folder, a simulated camera, a live camera.

The frame sources of `imitcli adapt` and `deploy --train --adapt-frames` (:mod:`.adapt`): a video
file (OpenCV), a folder (``frames.npz`` of ``imitcli deploy --record DIR`` or the parts of a
recording cut off, or ``.png``/``.jpg`` files), the simulator (random poses along the track under
one condition, driven a few steps by the autopilot, as :mod:`.scenedata` does) or a camera's read
function. Each yields RGB uint8 frames.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.config import CameraConfig, ExpertConfig, PerceptionConfig
from imitcli.deploy.recording import FRAMES_FILE, PART_GLOB
from imitcli.errors import ConfigError, UserError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
RECORDED_FRAMES = FRAMES_FILE  # what `imitcli deploy --record DIR` writes (key "frames", RGB uint8)
RECORDED_PARTS = PART_GLOB  # what it had written so far, if it was cut off


# ------------------------------------------------------------------------------------ frame sources
@dataclass
class FrameSource:
    """Frames of the new look, as RGB uint8 ``(H, W, 3)``, read lazily.

    Attributes:
        name: what the frames are, for the log and the report (``video runs/x.avi``).
        frames: the frames; only as many as asked for are read.
        empty: the one-line error when there is not a single frame.
    """

    name: str
    frames: Iterator[np.ndarray]
    empty: str


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Silence file descriptor 2: FFmpeg and libpng print their own complaints from C."""
    try:
        saved = os.dup(2)
    except OSError:  # no stderr at all
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def video_source(value: str, key: str = "adapt.video") -> FrameSource:
    """The frames of a video file, read with OpenCV.

    Raises:
        UserError: no such file, or one OpenCV cannot open.
    """
    import cv2

    path = Path(value).expanduser()
    if not path.is_file():
        raise UserError(f"{key}={value}: no such video file; pass a video OpenCV reads (.avi, .mp4)")
    with _quiet_stderr():
        capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        capture.release()
        raise UserError(
            f"{key}={value}: OpenCV cannot open it (not a video, damaged, or a codec this OpenCV lacks); "
            "convert it, e.g. to an MJPG .avi"
        )

    def frames() -> Iterator[np.ndarray]:
        try:
            while True:
                with _quiet_stderr():
                    ok, bgr = capture.read()
                if not ok:
                    return
                yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        finally:
            capture.release()

    empty = f"{key}={value}: OpenCV opens it but reads no frame from it (empty or damaged); pass another video"
    return FrameSource(f"video {path}", frames(), empty)


def _natural(path: Path) -> list[Any]:
    # frame_2.png before frame_10.png
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def folder_source(value: str, key: str = "adapt.folder") -> FrameSource:
    """The frames of a folder: ``frames.npz`` as ``imitcli deploy --record`` writes it, then image files.

    Raises:
        UserError: no such folder, or no frames in it.
    """
    folder = Path(value).expanduser()
    hint = f"`imitcli deploy --record DIR`'s {RECORDED_FRAMES}, or {'/'.join(IMAGE_SUFFIXES)} files"
    if not folder.is_dir():
        raise UserError(f"{key}={value}: no such folder; pass a folder of frames ({hint})")
    # A whole recording, else the parts of one that was cut off (each part is complete).
    whole = folder / RECORDED_FRAMES
    recorded = [whole] if whole.is_file() else sorted(folder.glob(RECORDED_PARTS))
    images = sorted((f for f in folder.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES and f.is_file()), key=_natural)
    if not recorded and not images:
        raise UserError(f"{key}={value}: the folder holds no frames; put {hint} there")

    def frames() -> Iterator[np.ndarray]:
        import cv2

        for path in recorded:
            yield from _recorded_frames(path, key)
        for image in images:
            with _quiet_stderr():
                bgr = cv2.imread(str(image), cv2.IMREAD_COLOR)
            if bgr is None:
                raise UserError(f"{key}={value}: cannot read image {image.name} (damaged?); remove it or replace it")
            yield cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)

    return FrameSource(f"folder {folder}", frames(), f"{key}={value}: the folder holds no frames; put {hint} there")


def _recorded_frames(path: Path, key: str) -> Iterator[np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            frames = data["frames"] if "frames" in data.files else None
    except Exception as exc:  # truncated, not a zip, pickled objects
        raise UserError(f"{key}: cannot read {path} ({type(exc).__name__}); record again or remove it") from None
    if frames is None or frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise UserError(f"{key}: {path} holds no RGB uint8 'frames' array (N, H, W, 3); record again or remove it")
    yield from frames


def drive_frames(
    world: Any,
    autopilot: Any,
    rng: np.random.Generator,
    lateral_sigma: float | None = None,
    heading_sigma: float | None = None,
    drive_steps: int | None = None,
) -> Iterator[np.ndarray]:
    """Endless simulator frames: a random perturbed pose, then ``drive_steps`` autopilot steps, and again.

    The same sampling as the perception's scene images (:mod:`.scenedata`, with the
    ``perception.*`` defaults for the perturbation), without their targets: nothing here is a label.
    """
    default = PerceptionConfig()
    lateral = default.lateral_sigma if lateral_sigma is None else lateral_sigma
    heading = default.heading_sigma if heading_sigma is None else heading_sigma
    steps = default.drive_steps if drive_steps is None else drive_steps
    for j in itertools.count():
        if j % (steps + 1) == 0:
            frame = world.reset(pose=world.random_pose(rng, lateral_sigma=lateral, heading_sigma=heading))
        else:
            steer, throttle = autopilot.act(world)
            # At least some motion, so a braking autopilot does not repeat the same frame.
            stepped = world.step(steer, max(throttle, 0.3))
            frame = stepped if stepped is not None else world.render()
        yield frame


def scene_source(scene: str, condition: str, camera: CameraConfig, expert: ExpertConfig, seed: int) -> FrameSource:
    """Frames rendered in the simulator under ``condition`` of ``scene`` (a shipped name or a file).

    Raises:
        SceneError: an unknown or malformed scene (one line from the scene loader).
        ConfigError: a condition the scene does not have.
    """
    from imitcli.sim import load_scene

    loaded = load_scene(scene)
    if condition not in loaded.condition_names:
        raise ConfigError(
            f"config error: adapt.condition={condition!r} is not a condition of scene {loaded.name} "
            f"({loaded.path}); pick one of: {', '.join(loaded.condition_names)}"
        )

    def frames() -> Iterator[np.ndarray]:
        from imitcli.sim import Autopilot, SimWorld

        with SimWorld(loaded, camera, condition=condition, seed=seed) as world:
            yield from drive_frames(world, Autopilot(expert), np.random.default_rng(seed))

    name = f"scene {loaded.name}, condition {condition}, {camera.width}x{camera.height} camera"
    return FrameSource(name, frames(), f"scene {loaded.name} rendered no frame")


def reader_source(read: Callable[[], np.ndarray | None], name: str) -> FrameSource:
    """Frames from a read function (a camera's), until it returns None."""

    def frames() -> Iterator[np.ndarray]:
        while (frame := read()) is not None:
            yield frame

    return FrameSource(name, frames(), f"{name} gave no frame; check that it is plugged in")
