"""`imitcli adapt` (AdaBN) and `deploy --train --adapt-frames`: BatchNorm statistics re-estimated on
unlabelled frames of a new look, every parameter bit-identical; video, folder and simulator sources."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from imitcli.cli import app
from imitcli.config import BackboneConfig, CameraConfig, ExpertConfig, PoolingConfig, compose
from imitcli.deploy.command import DeployArgs, run, train_overrides
from imitcli.deploy.loop import DeployOptions, run_deploy
from imitcli.errors import UserError
from imitcli.learn.policy import Agent, Heads, train_heads
from imitcli.perception import build_perception, load_perception
from imitcli.perception.adapt import (
    adapt_perception,
    adapted_key,
    collect_inputs,
    named_batchnorm_layers,
)
from imitcli.perception.batchnorm import reestimate_batchnorm
from imitcli.perception.checkpoint import save_perception
from imitcli.perception.frames import FrameSource, scene_source

from .conftest import run_cli

torch.set_num_threads(1)
SIZE = 64  # camera frames; the network input is 32 pixels
CAMERA = CameraConfig(width=SIZE, height=SIZE)
CAMERA_ARGS = [f"camera.width={SIZE}", f"camera.height={SIZE}"]
SOURCE_KEY = hashlib.sha256(b"a perception made on noon frames").hexdigest()
NEW_LOOK = "night_lamps"


def render(condition: str, n: int, seed: int = 0) -> np.ndarray:
    """Simulator frames of lane_keep under ``condition`` (random poses, autopilot steps)."""
    source = scene_source("lane_keep", condition, CAMERA, ExpertConfig(), seed)
    frames = [frame for _, frame in zip(range(n), source.frames, strict=False)]
    source.frames.close()
    return np.stack(frames)


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 32-pixel MobileNet whose statistics were estimated on noon frames (as pretraining does), as a
    perception checkpoint and as a policy with fitted heads."""
    perception = build_perception(BackboneConfig(input_size=32), PoolingConfig("avg"), seed=0)
    noon = render("noon", 16)
    reestimate_batchnorm(perception, perception.input_batches(noon, 16))
    perception.key = SOURCE_KEY
    folder = tmp_path_factory.mktemp("models")
    checkpoint = save_perception(perception, folder / "perception.pt")
    heads = Heads(perception.hypervector_size, seed=1)
    X = perception.features(noon)
    train_heads(heads, X, np.linspace(-1, 1, len(X)), np.linspace(0, 1, len(X)), max_iter=5)
    policy = Agent(perception, heads, {"frame_shape": [SIZE, SIZE]}).save(folder / "pi_1.pt")
    return {"perception": checkpoint, "policy": policy}


@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A video written by OpenCV from simulator frames of the new look."""
    path = tmp_path_factory.mktemp("video") / "dusk.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (SIZE, SIZE))
    for frame in render("dusk", 10, seed=3):
        writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def iter_source(frames: np.ndarray) -> FrameSource:
    return FrameSource("test frames", iter(list(frames)), "no test frames")


def copy(models: dict[str, Path], which: str, folder: Path) -> Path:
    return Path(shutil.copy(models[which], folder / models[which].name))


def invoke(*args: str):
    return CliRunner().invoke(app, ["adapt", *args])


def test_adabn_changes_only_batchnorm_statistics(models: dict[str, Path]) -> None:
    agent = Agent.load(models["policy"])
    perception = agent.perception
    parameters = {n: p.clone() for n, p in [*perception.named_parameters(), *agent.heads.named_parameters()]}
    bn = {id(b) for _, layer in named_batchnorm_layers(perception) for b in layer.buffers()}
    buffers = {n: b.clone() for n, b in perception.named_buffers()}
    others = {n: b.clone() for n, b in [*perception.named_buffers(), *agent.heads.named_buffers()] if id(b) not in bn}
    assert any(n.startswith(("x_mean", "x_scale")) for n in others)  # the heads' own buffers are checked too

    data = collect_inputs(perception, scene_source("lane_keep", NEW_LOOK, CAMERA, ExpertConfig(), 0), 12)
    adaptation = adapt_perception(perception, data, batch_size=8)

    now = dict([*perception.named_parameters(), *agent.heads.named_parameters()])
    assert all(torch.equal(v, now[n]) for n, v in parameters.items())
    now_buffers = dict([*perception.named_buffers(), *agent.heads.named_buffers()])
    assert all(torch.equal(v, now_buffers[n]) for n, v in others.items())
    means = [n for n in buffers if n.endswith("running_mean")]
    variances = [n for n in buffers if n.endswith("running_var")]
    assert len(means) == len(variances) == 27
    # Every layer's statistics are new: the night look moves each of the 27 (none kept from noon).
    assert [n for n in [*means, *variances] if torch.equal(buffers[n], now_buffers[n])] == []
    # And they are the statistics of the new frames: the first BatchNorm's input (the first
    # convolution of the frames, which no BatchNorm precedes) averaged per batch, as AdaBN's
    # cumulative average weighs the two batches of 6 alike.
    first_name, first = named_batchnorm_layers(perception)[0]
    seen: list[torch.Tensor] = []
    hook = first.register_forward_pre_hook(lambda _m, args: seen.append(args[0].mean(dim=(0, 2, 3))))
    with torch.no_grad():
        for batch in torch.tensor_split(data.inputs, 2):
            perception(batch)
    hook.remove()
    torch.testing.assert_close(first.running_mean, torch.stack(seen).mean(dim=0), rtol=1e-4, atol=1e-5)
    assert first_name == "layers.0.bn"
    # The report's figure for a layer is ||new - old|| / ||old||.
    r = adaptation.report
    name = "trunk.body.layers.3.bn.running_var"
    want = float(torch.linalg.vector_norm(now_buffers[name] - buffers[name]) / torch.linalg.vector_norm(buffers[name]))
    assert r["layers"][3]["name"] == "layers.3.bn"
    assert r["layers"][3]["running_var"] == pytest.approx(want, rel=1e-5)
    assert r["running_var"]["max"] == max(layer["running_var"] for layer in r["layers"])
    assert r["frames"] == 12 and r["batches"] == 2 and r["parameters_identical"]
    # The new key: the source key and the frames used, nothing else.
    assert perception.key == r["key"] == adapted_key(SOURCE_KEY, data, 8) != SOURCE_KEY
    assert r["source_key"] == SOURCE_KEY
    assert "moved by running_mean" in adaptation.summary()


def test_scene_source_adapts_a_policy_that_loads_and_sees_the_new_look(models, tmp_path: Path) -> None:
    policy = copy(models, "policy", tmp_path)
    result = invoke(str(policy), "adapt.scene=lane_keep", f"adapt.condition={NEW_LOOK}", "adapt.frames=12",
                    *CAMERA_ARGS)  # fmt: skip
    assert result.exit_code == 0, result.output
    assert "mean over 27 layers" in result.stdout and "max over 27 layers" in result.stdout
    adapted_path = tmp_path / "pi_1_adapted.pt"
    checkpoint = tmp_path / "pi_1_adapted_perception.pt"
    written = ["pi_1_adapted.pt", "pi_1_adapted.json", "pi_1_adapted_perception.pt", "pi_1_adapted_perception.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["pi_1.pt", *written])
    original, adapted = Agent.load(policy), Agent.load(adapted_path)
    report = json.loads(adapted_path.with_suffix(".json").read_text())["report"]["adaptation"]
    assert adapted.manifest["perception_key"] == report["key"] != original.manifest["perception_key"] == SOURCE_KEY
    assert adapted.manifest["frame_shape"] == [SIZE, SIZE]
    assert len(report["layers"]) == 27 and report["running_mean"]["max"] > 0 and report["frames"] == 12
    # Weights bit-identical (perception and heads); the hypervectors of the new look differ.
    for a, b in ((original.perception, adapted.perception), (original.heads, adapted.heads)):
        mine = dict(b.named_parameters())
        assert all(torch.equal(p, mine[n]) for n, p in a.named_parameters())
    frames = render(NEW_LOOK, 6, seed=9)
    h0, h1 = original.features(frames), adapted.features(frames)
    assert not np.allclose(h0, h1, atol=1e-3)
    # The perception checkpoint beside it is the same perception, with the same key.
    perception = load_perception(checkpoint)
    assert perception.key == report["key"]
    assert np.array_equal(perception.features(frames), h1)


def test_video_source_adapts_a_perception_checkpoint(models, video: Path, tmp_path: Path) -> None:
    out = tmp_path / "new" / "dusk.pt"  # a folder that does not exist yet
    result = invoke(str(models["perception"]), f"adapt.video={video}", f"adapt.out={out}")
    assert result.exit_code == 0, result.output
    perception = load_perception(out)
    report = json.loads(out.with_suffix(".json").read_text())["report"]["adaptation"]
    assert perception.key == report["key"] != SOURCE_KEY
    assert report["frames"] == 10  # the whole video: fewer frames than adapt.frames
    assert report["frame_source"] == f"video {video}"
    assert sorted(p.name for p in out.parent.iterdir()) == ["dusk.json", "dusk.pt"]


def test_folder_source_reads_what_deploy_records_and_image_files(models, video: Path, tmp_path: Path) -> None:
    folder = tmp_path / "record"
    # What `imitcli deploy --dry-run --record DIR` keeps: frames.npz and commands.csv.
    run_deploy(DeployOptions(models["policy"], str(video), dry_run=True, rate=0, record=folder), log=str)
    assert (folder / "frames.npz").is_file()
    for i, frame in enumerate(render(NEW_LOOK, 2, seed=5)):
        small = cv2.resize(frame, (48, 48))  # frames of another size are fine
        cv2.imwrite(str(folder / f"extra_{i}.png"), cv2.cvtColor(small, cv2.COLOR_RGB2BGR))
    out = tmp_path / "folder.pt"
    result = invoke(str(models["perception"]), f"adapt.folder={folder}", "adapt.frames=11", f"adapt.out={out}")
    assert result.exit_code == 0, result.output
    report = json.loads(out.with_suffix(".json").read_text())["report"]["adaptation"]
    assert report["frames"] == 11  # 10 recorded, then the first image
    assert report["frame_shapes"] == [[SIZE, SIZE], [48, 48]]
    # The same frames give the same key; other frames another one.
    again, fewer = tmp_path / "again.pt", tmp_path / "fewer.pt"
    for path, n in ((again, 11), (fewer, 10)):
        args = (f"adapt.folder={folder}", f"adapt.frames={n}", f"adapt.out={path}")
        assert invoke(str(models["perception"]), *args).exit_code == 0
    keys = [load_perception(p).key for p in (out, again, fewer)]
    assert keys[0] == keys[1] != keys[2]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["{dir}/missing.pt", "adapt.scene=lane_keep", "adapt.condition=dusk"], "missing.pt: no such file"),
        (["{damaged}", "adapt.scene=lane_keep", "adapt.condition=dusk"], "cannot read source model"),
        (["{policy}"], "adapt: no frame source"),
        (["{policy}", "adapt.video={garbage}", "adapt.folder={dir}"], "are 2 frame sources; give one"),
        (["{policy}", "adapt.scene=lane_keep", "adapt.condition=moonlight"], "adapt.condition='moonlight' is not"),
        (["{policy}", "adapt.scene=nowhere", "adapt.condition=dusk"], "scene file not found"),
        (["{policy}", "adapt.folder={empty}"], "the folder holds no frames"),
        (["{policy}", "adapt.video={garbage}", "adapt.frames=0"], "adapt.frames=0 is out of range"),
        (["{policy}", "adapt.video={garbage}", "adapt.out={policy}/x.pt"], "is not a folder"),
        (["{policy}", "adapt.video={garbage}"], "OpenCV cannot open it"),
    ],
)
def test_user_mistakes_are_one_line_and_write_nothing(models, tmp_path: Path, args: list[str], needle: str) -> None:
    policy = copy(models, "policy", tmp_path)
    damaged = tmp_path / "damaged.pt"
    damaged.write_bytes(policy.read_bytes()[:5000])
    garbage = tmp_path / "garbage.avi"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    (tmp_path / "empty").mkdir()
    before = sorted(tmp_path.rglob("*"))
    names = {"dir": tmp_path, "policy": policy, "damaged": damaged, "garbage": garbage, "empty": tmp_path / "empty"}
    result = invoke(*[a.format(**names) for a in args])
    assert result.exit_code == 2, result.output
    assert needle in result.stderr and result.stderr.startswith("error: ")
    assert result.stderr.strip().count("\n") == 0, result.stderr
    assert sorted(tmp_path.rglob("*")) == before


def test_an_unreadable_video_is_one_line_from_the_command_line(models, tmp_path: Path) -> None:
    fake = tmp_path / "clip.mp4"  # FFmpeg itself complains about this one ("moov atom not found")
    fake.write_text("not a video\n")
    result = run_cli("adapt", str(models["policy"]), f"adapt.video={fake}", cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f"error: adapt.video={fake}: OpenCV cannot open it (not a video, damaged, or a codec this OpenCV lacks); "
        "convert it, e.g. to an MJPG .avi"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["clip.mp4"]


def test_a_perception_without_batchnorm_and_too_few_frames_are_refused() -> None:
    vgg = build_perception(BackboneConfig(name="vgg19", input_size=32), PoolingConfig())
    frames = render(NEW_LOOK, 2)
    with pytest.raises(UserError, match="vgg19 perception has no BatchNorm layers") as info:
        adapt_perception(vgg, collect_inputs(vgg, iter_source(frames), 2))
    assert "\n" not in str(info.value)
    # One frame through a 32-pixel MobileNet ends in a 1x1 map: no variance to estimate; nothing changes.
    mobilenet = build_perception(BackboneConfig(input_size=32), PoolingConfig())
    state = {k: v.clone() for k, v in mobilenet.state_dict().items()}
    with pytest.raises(UserError, match="too few to estimate BatchNorm statistics"):
        adapt_perception(mobilenet, collect_inputs(mobilenet, iter_source(frames), 1))
    assert all(torch.equal(v, mobilenet.state_dict()[k]) for k, v in state.items())


def test_adapt_frames_is_an_option_of_on_robot_training_only(models) -> None:
    assert "onrobot.adapt_frames=7" in train_overrides(DeployArgs(train=True, sim=True, adapt_frames=7))
    with pytest.raises(UserError, match="--adapt-frames belongs to on-robot training"):
        run(DeployArgs(policy=models["policy"], dry_run=True, adapt_frames=7))
    assert compose("deploy_train", ["onrobot.dry_run=true"]).onrobot.adapt_frames == 0


def test_deploy_train_sim_adapts_the_perception_before_dagger(models, tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = run_cli(
        "deploy", "--train", "--sim", "--scripted", "--rate", "0", "--adapt-frames", "6",
        "camera=small", "backbone=mobilenet", "backbone.input_size=32", f"perception.checkpoint={models['perception']}",
        "scene=lane_keep", f"scene.condition={NEW_LOOK}", "head.max_iter=20", "dagger.iterations=2",
        "dagger.frames=8", f"hydra.run.dir={out}",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-2000:]
    log = result.stderr
    assert "AdaBN: reading 6 frames from the simulated camera (scene lane_keep, condition night_lamps)" in log
    moved = next(line for line in log.splitlines() if "the BatchNorm statistics moved by" in line)
    assert "running_mean" in moved and "running_var" in moved and "every parameter unchanged" in moved
    assert log.index("BatchNorm statistics moved") < log.index("iteration 1/2")
    adapted = load_perception(out / "perception_adapted.pt")
    report = json.loads((out / "perception_adapted.json").read_text())["report"]["adaptation"]
    assert report["frames"] == 6 and report["running_mean"]["mean"] > 0
    # Every policy of the run carries the adapted perception (its key), with the source's weights.
    source = load_perception(models["perception"])
    for i in (0, 1, 2):
        policy = Agent.load(out / "policies" / f"pi_{i}.pt")
        assert policy.manifest["perception_key"] == adapted.key == report["key"] != SOURCE_KEY
        mine = dict(policy.perception.named_parameters())
        assert all(torch.equal(p, mine[n]) for n, p in source.named_parameters())
    assert json.loads((out / "status.json").read_text())["state"] == "done"


def test_deploy_train_on_a_robot_camera_adapts_on_its_first_frames(models, video: Path, tmp_path: Path) -> None:
    from imitcli.deploy.onrobot import train_onrobot
    from imitcli.deploy.virtual_pad import VirtualGamepad

    overrides = [
        *CAMERA_ARGS, "backbone=mobilenet", "backbone.input_size=32",
        f"perception.checkpoint={models['perception']}", "head.max_iter=20",
        "dagger.iterations=1", "dagger.frames=4", f"onrobot.camera={video}", "onrobot.dry_run=true",
        "onrobot.rate=0", "onrobot.adapt_frames=4", "gamepad=generic",
    ]  # fmt: skip
    said: list[str] = []
    out = tmp_path / "robot"
    with VirtualGamepad(axes=2, buttons=4) as hand:
        hand.set_axis(1, -0.5)  # generic: Y pushed forward is throttle
        train_onrobot(compose("deploy_train", overrides), out, log=said.append)
    assert f"AdaBN: reading 4 frames from camera {video} ..." in said
    assert any(line.startswith("AdaBN on 4 frames (camera ") and "statistics moved by" in line for line in said)
    report = json.loads((out / "perception_adapted.json").read_text())["report"]["adaptation"]
    # The first four frames of the video: the camera's own frames, as the run reads them.
    capture = cv2.VideoCapture(str(video))
    digest = hashlib.sha256()
    for _ in range(4):
        frame = cv2.cvtColor(capture.read()[1], cv2.COLOR_BGR2RGB)
        digest.update(repr(frame.shape).encode())
        digest.update(frame.tobytes())
    capture.release()
    assert report["frames_sha256"] == digest.hexdigest()
    assert Agent.load(out / "policies" / "pi_1.pt").manifest["perception_key"] == report["key"]
