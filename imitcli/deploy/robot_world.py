"""The World of on-robot training: frames from a camera (or the simulator), commands to the board.

:class:`LoopWorld` satisfies the same ``World`` protocol as ``SimWorld`` (``reset``, ``step``,
``pose``, ``errors``, ``lane_state``), so :func:`imitcli.learn.dagger.dagger` drives it unchanged.
Each ``step`` polls the :class:`Operator` (the gamepad's buttons act before anything is sent),
holds while paused or e-stopped, sends DRIVE with the executed command, advances the frame
source, paces to the loop rate, and logs the frame: time, command sent, DRIVE seq and the board's
latest STATUS. The last frame of an episode (and an early end) leaves the robot at zero throttle,
so it stands while the heads retrain.

The frame source is a :class:`CameraSource` on the robot (no ground truth: errors and scene
targets are zeros and the pose stays at the origin) or a ``SimWorld`` for the sim-in-the-loop
rehearsal (the simulator's ground truth stays available).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from imitcli.deploy import protocol as p
from imitcli.deploy.camera import Camera
from imitcli.deploy.gamepad import Gamepad, Sticks
from imitcli.deploy.link import BoardLink, LinkLost
from imitcli.errors import UserError
from imitcli.learn.rollout import World
from imitcli.sim import FrameErrors, Pose

Log = Callable[[str], None]
STATUS_FIELDS = ("state", "last_seq", "pwm_left", "pwm_right", "ticks_left", "ticks_right")


def _stderr(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


class Hands(Protocol):
    """Whatever moves the sticks before each poll (the scripted person); a real person needs none."""

    def move(self) -> None: ...


@dataclass
class Event:
    """One thing that happened during the run (e-stop, re-arm, pause, end, link or gamepad lost)."""

    t: float  # time.monotonic()
    what: str


class Operator:
    """The person's side of the loop: sticks, and the buttons' actions on the board.

    ``estop`` sends ESTOP at once and latches; only ``arm`` (with the throttle stick at rest)
    clears it. A lost gamepad or a lost link latches too: nobody could stop the robot otherwise.
    """

    def __init__(self, pad: Gamepad, link: BoardLink | None, hands: Hands | None = None, log: Log = _stderr) -> None:
        self.pad, self.link, self.hands, self.log = pad, link, hands, log
        self.sticks = Sticks()
        self.latched = False
        self.paused = False
        self.end_requested = False
        self.estops = 0
        self.events: list[Event] = []

    def note(self, what: str) -> None:
        """Record an event and tell the person."""
        self.events.append(Event(time.monotonic(), what))
        self.log(what)

    def poll(self) -> Sticks:
        """Read the pad (hotplug, buttons, sticks) and act on what was pressed; return the sticks."""
        if self.hands is not None:
            self.hands.move()
        for message in self.pad.pump():
            self.note(message)
            if message.startswith("gamepad lost"):
                self.estop("gamepad lost")
        self.sticks = self.pad.sticks()
        for action in self.pad.take_pressed():
            if action == "estop":
                self.estop("e-stop button")
            elif action == "arm":
                self.rearm()
            elif action == "pause":
                self.paused = not self.paused
                self.note("paused: the robot holds; press pause again to go on" if self.paused else "resumed")
            elif action == "end":
                self.end_requested = True
                self.note("end button: this iteration ends now")
        return self.sticks

    def estop(self, why: str) -> None:
        """Send ESTOP now (if a board is there) and latch."""
        sent = False
        if self.link is not None and self.link.connected:
            try:
                self.link.estop()
                sent = True
            except LinkLost:
                pass
        self.estops += int(not self.latched)
        self.latched = True
        self.note(f"ESTOP ({why}){' sent' if sent else ''}; latched until the re-arm button")

    def rearm(self) -> None:
        """Clear the latch: the throttle stick must be at rest, and the board must leave ESTOP."""
        if not self.latched:
            return
        if self.sticks.throttle > 0.0:
            self.note("re-arm refused: bring the throttle stick to rest first")
            return
        if not self.pad.connected:
            self.note("re-arm refused: no gamepad")
            return
        if self.link is not None:
            if not self.link.connected:
                self.note("re-arm refused: the board link is down")
                return
            try:
                self.link.drive(0.0, 0.0)  # the board arms only after a zero-throttle DRIVE
                self.link.arm(0.0)
                self.link.wait_status(lambda s: s.state != p.BoardState.ESTOP, timeout=1.0)
            except (LinkLost, TimeoutError):
                self.note("re-arm refused by the board (no STATUS out of ESTOP); press re-arm again")
                return
        self.latched = False
        self.note("re-armed")


class CameraSource:
    """The robot's camera as a frame source: no ground truth (zeros), the pose stays at the origin."""

    def __init__(self, camera: Camera) -> None:
        self.camera = camera
        self._pose = Pose(0.0, 0.0, 0.0)

    @property
    def pose(self) -> Pose:
        """A robot has no ground-truth pose here; the origin."""
        return self._pose

    def read(self) -> np.ndarray:
        """The next camera frame.

        Raises:
            UserError: the camera gave no frame (unplugged, or the video file ended).
        """
        frame = self.camera.read()
        if frame is None:
            raise UserError(f"camera {self.camera.source} gave no frame (unplugged, or the video ended)")
        return frame

    def reset(self, pose: Pose | None = None) -> np.ndarray:
        """The current frame (the person placed the robot; the pose is not ours to set)."""
        return self.read()

    def step(self, steer: float, throttle: float, render: bool = True) -> np.ndarray | None:
        """The command went to the board already; read the next frame."""
        return self.read() if render else None

    def errors(self) -> FrameErrors:
        """No ground truth on a robot."""
        return FrameErrors(0.0, 0.0, 0.0)

    def lane_state(self) -> tuple[float, float]:
        """No ground truth on a robot."""
        return 0.0, 0.0


class StandStill:
    """Start poses on a robot: none; each iteration starts where the person left the robot."""

    def random_pose(self, rng: np.random.Generator) -> Pose | None:
        """No pose to draw."""
        return None


@dataclass
class FrameLog:
    """What ``step`` logged for each frame of the current episode."""

    t: list[float] = field(default_factory=list)
    dt: list[float] = field(default_factory=list)
    sent: list[tuple[float, float]] = field(default_factory=list)
    seq: list[int] = field(default_factory=list)
    status: list[tuple[int, ...]] = field(default_factory=list)
    status_age: list[float] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)

    def arrays(self, n: int) -> dict[str, np.ndarray]:
        """The first ``n`` rows as per-frame metadata columns."""
        status = np.array(self.status[:n], dtype=np.int64).reshape(n, len(STATUS_FIELDS))
        out = {
            "frame_time": np.array(self.t[:n]),
            "frame_dt": np.array(self.dt[:n]),
            "sent": np.array(self.sent[:n]).reshape(n, 2),
            "drive_seq": np.array(self.seq[:n], dtype=np.int64),
            "status_age": np.array(self.status_age[:n]),
        }
        out.update({f"board_{name}": status[:, k] for k, name in enumerate(STATUS_FIELDS)})
        return out


class LoopWorld:
    """A ``World`` that runs in wall-clock time with a person and (optionally) a board.

    Args:
        source: a ``SimWorld`` or a :class:`CameraSource`.
        operator: the gamepad and its buttons.
        link: the board, or None (simulator only, or a dry run).
        rate: frames per second of wall time (0: as fast as the parts allow).
        max_throttle: cap on the throttle sent (the world gets the same capped command).
        sim_dt: the simulator's frame time (the filter's dt); None on a robot: measured wall time.
        start_paused: each episode waits for the pause button before it drives.
        keep_frames: keep the episode's frames (for a reference policy with its own perception).
    """

    def __init__(
        self,
        source: World,
        operator: Operator,
        link: BoardLink | None,
        rate: float,
        max_throttle: float = 1.0,
        sim_dt: float | None = None,
        start_paused: bool = False,
        keep_frames: bool = False,
    ) -> None:
        self.source, self.operator, self.link = source, operator, link
        self.period = 1.0 / rate if rate > 0 else 0.0
        self.max_throttle, self.sim_dt = max_throttle, sim_dt
        self.start_paused, self.keep_frames = start_paused, keep_frames
        self.frame_index = 0
        self.log = FrameLog()
        self.t_start = time.monotonic()
        self._next_at = self._last_frame_at = time.monotonic()

    # -------------------------------------------------------------------- the World protocol
    @property
    def pose(self) -> Pose:
        """The source's pose (ground truth in the simulator, the origin on a robot)."""
        return self.source.pose

    def errors(self) -> FrameErrors:
        """The source's AEF components (zeros on a robot)."""
        return self.source.errors()

    def lane_state(self) -> tuple[float, float]:
        """The source's lane state (zeros on a robot)."""
        return self.source.lane_state()

    @property
    def frame_dt(self) -> float:
        """Seconds between the current frame and the one before (the simulator's dt there)."""
        return self.sim_dt if self.sim_dt is not None else (self.log.dt[-1] if self.log.dt else self.period or 0.1)

    def end_requested(self) -> bool:
        """Whether the person pressed the end button during this episode."""
        return self.operator.end_requested

    def reset(self, pose: Pose | None = None) -> np.ndarray:
        """Start an episode: clear the log, wait while paused or e-stopped, then the first frame."""
        self.operator.end_requested = False
        self.log = FrameLog()
        self.frame_index = 0
        if self.start_paused:
            self.operator.paused = True
            self.operator.note("iteration ready: press pause to start driving")
        self.operator.poll()
        self._hold()
        frame = self.source.reset(pose)
        self._frame_arrived(frame)
        self._next_at = time.monotonic() + self.period
        return frame

    def step(self, steer: float, throttle: float, render: bool = True) -> np.ndarray | None:
        """Send the executed command for the current frame, log it, pace, and return the next frame."""
        self.operator.poll()
        self._hold()
        stop = self.operator.end_requested
        command = (0.0, 0.0) if stop else (float(steer), min(float(throttle), self.max_throttle))
        seq = self._send(*command)
        self._log_frame(command, seq)
        self._pace()
        frame = self.source.step(command[0], command[1], render=render and not stop)
        if not render or stop:
            self._send(0.0, 0.0)  # the iteration is over: stand while the heads retrain
        self.frame_index += 1
        if frame is not None:
            self._frame_arrived(frame)
        return frame

    # --------------------------------------------------------------------------------- parts
    def _frame_arrived(self, frame: np.ndarray) -> None:
        now = time.monotonic()
        self.log.dt.append(now - self._last_frame_at if self.log.t else (self.period or 0.1))
        self.log.t.append(now - self.t_start)
        self._last_frame_at = now
        if self.keep_frames:
            self.log.frames.append(frame)

    def _log_frame(self, command: tuple[float, float], seq: int) -> None:
        status = self.link.status if self.link is not None else None
        self.log.sent.append(command)
        self.log.seq.append(seq)
        if status is None:
            self.log.status.append((-1,) * len(STATUS_FIELDS))
            self.log.status_age.append(float("inf"))
        else:
            assert self.link is not None
            self.log.status.append(tuple(int(getattr(status, f)) for f in STATUS_FIELDS))
            self.log.status_age.append(self.link.status_age)

    def _send(self, steer: float, throttle: float) -> int:
        """DRIVE now unless latched; the seq sent, or -1."""
        if self.link is None or self.operator.latched:
            return -1
        if not self.link.connected:
            self.operator.estop("board link lost")
            return -1
        try:
            return self.link.drive(steer, throttle)
        except LinkLost:
            self.operator.estop("board link lost")
            return -1

    def _hold(self) -> None:
        """While paused or e-stopped (and not ended), keep the robot still and keep polling."""
        op = self.operator
        while (op.paused or op.latched) and not op.end_requested:
            if not op.latched:
                self._send(0.0, 0.0)
            time.sleep(self.period or 0.02)
            op.poll()
        self._next_at = max(self._next_at, time.monotonic())

    def _pace(self) -> None:
        if self.period <= 0:
            return
        self._next_at += self.period
        delay = self._next_at - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            self._next_at = time.monotonic()

    def take_log(self, n: int) -> dict[str, np.ndarray]:
        """The episode's first ``n`` frame rows as metadata columns."""
        return self.log.arrays(n)
