"""Does the shipped perception (pretrained on 128 px renders) read 96 px renders of the same poses as
it reads the 128 px ones? The same poses rendered at both sizes (same seeded streams), hypervectors of
each, a ridge read-out of the targets fitted on 128 px hypervectors of the training looks, applied to
each size's hypervectors of held-out rows (other drives) and of the held-out scene."""
import dataclasses, sys, numpy as np, torch
torch.set_num_threads(1)
from imitcli.config import compose
from imitcli.perception.cache import load_or_pretrain
from imitcli.perception.scenedata import generate_scene_images
from imitcli.perception.ridge import fit_ridge, predict_ridge, r2_scores
from imitcli.sim.looks import resolve_conditions
cfg = compose("train", [])
per = int(sys.argv[1]) if len(sys.argv) > 1 else 150
perception = load_or_pretrain(cfg, log=print)
pc = dataclasses.replace(cfg.perception, render_processes=1)
train, held = resolve_conditions(pc)
out = {}
for size in (128, 96):
    cam = dataclasses.replace(cfg.camera, width=size, height=size)
    imgs = generate_scene_images(pc, cam, cfg.expert, train + held, per, 7, "render")
    scene = generate_scene_images(dataclasses.replace(pc, scenes=list(pc.holdout_scenes), random_scenes=0), cam, cfg.expert, train, max(1, per // 3), 8, "render held-out scene")
    H = np.concatenate([perception.features(np.asarray(imgs.frames[i:i+256])) for i in range(0, len(imgs.frames), 256)])
    Hs = np.concatenate([perception.features(np.asarray(scene.frames[i:i+256])) for i in range(0, len(scene.frames), 256)])
    out[size] = (imgs, scene, H, Hs)
i128, s128, H128, Hs128 = out[128]; i96, s96, H96, Hs96 = out[96]
assert np.array_equal(i128.targets, i96.targets) and np.array_equal(s128.targets, s96.targets), "poses differ"
Y = i128.targets; names = i128.target_names
fit_rows = (i128.drive % 2 == 0) & (i128.condition < len(train))
test = ~fit_rows
rel = np.linalg.norm(H96 - H128, axis=1) / np.linalg.norm(H128 - H128.mean(0), axis=1).mean()
print(f"{len(Y)} images ({len(train)} training + {len(held)} held-out looks), {len(s128.targets)} of the held-out scene")
print(f"hypervector difference 96 vs 128, relative to the spread: median {np.median(rel):.3f}, 90th pct {np.percentile(rel, 90):.3f}")
for pen in (1e2,):
    fit = fit_ridge(H128[fit_rows], Y[fit_rows], pen)
    print(f"{'target':22s} {'other drives 128':>16s} {'96':>6s} {'held-out scene 128':>19s} {'96':>6s}")
    a = r2_scores(Y[test], predict_ridge(fit, H128[test])); b = r2_scores(Y[test], predict_ridge(fit, H96[test]))
    c = r2_scores(s128.targets, predict_ridge(fit, Hs128)); d = r2_scores(s128.targets, predict_ridge(fit, Hs96))
    for k, n in enumerate(names):
        print(f"{n:22s} {a[k]:16.3f} {b[k]:6.3f} {c[k]:19.3f} {d[k]:6.3f}")
fit96 = fit_ridge(H96[fit_rows], Y[fit_rows], 1e2)
b2 = r2_scores(Y[test], predict_ridge(fit96, H96[test])); d2 = r2_scores(s128.targets, predict_ridge(fit96, Hs96))
print("read-out fitted on each size's own hypervectors:")
print(f"{'target':22s} {'other drives 128':>16s} {'96':>6s} {'held-out scene 128':>19s} {'96':>6s}")
for k, n in enumerate(names):
    print(f"{n:22s} {a[k]:16.3f} {b2[k]:6.3f} {c[k]:19.3f} {d2[k]:6.3f}")
