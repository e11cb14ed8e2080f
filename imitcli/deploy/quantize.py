"""`imitcli export --quantize int8`: onnxruntime's static int8 quantisation, calibrated on scene frames.

The convolutions (where the perception's time goes) get int8 weights, one scale per output
channel, and int8 activations whose ranges are calibrated (min/max) on frames the simulator
renders at random poses of the scenes the perception was pretrained on (the scene of the
policy's manifest first), in each of their conditions. The preprocessing (a resize as two
matrices, the per-frame standardisation) and the heads stay float32: they cost little and the
heads' few weights are what steers. The file keeps the imitcli metadata, so deploy, drive and
evaluate run it as they run the float32 export.
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

SCENES = ("lane_keep", "overtake", "obstacle", "brake_wall")
QUANTIZED_OPS = ["Conv"]
BATCH = 8


def calibration_frames(
    frame_shape: tuple[int, int], n: int, first_scene: str | None = None, seed: int = 0
) -> np.ndarray:
    """``n`` uint8 frames ``(n, H, W, 3)`` rendered at random poses of the scenes, in each scene's conditions."""
    from imitcli.config import CameraConfig
    from imitcli.sim import SimWorld, load_scene

    camera = CameraConfig(height=int(frame_shape[0]), width=int(frame_shape[1]))
    scenes = [first_scene] if first_scene in SCENES else []
    scenes += [s for s in SCENES if s not in scenes]
    rng = np.random.default_rng([seed, 0x18])
    frames: list[np.ndarray] = []
    for k, scene in enumerate(scenes):
        share = (n - len(frames)) // (len(scenes) - k)  # an even split of what is left
        with SimWorld(load_scene(scene), camera, seed=seed) as world:
            conditions = list(world.scene.conditions)
            for j in range(share):
                world.set_condition(conditions[j % len(conditions)])
                frames.append(world.reset(world.random_pose(rng, 0.15, 0.3)))
    return np.stack(frames)


class _Frames:
    """onnxruntime's CalibrationDataReader over batches of frames."""

    def __init__(self, frames: np.ndarray) -> None:
        self.batches = iter([frames[i : i + BATCH] for i in range(0, len(frames), BATCH)])

    def get_next(self) -> dict[str, np.ndarray] | None:
        batch = next(self.batches, None)
        return None if batch is None else {"frames": batch}


def quantize_int8(model: Any, frames: int = 64) -> Any:
    """The int8 (QDQ, per-channel) version of an imitcli ONNX ``model``, calibrated on ``frames`` scene frames."""
    import json

    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    meta = {p.key: p.value for p in model.metadata_props}
    manifest = json.loads(meta["imitcli_manifest"])
    shape = manifest["frame_shape"]
    calibration = calibration_frames((int(shape[0]), int(shape[1])), frames, manifest.get("scene"))
    with tempfile.TemporaryDirectory(prefix="imitcli-int8-") as tmp:
        src, dst = Path(tmp) / "float32.onnx", Path(tmp) / "int8.onnx"
        src.write_bytes(model.SerializeToString())
        quiet = logging.getLogger().level
        logging.getLogger().setLevel(logging.ERROR)  # its advice to pre-process goes to the root logger
        try:
            quantize_static(
                str(src),
                str(dst),
                _Frames(calibration),
                quant_format=QuantFormat.QDQ,
                op_types_to_quantize=QUANTIZED_OPS,
                per_channel=True,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
                calibrate_method=CalibrationMethod.MinMax,
            )
        finally:
            logging.getLogger().setLevel(quiet)
        out = onnx.load(str(dst))
    del out.metadata_props[:]
    for key, value in {
        **meta,
        "imitcli_quantized": f"int8 (QDQ, per-channel Conv; {len(calibration)} scene frames)",
    }.items():
        entry = out.metadata_props.add()
        entry.key, entry.value = key, value
    out.producer_name = "imitcli"
    onnx.checker.check_model(out)
    return out
