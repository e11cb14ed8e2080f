"""The beta schedule and the mixed policy pi_mix of Algorithm 1, as small tested pieces.

``beta`` is the expert's share of control in an iteration. The schedules:

- ``exponential`` (the paper): beta = beta0 ** (i - 1), so iteration 1 is expert-only.
- ``linear``: beta = max(0, 1 - (1 - beta0)(i - 1)), the same first step, then a straight line.
- ``constant``: beta = 1 in iteration 1 (someone has to drive before the agent learned anything),
  then beta0 in every later iteration.

The mixing modes turn (expert action, agent action, beta) into the executed command:

- ``blend``: beta * expert + (1 - beta) * agent (the paper's reading, and what a person on a gamepad
  feels as shared control).
- ``sample``: a per-frame coin flip; with probability beta the expert's action, else the agent's
  (Ross et al.'s DAgger, as in the imitation library).
- ``gated``: the agent drives until the robot leaves a safe envelope (lateral offset or heading
  error past a threshold); then the expert drives until the robot is back well inside (half the
  thresholds), as in Duckietown's DAgger. Each hand-over to the expert counts as a takeover.
  Iteration 1 (beta = 1) is expert-only here too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

SCHEDULES = ("exponential", "linear", "constant")
MIXING_MODES = ("blend", "sample", "gated")

Action = tuple[float, float]


def check_beta0(beta0: float) -> None:
    """Refuse a beta0 outside the open interval (0, 1).

    Raises:
        ValueError: with the allowed range.
    """
    if not 0.0 < beta0 < 1.0:
        raise ValueError(f"beta0={beta0} is out of range; allowed (0, 1)")


def beta_schedule(kind: str, beta0: float) -> Callable[[int], float]:
    """The function i -> beta for iteration i = 1, 2, ... of a schedule ``kind``."""
    check_beta0(beta0)
    if kind == "exponential":
        return lambda i: float(beta0 ** (i - 1))
    if kind == "linear":
        return lambda i: float(max(0.0, 1.0 - (1.0 - beta0) * (i - 1)))
    if kind == "constant":
        return lambda i: 1.0 if i == 1 else float(beta0)
    raise ValueError(f"schedule={kind!r} is not one of {', '.join(SCHEDULES)}")


@dataclass
class Envelope:
    """The safe envelope of the ``gated`` mode (absolute lateral offset and heading error)."""

    lateral_m: float
    heading_rad: float

    def outside(self, lateral: float, heading: float, scale: float = 1.0) -> bool:
        """Whether (lateral, heading) is past ``scale`` times the thresholds."""
        return abs(lateral) > scale * self.lateral_m or abs(heading) > scale * self.heading_rad


@dataclass
class Mixer:
    """pi_mix for one iteration: decides each frame's executed command.

    Call it once per frame with the expert's and the agent's actions and the robot's lateral
    offset and heading error (used only by ``gated``). It returns the executed action and whether
    the expert was in control (fully, for ``sample`` and ``gated``; beta == 1 for ``blend``).
    """

    mode: str
    beta: float
    rng: np.random.Generator
    envelope: Envelope | None = None
    takeovers: int = 0
    _expert_driving: bool = field(default=False, repr=False)

    def __post_init__(self) -> None:
        if self.mode not in MIXING_MODES:
            raise ValueError(f"mixing={self.mode!r} is not one of {', '.join(MIXING_MODES)}")
        if self.mode == "gated" and self.envelope is None:
            raise ValueError("mixing=gated needs an envelope")

    def decide(self, lateral: float = 0.0, heading: float = 0.0) -> bool:
        """Whether the expert alone drives this frame (then the agent's action is not needed to act).

        Called once per frame, before :meth:`mix`: it draws ``sample``'s coin and moves ``gated``'s
        hand-over state, neither of which depends on the agent's action, so a rollout can leave the
        agent's action of an expert-driven frame to be computed later, in a batch.
        """
        if self.beta >= 1.0:
            return True
        if self.mode == "blend":
            return False
        if self.mode == "sample":
            return bool(self.rng.random() < self.beta)
        assert self.envelope is not None
        if self._expert_driving:
            if not self.envelope.outside(lateral, heading, scale=0.5):
                self._expert_driving = False
        elif self.envelope.outside(lateral, heading):
            self._expert_driving = True
            self.takeovers += 1
        return self._expert_driving

    def mix(self, expert: Action, agent: Action, expert_drives: bool) -> tuple[Action, bool]:
        """The executed action of a frame :meth:`decide` judged, and whether the expert was in control."""
        if expert_drives:
            return expert, True
        if self.mode == "blend":
            b = self.beta
            return (b * expert[0] + (1 - b) * agent[0], b * expert[1] + (1 - b) * agent[1]), False
        return agent, False

    def __call__(
        self, expert: Action, agent: Action, lateral: float = 0.0, heading: float = 0.0
    ) -> tuple[Action, bool]:
        """Decide and mix one frame."""
        return self.mix(expert, agent, self.decide(lateral, heading))
