"""The gamepad expert: a person's sticks read through pygame, headless, with hotplug, low-pass filtered.

:class:`Gamepad` opens the first joystick (or the first whose name contains ``gamepad.device``),
follows SDL's device added/removed events, and turns button presses into the four actions of
on-robot training (``estop``, ``arm``, ``end``, ``pause``) from their ``JOYBUTTONDOWN`` events,
so a press shorter than a frame is not missed. The axis mapping (which axis steers, which sets
the throttle, inversion, dead zone) comes from ``conf/gamepad/``.

:class:`GamepadExpert` is the Expert interface (``act(world) -> (steer, throttle)``): it polls
the operator (buttons first, so an e-stop acts before anything else), and returns the stick
command through a first-order low-pass (:class:`LowPass`); the raw and the filtered labels of
every frame are both kept. The paper found the filter essential: a person's labels get noisy as
control passes to the agent.

Run ``python -m imitcli.deploy.gamepad [--preset generic]`` to print a pad's axes and buttons.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from imitcli.config import GamepadConfig
from imitcli.learn.mixed_policy import Action

ACTIONS = ("estop", "arm", "end", "pause")


def headless_sdl() -> None:
    """Let SDL run without a display or sound, and deliver joystick events without window focus."""
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")


def pygame_module() -> Any:
    """pygame with its display (the event queue) and joystick subsystems initialised, headless."""
    headless_sdl()
    import pygame

    if not pygame.display.get_init():
        pygame.display.init()
    if not pygame.joystick.get_init():
        pygame.joystick.init()
    return pygame


# ------------------------------------------------------------------------------------- mapping
def _dead(v: float, deadzone: float) -> float:
    """Zero inside the dead zone, rescaled outside it so the response stays continuous."""
    if abs(v) <= deadzone:
        return 0.0
    return math.copysign((abs(v) - deadzone) / (1.0 - deadzone), v)


def steer_of(axis: float, m: GamepadConfig) -> float:
    """The steer command (-1 full left .. +1 full right) of the steer axis' reading."""
    v = -axis if m.steer_invert else axis
    return float(np.clip(_dead(v, m.deadzone), -1.0, 1.0))


def throttle_of(axis: float, m: GamepadConfig) -> float:
    """The throttle command (0 .. 1) of the throttle axis' reading."""
    v = -axis if m.throttle_invert else axis
    if m.throttle_range == "full":
        u = 0.5 * (v + 1.0)
        return 0.0 if u <= m.deadzone else float(np.clip((u - m.deadzone) / (1.0 - m.deadzone), 0.0, 1.0))
    return float(np.clip(_dead(v, m.deadzone), 0.0, 1.0))


def axis_for_steer(steer: float, m: GamepadConfig) -> float:
    """The axis reading that :func:`steer_of` maps to ``steer`` (for a scripted person's hand)."""
    s = float(np.clip(steer, -1.0, 1.0))
    v = 0.0 if s == 0.0 else math.copysign(m.deadzone + abs(s) * (1.0 - m.deadzone), s)
    return -v if m.steer_invert else v


def axis_for_throttle(throttle: float, m: GamepadConfig) -> float:
    """The axis reading that :func:`throttle_of` maps to ``throttle``."""
    u = float(np.clip(throttle, 0.0, 1.0))
    if m.throttle_range == "full":
        v = 2.0 * (0.0 if u == 0.0 else m.deadzone + u * (1.0 - m.deadzone)) - 1.0
    else:
        v = 0.0 if u == 0.0 else m.deadzone + u * (1.0 - m.deadzone)
    return -v if m.throttle_invert else v


@dataclass
class Sticks:
    """The person's command as the sticks say it, after the mapping (before any filtering)."""

    steer: float = 0.0
    throttle: float = 0.0


# ------------------------------------------------------------------------------------- reading
class Gamepad:
    """One joystick read through pygame, following hotplug events; ``connected`` says if one is open."""

    def __init__(self, mapping: GamepadConfig) -> None:
        self.mapping = mapping
        self.pg = pygame_module()
        self.joystick: Any = None
        self.instance_id = -1
        self.pressed: list[str] = []
        self.lost = 0
        self._buttons = {
            mapping.estop_button: "estop",
            mapping.arm_button: "arm",
            mapping.end_button: "end",
            mapping.pause_button: "pause",
        }
        self._open_first()

    @property
    def connected(self) -> bool:
        """Whether a matching joystick is open."""
        return self.joystick is not None

    @property
    def name(self) -> str:
        """The open joystick's name ('' when none)."""
        return str(self.joystick.get_name()) if self.joystick is not None else ""

    def _matches(self, name: str) -> bool:
        return self.mapping.device is None or self.mapping.device.lower() in name.lower()

    def _open_first(self) -> bool:
        return any(self._open(index) for index in range(self.pg.joystick.get_count()))

    def _open(self, index: int) -> bool:
        joy = self.pg.joystick.Joystick(index)
        if not self._matches(joy.get_name()):
            return False
        m = self.mapping
        if joy.get_numaxes() <= max(m.steer_axis, m.throttle_axis) or joy.get_numbuttons() <= max(self._buttons):
            return False
        self.joystick, self.instance_id = joy, joy.get_instance_id()
        return True

    def pump(self) -> list[str]:
        """Handle the queued events: hotplug (returned as messages) and button presses (kept in ``pressed``)."""
        pg, messages = self.pg, []
        for event in pg.event.get((pg.JOYDEVICEADDED, pg.JOYDEVICEREMOVED, pg.JOYBUTTONDOWN)):
            if event.type == pg.JOYDEVICEADDED and self.joystick is None and self._open(event.device_index):
                messages.append(f"gamepad connected: {self.name}")
            elif event.type == pg.JOYDEVICEREMOVED and event.instance_id == self.instance_id:
                messages.append(f"gamepad lost: {self.name}")
                self.joystick, self.instance_id = None, -1
                self.lost += 1
            elif event.type == pg.JOYBUTTONDOWN and event.instance_id == self.instance_id:
                action = self._buttons.get(event.button)
                if action is not None:
                    self.pressed.append(action)
        return messages

    def take_pressed(self) -> list[str]:
        """The actions pressed since the last call, in order."""
        pressed, self.pressed = self.pressed, []
        return pressed

    def sticks(self) -> Sticks:
        """The mapped stick command now (rest when no gamepad is connected)."""
        if self.joystick is None:
            return Sticks()
        m = self.mapping
        axis = self.joystick.get_axis
        return Sticks(steer_of(axis(m.steer_axis), m), throttle_of(axis(m.throttle_axis), m))

    def wait_connected(self, timeout: float, poll_s: float = 0.05) -> bool:
        """Wait up to ``timeout`` seconds for a matching joystick to be plugged in."""
        deadline = time.monotonic() + timeout
        while not self.connected:
            self.pump()
            if self.connected or time.monotonic() >= deadline:
                break
            time.sleep(poll_s)
        return self.connected


# ----------------------------------------------------------------------------------- filtering
@dataclass
class LowPass:
    """First-order low-pass with cutoff ``cutoff_hz``: y += a (x - y), a = 1 - exp(-2 pi fc dt).

    The exact discretisation of the RC filter for a held input, so a step reaches 1 - 1/e (63 %)
    after one time constant 1 / (2 pi fc) whatever the frame time ``dt``. The first sample after
    :meth:`reset` passes through.
    """

    cutoff_hz: float
    y: np.ndarray | None = None

    @property
    def time_constant(self) -> float:
        """RC = 1 / (2 pi fc) in seconds."""
        return 1.0 / (2.0 * math.pi * self.cutoff_hz)

    def reset(self) -> None:
        """Forget the state: the next sample passes through."""
        self.y = None

    def __call__(self, x: np.ndarray, dt: float) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if self.y is None:
            self.y = x.copy()
        else:
            alpha = 1.0 - math.exp(-max(dt, 0.0) / self.time_constant)
            self.y = self.y + alpha * (x - self.y)
        return self.y.copy()


# -------------------------------------------------------------------------------------- expert
class Operator(Protocol):
    """Whoever polls the gamepad and acts on its buttons (``deploy.robot_world.Operator``)."""

    def poll(self) -> Sticks: ...


class FrameClock(Protocol):
    """The world as the expert sees it: the frame number in the episode and the frame time."""

    @property
    def frame_index(self) -> int: ...

    @property
    def frame_dt(self) -> float: ...


@dataclass
class GamepadExpert:
    """The Expert interface for a person: ``act(world)`` polls the pad and returns the filtered labels.

    ``raw`` and ``filtered`` hold one (steer, throttle) row per ``act`` of the current episode
    (cleared when the world's frame index is back at 0, as at every reset).
    """

    operator: Operator
    cutoff_hz: float
    raw: list[tuple[float, float]] = field(default_factory=list)
    filtered: list[tuple[float, float]] = field(default_factory=list)
    dts: list[float] = field(default_factory=list)  # the frame time each filter step used

    def __post_init__(self) -> None:
        self.filter = LowPass(self.cutoff_hz)

    def act(self, world: FrameClock) -> Action:
        """(steer, throttle): the person's stick command, low-pass filtered."""
        if world.frame_index == 0:
            self.filter.reset()
            self.raw, self.filtered, self.dts = [], [], []
        sticks = self.operator.poll()
        raw = (sticks.steer, sticks.throttle)
        self.dts.append(world.frame_dt)
        y = self.filter(np.array(raw), world.frame_dt)
        label = (float(y[0]), float(y[1]))
        self.raw.append(raw)
        self.filtered.append(label)
        return label


def main(argv: list[str] | None = None) -> None:
    """Print the first gamepad's axes, buttons and mapped command ten times a second, until Ctrl-C."""
    import argparse

    from imitcli.config import compose

    parser = argparse.ArgumentParser(prog="python -m imitcli.deploy.gamepad", description=main.__doc__)
    parser.add_argument("--preset", default="f710", help="conf/gamepad preset (f710, generic)")
    args = parser.parse_args(argv)
    mapping = compose("deploy_train", [f"gamepad={args.preset}", "onrobot.dry_run=true"]).gamepad
    pad = Gamepad(mapping)
    if not pad.wait_connected(30.0):
        raise SystemExit("no gamepad found within 30 s; plug one in")
    print(f"{pad.name}: {pad.joystick.get_numaxes()} axes, {pad.joystick.get_numbuttons()} buttons")
    try:
        while True:
            for message in pad.pump():
                print(message)
            if pad.joystick is not None:
                axes = " ".join(f"{pad.joystick.get_axis(i):+.2f}" for i in range(pad.joystick.get_numaxes()))
                down = [i for i in range(pad.joystick.get_numbuttons()) if pad.joystick.get_button(i)]
                s = pad.sticks()
                command = f"steer {s.steer:+.2f} throttle {s.throttle:.2f}"
                print(f"axes {axes}  buttons {down}  -> {command} {pad.take_pressed()}")
            time.sleep(0.1)
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
