"""The one steer/throttle -> wheel-speed mixing of the differential drive.

The firmware mirrors this function in ``firmware/imitbot/mixing.h`` (fixed point); both are checked
against the shared vectors in ``tests/vectors/mixing.json``.

A positive steer turns right: the left wheel runs faster. Wheels never reverse, so a throttle of
zero always means standing still, whatever the steer says (braking is the safety head's job).
"""

from __future__ import annotations

TURN_GAIN = 1.0


def clamp(value: float, low: float, high: float) -> float:
    """Limit ``value`` to [low, high]."""
    return max(low, min(high, value))


def mix(steer: float, throttle: float, turn_gain: float = TURN_GAIN) -> tuple[float, float]:
    """Map (steer in [-1, 1], throttle in [0, 1]) to (left, right) wheel speeds in [0, 1].

    left = t (1 + g s), right = t (1 - g s), then both are scaled down together so that the faster
    wheel is at most 1. Out-of-range inputs are clamped first.
    """
    s = clamp(steer, -1.0, 1.0)
    t = clamp(throttle, 0.0, 1.0)
    left = max(0.0, t * (1.0 + turn_gain * s))
    right = max(0.0, t * (1.0 - turn_gain * s))
    top = max(left, right)
    if top > 1.0:
        left, right = left / top, right / top
    return left, right
