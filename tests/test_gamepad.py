"""The gamepad expert through pygame's real joystick code path, on SDL's virtual joystick."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imitcli.config import GamepadConfig, compose
from imitcli.deploy.gamepad import (
    Gamepad,
    GamepadExpert,
    LowPass,
    Sticks,
    axis_for_steer,
    axis_for_throttle,
    steer_of,
    throttle_of,
)
from imitcli.deploy.virtual_pad import VirtualGamepad
from imitcli.errors import ConfigError

F710 = compose("deploy_train", ["onrobot.dry_run=true"]).gamepad
GENERIC = compose("deploy_train", ["gamepad=generic", "onrobot.dry_run=true"]).gamepad


@pytest.fixture
def pad():
    with VirtualGamepad(axes=6, buttons=11) as virtual:
        gamepad = Gamepad(F710)
        assert gamepad.wait_connected(2.0)
        yield virtual, gamepad


def test_axes_set_on_the_virtual_pad_read_back_through_pygame(pad) -> None:
    virtual, gamepad = pad
    for axis, value in [(0, 0.5), (1, -0.25), (3, -1.0), (4, 0.75)]:
        virtual.set_axis(axis, value)
    gamepad.pump()
    joy = gamepad.joystick
    assert joy.get_axis(0) == pytest.approx(0.5, abs=1e-4)
    assert joy.get_axis(1) == pytest.approx(-0.25, abs=1e-4)
    assert joy.get_axis(3) == pytest.approx(-1.0, abs=1e-4)
    assert joy.get_axis(4) == pytest.approx(0.75, abs=1e-4)
    # F710: right stick X steers, left stick Y pushed forward (negative) is throttle; 5 % dead zone.
    sticks = gamepad.sticks()
    assert sticks.steer == pytest.approx(-1.0, abs=1e-4)
    assert sticks.throttle == pytest.approx((0.25 - 0.05) / 0.95, abs=1e-4)


def test_buttons_become_actions_even_when_released_before_the_poll(pad) -> None:
    virtual, gamepad = pad
    for button in (1, 7, 3, 2, 5):  # B, Start, Y, X and RB (unmapped)
        virtual.set_button(button, True)
        gamepad.pump()
        virtual.set_button(button, False)
    gamepad.pump()
    assert gamepad.joystick.get_button(1) == 0
    assert gamepad.take_pressed() == ["estop", "arm", "end", "pause"]
    assert gamepad.take_pressed() == []


def test_hotplug_removed_then_added_again(pad) -> None:
    virtual, gamepad = pad
    virtual.detach()
    assert gamepad.pump() == ["gamepad lost: Virtual Controller"]
    assert not gamepad.connected and gamepad.sticks() == Sticks()
    virtual.attach()
    virtual.set_axis(3, 0.6)
    assert gamepad.pump() == ["gamepad connected: Virtual Controller"]
    gamepad.pump()
    assert gamepad.sticks().steer == pytest.approx((0.6 - 0.05) / 0.95, abs=1e-4)
    assert gamepad.lost == 1


@pytest.mark.parametrize("mapping", [F710, GENERIC])
@pytest.mark.parametrize("command", [-1.0, -0.5, -0.01, 0.0, 0.3, 1.0])
def test_the_scripted_hand_inverts_the_mapping(mapping: GamepadConfig, command: float) -> None:
    assert steer_of(axis_for_steer(command, mapping), mapping) == pytest.approx(command, abs=1e-9)
    u = abs(command)
    assert throttle_of(axis_for_throttle(u, mapping), mapping) == pytest.approx(u, abs=1e-9)


def test_full_range_trigger_throttle() -> None:
    trigger = GamepadConfig(throttle_axis=5, throttle_invert=False, throttle_range="full", deadzone=0.1)
    assert throttle_of(-1.0, trigger) == 0.0
    assert throttle_of(1.0, trigger) == 1.0
    assert throttle_of(0.0, trigger) == pytest.approx((0.5 - 0.1) / 0.9)


@pytest.mark.parametrize("override", ["gamepad.arm_button=1", "gamepad.steer_axis=1"])
def test_clashing_mapping_is_one_line(override: str) -> None:
    with pytest.raises(ConfigError) as info:
        compose("deploy_train", [override, "onrobot.dry_run=true"])
    assert "must differ" in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(("cutoff", "rate"), [(0.5, 10.0), (1.5, 10.0), (2.0, 30.0), (1.0, 50.0)])
def test_step_response_reaches_63_percent_after_one_time_constant(cutoff: float, rate: float) -> None:
    dt = 1.0 / rate
    lp = LowPass(cutoff)
    lp(np.zeros(1), dt)
    outputs = [float(lp(np.ones(1), dt)[0]) for _ in range(200)]
    n = next(k for k, y in enumerate(outputs, start=1) if y >= 1.0 - math.exp(-1.0))
    assert abs(n * dt - 1.0 / (2 * math.pi * cutoff)) <= dt
    # And the exact shape: 1 - exp(-t / RC) at every frame.
    t = dt * np.arange(1, 201)
    assert np.allclose(outputs, 1.0 - np.exp(-t * 2 * math.pi * cutoff), atol=1e-12)


class _Clock:
    def __init__(self, dt: float) -> None:
        self.frame_index, self.frame_dt = 0, dt


class _Hand:
    def __init__(self, values: list[float]) -> None:
        self.values = iter(values)

    def poll(self) -> Sticks:
        return Sticks(next(self.values), 0.5)


def test_the_expert_keeps_raw_and_filtered_and_resets_each_episode() -> None:
    clock = _Clock(0.1)
    expert = GamepadExpert(_Hand([0.0, 1.0, 1.0, 0.4, 0.4]), cutoff_hz=1.0)
    labels = []
    for _ in range(3):
        labels.append(expert.act(clock))
        clock.frame_index += 1
    alpha = 1 - math.exp(-0.1 * 2 * math.pi)
    assert [r[0] for r in expert.raw] == [0.0, 1.0, 1.0]
    assert [f[0] for f in expert.filtered] == pytest.approx([0.0, alpha, alpha + alpha * (1 - alpha)])
    assert labels[-1] == expert.filtered[-1]
    clock.frame_index = 0  # a new episode: the filter starts from the stick again
    assert expert.act(clock) == (0.4, 0.5)
    assert expert.raw == [(0.4, 0.5)]
