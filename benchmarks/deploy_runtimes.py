"""The deploy loop on three runtimes: torch (``pi.pt``), onnxruntime float32 (``pi.onnx``) and int8 (``pi.int8.onnx``).

One policy (random weights: the timing does not depend on them) is saved as a torch file and
exported twice (``imitcli export``, and ``--quantize int8``). Each runtime runs the same loop as
:mod:`benchmarks.deploy_latency` (a frame in memory -> policy -> DRIVE bytes written by
``BoardLink`` to the board emulator on a pty) in its own child process, so that its peak RSS
(VmHWM) is that runtime's alone; one thread each (``torch.set_num_threads(1)``, onnxruntime's
``intra_op_num_threads=1``). The runtimes take turns, round after round, so they see the same load;
a figure is the median over the rounds. Targets: the onnxruntime loop's peak RSS
<= 300 MiB and its p50 no slower than torch's.

Usage: python -m benchmarks.deploy_runtimes [--quick]
       python -m benchmarks.deploy_runtimes --child POLICY --frames FRAMES.npy --n N   (one child)
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import Section, Sizes, expert_frames, percentile, run_measured

MIB = 1024 * 1024
RSS_TARGET_MIB = 300.0
RUNTIMES = ("torch", "onnx", "int8")
SUFFIX = {"torch": ".pt", "onnx": ".onnx", "int8": ".int8.onnx"}


def child(policy: Path, frames_path: Path, n: int) -> dict[str, Any]:
    """Run the loop ``n`` times in this process; the latencies and whether torch was imported."""
    from benchmarks.deploy_latency import board_link, loop_once

    frames = np.load(frames_path)
    if policy.suffix == ".onnx":
        from imitcli.deploy.onnx_policy import OnnxPolicy

        agent: Any = OnnxPolicy(policy, threads=1)
    else:
        import torch

        torch.set_num_threads(1)
        from imitcli.learn.policy import Agent

        agent = Agent.load(policy)
    with board_link() as link:
        for i in range(3):
            loop_once(agent, link, frames[i % len(frames)])
        loop = [loop_once(agent, link, frames[i % len(frames)]) for i in range(n)]
    return {
        "p50_ms": percentile(loop, 50) * 1e3,
        "p99_ms": percentile(loop, 99) * 1e3,
        "torch_imported": "torch" in sys.modules,
    }


def make_policies(folder: Path, sizes: Sizes, backbone: str) -> dict[str, Any]:
    """pi.pt of a random-weight ``backbone`` with linear heads, and its float32 and int8 ONNX exports."""
    from imitcli.config import BackboneConfig, HeadConfig, PoolingConfig
    from imitcli.deploy.export import export_policy
    from imitcli.learn.policy import Agent, Heads
    from imitcli.perception import build_perception
    from imitcli.perception.backbones import MIN_INPUT

    size = max(sizes.input_size, MIN_INPUT[backbone])
    perception = build_perception(BackboneConfig(name=backbone, input_size=size), PoolingConfig("avg"))
    heads = Heads(perception.hypervector_size, HeadConfig(), seed=0)
    pt = Agent(perception, heads, {"frame_shape": [sizes.camera, sizes.camera]}).save(folder / f"{backbone}.pt")
    return {
        "size": size,
        "torch": pt,
        "onnx": export_policy(pt, "onnx"),
        "int8": export_policy(pt, "onnx", quantize="int8", calibration_frames=8 if sizes.quick else 64),
    }


def run(sizes: Sizes) -> Section:
    """torch vs onnxruntime float32 vs int8 side by side: p50/p99 frame->DRIVE and peak RSS per runtime."""
    section = Section("runtimes")
    backbones = ("nature_cnn",) if sizes.quick else ("nature_cnn", "mobilenet")
    rounds = 1 if sizes.quick else 3
    details: dict[str, Any] = {"rounds": rounds, "frames_per_round": sizes.deploy_frames, "threads": 1}
    with tempfile.TemporaryDirectory(prefix="imitcli_runtimes_") as tmp:
        folder = Path(tmp)
        frames_path = folder / "frames.npy"
        np.save(frames_path, expert_frames(sizes.camera, 16))
        for backbone in backbones:
            policies = make_policies(folder, sizes, backbone)
            runs: dict[str, list[dict[str, Any]]] = {r: [] for r in RUNTIMES}
            for _ in range(rounds):
                for runtime in RUNTIMES:
                    cmd = [sys.executable, "-m", "benchmarks.deploy_runtimes", "--child", str(policies[runtime])]
                    cmd += ["--frames", str(frames_path), "--n", str(sizes.deploy_frames)]
                    _, rss, out = run_measured(cmd, env={"OMP_NUM_THREADS": "1"})
                    runs[runtime].append({**json.loads(out.strip().splitlines()[-1]), "peak_rss_bytes": rss})
            med = {
                r: {k: statistics.median(float(x[k]) for x in runs[r]) for k in ("p50_ms", "p99_ms", "peak_rss_bytes")}
                for r in RUNTIMES
            }
            where = f"{backbone} {policies['size']}px, {sizes.camera}px frames"
            for r in RUNTIMES:
                torch_note = "torch imported" if any(x["torch_imported"] for x in runs[r]) else "no torch"
                section.add(
                    f"{where}: {r} frame->DRIVE p50", med[r]["p50_ms"], "ms", note=f"p99 {med[r]['p99_ms']:.2f} ms"
                )
                section.add(f"{where}: {r} peak RSS", med[r]["peak_rss_bytes"] / MIB, "MiB", note=torch_note)
            for r in ("onnx", "int8"):
                ratio = med[r]["p50_ms"] / med["torch"]["p50_ms"]
                section.add(f"{where}: ratio p50 {r} / torch", ratio, "x", "<= 1.0", ratio <= 1.0)
                rss_mib = med[r]["peak_rss_bytes"] / MIB
                section.add(
                    f"{where}: {r} peak RSS (target)",
                    rss_mib,
                    "MiB",
                    f"<= {RSS_TARGET_MIB:g}",
                    rss_mib <= RSS_TARGET_MIB,
                )
            sizes_on_disk = {r: policies[r].stat().st_size for r in RUNTIMES}
            details[backbone] = {"median": med, "runs": runs, "file_bytes": sizes_on_disk}
    section.details = details
    return section


def main() -> None:
    """Measure and print (or, with --child, run one runtime and print one JSON line for the parent)."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--child", type=Path, default=None, help="the policy file one child process runs")
    parser.add_argument("--frames", type=Path, default=None)
    parser.add_argument("--n", type=int, default=100)
    args = parser.parse_args()
    if args.child is not None:
        print(json.dumps(child(args.child, args.frames, args.n)))
        return
    for row in run(Sizes.make(args.quick)).rows:
        print(f"{row.name:56s} {row.value:10.3f} {row.unit:4s} {row.target} {row.note}".rstrip())


if __name__ == "__main__":
    main()
