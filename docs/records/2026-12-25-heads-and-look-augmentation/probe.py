"""Perception or heads? On a run's own DAgger frames D: is what the autopilot evades linearly in the
hypervector (ridge, leave-one-iteration-out), and how close do the run's heads come on those frames."""
import sys, numpy as np, torch
torch.set_num_threads(1)
from pathlib import Path
from imitcli.learn.blocks import load_block
from imitcli.learn.policy import Agent
from imitcli.perception.ridge import fit_ridge, predict_ridge, r2_scores
from imitcli.sim import SimWorld, load_scene, Pose
from imitcli.sim.targets import scene_targets, TARGET_NAMES
from imitcli.commands.train import resume_config
run = Path(sys.argv[1]); scene = sys.argv[2]
cfg = resume_config(run)
blocks = sorted((run / "dataset").glob("iter_*.npz"))
B = [load_block(b) for b in blocks]
H = np.concatenate([b.hypervectors for b in B]); Y = np.concatenate([b.expert for b in B]); P = np.concatenate([b.poses for b in B])
it = np.concatenate([np.full(b.n, k) for k, b in enumerate(B)])
w = SimWorld(load_scene(scene), cfg.camera, seed=0)
T = []
for x, y, yaw in P:
    w._place(Pose(float(x), float(y), float(yaw)))
    T.append(scene_targets(w))
T = np.array(T)
d, side = T[:, 3], T[:, 5]
evade = side * (1 - d / 2.5) * (d < 2.5)
cols = {"steer": Y[:, 0], "throttle": Y[:, 1], "obstacle_distance": d, "obstacle_side": side, "gap": T[:, 4], "side_x_near": evade, "lateral": T[:, 0], "heading": T[:, 1]}
Z = np.stack(list(cols.values()), 1)
best = None
for pen in (1e1, 1e2, 1e3, 1e4):
    pr = np.zeros_like(Z)
    for k in range(len(B)):
        tr, te = it != k, it == k
        pr[te] = predict_ridge(fit_ridge(H[tr], Z[tr], pen * len(H) / 1000), H[te])
    sc = r2_scores(Z, pr)
    print("  penalty", pen, " ".join(f"{v:.2f}" for v in sc))
    if best is None: best = pr.copy(); bsc = sc
    else:
        better = sc > bsc
        best[:, better] = pr[:, better]; bsc = np.maximum(bsc, sc)
pred = best
near = d < 1.5
print(f"{run.name}: {len(H)} frames, {near.sum()} with an obstacle in the path within 1.5 m")
r_all, r_near = r2_scores(Z, pred), r2_scores(Z[near], pred[near])
agent = Agent.load(run / "policies" / f"pi_{len(B)}.pt")
s, t = agent.act_hypervectors(H)
heads_all = r2_scores(Y[:, :1], np.asarray(s)[:, None])[0]; heads_near = r2_scores(Y[near, :1], np.asarray(s)[near, None])[0]
for k, name in enumerate(cols):
    print(f"  {name:18s} ridge LOIO R2 all {r_all[k]:6.3f}  near {r_near[k]:6.3f}")
print(f"  heads pi_N steer (in-sample)  all {heads_all:6.3f}  near {heads_near:6.3f}")
print(f"  expert steer on near frames: mean |steer| {np.abs(Y[near,0]).mean():.3f}; agent {np.abs(np.asarray(s)[near]).mean():.3f}")
from imitcli.learn.policy import Heads, train_heads
import copy
import dataclasses, os
hc = agent.heads.config
for kv in os.environ.get("HEAD", "").split():
    key, val = kv.split("=")
    hc = dataclasses.replace(hc, **{key: (float(val) if key == "l2" else [int(v) for v in val.split(",") if v])})
print("  heads", hc.hidden, hc.l2)
hs = np.zeros(len(H))
for k in range(len(B)):
    tr, te = it != k, it == k
    heads = Heads(H.shape[1], hc, seed=0)
    train_heads(heads, H[tr], Y[tr, 0].astype(np.float32), Y[tr, 1].astype(np.float32), seed=0)
    ag = Agent(agent.perception, heads, agent.manifest)
    hs[te] = np.asarray(ag.act_hypervectors(H[te])[0])
print(f"  heads LOIO steer R2 all {r2_scores(Y[:, :1], hs[:, None])[0]:6.3f}  near {r2_scores(Y[near, :1], hs[near, None])[0]:6.3f}")
ev = near & (np.abs(Y[:, 0]) > 0.2)
print(f"  frames near with |expert steer|>0.2: {ev.sum()}; heads LOIO mean |steer| there {np.abs(hs[ev]).mean():.3f} vs expert {np.abs(Y[ev,0]).mean():.3f}; sign agree {np.mean(np.sign(hs[ev])==np.sign(Y[ev,0])):.2f}")
