"""The scripted person of the sim-in-the-loop rehearsal: the autopilot with a human's hand.

It sees the simulated robot (ground truth), decides what the autopilot would command, and puts
that on the virtual gamepad's sticks late and imprecisely, as a person does: the command of
``delay_s`` ago (reaction time), plus a slow correlated error (an AR(1) process with correlation
time ``noise_tau_s``) and per-frame jitter. It can also press buttons at scripted poll ticks
(``presses: ["40:estop", "46:arm"]``), each held down for one tick.

The person's sticks change once per simulated frame, so for one seed the labels depend only on
the states visited, not on wall-clock timing.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from imitcli.config import GamepadConfig, PersonConfig
from imitcli.deploy.gamepad import axis_for_steer, axis_for_throttle
from imitcli.deploy.virtual_pad import VirtualGamepad
from imitcli.sim import Autopilot, SimWorld


class ScriptedPerson:
    """Drives a :class:`VirtualGamepad` from the autopilot's commands, late and noisy (``Hands``)."""

    def __init__(
        self, pad: VirtualGamepad, mapping: GamepadConfig, world: SimWorld, autopilot: Autopilot, cfg: PersonConfig
    ) -> None:
        self.pad, self.mapping, self.world, self.autopilot, self.cfg = pad, mapping, world, autopilot, cfg
        self.rng = np.random.default_rng([cfg.seed, 7])
        self.delay_frames = max(0, round(cfg.delay_s / world.dt))
        self.seen: deque[tuple[float, float]] = deque(maxlen=self.delay_frames + 1)
        self.error = np.zeros(2)
        self.presses = {int(t): a for t, _, a in (p.partition(":") for p in cfg.presses)}
        self.button_of = {
            "estop": mapping.estop_button,
            "arm": mapping.arm_button,
            "end": mapping.end_button,
            "pause": mapping.pause_button,
        }
        self.tick = 0
        self._held: int | None = None
        self._last_frame: tuple[int, float] | None = None
        self.command = (0.0, 0.0)

    def move(self) -> None:
        """One poll tick: release/press scripted buttons; on a new frame, move the sticks."""
        self.tick += 1
        if self._held is not None:
            self.pad.set_button(self._held, False)
            self._held = None
        action = self.presses.get(self.tick)
        if action is not None:
            self._held = self.button_of[action]
            if action == "arm":  # a person lets go of the throttle before re-arming
                self._put((self.command[0], 0.0))
            self.pad.set_button(self._held, True)
        frame = (self.world.frame_index, self.world.t)
        if frame == self._last_frame:
            return
        if self.world.frame_index == 0:  # a new episode: the person sees it afresh
            self.seen.clear()
        self._last_frame = frame
        self.seen.append(self.autopilot.act(self.world))
        late = self.seen[0]  # the command of delay_frames frames ago (or the oldest seen)
        cfg, dt = self.cfg, self.world.dt
        a = math.exp(-dt / cfg.noise_tau_s)
        sigma = np.array([cfg.steer_noise, cfg.throttle_noise])
        self.error = a * self.error + math.sqrt(1.0 - a * a) * sigma * self.rng.standard_normal(2)
        jitter = cfg.jitter * self.rng.standard_normal(2)
        steer = float(np.clip(late[0] + self.error[0] + jitter[0], -1.0, 1.0))
        throttle = float(np.clip(late[1] + self.error[1] + jitter[1], 0.0, 1.0))
        self._put((steer, throttle))

    def _put(self, command: tuple[float, float]) -> None:
        self.command = command
        self.pad.set_axis(self.mapping.steer_axis, axis_for_steer(command[0], self.mapping))
        self.pad.set_axis(self.mapping.throttle_axis, axis_for_throttle(command[1], self.mapping))
