"""The paper's average error per frame (AEF).

Equation 1 (simulation), per frame i: ``x1`` collision in {0, 1}, ``x2`` the fraction of the
robot's footprint area in the other lane, ``x3`` the fraction off the road; AEF is the mean of
``x1 + x2 + x3`` over the frames (the areas come from `imitcli.sim.lanes`). Equation 2 (real
world) is the mean absolute steering difference to the expert. Components are kept separate as
well as summed. numpy only, so the robot's on-robot training imports it without the simulator.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True)
class FrameErrors:
    """The Eq. 1 components of one frame."""

    collision: float  # x1
    other_lane: float  # x2
    offroad: float  # x3

    @property
    def total(self) -> float:
        """x1 + x2 + x3 (at most 2, since x2 + x3 <= 1)."""
        return self.collision + self.other_lane + self.offroad


def steer_aef(agent_steer: Sequence[float], expert_steer: Sequence[float]) -> float:
    """Equation 2: mean |steer_agent - steer_expert| over the frames (at most 2)."""
    a, e = np.asarray(agent_steer, dtype=float), np.asarray(expert_steer, dtype=float)
    if a.shape != e.shape:
        raise ValueError(f"steer sequences differ in length: {a.shape} vs {e.shape}")
    return float(np.mean(np.abs(a - e))) if a.size else 0.0


@dataclass
class EpisodeAEF:
    """Accumulates the per-frame errors of an episode: Eq. 1 components and Eq. 2."""

    frames: int = 0
    collision_sum: float = 0.0
    other_lane_sum: float = 0.0
    offroad_sum: float = 0.0
    steer_diffs: list[float] = field(default_factory=list)

    def add(self, errors: FrameErrors, agent_steer: float | None = None, expert_steer: float | None = None) -> None:
        """Add one frame; pass both steers to also accumulate Eq. 2."""
        self.frames += 1
        self.collision_sum += errors.collision
        self.other_lane_sum += errors.other_lane
        self.offroad_sum += errors.offroad
        if agent_steer is not None and expert_steer is not None:
            self.steer_diffs.append(abs(agent_steer - expert_steer))

    def _mean(self, total: float) -> float:
        return total / self.frames if self.frames else 0.0

    @property
    def collision(self) -> float:
        """Mean x1."""
        return self._mean(self.collision_sum)

    @property
    def other_lane(self) -> float:
        """Mean x2."""
        return self._mean(self.other_lane_sum)

    @property
    def offroad(self) -> float:
        """Mean x3."""
        return self._mean(self.offroad_sum)

    @property
    def aef(self) -> float:
        """Equation 1: mean of x1 + x2 + x3."""
        return self.collision + self.other_lane + self.offroad

    @property
    def steer(self) -> float:
        """Equation 2: mean |steer_agent - steer_expert| (0 when no steers were given)."""
        return float(np.mean(self.steer_diffs)) if self.steer_diffs else 0.0

    def as_dict(self) -> dict[str, float]:
        """The figures under the metric names used in metrics.csv."""
        return {
            "aef": self.aef,
            "aef_collision": self.collision,
            "aef_other_lane": self.other_lane,
            "aef_offroad": self.offroad,
            "aef_steer": self.steer,
        }


def __getattr__(name: str) -> Any:
    """`LaneAreas` moved to `imitcli.sim.lanes` (shapely); the old import path still works."""
    if name == "LaneAreas":
        from imitcli.sim.lanes import LaneAreas

        return LaneAreas
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
