"""The torch-free robot: an ONNX perception, numpy heads retrained in closed form, int8 export.

`deploy --train --sim --scripted` with ``perception.checkpoint=<perception>.onnx`` runs in a fresh
process that must never import torch; its numpy heads are checked against the torch closed-form
ridge on the same D, and its ONNX policies against the actions the run logged. On the robot itself
(a video as the camera, the board emulator on a pty, a virtual gamepad) the same command runs in a
process where torch, torchvision, pybullet, shapely and gymnasium cannot be imported at all.
"""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
import torch

from imitcli.config import BackboneConfig, HeadConfig, PoolingConfig, compose
from imitcli.deploy import protocol as p
from imitcli.deploy.emulator import BoardEmulator
from imitcli.deploy.export import export_policy
from imitcli.deploy.numpy_heads import NumpyHeads
from imitcli.deploy.onnx_policy import OnnxPerception, OnnxPolicy
from imitcli.deploy.quantize import calibration_frames
from imitcli.learn.blocks import load_block
from imitcli.learn.policy import Agent, Heads
from imitcli.learn.ridge_heads import RidgeHeads
from imitcli.perception import build_perception
from imitcli.perception.checkpoint import save_perception
from imitcli.sim import SimWorld

from .conftest import REPO, run_cli
from .robot_process import check_robot_imports, run_on_robot

pytestmark = pytest.mark.slow
torch.set_num_threads(1)

FRAMES = 20
ITERATIONS = 3
L2 = 1e-3


@pytest.fixture(scope="module")
def perception_pt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    built = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    return save_perception(built, tmp_path_factory.mktemp("perception") / "mobilenet-32.pt")


@pytest.fixture(scope="module")
def perception_onnx(perception_pt: Path) -> Path:
    return export_policy(perception_pt, "onnx", perception_pt.with_suffix(".onnx"), frame_shape=(32, 32))


def _args(perception: Path, out: Path) -> list[str]:
    return [
        "deploy", "--train", "--sim", "--scripted", "--rate", "0",
        "camera=small", "backbone=mobilenet", "backbone.input_size=32", f"perception.checkpoint={perception}",
        "head.solver=ridge", f"head.l2={L2}", "scene=lane_keep", f"dagger.frames={FRAMES}",
        f"dagger.iterations={ITERATIONS}", f"hydra.run.dir={out}",
    ]  # fmt: skip


@pytest.fixture(scope="module")
def numpy_run(perception_onnx: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """An on-robot rehearsal with the ONNX perception, in a fresh process; (run dir, its stdout)."""
    out = tmp_path_factory.mktemp("numpy_run") / "run"
    script = (
        "import sys\n"
        "from imitcli.cli import app\n"
        f"try:\n    app({_args(perception_onnx, out)!r})\n"
        "except SystemExit as exc:\n    assert not exc.code, exc.code\n"
        "print('torch imported:', 'torch' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    return out, result.stdout + result.stderr


def _rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def test_the_onnx_perception_equals_the_torch_one(perception_pt: Path, perception_onnx: Path) -> None:
    from imitcli.perception.checkpoint import load_perception

    frames = calibration_frames((32, 32), 24, "lane_keep")
    want = load_perception(perception_pt).features(frames)
    got = OnnxPerception(perception_onnx).features(frames)
    diff = float(np.abs(got - want).max())
    print(f"ONNX perception vs torch on 24 scene frames: max abs {diff:.2e} (max |h| {np.abs(want).max():.2e})")
    assert got.shape == (24, 1024)
    assert diff <= 1e-4 * float(np.abs(want).max())
    meta = {p.key: p.value for p in onnx.load(str(perception_onnx)).metadata_props}
    assert meta["imitcli_format"] == "imitcli-perception-onnx/1"


def test_on_robot_training_with_an_onnx_perception_never_imports_torch(numpy_run: tuple[Path, str]) -> None:
    run, said = numpy_run
    assert "torch imported: False" in said
    rows = _rows(run)
    assert [int(r["iteration"]) for r in rows] == list(range(1, ITERATIONS + 1))
    assert [int(r["frames_total"]) for r in rows] == [FRAMES * i for i in range(1, ITERATIONS + 1)]
    assert [float(r["beta"]) for r in rows] == pytest.approx([0.7 ** (i - 1) for i in range(1, ITERATIONS + 1)])
    assert sorted(p.name for p in (run / "policies").iterdir()) == [f"pi_{i}.onnx" for i in range(ITERATIONS + 1)]
    for i, row in enumerate(rows, start=1):
        block = load_block(run / "dataset" / f"iter_{i:03d}.npz")
        assert float(row["aef"]) == pytest.approx(np.abs(block.agent[:, 0] - block.expert[:, 0]).mean(), abs=1e-5)
        # pi_(i-1).onnx acting on iteration i's hypervectors gives the actions the run logged
        policy = OnnxPolicy(run / "policies" / f"pi_{i - 1}.onnx")
        steer, throttle = policy.act_hypervectors(block.hypervectors)
        assert np.abs(steer - block.agent[:, 0]).max() < 1e-5
        assert np.abs(throttle - block.agent[:, 1]).max() < 1e-5
    for name in ("aef.png", "retrain.png", "head_weights.png", "trajectories.png"):
        assert (run / "plots" / name).read_bytes()[:4] == b"\x89PNG"


def test_numpy_heads_equal_the_torch_ridge_on_the_same_D(numpy_run: tuple[Path, str]) -> None:
    run, _ = numpy_run
    blocks = [load_block(run / "dataset" / f"iter_{i:03d}.npz") for i in range(1, ITERATIONS + 1)]
    X = np.concatenate([b.hypervectors for b in blocks])
    steer, throttle = (np.concatenate([b.expert[:, k] for b in blocks]) for k in (0, 1))
    torch_heads = Heads(X.shape[1], HeadConfig(solver="ridge", l2=L2))
    ridge = RidgeHeads()
    for end in range(FRAMES, len(X) + 1, FRAMES):  # as the run grew D
        ridge.fit(torch_heads, X[:end], steer[:end], throttle[:end], l2=L2)
    with torch.no_grad():
        want = [t.numpy() for t in torch_heads(torch.as_tensor(X))]
    saved = OnnxPolicy(run / "policies" / f"pi_{ITERATIONS}.onnx")
    got = saved.act_hypervectors(X)
    diff = max(float(np.abs(g - w).max()) for g, w in zip(got, want, strict=True))
    print(f"numpy heads vs torch RidgeHeads on |D| = {len(X)}: max abs action difference {diff:.2e}")
    assert diff < 1e-4
    heads = NumpyHeads.from_onnx(saved.model, "pi")
    assert heads.fitted and heads.size == X.shape[1]
    assert np.allclose(heads.mean, torch_heads.x_mean.numpy(), atol=1e-6)


def _camera_video(path: Path, frames: int) -> Path:
    """``frames`` frames of lane_keep at 32x32 as an MJPG video: the robot's camera."""
    cfg = compose("deploy_train", ["camera=small", "onrobot.dry_run=true"])
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 10, (32, 32))
    with SimWorld("lane_keep", cfg.camera) as sim:
        frame = sim.reset()
        for _ in range(frames):
            writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
            frame = sim.step(0.1, 0.5)
    writer.release()
    return path


def test_on_robot_training_imports_no_torch_pybullet_shapely_or_gymnasium(
    perception_onnx: Path, tmp_path: Path
) -> None:
    """`deploy --train` on the robot: a video camera, the board on a pty, a person holding a virtual pad."""
    frames, iterations = 12, 2
    video = _camera_video(tmp_path / "camera.avi", frames * iterations + 4)
    out = tmp_path / "robot"
    with BoardEmulator(link=str(tmp_path / "board")) as board:
        argv = [
            "deploy", "--train", "--camera", str(video), "--port", board.port, "--boot-wait", "0", "--rate", "0",
            "camera=small", "backbone=mobilenet", "backbone.input_size=32", f"perception.checkpoint={perception_onnx}",
            "head.solver=ridge", f"head.l2={L2}", "gamepad=generic", f"dagger.frames={frames}",
            f"dagger.iterations={iterations}", f"hydra.run.dir={out}",
        ]  # fmt: skip
        robot = run_on_robot(argv, tmp_path, pad=[0.5, -0.6])  # steer right, generic: Y forward is throttle
        assert board.snapshot().state == p.BoardState.ESTOP  # ESTOP on the way out
    check_robot_imports(robot)
    rows = _rows(out)
    assert [int(r["iteration"]) for r in rows] == list(range(1, iterations + 1))
    assert [int(r["frames_total"]) for r in rows] == [frames * i for i in range(1, iterations + 1)]
    assert {r["aef_against"] for r in rows} == {"filtered_labels"}
    assert sorted(q.name for q in (out / "policies").iterdir()) == [f"pi_{i}.onnx" for i in range(iterations + 1)]
    driven: set[int] = set()
    for i, row in enumerate(rows, start=1):
        block = load_block(out / "dataset" / f"iter_{i:03d}.npz")
        assert block.n == frames and not block.poses.any()  # no ground truth on a robot
        # Eq. 2 against the person's filtered stick, which the held pad makes constant after the low-pass
        assert float(row["aef"]) == pytest.approx(np.abs(block.agent[:, 0] - block.expert[:, 0]).mean(), abs=1e-5)
        assert math.isnan(float(row["aef_collision"]))
        assert np.allclose(block.meta["expert_raw"], [(0.5 - 0.08) / 0.92, (0.6 - 0.08) / 0.92], atol=1e-4)
        # the board drove: frames whose STATUS acknowledges one of this iteration's DRIVEs are RUN (or its
        # watchdog's stop when this loaded machine stalled), never ESTOP
        m = block.meta
        ours = {int(s) for s in m["drive_seq"] if s >= 0}
        acked = np.array([int(s) in ours for s in m["board_last_seq"]])
        states = set(m["board_state"][acked].tolist())
        assert states <= {p.BoardState.RUN, p.BoardState.WATCHDOG}
        driven |= states
    # on a loaded machine one iteration's 12 frames may all be read before the board acknowledges
    # any of its DRIVEs; over the run it does
    assert p.BoardState.RUN in driven
    for name in ("aef.png", "retrain.png", "head_weights.png"):
        assert (out / "plots" / name).read_bytes()[:4] == b"\x89PNG"


def test_a_numpy_run_resumes_from_its_onnx_policies(numpy_run: tuple[Path, str]) -> None:
    run, _ = numpy_run
    result = run_cli("deploy", "--train", "--resume", str(run), f"resume_from={ITERATIONS - 1}")
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"resuming after iteration {ITERATIONS - 1}: |D| = {FRAMES * (ITERATIONS - 1)} frames" in result.stderr
    assert len(_rows(run)) == ITERATIONS
    assert (run / "policies" / f"pi_{ITERATIONS}.onnx").is_file()
    aside = list((run / "set_aside").rglob(f"pi_{ITERATIONS}.onnx"))
    assert len(aside) == 1  # the replaced policy was set aside, not deleted


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ([], "an ONNX perception retrains numpy heads in closed form; add head=linear head.solver=ridge"),
        (["head.solver=ridge", "camera.width=48"], "was exported for 32x32 frames but the camera gives 32x48"),
        (["head.solver=ridge", "backbone=nature_cnn"], "was made for backbone='mobilenet'"),
    ],
)
def test_mismatched_onnx_perception_is_one_line(perception_onnx: Path, tmp_path: Path, extra, needle) -> None:
    args = ["deploy", "--train", "--sim", "--scripted", "camera=small", "backbone=mobilenet"]
    args += ["backbone.input_size=32", f"perception.checkpoint={perception_onnx}", *extra]
    result = run_cli(*args, f"hydra.run.dir={tmp_path / 'run'}")
    assert result.returncode != 0
    assert needle in result.stderr and "Traceback" not in result.stderr, result.stderr[-1500:]
    assert len([ln for ln in result.stderr.splitlines() if ln.startswith("error")]) == 1


def test_int8_export_runs_and_stays_near_float32(tmp_path: Path) -> None:
    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    heads = Heads(perception.hypervector_size, HeadConfig(), seed=2)
    heads.x_scale.fill_(3e-5)  # the random trunk's hypervectors are ~1e-5: scaled, steering varies
    pt = Agent(perception, heads, {"frame_shape": [32, 32]}).save(tmp_path / "pi_1.pt")
    fp32 = export_policy(pt, "onnx")
    int8 = export_policy(pt, "onnx", quantize="int8", calibration_frames=16)
    assert int8.name == "pi_1.int8.onnx"
    meta = {p.key: p.value for p in onnx.load(str(int8)).metadata_props}
    assert meta["imitcli_quantized"].startswith("int8")
    ops = {n.op_type for n in onnx.load(str(int8)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    frames = calibration_frames((32, 32), 32, "overtake", seed=3)  # other frames than the calibration's
    s32, _, h32 = OnnxPolicy(fp32).run(frames)
    s8, _, h8 = OnnxPolicy(int8).run(frames)
    rel = float(np.abs(h8 - h32).max() / np.abs(h32).max())
    print(f"int8 vs float32: hypervector max abs {rel:.3f} of max |h|; steer max abs {np.abs(s8 - s32).max():.3f}")
    assert rel < 0.25
    assert np.corrcoef(h8.ravel(), h32.ravel())[0, 1] > 0.98
    assert int8.stat().st_size < 0.5 * fp32.stat().st_size


def test_export_options_that_do_not_fit_are_one_line(perception_pt: Path, tmp_path: Path) -> None:
    from imitcli.deploy.export import parse_frame_shape
    from imitcli.errors import UserError

    assert parse_frame_shape("48x64") == (48, 64)
    for bad in ("128", "0x5", "axb", "1x2x3"):
        with pytest.raises(UserError, match="give HEIGHTxWIDTH in pixels"):
            parse_frame_shape(bad)
    with pytest.raises(UserError, match="a perception checkpoint exports as --format onnx only"):
        export_policy(perception_pt, "torchscript", tmp_path / "p.ts")
    with pytest.raises(UserError, match="--quantize int8 is for --format onnx"):
        export_policy(perception_pt, "torchscript", quantize="int8")
    with pytest.raises(UserError, match="--quantize int4 is not supported"):
        export_policy(perception_pt, "onnx", quantize="int4")
    result = run_cli("export", str(perception_pt), "--frame-shape", "tall")
    assert result.returncode == 2 and result.stderr.strip().count("\n") == 0, result.stderr
    assert "--frame-shape tall: give HEIGHTxWIDTH" in result.stderr
