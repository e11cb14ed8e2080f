"""Fault injection, part two (issue 14): the outputs and inputs around a run.

Hydra's own log on a full disk (its own tiny tmpfs, and the run's disk), `deploy --record`
(onto a file, onto a folder that holds a recording, onto a read-only disk, kill -9 mid-recording),
Ctrl-C while the world processes are forked, and damaged inputs: policy files with a broken
manifest, a crafted weights file, binary scene files. Everything is real: real processes (killed
with SIGKILL, interrupted with SIGINT to their process group), real tmpfs mounts (skipped without
root), real files. Each refusal is one line and a non-zero exit with no traceback; nothing
completed is lost.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from imitcli.errors import SceneError, UserError
from imitcli.runs import FAILED, INTERRUPTED, RunDir

from .conftest import REPO, copy_run, run_cli, smoke_cache
from .test_deploy import drive_video, random_policy
from .test_faults import assert_one_error, remount, same_results, temporaries, tmpfs
from .test_integrity import assert_one_line, error_lines, tree_hashes
from .test_train_run import smoke_args


@pytest.fixture(scope="module")
def cache(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The module's perception cache, holding the session's smoke perception."""
    return smoke_cache(smoke_perception, tmp_path_factory.mktemp("perception_cache"))


@pytest.fixture(scope="module")
def reference(smoke_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted smoke run: what every run below must end as."""
    return copy_run(smoke_run, tmp_path_factory.mktemp("runs") / "reference")


# ----------------------------------------------------------------------- Hydra's log, full disk
def test_a_full_disk_under_hydras_log_is_one_warning_and_the_run_goes_on(
    reference: Path, cache: Path, tmp_path: Path
) -> None:
    """`hydra.verbose=true` logs ~90 kB (matplotlib's font search); its file on a 64 kB tmpfs
    printed logging's traceback for each of 73 records, exit 0. Now: one warning, a whole run."""
    with tmpfs(tmp_path / "logs", "64k") as disk:
        out = tmp_path / "run"
        log = disk / "app.log"
        result = run_cli(
            "train", *smoke_args(cache, out), "hydra.verbose=true", f"hydra.job_logging.handlers.file.filename={log}"
        )
        assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr[-2000:]
        assert "Logging error" not in result.stderr
        warnings = [ln for ln in result.stderr.splitlines() if ln.startswith("warning:")]
        assert warnings == [
            f"warning: cannot write {log}: no space left on the device (0 B free of 66 kB); free some space there "
            "or write to another disk; the log stops here, the command goes on"
        ]
        assert 0 < log.stat().st_size <= 64 * 1024
        same_results(out, reference)


def test_hydras_log_on_the_runs_full_disk_gives_way_to_the_status(reference: Path, cache: Path, tmp_path: Path) -> None:
    """The run's disk has room for its policies and dataset but not for the plots and the verbose
    log: the log takes the last bytes, a plot fails, and the status (which needs a page) is written
    after the run empties its own log. Then, with room, the resume is byte-identical."""
    with tmpfs(tmp_path / "disk", "40m") as disk:
        probe = disk / "probe"
        shutil.copytree(reference, probe, ignore=shutil.ignore_patterns("plots", "hydra_app.log"))
        stat = os.statvfs(disk)
        used_kb = (stat.f_blocks - stat.f_bfree) * stat.f_frsize // 1024
        shutil.rmtree(probe)
        remount(disk, f"size={used_kb + 24}k")  # the run's files, less its plots, and a few pages
        out = disk / "run"
        result = run_cli("train", *smoke_args(cache, out), "hydra.verbose=true")
        line = assert_one_error(result, "no space left on the device (")
        assert line.startswith(f"error: cannot write {out}/"), line
        assert line.endswith(f"iterations 1..4 are kept; resume with imitcli train resume={out}"), line
        assert "Logging error" not in result.stderr
        assert f"warning: cannot write {out}/hydra_app.log: no space left on the device" in result.stderr
        status = RunDir(out).status()
        assert status["state"] == FAILED and status["last_completed"] == 4, status
        assert not temporaries(out)
        ours, theirs = tree_hashes(out), tree_hashes(reference)
        for name in (k for k in theirs if k.startswith(("policies/", "dataset/"))):
            assert ours[name] == theirs[name], name
        remount(disk, "size=40m")
        resumed = run_cli("train", f"resume={out}")
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        same_results(out, reference)


# --------------------------------------------------------------------------- deploy --record
@pytest.fixture(scope="module")
def video(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return drive_video(tmp_path_factory.mktemp("drive"), 160)


@pytest.fixture(scope="module")
def policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return random_policy(tmp_path_factory.mktemp("policy"))


def deploy(policy: Path, video: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return run_cli("deploy", "--dry-run", "--policy", str(policy), "--camera", str(video), *extra)


def test_record_refuses_a_file_and_a_folder_that_holds_a_recording(policy: Path, video: Path, tmp_path: Path) -> None:
    target = tmp_path / "taken"
    target.write_text("someone's file\n")
    assert_one_line(deploy(policy, video, "--record", str(target)), f"--record {target}: is a file, not a folder")
    assert target.read_text() == "someone's file\n"

    folder = tmp_path / "rec"
    first = deploy(policy, video, "--rate", "0", "--frames", "30", "--record", str(folder))
    assert first.returncode == 0, first.stderr[-2000:]
    assert sorted(p.name for p in folder.iterdir()) == ["commands.csv", "frames.npz"]  # the parts are gone
    before = tree_hashes(folder)
    assert np.load(folder / "frames.npz")["frames"].shape == (30, 32, 32, 3)
    assert len((folder / "commands.csv").read_text().splitlines()) == 31
    # Recording again into it silently replaced commands.csv and frames.npz: now refused, untouched.
    line = assert_one_line(
        deploy(policy, video, "--record", str(folder)), f"--record {folder} already holds a recording"
    )
    assert line.endswith("(frames.npz, commands.csv); pass a new folder, or move that recording away first")
    assert tree_hashes(folder) == before


def test_record_on_a_read_only_disk_is_refused_before_the_loop(policy: Path, video: Path, tmp_path: Path) -> None:
    with tmpfs(tmp_path / "ro", "1m", read_only=True) as ro:
        result = deploy(policy, video, "--record", str(ro / "rec"))
        assert_one_line(result, f"cannot write {ro / 'rec'}: the file system is read-only; write to another folder")
        assert "loop" not in result.stderr and list(ro.iterdir()) == []


def test_kill_9_mid_recording_keeps_whole_parts_that_adapt_reads(policy: Path, video: Path, tmp_path: Path) -> None:
    """The loop at 40 Hz over 160 frames is killed once its first part (100 frames) is on disk:
    no file there is half-written, the frames so far are readable, and the folder is not reused."""
    from imitcli.perception.frames import folder_source

    folder = tmp_path / "rec"
    args = ["deploy", "--dry-run", "--policy", str(policy), "--camera", str(video), "--rate", "40"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "imitcli", *args, "--record", str(folder)],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    part = folder / "frames_part_00000.npz"
    deadline = time.time() + 120
    while not part.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the loop ended before its first part"
    names = sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))
    assert names[0] == "frames_part_00000.npz" and "frames.npz" not in names, names
    for name in names:  # every file a reader sees is whole
        with np.load(folder / name) as data:
            assert data["frames"].shape == (100, 32, 32, 3) and data["commands"].shape == (100, 6)
            assert [int(f) for f in data["commands"][:, 0]] == list(
                range(100 * int(name[12:17]), 100 * int(name[12:17]) + 100)
            )
    frames = list(folder_source(str(folder)).frames)
    assert len(frames) == 100 * len(names)
    line = assert_one_line(
        deploy(policy, video, "--record", str(folder)), "already holds a recording (frames_part_00000"
    )
    assert "pass a new folder" in line


# ------------------------------------------------------------------------------------ Ctrl-C
def _in_a_terminal() -> None:
    # A background job starts with SIGINT ignored; Ctrl-C at a terminal meets the default handler.
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    os.setsid()


@pytest.mark.parametrize("after", [0.0, 0.05, 0.1, 0.2])
def test_ctrl_c_while_the_world_processes_start_is_one_line_and_interrupted(
    cache: Path, tmp_path: Path, after: float
) -> None:
    """SIGINT to the whole process group (as a terminal sends it) just after pi_0 is saved, when the
    world processes are forked: a KeyboardInterrupt inside the at-fork handlers was lost (the run
    went on to done, exit 0, or ended failed), and each world process printed a BrokenPipeError."""
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "imitcli", "train", *smoke_args(cache, out)],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_in_a_terminal,
    )
    deadline = time.time() + 120
    while not (out / "policies" / "pi_0.pt").exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.005)
    time.sleep(after)
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in stderr and "Exception ignored" not in stderr, stderr[-3000:]
    assert error_lines(stderr)[-1] == f"interrupted; resume with: imitcli train resume={out}"
    assert RunDir(out).status()["state"] == INTERRUPTED


# ------------------------------------------------------------------------------ damaged inputs
def _policy_variants(policy: Path, folder: Path) -> dict[str, tuple[Path, str]]:
    """Edited copies of a good policy file, each with what its refusal says."""
    import torch

    good = torch.load(policy, weights_only=True)
    manifest = json.loads(good["manifest"])
    edits = {
        "no manifest": ({"manifest": None}, "has a damaged manifest (none)"),
        "manifest not JSON": ({"manifest": "garbage{"}, "has a damaged manifest (not a JSON object)"),
        "manifest a list": ({"manifest": "[1, 2]"}, "has a damaged manifest (not a JSON object)"),
        "no backbone": ({"manifest": {k: v for k, v in manifest.items() if k != "backbone"}}, "(no 'backbone')"),
        "hypervector_size text": ({"manifest": {**manifest, "hypervector_size": "x"}}, "hypervector_size='x' is not"),
        "input_size negative": ({"manifest": {**manifest, "input_size": -4}}, "input_size=-4 is not a positive"),
        "head not a mapping": ({"manifest": {**manifest, "head": 5}}, "damaged manifest or weights (TypeError: "),
        "no heads": ({"heads": None}, "has a damaged manifest or weights (no 'heads')"),
    }
    out = {}
    for n, (name, (edit, needle)) in enumerate(edits.items()):
        payload = dict(good)
        for key, value in edit.items():
            if value is None:
                payload.pop(key)
            else:
                payload[key] = json.dumps(value) if isinstance(value, dict) else value
        path = folder / f"edited_{n}.pt"
        torch.save(payload, path)
        out[name] = (path, needle)
    return out


def test_a_policy_with_a_broken_manifest_is_one_line_everywhere(policy: Path, video: Path, tmp_path: Path) -> None:
    from imitcli.deploy.policy_file import load_policy

    variants = _policy_variants(policy, tmp_path)
    for name, (path, needle) in variants.items():
        with pytest.raises(UserError) as caught:
            load_policy(path)
        message = str(caught.value)
        assert message.startswith(f"policy {path} has a damaged manifest") and needle in message, (name, message)
        assert "\n" not in message and message.endswith("the file was edited or damaged; export or train it again")
    path, needle = variants["no manifest"]  # the KeyError: 'manifest', through two commands
    assert_one_line(deploy(path, video, "--frames", "2"), needle)
    drive = tmp_path / "drive"
    result = run_cli("drive", "scene=lane_keep", "drive.frames=2", f"drive.policy={path}", f"hydra.run.dir={drive}")
    assert_one_line(result, f"drive.policy: policy {path} has a damaged manifest (none)")
    assert not drive.exists()  # refused after Hydra made the folder: what it made is gone again


def test_a_crafted_weights_file_is_refused_without_torchs_advice(tmp_path: Path) -> None:
    import torch

    class Payload:
        def __reduce__(self) -> tuple[object, tuple[str]]:
            return (os.system, (f"touch {tmp_path / 'ran'}",))

    crafted = tmp_path / "crafted.pt"
    torch.save({"state_dict": Payload()}, crafted)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(np.random.default_rng(0).bytes(5000))
    out = tmp_path / "pretrain"
    for path, needle in (
        (crafted, "it holds Python objects besides tensors, which imitcli never loads (loading them could run code)"),
        (garbage, "not a torch file of tensors (damaged?)"),
    ):
        result = run_cli(
            "pretrain",
            "camera=small",
            f"backbone.weights={path}",
            f"perception.cache_dir={tmp_path}",
            f"hydra.run.dir={out}",
        )
        line = assert_one_line(result, f"cannot read weights file {path}: {needle}")
        assert "weights_only" not in line
    assert not (tmp_path / "ran").exists() and not out.exists()


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        (np.random.default_rng(1).bytes(3000), "not a text file (byte 0x"),
        (b"name: x\ntrack: \x00\x01\n", "offset 15: not valid YAML (special characters are not allowed)"),
        (b"track: [1, 2\n", "line 2: not valid YAML (expected ',' or ']', but got '<stream end>')"),
    ],
    ids=["binary", "nul", "unclosed"],
)
def test_a_binary_or_broken_scene_file_is_one_line(tmp_path: Path, content: bytes, needle: str) -> None:
    from imitcli.sim.scene_file import load_scene

    path = tmp_path / "scene.yaml"
    path.write_bytes(content)
    with pytest.raises(SceneError) as caught:
        load_scene(path)
    assert str(caught.value).startswith(f"{path}: ") and needle in str(caught.value) and "\n" not in str(caught.value)
    if needle.startswith("not a text"):  # through the command line too, before any folder is made
        out = tmp_path / "drive"
        assert_one_line(run_cli("drive", f"scene.name={path}", f"hydra.run.dir={out}"), needle)
        assert not out.exists()


def test_a_damaged_perception_checkpoint_is_refused_before_the_run_folder(policy: Path, tmp_path: Path) -> None:
    """An explicit perception.checkpoint was read only once the run had begun: a failed run was left."""
    import torch

    from imitcli.commands import hydra_app

    payload = torch.load(policy, weights_only=True)
    checkpoint = tmp_path / "perception.pt"
    torch.save({"format": "imitcli-perception/1", "state_dict": payload["perception"]}, checkpoint)
    out = tmp_path / "never"
    for path, needle in (
        (checkpoint, f"perception checkpoint {checkpoint} has a damaged manifest (none)"),
        (tmp_path / "missing.pt", f"perception checkpoint {tmp_path / 'missing.pt'} not found"),
        (policy, f"{policy} is not an imitcli perception checkpoint"),
    ):
        with pytest.raises(UserError) as caught:
            hydra_app.run("train", ["+experiment=smoke", f"perception.checkpoint={path}", f"hydra.run.dir={out}"])
        assert str(caught.value).startswith(needle) and "\n" not in str(caught.value), str(caught.value)
        assert not out.exists()
