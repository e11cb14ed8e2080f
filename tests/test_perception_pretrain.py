"""Transfer learning, the perception checkpoint cache and the describe/pretrain commands (tiny settings)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from imitcli.config import compose
from imitcli.errors import UserError
from imitcli.perception import build_perception, find_checkpoint, load_or_pretrain, load_perception
from imitcli.perception import transfer as transfer_module
from imitcli.perception.ridge import heldout_r2, r2_scores

torch.set_num_threads(1)


def _tiny(tmp_path, *extra: str):
    return compose(
        "pretrain",
        [
            "camera=small",
            "backbone=mobilenet",
            "backbone.input_size=32",
            "perception.scenes=[lane_keep]",
            "perception.conditions=[noon,dusk,overcast]",
            "perception.holdout_conditions=1",
            "perception.images_per_condition=6",
            "perception.bn_images=8",
            "perception.epochs=2",
            "perception.batch_size=4",
            "perception.random_scenes=1",
            "perception.holdout_scene_images=4",
            f"perception.cache_dir={tmp_path / 'cache'}",
            *extra,
        ],
    )


def test_pretraining_renders_its_images_at_render_size_whatever_the_camera(tmp_path) -> None:
    """render_size=24 on the 32 px camera makes the perception (key and weights) that a 24 px camera makes
    with render_size=null, and so does a 48 px camera; a 48 x 32 one renders 36 x 24 images."""
    sized = _tiny(tmp_path, "perception.render_size=24", "perception.epochs=1")
    camera24 = _tiny(tmp_path, "camera.width=24", "camera.height=24", "perception.epochs=1")
    larger = _tiny(tmp_path, "camera.width=48", "camera.height=48", "perception.render_size=24", "perception.epochs=1")
    plain = _tiny(tmp_path, "perception.epochs=1")
    assert find_checkpoint(sized)[0] == find_checkpoint(camera24)[0] == find_checkpoint(larger)[0]
    assert find_checkpoint(plain)[0] != find_checkpoint(sized)[0]
    wide = _tiny(tmp_path, "camera.width=48", "perception.render_size=24")
    images = wide.perception.images_camera(wide.camera)
    assert (images.width, images.height) == (36, 24)

    def features(cfg) -> np.ndarray:
        perception = transfer_module.pretrain(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, log=str).perception
        return perception.features(np.random.default_rng(0).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8))

    # Bit-identical only if the 32 px camera's pretraining rendered its images at 24 px.
    assert np.array_equal(features(sized), features(camera24))


def test_pretrain_changes_only_the_last_layers(tmp_path) -> None:
    cfg = _tiny(tmp_path)
    fresh = build_perception(cfg.backbone, cfg.pooling, seed=cfg.perception.seed)
    before = {k: v.clone() for k, v in fresh.trunk.body.named_parameters()}
    result = transfer_module.pretrain(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, cfg.expert, log=str)
    after = dict(result.perception.trunk.body.named_parameters())
    k = transfer_module.trainable_layers(cfg.perception, cfg.backbone.name)
    assert k == 6  # the default: the last three depthwise-separable blocks
    trained = {name for name in before if name.startswith(tuple(f"layers.{i}." for i in range(27 - k, 27)))}
    assert len(trained) == 3 * k  # conv + BN gamma/beta of each trained layer
    for name, value in before.items():
        if name in trained:
            assert not torch.equal(value, after[name]), name
        else:
            assert torch.equal(value, after[name]), name  # bit-identical
    report = result.report
    assert report["frozen_parameters_identical"] is True
    assert sorted(report["changed_parameters"]) == sorted(trained)
    assert report["images"] == 18
    assert report["heldout_conditions"] == ["overcast"]
    assert set(report["r2_heldout"]) == {
        "lateral_offset",
        "heading_error",
        "curvature_ahead",
        "obstacle_distance",
        "obstacle_gap",
        "obstacle_side",
        "time_to_collision",
        "wall_distance",
    }
    assert set(report["r2_within"]) == set(report["r2_heldout"])
    assert not any(p.requires_grad for p in result.perception.parameters())
    # The reported R^2 recomputed from outside: the same images (seeded), the returned perception's
    # own hypervectors, the ridge read-out on the reported rows and penalty, scored on the held-out
    # condition (r2_heldout) and the probe drives (r2_within). Measured: the figures agree to 2e-4.
    from imitcli.perception.scenedata import generate_scene_images

    looks = ["noon", "dusk", "overcast"]
    images = generate_scene_images(cfg.perception, cfg.camera, cfg.expert, looks, 6, cfg.perception.seed)
    H, Y = result.perception.features(images.frames), images.targets
    train = images.condition < 2
    valid = transfer_module.validation_drives(images.drive, train, cfg.perception.seed)
    readout, probe = transfer_module.readout_rows(images.drive, train & ~valid, valid, cfg.perception.seed)
    penalty = report["ridge_penalty"]
    heldout = heldout_r2(H[readout], Y[readout], H[~train], Y[~train], penalty)
    assert list(report["r2_heldout"].values()) == pytest.approx(heldout, abs=1e-3)
    within = heldout_r2(H[readout], Y[readout], H[probe], Y[probe], penalty)
    assert list(report["r2_within"].values()) == pytest.approx(within, abs=1e-3)
    # lane_keep has no obstacle and no wall: those targets are constant, and their R^2 is 0 exactly.
    for name in ("obstacle_distance", "obstacle_gap", "obstacle_side", "wall_distance"):
        assert report["r2_heldout"][name] == 0.0 and report["r2_within"][name] == 0.0


def test_trainable_layers_is_a_config_value(tmp_path) -> None:
    cfg = _tiny(tmp_path, "perception.trainable_layers=3", "perception.epochs=1")
    report = transfer_module.pretrain(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, log=str).report
    assert {k.split(".")[1] for k in report["changed_parameters"]} == {"24", "25", "26"}


def test_checkpoint_is_found_again_by_content_key(tmp_path, monkeypatch) -> None:
    cfg = _tiny(tmp_path, "perception.epochs=1")
    path, exists = find_checkpoint(cfg)
    assert not exists
    first = load_or_pretrain(cfg, log=str)
    assert path.is_file() and path.with_suffix(".json").is_file()
    assert first.key and path.name.startswith("mobilenet-" + first.key[:16])

    def no_pretrain(*args, **kwargs):
        raise AssertionError("the cached checkpoint should have been used")

    monkeypatch.setattr("imitcli.perception.cache.pretrain", no_pretrain)
    again = load_or_pretrain(cfg, log=str)
    frames = np.random.default_rng(0).integers(0, 256, (3, 32, 32, 3), dtype=np.uint8)
    assert np.array_equal(first.features(frames), again.features(frames))
    assert again.report["r2_heldout"] == first.report["r2_heldout"]
    # Another seed is another perception.
    assert find_checkpoint(_tiny(tmp_path, "perception.epochs=1", "perception.seed=1"))[0] != path


def test_explicit_checkpoint_with_another_input_size_is_refused(tmp_path) -> None:
    cfg = _tiny(tmp_path, "perception.epochs=0")
    load_or_pretrain(cfg, log=str)
    path, _ = find_checkpoint(cfg)
    other = _tiny(tmp_path, "backbone.input_size=64", f"perception.checkpoint={path}")
    with pytest.raises(UserError, match="input_size=32") as info:
        load_or_pretrain(other, log=str)
    assert "\n" not in str(info.value)
    assert load_perception(path).input_size == 32


def test_ridge_r2_is_exact_on_linear_data() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 5))
    Y = X @ rng.normal(size=(5, 2)) + 3.0
    r2 = heldout_r2(X[:150], Y[:150], X[150:], Y[150:], penalty=1e-6)
    np.testing.assert_allclose(r2, [1.0, 1.0], atol=1e-6)
    assert r2_scores(Y, np.repeat(Y.mean(axis=0, keepdims=True), len(Y), axis=0)) == pytest.approx([0.0, 0.0])


def test_r2_within_scores_whole_unseen_drives() -> None:
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 5))
    drives = np.arange(200) // 4
    train = np.arange(200) < 160
    # Linear targets: exact on unseen drives; a target that is only each drive's own constant
    # (which no read-out of X can know for a drive it never saw) scores R^2 <= 0 there.
    Y = np.stack([X @ rng.normal(size=5), rng.normal(size=50)[drives]], axis=1)
    valid = transfer_module.validation_drives(drives, train, seed=0)
    assert valid.sum() == 32 and not valid[~train].any()  # 8 of the 40 training drives
    assert set(drives[valid]).isdisjoint(drives[train & ~valid])  # whole drives on one side
    r2 = transfer_module._scored(X, Y, train & ~valid, valid, penalty=1e-6)
    assert r2[0] == pytest.approx(1.0, abs=1e-4)
    assert r2[1] < 0.05
    assert not transfer_module.validation_drives(np.zeros(200, int), train, 0).any()


@pytest.mark.parametrize(
    ("backbone", "params", "with_stats", "size"),
    [
        ("mobilenet", 3_206_976, 3_228_864, 1024),
        ("vgg19", 20_024_384, 20_024_384, 512),
        ("inceptionv3", 21_785_568, 21_820_000, 2048),
        ("nature_cnn", 601_408, 602_752, 512),
    ],
)
@pytest.mark.parametrize("pooling", ["avg", "max"])
def test_describe_counts(backbone: str, params: int, with_stats: int, size: int, pooling: str) -> None:
    from imitcli.perception.describe import describe_model

    d = describe_model(compose("describe", [f"backbone={backbone}", f"pooling={pooling}", "head=linear"]))
    assert (d["conv_parameters"], d["conv_parameters_with_bn_statistics"]) == (params, with_stats)
    assert d["hypervector_size"] == size
    assert d["pooling"] == pooling
    assert d["head"]["trainable_parameters"] == 2 * (size + 1)


def test_describe_command_prints_json(cli) -> None:
    result = cli("describe", "backbone=mobilenet", "head=1024-8")
    assert result.returncode == 0, result.stderr
    d = json.loads(result.stdout)
    assert d["conv_parameters"] == 3_206_976
    assert d["conv_parameters_with_bn_statistics"] == 3_228_864
    assert d["head"] == {
        "layout": "1024-8",
        "sizes": [1024, 8, 1],
        "outputs": {"steer": "tanh [-1, 1]", "throttle": "sigmoid [0, 1]"},
        "trainable_parameters": 2 * (1024 * 8 + 8 + 9),
    }


def test_pretrain_command_writes_a_checkpoint_and_reports_r2(cli, tmp_path) -> None:
    cfg_args = [
        "camera=small",
        "backbone=mobilenet",
        "backbone.input_size=32",
        "perception.scenes=[lane_keep]",
        "perception.conditions=[noon,dusk]",
        "perception.holdout_conditions=1",
        "perception.images_per_condition=4",
        "perception.bn_images=4",
        "perception.epochs=1",
        f"perception.cache_dir={tmp_path / 'cache'}",
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    result = cli("pretrain", *cfg_args)
    assert result.returncode == 0, result.stderr
    assert "lateral_offset" in result.stdout
    saved = json.loads((tmp_path / "run" / "pretrain_report.json").read_text())
    assert saved["cached"] is False
    assert saved["report"]["frozen_parameters_identical"] is True
    assert len(list((tmp_path / "cache").glob("mobilenet-*.pt"))) == 1
    bad = cli("pretrain", "perception.trainable_layers=-1")
    assert bad.returncode == 2 and "perception.trainable_layers" in bad.stderr


def test_nature_cnn_trains_every_layer_and_has_no_imagenet_weights(tmp_path) -> None:
    cfg = _tiny(tmp_path, "backbone=nature_cnn", "backbone.input_size=40", "perception.epochs=1")
    report = load_or_pretrain(cfg, log=lambda s: None).report
    assert report["trainable_layers"] == 4 and report["epochs"] == 1
    assert report["trained_parameters"] == 601_408  # every layer: nothing of it stays random
    with pytest.raises(UserError, match="nature_cnn has no ImageNet weights"):
        build_perception(compose("pretrain", ["backbone=nature_cnn", "backbone.weights=imagenet"]).backbone,
                         compose("pretrain", []).pooling)  # fmt: skip


def test_target_weights_of_the_wrong_length_are_refused_in_one_line(tmp_path) -> None:
    cfg = _tiny(tmp_path, "perception.target_weights=[1,2]")
    with pytest.raises(UserError, match=r"perception.target_weights=\[1.0, 2.0\]: give 8 finite weights") as info:
        transfer_module.pretrain(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, cfg.expert, log=str)
    assert "\n" not in str(info.value)


def _within_pose_share(perception, images) -> float:
    """Share of the hypervectors' variance that lies between the looks of one pose (pairs of rows)."""
    h = perception.features(images.frames)
    pairs = h.reshape(-1, 2, h.shape[1])
    within = ((pairs[:, 0] - pairs[:, 1]) ** 2).sum(axis=1).mean() / 2
    return float(within / h.var(axis=0).sum())


def test_consistency_pulls_the_looks_of_one_pose_together(tmp_path) -> None:
    from imitcli.perception.scenedata import generate_scene_images

    trained, fresh = [], []
    for weight in (0.0, 5.0):
        cfg = _tiny(
            tmp_path,
            "backbone=nature_cnn",
            "backbone.input_size=36",
            "perception.images_per_condition=16",
            "perception.looks_per_pose=2",
            "perception.random_looks=1.0",
            "perception.epochs=6",
            f"perception.consistency={weight}",
        )
        result = transfer_module.pretrain(cfg.backbone, cfg.pooling, cfg.perception, cfg.camera, cfg.expert, log=str)
        # The very images it trained on (same conditions, count and seed), less the held-out condition.
        looks = ["noon", "dusk", "overcast"]
        seen = generate_scene_images(cfg.perception, cfg.camera, cfg.expert, looks, 16, cfg.perception.seed)
        trained.append(_within_pose_share(result.perception, seen.subset(seen.condition < 2)))
        images = generate_scene_images(cfg.perception, cfg.camera, cfg.expert, ["noon", "dusk"], 16, 7)
        fresh.append(_within_pose_share(result.perception, images))
    print("within-pose share, consistency 0 vs 5: trained poses", trained, "fresh poses", fresh)
    # On the poses it trains on, the term does what it says: measured 0.96 -> 0.40 (1 torch thread).
    # A loss without the term (or with its sign flipped) leaves the share near 0.96.
    assert trained[0] > 0.8 and trained[1] < 0.6 * trained[0], trained
    # On poses it never saw it pulls far less: measured 0.66 -> 0.65 on one CPU and 0.74 -> 0.54 on an
    # AVX-512 one (the float path of 6 epochs differs), against 0.92 -> 0.45 on the trained poses
    # there. The option is off by default for that reason; a change that makes it carry over as far
    # as on the trained poses fails here.
    assert fresh[1] / fresh[0] > trained[1] / trained[0] + 0.15, (trained, fresh)


def test_mirrored_rows_are_the_flipped_frames_with_their_mirrored_targets(tmp_path) -> None:
    """A flipped row's input is the network input of the frame flipped left-right (NatureCNN: the
    frames themselves, flipped per batch; MobileNet: a mirrored cache of the frozen part), and its
    targets are the scene targets of the mirror image (lateral about the centreline, heading,
    curvature and the obstacle's side negated)."""
    from imitcli.perception.scenedata import generate_scene_images

    cfg = _tiny(tmp_path, "perception.mirror=0.5")  # without it, no mirrored targets are computed
    images = generate_scene_images(cfg.perception, cfg.camera, cfg.expert, ["noon"], 6, 3)
    assert images.mirrored is not None
    np.testing.assert_allclose(images.mirrored[:, 0], 0.45 - images.targets[:, 0], atol=1e-5)
    np.testing.assert_array_equal(images.mirrored[:, 1:3], -images.targets[:, 1:3])
    np.testing.assert_array_equal(images.mirrored[:, 3:], images.targets[:, 3:] * [1, 1, -1, 1, 1])
    idx = torch.tensor([0, 2, 3])
    flip = torch.tensor([True, False, True])
    targets = torch.as_tensor(images.mirrored)
    flipped_frames = np.ascontiguousarray(images.frames[idx.numpy()][:, :, ::-1])
    for backbone, start in (("nature_cnn", 0), ("mobilenet", 20)):
        perception = build_perception(compose("pretrain", [f"backbone={backbone}"]).backbone, cfg.pooling, seed=0)
        cache = transfer_module.frozen_activations(perception, images.frames, start, 4)
        if start == 0:
            mirror = transfer_module.Mirror(1.0, targets, None, torch.Generator())
            want = perception.preprocess(flipped_frames).half().float()
        else:
            activations = transfer_module.mirrored_activations(perception, images.frames, start, 4)
            mirror = transfer_module.Mirror(1.0, targets, activations, torch.Generator())
            with torch.no_grad():
                want = perception.trunk.run_units(perception.preprocess(flipped_frames), 0, start).half().float()
        x, y = mirror.apply(cache[idx].float(), torch.as_tensor(images.targets)[idx], idx, flip)
        scale = want.abs().max().item()
        assert (x[0] - want[0]).abs().max().item() < 0.01 * scale  # float16 caches
        assert (x[2] - want[2]).abs().max().item() < 0.01 * scale
        assert torch.equal(x[1], cache[idx[1:2]].float()[0])  # not flipped: as cached
        assert torch.equal(y[0], targets[0]) and torch.equal(y[1], torch.as_tensor(images.targets[2]))
        assert torch.equal(y[2], targets[3])
        # A flipped row is not the unflipped one (a frame is not its own mirror image).
        assert (x[0] - cache[idx[:1]].float()[0]).abs().max().item() > 0.1 * scale


def test_mirror_share_draws_its_own_stream_and_keys_the_checkpoint(tmp_path) -> None:
    from imitcli.perception.checkpoint import content_key

    mirror = transfer_module.Mirror(0.5, torch.zeros(1), None, torch.Generator().manual_seed(1))
    drawn = torch.cat([mirror.draw(50, 2) for _ in range(20)])
    assert 0.45 < drawn.float().mean().item() < 0.55
    assert torch.equal(drawn[0::2], drawn[1::2])  # both looks of a pose alike

    def key(override: str) -> str:
        c = _tiny(tmp_path, override)
        return content_key(c.backbone, c.pooling, c.perception, c.camera, c.expert)

    keys = {m: key(f"perception.mirror={m}") for m in (0.0, 0.5)}
    assert keys[0.0] != keys[0.5]
    assert key("perception.right_loops=0") not in keys.values()  # no right-turning random loops: other images


def test_network_inputs_on_disk_train_the_weights_that_per_batch_preprocessing_trains(tmp_path) -> None:
    """With every layer trained, the preprocessed inputs are written once to a float16 file and read
    per batch in their own memory layout; on a disk without room for them the frames are
    preprocessed per batch instead: the same values, so bit-identical weights. Nothing stays behind."""
    from imitcli.perception.rowfile import NoRoom, RowFile
    from imitcli.perception.scenedata import generate_scene_images
    from tests.test_faults import tmpfs

    cfg = _tiny(tmp_path, "backbone=nature_cnn", "backbone.input_size=40", "perception.mirror=0.5")
    images = generate_scene_images(cfg.perception, cfg.camera, cfg.expert, ["noon"], 10, 3)
    assert isinstance(images.frames, RowFile) and images.frames.shape == (10, 32, 32, 3)
    perception = build_perception(cfg.backbone, cfg.pooling, seed=0)
    on_disk = transfer_module.frozen_activations(perception, images.frames, 0, 4)
    per_batch = transfer_module.InputsAsCache(perception, images.frames)
    assert isinstance(on_disk, transfer_module.InputFile)
    rows = torch.tensor([7, 0, 3, 9])
    assert on_disk[rows].dtype == torch.float16
    assert torch.equal(on_disk[rows], per_batch[rows]) and torch.equal(on_disk[2:5], per_batch[2:5])
    assert on_disk[rows].stride() == per_batch[rows].stride()  # the layout too: convolutions differ by it
    folder = on_disk.rows.path.parent
    del on_disk
    assert not folder.exists()  # a temporary folder goes with its cache

    frames = 3 * 6 * 32 * 32 * 3  # the uint8 frames of the tiny config's 3 conditions x 6 images
    states, logs = [], []
    with tmpfs(tmp_path / "small_disk", f"{(frames + 8192) // 1024 + 16}k") as small:
        for cache_dir in (tmp_path / "cache", small / "cache"):
            lines: list[str] = []
            c = _tiny(tmp_path, "backbone=nature_cnn", "backbone.input_size=40", f"perception.cache_dir={cache_dir}")
            result = transfer_module.pretrain(c.backbone, c.pooling, c.perception, c.camera, c.expert, log=lines.append)
            states.append(result.perception.state_dict())
            logs.append(" ".join(lines))
            assert not (cache_dir / transfer_module.WORK_DIR).exists()  # its files are gone
        with pytest.raises(NoRoom, match=r"no room for pretraining's images: .* set perception.cache_dir"):
            RowFile(small / "big.u8", (10**6, 64, 64, 3), np.uint8)
        assert not (small / "big.u8").exists()
    assert "wrote the preprocessed inputs" in logs[0] and "preprocessed per batch" in logs[1]
    assert states[0].keys() == states[1].keys()
    assert all(torch.equal(states[0][k], states[1][k]) for k in states[0])


def test_swa_ends_at_the_mean_of_the_last_steps_weights(tmp_path) -> None:
    from torch.optim.optimizer import register_optimizer_step_post_hook

    from imitcli.perception.checkpoint import content_key

    def trained(swa: float) -> tuple[dict[str, torch.Tensor], list[dict[str, torch.Tensor]]]:
        c = _tiny(
            tmp_path, "backbone=nature_cnn", "backbone.input_size=40", "perception.epochs=4", f"perception.swa={swa}"
        )
        fresh = build_perception(c.backbone, c.pooling, seed=c.perception.seed)
        names = [n for n, _ in fresh.trunk.body.named_parameters()]
        steps: list[dict[str, torch.Tensor]] = []

        def snapshot(opt: torch.optim.Optimizer, *_: object) -> None:
            steps.append({n: p.detach().clone() for n, p in zip(names, opt.param_groups[0]["params"], strict=False)})

        hook = register_optimizer_step_post_hook(snapshot)
        try:
            result = transfer_module.pretrain(c.backbone, c.pooling, c.perception, c.camera, c.expert, log=str)
        finally:
            hook.remove()
        assert result.report["frozen_parameters_identical"] is True
        return dict(result.perception.trunk.body.named_parameters()), steps

    last, steps = trained(0.0)
    averaged, same_steps = trained(0.5)
    assert len(steps) == 4 * 3  # 4 epochs of 10 training images (2 of 12 drives kept out) in batches of 4
    for name, value in last.items():
        assert torch.equal(value, steps[-1][name]), name  # swa=0: the last step's weights
        assert torch.equal(steps[-1][name], same_steps[-1][name])  # averaging leaves the steps alone
        mean = torch.stack([s[name] for s in steps[6:]]).mean(dim=0)  # the last half: steps 7-12
        assert torch.allclose(averaged[name], mean, atol=1e-6), name
        assert not torch.equal(averaged[name], value), name

    def key(swa: float) -> str:
        c = _tiny(tmp_path, f"perception.swa={swa}")
        return content_key(c.backbone, c.pooling, c.perception, c.camera, c.expert)

    assert key(0.0) != key(0.5)
