"""A joystick that exists only inside SDL: ``SDL_JoystickAttachVirtual`` through ctypes on pygame's SDL.

pygame reads it through the same joystick code path as a real pad (device added/removed events,
axes, buttons), which is how the tests and the headless sim-in-the-loop rehearsal drive the
gamepad expert without /dev/uinput. The library loaded here must be the very SDL that pygame
uses (its bundled copy), or the virtual device would live in another SDL instance.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
from pathlib import Path

from imitcli.deploy.gamepad import pygame_module
from imitcli.errors import UserError

SDL_JOYSTICK_TYPE_GAMECONTROLLER = 1
AXIS_MAX = 32767


def _sdl_candidates() -> list[str]:
    import pygame

    root = Path(pygame.__file__).resolve().parent
    patterns = [
        str(root.parent / "pygame.libs" / "libSDL2-2*"),  # Linux wheels (auditwheel)
        str(root / ".dylibs" / "libSDL2*"),  # macOS wheels (delocate)
        str(root / "SDL2.dll"),  # Windows wheels
        str(root / "libSDL2*"),
    ]
    found = [path for pattern in patterns for path in sorted(glob.glob(pattern))]
    system = ctypes.util.find_library("SDL2")
    return found + ([system] if system else [])


def load_sdl() -> ctypes.CDLL:
    """pygame's SDL2 library, with the prototypes of the virtual-joystick calls set.

    Raises:
        UserError: no SDL library found, or one older than 2.0.14 (no virtual joysticks).
    """
    pygame_module()  # SDL initialised (and its library loaded) by pygame first
    for path in _sdl_candidates():
        try:
            sdl = ctypes.CDLL(path)
        except OSError:
            continue
        if not hasattr(sdl, "SDL_JoystickAttachVirtual"):
            continue
        sdl.SDL_JoystickAttachVirtual.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int]
        sdl.SDL_JoystickAttachVirtual.restype = ctypes.c_int
        sdl.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickOpen.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickOpen.restype = ctypes.c_void_p
        sdl.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
        sdl.SDL_JoystickInstanceID.argtypes = [ctypes.c_void_p]
        sdl.SDL_JoystickGetDeviceInstanceID.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
        sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
        sdl.SDL_GetError.restype = ctypes.c_char_p
        return sdl
    raise UserError(
        "no SDL2 library with virtual joysticks (SDL >= 2.0.14) found beside pygame; "
        f"reinstall pygame >= 2.1 (looked for: {', '.join(_sdl_candidates()) or 'libSDL2 beside pygame'})"
    )


class VirtualGamepad:
    """A virtual joystick with ``axes`` axes and ``buttons`` buttons; use as a context manager.

    ``attach`` plugs it in (pygame sees a device-added event), ``detach`` pulls it out (a
    device-removed event); ``set_axis`` takes a value in [-1, 1], ``set_button`` a bool.
    """

    def __init__(self, axes: int = 6, buttons: int = 11) -> None:
        self.axes, self.buttons = axes, buttons
        self.sdl = load_sdl()
        self.handle: int | None = None
        self.instance_id = -1

    def attach(self) -> VirtualGamepad:
        """Plug the device in, every axis at 0 and every button up."""
        index = self.sdl.SDL_JoystickAttachVirtual(SDL_JOYSTICK_TYPE_GAMECONTROLLER, self.axes, self.buttons, 0)
        if index < 0:
            raise UserError(f"SDL refused a virtual joystick: {self.sdl.SDL_GetError().decode(errors='replace')}")
        handle = self.sdl.SDL_JoystickOpen(index)
        if not handle:
            raise UserError(f"SDL cannot open its virtual joystick: {self.sdl.SDL_GetError().decode(errors='replace')}")
        self.handle, self.instance_id = handle, int(self.sdl.SDL_JoystickInstanceID(handle))
        for axis in range(self.axes):  # a game-controller type starts its triggers at -1
            self.set_axis(axis, 0.0)
        return self

    def _device_index(self) -> int:
        for index in range(self.sdl.SDL_NumJoysticks()):
            if self.sdl.SDL_JoystickGetDeviceInstanceID(index) == self.instance_id:
                return index
        return -1

    def detach(self) -> None:
        """Pull the device out."""
        if self.handle is None:
            return
        index = self._device_index()
        self.sdl.SDL_JoystickClose(self.handle)
        self.handle = None
        if index >= 0:
            self.sdl.SDL_JoystickDetachVirtual(index)

    def set_axis(self, axis: int, value: float) -> None:
        """Put axis ``axis`` at ``value`` in [-1, 1] (pygame reads it after the next event pump)."""
        if self.handle is not None:
            raw = round(max(-1.0, min(1.0, value)) * AXIS_MAX)
            self.sdl.SDL_JoystickSetVirtualAxis(self.handle, axis, raw)

    def set_button(self, button: int, down: bool) -> None:
        """Press (True) or release (False) button ``button``."""
        if self.handle is not None:
            self.sdl.SDL_JoystickSetVirtualButton(self.handle, button, 1 if down else 0)

    def __enter__(self) -> VirtualGamepad:
        return self.attach()

    def __exit__(self, *exc: object) -> None:
        self.detach()
