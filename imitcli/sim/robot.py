"""The simulated robot: its dimensions, the URDF the project writes, and differential-drive kinematics.

Sized like the paper's small indoor robot. The base frame sits at the middle of the wheel axle on
the ground, x forward, y left; the chassis is centred on it so the footprint is symmetric.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from imitcli.mixing import mix

LENGTH = 0.22  # chassis length (m), the footprint's long side
WIDTH = 0.16  # chassis width (m)
WHEEL_BASE = 0.14  # distance between the driven wheels (m); the wheels sit inside the footprint
WHEEL_RADIUS = 0.033
CHASSIS_HEIGHT = 0.05
CHASSIS_BOTTOM = 0.02
TOP_SPEED = 0.5  # wheel ground speed (m/s) at mix() = 1
PHYSICS_DT = 1.0 / 240.0  # integration substep (s)


@dataclass(frozen=True)
class Pose:
    """Planar pose in the world frame: position (m) and yaw (rad, counter-clockwise from +x)."""

    x: float
    y: float
    yaw: float


def wheel_speeds(steer: float, throttle: float) -> tuple[float, float]:
    """Left and right wheel ground speeds (m/s) for a command, through the one mixing function."""
    left, right = mix(steer, throttle)
    return left * TOP_SPEED, right * TOP_SPEED


def integrate(pose: Pose, v_left: float, v_right: float, duration: float, dt: float = PHYSICS_DT) -> Pose:
    """Advance a differential-drive pose for ``duration`` seconds in fixed substeps of ``dt``.

    Each substep moves along the exact arc for constant wheel speeds, so the result does not
    depend on the substep size except through the rounding of ``duration / dt``.
    """
    v = 0.5 * (v_left + v_right)
    omega = (v_right - v_left) / WHEEL_BASE
    x, y, yaw = pose.x, pose.y, pose.yaw
    steps = max(1, round(duration / dt))
    h = duration / steps
    for _ in range(steps):
        if abs(omega) < 1e-9:
            x += v * h * math.cos(yaw)
            y += v * h * math.sin(yaw)
        else:
            yaw1 = yaw + omega * h
            r = v / omega
            x += r * (math.sin(yaw1) - math.sin(yaw))
            y -= r * (math.cos(yaw1) - math.cos(yaw))
            yaw = yaw1
    return Pose(x, y, math.atan2(math.sin(yaw), math.cos(yaw)))


def footprint(pose: Pose) -> list[tuple[float, float]]:
    """Corners of the chassis rectangle on the ground, counter-clockwise."""
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    hl, hw = 0.5 * LENGTH, 0.5 * WIDTH
    corners = [(hl, -hw), (hl, hw), (-hl, hw), (-hl, -hw)]
    return [(pose.x + c * a - s * b, pose.y + s * a + c * b) for a, b in corners]


def camera_mount(pose: Pose, height: float) -> tuple[float, float, float]:
    """World position of the forward camera: the front edge of the chassis at ``height``."""
    ahead = 0.5 * LENGTH
    return pose.x + ahead * math.cos(pose.yaw), pose.y + ahead * math.sin(pose.yaw), height


def write_urdf(folder: Path, camera_height: float) -> Path:
    """Write the robot's URDF (box chassis, two driven wheels, a caster, a camera mount) into ``folder``."""
    z_chassis = CHASSIS_BOTTOM + 0.5 * CHASSIS_HEIGHT
    wheel_y = 0.5 * WHEEL_BASE
    caster_r = CHASSIS_BOTTOM * 0.5
    box = f'<box size="{LENGTH} {WIDTH} {CHASSIS_HEIGHT}"/>'
    text = f"""<?xml version="1.0"?>
<robot name="imitbot">
  <material name="body"><color rgba="0.15 0.35 0.75 1"/></material>
  <material name="tyre"><color rgba="0.05 0.05 0.05 1"/></material>
  <link name="chassis">
    {_inertial(0.8, 0.004)}
    <visual><origin xyz="0 0 {z_chassis}"/><geometry>{box}</geometry><material name="body"/></visual>
    <collision><origin xyz="0 0 {z_chassis}"/><geometry>{box}</geometry></collision>
  </link>
{_wheel("left", wheel_y, z_chassis)}
{_wheel("right", -wheel_y, z_chassis)}
  <link name="caster">
    {_inertial(0.02, 1e-6)}
    <visual><geometry><sphere radius="{caster_r}"/></geometry><material name="tyre"/></visual>
  </link>
  <joint name="caster_mount" type="fixed"><parent link="chassis"/><child link="caster"/>
    <origin xyz="{0.38 * LENGTH} 0 {caster_r}"/></joint>
  <link name="camera">
    {_inertial(0.01, 1e-6)}
  </link>
  <joint name="camera_mount" type="fixed"><parent link="chassis"/><child link="camera"/>
    <origin xyz="{0.5 * LENGTH} 0 {camera_height}"/></joint>
</robot>
"""
    path = folder / "imitbot.urdf"
    path.write_text(text)
    return path


def _wheel(side: str, y: float, z_chassis: float) -> str:
    """URDF text of one driven wheel on a continuous joint (turned by the kinematics, not motors)."""
    tyre = f'<cylinder radius="{WHEEL_RADIUS}" length="0.02"/>'
    return f"""  <link name="{side}_wheel">
    {_inertial(0.05, 1e-5)}
    <visual><origin rpy="1.5708 0 0"/><geometry>{tyre}</geometry><material name="tyre"/></visual>
    <collision><origin rpy="1.5708 0 0"/><geometry>{tyre}</geometry></collision>
  </link>
  <joint name="{side}_wheel_joint" type="continuous"><parent link="chassis"/><child link="{side}_wheel"/>
    <origin xyz="0 {y} {WHEEL_RADIUS}"/><axis xyz="0 1 0"/></joint>"""


def _inertial(mass: float, inertia: float) -> str:
    """A URDF inertial element (pybullet wants one per link; the values only matter for dynamics)."""
    i = f'ixx="{inertia}" iyy="{inertia}" izz="{inertia}" ixy="0" ixz="0" iyz="0"'
    return f'<inertial><mass value="{mass}"/><inertia {i}/></inertial>'
