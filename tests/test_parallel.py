"""World processes: their lifecycle (start, refuse, fail, close, die with the parent)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from imitcli.learn.dagger import rng_for
from imitcli.learn.mixed_policy import Mixer
from imitcli.learn.parallel import EpisodeSpec, WorldPool, WorldProcessError
from imitcli.sim import Autopilot, SimWorld

from .conftest import REPO, egl_unavailable


@pytest.fixture(scope="module")
def world():
    w = SimWorld("lane_keep")
    yield w
    w.close()


def _alive(pids: list[int]) -> list[int]:
    """The pids that still run (not gone, not zombies)."""
    alive = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().rsplit(")", 1)[1].split()[0] != "Z":
                    alive.append(pid)
        except FileNotFoundError:
            pass
    return alive


def test_a_pool_drives_expert_episodes_and_refuses_more_than_it_has(world) -> None:
    with WorldPool(world, Autopilot(), 2) as pool:
        runs = pool.run(None, [EpisodeSpec(Mixer("blend", 1.0, rng_for(0, k)), 5 + k, None) for k in range(2)])
        assert [r.n for r in runs] == [5, 6] and [r.hypervectors.shape[1] for r in runs] == [0, 0]
        # Rendering frames nobody looks at (the benchmark's render-only limit) drives the same episodes.
        drawn = pool.run(None, [EpisodeSpec(Mixer("blend", 1.0, rng_for(0, k)), 5 + k, None) for k in range(2)], True)
        for a, b in zip(runs, drawn, strict=True):
            assert np.array_equal(a.poses, b.poses) and np.array_equal(a.expert, b.expert)
            assert a.frames is None and b.frames is None
        with pytest.raises(ValueError, match="the pool has 2"):
            pool.run(None, [EpisodeSpec(Mixer("blend", 1.0, rng_for(0, k)), 2, None) for k in range(3)])
        pids = [p.pid for p in pool._procs]
    assert _alive(pids) == []


def test_a_world_process_that_cannot_build_its_world_is_one_error(world) -> None:
    class Broken:
        scene, cfg, condition_name, seed = world.scene, world.cfg, "no-such-condition", 0

    with pytest.raises(WorldProcessError, match="no-such-condition"):
        WorldPool(Broken(), Autopilot(), 1)  # type: ignore[arg-type]


def test_world_processes_die_with_a_killed_parent() -> None:
    code = (
        "from imitcli.sim import SimWorld, Autopilot\n"
        "from imitcli.learn.parallel import WorldPool\n"
        "import os, time\n"
        "pool = WorldPool(SimWorld('lane_keep'), Autopilot(), 3)\n"
        "print(' '.join(str(p.pid) for p in pool._procs), flush=True)\n"
        "time.sleep(120)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    pids = [int(p) for p in proc.stdout.readline().split()]
    assert len(_alive(pids)) == 3
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 5
    while _alive(pids) and time.time() < deadline:
        time.sleep(0.05)
    assert _alive(pids) == []


@pytest.mark.skipif(egl_unavailable() is not None, reason=str(egl_unavailable()))
def test_two_world_processes_render_with_egl_from_a_parent_that_renders_with_egl() -> None:
    from imitcli.config import CameraConfig
    from imitcli.learn.rollout import rollout

    def spec() -> EpisodeSpec:
        return EpisodeSpec(Mixer("blend", 1.0, rng_for(0, 0)), 6, None, keep_frames=True)

    egl = SimWorld("lane_keep", CameraConfig(width=32, height=32, renderer="egl"))
    tiny = SimWorld("lane_keep", CameraConfig(width=32, height=32))
    try:
        assert (egl.camera.renderer_name, tiny.camera.renderer_name) == ("egl", "tiny")
        here = rollout(egl, Autopilot(), None, spec().mixer, 6, None, keep_frames=True).frames
        software = rollout(tiny, Autopilot(), None, spec().mixer, 6, None, keep_frames=True).frames
        assert here is not None and software is not None
        assert (here != software).any()  # the two rasterisers differ, so the frames tell which one drew
        started = time.monotonic()
        with WorldPool(egl, Autopilot(), 2) as pool:  # forked, both hung in EGL's start-up for 60 s
            assert pool.renderers == ["egl", "egl"]
            runs = pool.run(None, [spec(), spec()])
        assert time.monotonic() - started < 30
        for run in runs:
            assert run.frames is not None and run.frames.shape == (6, 32, 32, 3)
            assert np.array_equal(run.frames, here)  # drawn by EGL, as in this process
    finally:
        egl.close()
        tiny.close()


@pytest.mark.skipif(egl_unavailable() is not None, reason=str(egl_unavailable()))
def test_a_run_with_egl_pretrains_its_perception_then_drives(tmp_path) -> None:
    """`imitcli train camera.renderer=egl` from an empty cache: the perception of an EGL camera is
    pretrained first (its render processes are forked, and a fork of a process that already holds an
    EGL context hung there for good), then the run drives in spawned EGL world processes."""
    from imitcli.runs import RunDir

    from .conftest import run_cli

    out, cache = tmp_path / "run", tmp_path / "cache"
    # One scene and no random layouts to pretrain on: each EGL world of a render process costs seconds.
    few = ["perception.scenes=[lane_keep]", "perception.random_scenes=0"]
    args = ["+experiment=smoke", "camera.renderer=egl", "dagger.iterations=1", "threads=1", *few]
    result = run_cli("train", *args, f"perception.cache_dir={cache}", f"hydra.run.dir={out}", timeout=240)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "pretraining (nature_cnn, 40px)" in result.stdout + result.stderr
    assert len(list(cache.glob("nature_cnn-*.pt"))) == 1
    assert RunDir(out).status()["state"] == "done"
    assert [int(r["iteration"]) for r in RunDir(out).read_metrics()] == [1]


EGL_THEN_RENDER = """
import sys
import numpy as np
from imitcli.config import compose
from imitcli.perception.scenedata import generate_scene_images
from imitcli.sim import SimWorld
from imitcli.sim.camera import holds_egl

few = ["perception.scenes=[lane_keep]", "perception.random_scenes=0"]  # EGL worlds cost seconds each
cfg = compose("train", ["+experiment=smoke", "camera.renderer=egl", f"perception.render_processes={sys.argv[3]}", *few])
before = holds_egl()
if sys.argv[1] == "egl-first":
    SimWorld("lane_keep", cfg.camera).close()  # this process now holds an EGL context
print("holds_egl", before, holds_egl())
images = generate_scene_images(cfg.perception, cfg.camera, cfg.expert, ["noon", "dusk"], 4, 0)
np.save(sys.argv[2], np.asarray(images.frames))
"""


@pytest.mark.skipif(egl_unavailable() is not None, reason=str(egl_unavailable()))
def test_pretraining_images_from_a_process_that_holds_egl_are_rendered_there(tmp_path) -> None:
    """With an EGL context in this process (`deploy --train` in the simulator makes its world first),
    two render processes asked for, the scene images are rendered here instead of in forked render
    processes, which hung: the images one render process gives from a clean process (with EGL, one
    process's later conditions differ a little from those of a process of their own)."""
    frames = {}
    for order, processes in (("egl-first", 2), ("clean", 1)):
        out = tmp_path / f"{order}.npy"
        script = [sys.executable, "-c", EGL_THEN_RENDER, order, str(out), str(processes)]
        result = subprocess.run(script, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr[-2000:]
        held = [line.split()[1:] for line in result.stdout.splitlines() if line.startswith("holds_egl ")]
        assert held == [["False", str(order == "egl-first")]]
        frames[order] = np.load(out)
    assert frames["clean"].shape[0] == 8 and frames["clean"].std() > 0
    assert np.array_equal(frames["egl-first"], frames["clean"])
