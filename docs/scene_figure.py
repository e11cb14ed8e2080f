"""The README's picture: camera frames of an `imitcli drive` run beside its top-down plot.

    imitcli drive drive.frames=120 hydra.run.dir=/tmp/drive
    python docs/scene_figure.py /tmp/drive docs/assets/scene.png
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

FRAMES = (0, 40, 80, 119)  # which camera frames to show


def main(run: Path, out: Path) -> None:
    """Read the run's video and trajectory plot; write one figure."""
    video = cv2.VideoCapture(str(run / "drive.avi"))
    frames = []
    for k in range(max(FRAMES) + 1):
        ok, frame = video.read()
        if not ok:
            raise SystemExit(f"{run / 'drive.avi'} has {k} frames; drive at least {max(FRAMES) + 1}")
        if k in FRAMES:
            frames.append(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
    top = plt.imread(run / "trajectory.png")
    fig = plt.figure(figsize=(8.0, 3.3), dpi=100)
    grid = fig.add_gridspec(2, 3, width_ratios=[1, 1, 3.2], wspace=0.05, hspace=0.15)
    for i, (k, frame) in enumerate(zip(FRAMES, frames, strict=True)):
        ax = fig.add_subplot(grid[i // 2, i % 2])
        ax.imshow(frame)
        ax.set_title(f"camera, frame {k}", fontsize=8)
        ax.axis("off")
    ax = fig.add_subplot(grid[:, 2])
    ax.imshow(top)
    ax.axis("off")
    fig.subplots_adjust(left=0.01, right=0.99, top=0.93, bottom=0.02)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
