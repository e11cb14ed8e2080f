"""``imitcli deploy --record DIR``: the frames the loop saw and the commands it sent, never half-written.

While the loop runs, every ``part_frames`` frames go into ``DIR/frames_part_<k>.npz`` (the frames
and their command rows since the previous part, written atomically), so a loop that is killed or
loses power keeps every complete part and no file a reader could take for whole is ever half
there. At the end the whole recording is written as ``frames.npz`` and ``commands.csv`` (each
atomically) and the parts are removed. A folder that already holds a recording (whole, or the
parts of one cut off) is refused before the loop starts, so one recording never overwrites or
mixes with another.
"""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path

import numpy as np

from imitcli.errors import UserError
from imitcli.storage import check_writable, write_npz, write_text

FRAMES_FILE = "frames.npz"  # key "frames": RGB uint8 (N, H, W, 3)
COMMANDS_FILE = "commands.csv"
PART_GLOB = "frames_part_*.npz"  # keys "frames" and "commands" (the CSV rows of those frames)
COLUMNS = ["frame", "t", "steer", "throttle", "sent", "board_state"]
PART_FRAMES = 100


def part_name(k: int) -> str:
    """The file name of part ``k`` (0-based)."""
    return f"frames_part_{k:05d}.npz"


def recording_files(folder: Path) -> list[Path]:
    """The files of a recording in ``folder`` (whole, or the parts of a cut-off one)."""
    whole = [folder / name for name in (FRAMES_FILE, COMMANDS_FILE) if (folder / name).exists()]
    return whole + sorted(folder.glob(PART_GLOB))


def check_target(folder: Path) -> None:
    """Refuse a ``--record`` target that is a file, already holds a recording, or cannot be written.

    Raises:
        UserError: one line naming the folder and what to do (DiskError for a read-only or full disk).
    """
    if folder.exists() and not folder.is_dir():
        raise UserError(f"--record {folder}: is a file, not a folder; pass a new (or empty) folder")
    if folder.is_dir():
        held = recording_files(folder)
        if held:
            names = ", ".join(p.name for p in held[:3]) + (", ..." if len(held) > 3 else "")
            raise UserError(
                f"--record {folder} already holds a recording ({names}); pass a new folder, "
                "or move that recording away first"
            )
    check_writable(folder, "--record DIR")


class Recorder:
    """Keeps each frame and its command; writes parts as it goes and the whole at :meth:`close`."""

    def __init__(self, folder: Path, part_frames: int = PART_FRAMES) -> None:
        check_target(folder)
        folder.mkdir(parents=True, exist_ok=True)
        self.folder = folder
        self.part_frames = part_frames
        self.frames: list[np.ndarray] = []
        self.rows: list[list[str]] = []
        self._parts: list[Path] = []

    def add(self, i: int, t: float, frame: np.ndarray, steer: float, throttle: float, sent: bool, state: str) -> None:
        """Keep one frame and its command; a part is written once ``part_frames`` are new."""
        self.frames.append(frame)
        self.rows.append([str(i), f"{t:.4f}", f"{steer:.5f}", f"{throttle:.5f}", str(int(sent)), state])
        if len(self.frames) - len(self._parts) * self.part_frames >= self.part_frames:
            self._write_part()

    def _write_part(self) -> None:
        first = len(self._parts) * self.part_frames
        path = self.folder / part_name(len(self._parts))
        rows = self.rows[first:]
        write_npz(path, frames=np.stack(self.frames[first:]), commands=np.array(rows, dtype=str))
        self._parts.append(path)

    def close(self) -> None:
        """Write the whole recording (``frames.npz``, ``commands.csv``) and remove the parts."""
        if not self.frames:
            return
        text = io.StringIO()
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(COLUMNS)
        writer.writerows(self.rows)
        write_npz(self.folder / FRAMES_FILE, compressed=True, frames=np.stack(self.frames))
        write_text(self.folder / COMMANDS_FILE, text.getvalue())
        for part in self._parts:  # the whole is on disk: the parts are copies now
            with contextlib.suppress(OSError):
                part.unlink()
