"""CPU time of a TinyRenderer frame at 128 and at 96 px: the same 200 autopilot poses on overtake,
best of 4 rounds, the sizes in alternation. Run from a checkout: python render_cost.py"""
import time
from imitcli.config import CameraConfig
from imitcli.sim import SimWorld
from benchmarks.render_speed import drive_poses
ws = {s: SimWorld("overtake", CameraConfig(width=s, height=s)) for s in (128, 96)}
poses = drive_poses(ws[128], 200)
best = {s: 9e9 for s in ws}
for r in range(4):
    for s, w in ws.items():
        c = time.process_time()
        for p in poses: w.reset(p)
        best[s] = min(best[s], (time.process_time() - c) / len(poses) * 1e3)
print(best, best[128] / best[96])
