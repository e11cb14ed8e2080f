"""`imitcli export` to ONNX / TorchScript, and the exported policy in deploy (without torch), drive and evaluate.

The ONNX files are checked with the real onnx and run with the real onnxruntime, against the torch
policy they came from: on 100 frames rendered in a scene, and cell by cell in the evaluation matrix.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import cv2
import numpy as np
import onnx
import pytest
import torch

from imitcli.commands.evaluate import evaluate_matrix
from imitcli.config import BackboneConfig, HeadConfig, PoolingConfig, compose
from imitcli.deploy.emulator import BoardEmulator
from imitcli.deploy.export import export_policy
from imitcli.deploy.onnx_policy import OnnxPolicy
from imitcli.deploy.protocol import BoardState
from imitcli.errors import UserError
from imitcli.learn.policy import Agent, Heads
from imitcli.perception import build_perception
from imitcli.sim import SimWorld, load_scene

from .conftest import copy_run, run_cli
from .robot_process import check_robot_imports, run_on_robot

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def smoke_policy(smoke_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The last policy of a `+experiment=smoke` run: NatureCNN, per-frame normalisation, 32x32 frames."""
    return copy_run(smoke_run, tmp_path_factory.mktemp("smoke") / "run") / "policies" / "pi_4.pt"


@pytest.fixture(scope="module")
def smoke_onnx(smoke_policy: Path) -> Path:
    return export_policy(smoke_policy, "onnx")


@pytest.fixture(scope="module")
def mobilenet_policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A MobileNet (fixed [-1, 1] scaling) policy on 48x64 frames resized to 32, with non-trivial heads."""
    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    heads = Heads(perception.hypervector_size, HeadConfig(), seed=2)
    heads.x_scale.fill_(3e-5)  # the random 32 px trunk's hypervectors are ~1e-5: scaled, steering varies
    path = tmp_path_factory.mktemp("mobilenet") / "pi_1.pt"
    return Agent(perception, heads, {"frame_shape": [48, 64]}).save(path)


def _scene_frames(n: int, height: int, width: int) -> np.ndarray:
    """``n`` frames rendered at random poses of two scenes, in two conditions."""
    cfg = compose("drive", [f"camera.width={width}", f"camera.height={height}"])
    rng = np.random.default_rng(0)
    frames = []
    for scene, condition in (("lane_keep", "noon"), ("overtake", "dusk")):
        with SimWorld(load_scene(scene), cfg.camera, condition=condition, seed=0) as world:
            for _ in range(n // 2):
                frames.append(world.reset(world.random_pose(rng, 0.15, 0.3)))
    return np.stack(frames)


def test_onnx_is_checked_and_carries_the_manifest(smoke_policy: Path, smoke_onnx: Path) -> None:
    model = onnx.load(str(smoke_onnx))
    onnx.checker.check_model(model, full_check=True)
    meta = {p.key: p.value for p in model.metadata_props}
    manifest = json.loads(meta["imitcli_manifest"])
    assert manifest == Agent.load(smoke_policy).manifest
    for key in ("backbone", "weights", "input_size", "normalisation", "perception_key", "frame_shape", "preprocessing"):
        assert key in manifest
    assert manifest["backbone"] == "nature_cnn" and manifest["normalisation"] == "per_frame"
    assert [i.name for i in model.graph.input] == ["frames"]
    assert model.graph.input[0].type.tensor_type.elem_type == onnx.TensorProto.UINT8
    assert [o.name for o in model.graph.output] == ["steer", "throttle", "hypervector"]


@pytest.mark.parametrize("which", ["smoke", "mobilenet"])
def test_onnxruntime_equals_torch_on_100_scene_frames(which: str, request: pytest.FixtureRequest) -> None:
    path: Path = request.getfixturevalue(f"{which}_policy")
    onnx_path = export_policy(path, "onnx", path.with_name(f"{which}.onnx"))
    agent, exported = Agent.load(path), OnnxPolicy(onnx_path)
    height, width = agent.manifest["frame_shape"]
    frames = _scene_frames(100, height, width)
    h = agent.features(frames)
    s, t = agent.act_hypervectors(h)
    s_onnx, t_onnx, h_onnx = exported.run(frames)
    diff = max(float(np.abs(a - b).max()) for a, b in ((h, h_onnx), (s, s_onnx), (t, t_onnx)))
    relative = float(np.abs(h - h_onnx).max() / np.abs(h).max())
    print(
        f"{which}: onnxruntime vs torch on 100 scene frames, max abs difference {diff:.2e} ({relative:.1e} of max |h|)"
    )
    assert diff < 1e-4 and relative < 1e-4
    assert float(s.std()) > 1e-3  # steering that varies from frame to frame: a wrong graph would show
    s_heads, _ = exported.act_hypervectors(h)  # the heads alone, cut out of the same graph
    assert float(np.abs(s_heads - s).max()) < 1e-5


def test_torchscript_export_equals_torch(mobilenet_policy: Path, tmp_path: Path) -> None:
    out = export_policy(mobilenet_policy, "torchscript", tmp_path / "pi.ts")
    extra = {"imitcli_manifest.json": ""}
    module = torch.jit.load(str(out), _extra_files=extra)
    assert json.loads(extra["imitcli_manifest.json"])["frame_shape"] == [48, 64]
    frames = _scene_frames(4, 48, 64)
    agent = Agent.load(mobilenet_policy)
    steer, _, h = module(torch.as_tensor(frames))
    assert float((h.numpy() - agent.features(frames)).__abs__().max()) < 1e-5
    assert float(np.abs(steer.numpy() - agent.act_batch(frames)[0]).max()) < 1e-5


def test_evaluate_of_the_onnx_equals_the_pt_per_cell(smoke_policy: Path, smoke_onnx: Path, tmp_path: Path) -> None:
    cfg = compose(
        "evaluate",
        [
            "camera=small",
            "evaluate.episodes=2",
            "evaluate.frames=20",
            "evaluate.scenes=[lane_keep,overtake]",
            "evaluate.conditions=[noon,dusk]",
            "evaluate.world_processes=false",
            "threads=1",
            f"evaluate.out={tmp_path / 'out'}",
        ],
    )
    cells = evaluate_matrix(cfg, [("pt", smoke_policy), ("onnx", smoke_onnx)], log=lambda _: None)
    pt = {(c.scene, c.condition): c for c in cells if c.policy == "pt"}
    ox = {(c.scene, c.condition): c for c in cells if c.policy == "onnx"}
    assert len(pt) == len(ox) == 4
    worst = max(abs(pt[k].aef - ox[k].aef) for k in pt)
    print(f"evaluate: AEF of pi_4.onnx vs pi_4.pt, worst cell difference {worst:.2e}")
    # The actions agree to ~1e-7 on every frame; in closed loop this barely trained smoke policy
    # (3-8x the expert) turns one such difference into another path in a cell or two (measured
    # 6.3e-3 on overtake, 0 in the other cells; which cells depends on the smoke policy's own
    # path), so the cells are compared at 1e-2 here; the default run's pi_15 is compared at 1e-3
    # in the README.
    assert worst < 1e-2
    assert sum(abs(pt[k].aef - ox[k].aef) < 1e-4 for k in pt) >= 2
    assert all(abs(pt[k].progress - ox[k].progress) < 1e-2 for k in pt)


def test_drive_accepts_an_onnx_policy(smoke_onnx: Path, tmp_path: Path) -> None:
    out = tmp_path / "drive"
    args = ["scene=lane_keep", "camera=small", "drive.frames=10", f"drive.policy={smoke_onnx}", f"hydra.run.dir={out}"]
    result = run_cli("drive", *args)
    assert result.returncode == 0, result.stderr[-1500:]
    with open(next(out.glob("*.csv")), newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 10


def test_drive_runs_a_pt_policys_perception_in_onnxruntime_with_drive_runtime_onnx(
    smoke_policy: Path, tmp_path: Path
) -> None:
    steering = {}
    for runtime in ("torch", "onnx"):
        out = tmp_path / runtime
        args = ["scene=lane_keep", "camera=small", "drive.frames=10", "drive.video=false", f"hydra.run.dir={out}"]
        result = run_cli("drive", *args, f"drive.policy={smoke_policy}", f"drive.runtime={runtime}", "threads=1")
        assert result.returncode == 0, result.stderr[-1500:]
        assert json.loads((out / "summary.json").read_text())["perception_runtime"] == runtime
        with open(out / "frames.csv", newline="") as fh:
            steering[runtime] = [float(row["steer"]) for row in csv.DictReader(fh)]
    assert len(steering["onnx"]) == 10
    assert np.abs(np.subtract(steering["onnx"][:3], steering["torch"][:3])).max() < 1e-4  # the same frames at first


def test_deploy_with_an_onnx_policy_imports_no_torch_pybullet_shapely_or_gymnasium(
    smoke_onnx: Path, tmp_path: Path
) -> None:
    """`deploy --policy pi.onnx` on the robot: a video camera, the board emulator on a pty."""
    video = tmp_path / "camera.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 10, (32, 32))
    for frame in _scene_frames(12, 32, 32):
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    record = tmp_path / "record"
    with BoardEmulator(link=str(tmp_path / "board")) as board:
        argv = ["deploy", "--policy", str(smoke_onnx), "--camera", str(video), "--port", board.port]
        robot = run_on_robot([*argv, "--boot-wait", "0", "--rate", "0", "--record", str(record)], tmp_path)
        assert board.snapshot().state == BoardState.ESTOP  # ESTOP at the end of the video
    check_robot_imports(robot)
    assert "frames=12" in robot.stdout and "drives_sent=12" in robot.stdout, robot.stdout
    with open(record / "commands.csv", newline="") as fh:
        sent = [(float(r["steer"]), float(r["throttle"])) for r in csv.DictReader(fh)]
    frames = np.load(record / "frames.npz")["frames"]
    steer, throttle, _ = OnnxPolicy(smoke_onnx).run(frames)  # what the robot computed, recomputed here
    assert np.abs(np.array(sent) - np.stack([steer, throttle], axis=1)).max() < 1e-4


def test_an_onnx_that_is_no_policy_is_one_line(smoke_onnx: Path, tmp_path: Path) -> None:
    plain = onnx.load(str(smoke_onnx))
    del plain.metadata_props[:]
    foreign = tmp_path / "foreign.onnx"
    foreign.write_bytes(plain.SerializeToString())
    truncated = tmp_path / "truncated.onnx"
    truncated.write_bytes(smoke_onnx.read_bytes()[:3000])
    with pytest.raises(UserError, match="is an ONNX model but not an imitcli policy"):
        OnnxPolicy(foreign)
    with pytest.raises(UserError, match=r"cannot read ONNX policy .*truncated.onnx|onnxruntime cannot run"):
        OnnxPolicy(truncated)
    with pytest.raises(UserError, match="not found"):
        OnnxPolicy(tmp_path / "absent.onnx")
    result = run_cli("deploy", "--dry-run", "--policy", str(foreign), "--camera", "0")
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "not an imitcli policy" in lines[0], result.stderr


def test_export_refuses_bad_input_in_one_line(smoke_policy: Path, tmp_path: Path) -> None:
    not_policy = tmp_path / "x.pt"
    not_policy.write_bytes(b"not a policy")
    cases = [
        ((not_policy, "onnx", None), "cannot read policy"),
        ((smoke_policy, "tflite", None), "--format tflite is not one of onnx, torchscript"),
        ((smoke_policy, "onnx", tmp_path / "pi.txt"), "must end in .onnx"),
    ]
    for args, message in cases:
        with pytest.raises(UserError, match=re.escape(message)):
            export_policy(*args)
    result = run_cli("export", str(not_policy))  # the same through the CLI: one line, exit 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert result.returncode == 2 and len(lines) == 1 and "cannot read policy" in lines[0], result.stderr
    assert not list(tmp_path.glob("*.onnx")) and not list(tmp_path.glob(".*.tmp"))
