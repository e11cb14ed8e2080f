"""Hypervector extraction: frames/s of each backbone at batch 1 and a large batch (the limit of any frame loop).

Usage: python -m benchmarks.extract_speed [--quick]
"""

from __future__ import annotations

import numpy as np

from benchmarks.common import Section, Sizes, expert_frames, script_main, seconds_per_call

MIN_INPUT = {"inceptionv3": 75}  # torchvision's InceptionV3 needs at least 75 px


def input_size_for(backbone: str, size: int) -> int:
    """The input side used for ``backbone``: the asked one, raised to the backbone's minimum."""
    return max(size, MIN_INPUT.get(backbone, 0))


def measure(backbone: str, input_size: int, frames: np.ndarray, batch: int, reps: int) -> dict[str, float]:
    """frames/s of one backbone at batch 1 and at ``batch`` on real frames."""
    from imitcli.config import BackboneConfig, PoolingConfig
    from imitcli.perception import build_perception

    perception = build_perception(BackboneConfig(name=backbone, input_size=input_size), PoolingConfig("avg"), seed=0)
    perception.freeze()
    big = np.resize(frames, (batch, *frames.shape[1:]))
    one = seconds_per_call(lambda: perception.features(frames[:1]), reps)
    many = seconds_per_call(lambda: perception.features(big, batch_size=batch), max(2, reps // 4))
    return {
        "input_size": input_size,
        "hypervector_size": perception.hypervector_size,
        "fps_batch1": 1.0 / one,
        f"fps_batch{batch}": batch / many,
        "ms_batch1": one * 1000.0,
    }


def run(sizes: Sizes) -> Section:
    """The extraction measurement."""
    section = Section("extraction")
    frames = expert_frames(sizes.camera, 8)
    for name in sizes.backbones:
        size = input_size_for(name, sizes.input_size)
        r = measure(name, size, frames, sizes.batch, sizes.reps)
        section.details[name] = r
        section.add(f"{name} {size}px batch 1", r["fps_batch1"], "frames/s")
        section.add(f"{name} {size}px batch {sizes.batch}", r[f"fps_batch{sizes.batch}"], "frames/s")
    return section


def main() -> None:
    """Measure and print."""
    script_main(run, __doc__ or "")


if __name__ == "__main__":
    main()
