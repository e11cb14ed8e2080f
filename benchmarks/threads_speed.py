"""drive with a policy beside busy cores: the thread rule idle and beside one busy loop per core, and a
thread per core (torch's default) beside the same loops.

Each figure is ``imitcli drive``'s own frames/s (its summary.json) in a fresh process, without
``OMP_NUM_THREADS``, so the command's thread rule (:mod:`imitcli.threads`) picks the threads.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from benchmarks.common import ROOT, Section, Sizes, script_main


@contextlib.contextmanager
def busy_loops(processes: int) -> Iterator[None]:
    """``processes`` busy loops, killed when the block ends."""
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(processes)]
    try:
        yield
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()


def _policy(folder: Path, camera: int) -> Path:
    from imitcli.config import compose
    from imitcli.learn.policy import Agent, Heads
    from imitcli.perception import build_perception

    cfg = compose("train", [])
    perception = build_perception(cfg.backbone, cfg.pooling)
    agent = Agent(perception, Heads(perception.hypervector_size, cfg.head, seed=0), {"frame_shape": [camera, camera]})
    path = folder / "pi_1.pt"
    agent.save(path)
    return path


def _drive(policy: Path, out: Path, frames: int, *extra: str) -> tuple[float, int]:
    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    args = [f"drive.policy={policy}", f"drive.frames={frames}", "drive.video=false", f"hydra.run.dir={out}", *extra]
    done = subprocess.run(
        [sys.executable, "-m", "imitcli", "drive", *args], cwd=ROOT, env=env, capture_output=True, text=True
    )
    if done.returncode != 0:
        raise RuntimeError(f"imitcli drive failed: {done.stderr.strip().splitlines()[-1:]}")
    summary = json.loads((out / "summary.json").read_text())
    return float(summary["frames_per_s"]), int(summary["threads"])


def run(sizes: Sizes) -> Section:
    """The rule's frames/s idle and beside busy loops, and a thread per core beside them."""
    section = Section("threads")
    cores = os.cpu_count() or 1
    frames = 40 if sizes.quick else 600
    with tempfile.TemporaryDirectory(prefix="imitcli-bench-threads-") as tmp:
        folder = Path(tmp)
        policy = _policy(folder, 128)
        idle, idle_threads = _drive(policy, folder / "idle", frames)
        with busy_loops(cores):
            rule, rule_threads = _drive(policy, folder / "rule", frames)
            every, _ = _drive(policy, folder / "every", frames, f"threads={cores}")
    section.add("drive with a policy, idle (the thread rule)", idle, "frames/s", note=f"{idle_threads} thread(s)")
    section.add(
        f"the same beside {cores} busy loops (the thread rule)", rule, "frames/s", note=f"{rule_threads} thread(s)"
    )
    section.add("ratio beside busy loops / idle (the thread rule)", rule / idle, "x")
    section.add(f"beside the busy loops, {cores} threads (one per core)", every, "frames/s")
    section.add("ratio thread rule / one thread per core, beside busy loops", rule / every, "x")
    section.details.update(
        {"frames": frames, "cores": cores, "idle_fps": idle, "rule_fps": rule, "every_fps": every,
         "idle_threads": idle_threads, "rule_threads": rule_threads}
    )  # fmt: skip
    return section


if __name__ == "__main__":
    script_main(run, __doc__ or "")
