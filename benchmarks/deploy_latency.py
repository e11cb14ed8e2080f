"""Deploy loop latency: camera frame -> agent -> DRIVE bytes written to a serial port, against the CNN forward.

The board is the Python board emulator (``python -m imitcli.deploy.emulator``) in its own process
on a pseudo-terminal, as a real board is its own machine; the host side is
``imitcli.deploy.link.BoardLink`` over pyserial, as on a robot. A loop step ends when
``BoardLink.drive`` has written the DRIVE frame. Loop and CNN are timed alternately, frame by
frame, so both see the same load; the target holds the loop's p99 to 1.25x the CNN's p99. The
sustained loop rate is measured in a child process pinned to one core with ``taskset -c 0`` and
one torch thread.

Usage: python -m benchmarks.deploy_latency [--quick] | --sustained SECONDS --size PX --input PX
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import Section, Sizes, expert_frames, percentile, run_measured

TARGET = 1.25


@contextlib.contextmanager
def board_link() -> Iterator[Any]:
    """A BoardLink connected to a board emulator process on a pty (HELLO received)."""
    from imitcli.deploy.link import BoardLink

    with tempfile.TemporaryDirectory(prefix="imitcli_board_") as tmp:
        port = str(Path(tmp) / "board")
        board = subprocess.Popen(
            [sys.executable, "-m", "imitcli.deploy.emulator", "--link", port], stdout=subprocess.PIPE, text=True
        )
        try:
            assert board.stdout is not None
            board.stdout.readline()  # "pty: ..." once the board is up
            with BoardLink(port, boot_wait=0.2, reconnect=False) as link:
                yield link
        finally:
            board.terminate()
            board.wait(timeout=10)


def make_agent(input_size: int, frame_shape: tuple[int, int]) -> Any:
    """A MobileNet + linear heads Agent (random weights: the timing does not depend on them)."""
    from imitcli.config import BackboneConfig, HeadConfig, PoolingConfig
    from imitcli.learn.policy import Agent, Heads
    from imitcli.perception import build_perception

    perception = build_perception(BackboneConfig(input_size=input_size), PoolingConfig("avg"), seed=0)
    return Agent(
        perception, Heads(perception.hypervector_size, HeadConfig(), seed=0), {"frame_shape": list(frame_shape)}
    )


def loop_once(agent: Any, link: Any, frame: np.ndarray) -> float:
    """One control step from a frame in memory to DRIVE bytes written; its wall seconds."""
    t0 = time.perf_counter()
    steer, throttle = agent.act(frame)
    link.drive(steer, throttle)
    return time.perf_counter() - t0


def latencies(agent: Any, frames: np.ndarray, n: int) -> tuple[list[float], list[float]]:
    """(loop seconds, CNN-forward seconds), interleaved frame by frame."""
    loop, cnn = [], []
    with board_link() as link:
        for i in range(3):
            loop_once(agent, link, frames[i % len(frames)])
        for i in range(n):
            frame = frames[i % len(frames)]
            loop.append(loop_once(agent, link, frame))
            t0 = time.perf_counter()
            agent.features(frame[None])
            cnn.append(time.perf_counter() - t0)
    return loop, cnn


def sustained(seconds: float, size: int, input_size: int) -> dict[str, Any]:
    """Loops per second over ``seconds`` of back-to-back control steps (run pinned, in a child)."""
    import torch

    torch.set_num_threads(1)
    frames = expert_frames(size, 8)
    agent = make_agent(input_size, (size, size))
    with board_link() as link:
        for i in range(3):
            loop_once(agent, link, frames[i])
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            loop_once(agent, link, frames[n % len(frames)])
            n += 1
        rate = n / (time.perf_counter() - t0)
    return {"loops_per_second": rate, "loops": n, "torch_threads": torch.get_num_threads()}


def run(sizes: Sizes) -> Section:
    """The deploy latency measurement (and the deploy process's peak RSS for the memory one)."""
    section = Section("deploy")
    frames = expert_frames(sizes.camera, 16)
    agent = make_agent(sizes.input_size, (sizes.camera, sizes.camera))
    loop, cnn = latencies(agent, frames, sizes.deploy_frames)
    p50, p99 = percentile(loop, 50) * 1e3, percentile(loop, 99) * 1e3
    c50, c99 = percentile(cnn, 50) * 1e3, percentile(cnn, 99) * 1e3
    section.add("CNN forward p50 / p99", c50, "ms", note=f"p99 {c99:.2f} ms")
    section.add("loop frame->DRIVE p50", p50, "ms", note="BoardLink -> pty board emulator")
    section.add("loop frame->DRIVE p99", p99, "ms")
    section.add("ratio loop p99 / CNN p99", p99 / c99, "x", f"<= {TARGET}", p99 / c99 <= TARGET)
    cmd = [sys.executable, "-m", "benchmarks.deploy_latency", "--sustained", str(sizes.sustained_seconds)]
    cmd += ["--size", str(sizes.camera), "--input", str(sizes.input_size)]
    pinned = shutil.which("taskset") is not None
    if pinned:
        cmd = ["taskset", "-c", "0", *cmd]
    _, rss, out = run_measured(cmd, env={"OMP_NUM_THREADS": "1"})
    result = json.loads(out.strip().splitlines()[-1])
    where = "taskset -c 0, 1 torch thread" if pinned else "not pinned: taskset not found"
    section.add("sustained loop rate", result["loops_per_second"], "loops/s", note=where)
    section.details = {
        "loop_ms": {"p50": p50, "p99": p99, "max": max(loop) * 1e3},
        "cnn_ms": {"p50": c50, "p99": c99},
        "samples": len(loop),
        "port": "imitcli.deploy BoardLink (pyserial) to BoardEmulator on a pty",
        "sustained": {**result, "pinned": pinned},
        "deploy_peak_rss_bytes": rss,
    }
    return section


def main() -> None:
    """Measure and print (or, with --sustained, print one JSON line for the parent)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--sustained", type=float, default=0.0, help="run the sustained loop for this many seconds")
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--input", type=int, default=96)
    args = parser.parse_args()
    if args.sustained:
        print(json.dumps(sustained(args.sustained, args.size, args.input)))
        return
    for row in run(Sizes.make(args.quick)).rows:
        print(f"{row.name:32s} {row.value:9.3f} {row.unit} {row.target} {row.note}")


if __name__ == "__main__":
    main()
