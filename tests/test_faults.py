"""Fault injection (issue 14): a full disk, a read-only output, kill -9 during every kind of write,
truncated and garbage versions of every file a run holds, NaN and infinity in every integer key,
two writers started at once, presets for every command and late config errors.

Everything is real: real processes (started, raced and killed with SIGKILL), real files, real
tmpfs mounts (the full-disk and read-only cases need root to mount one and are skipped without
it). Each refusal is one line and a non-zero exit, leaves no ``running`` status and no temporary
file, and loses nothing already completed: a finished run's files are byte-identical afterwards
(checked with file hashes), and a resume after the fault gives the uninterrupted run's metrics
and files, byte for byte.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from omegaconf import OmegaConf

from imitcli.commands import hydra_app
from imitcli.commands.presets import apply_presets
from imitcli.commands.sweep import Job, outcome, plan
from imitcli.config import SCHEMAS, compose, validate
from imitcli.errors import ConfigError, DiskError, SceneError, UserError
from imitcli.report.summary import write_report
from imitcli.runs import DONE, FAILED, INTERRUPTED, RunDir
from imitcli.storage import write_json, write_npz, write_text

from .conftest import REPO, run_cli, smoke_cache
from .test_integrity import assert_one_line, error_lines, float_keys, tree_hashes
from .test_train_run import deterministic_rows, smoke_args

SEED = 14
# Files whose bytes depend on the wall clock or the pid: the rest of a run is byte-identical.
CLOCK_FILES = {"metrics.csv", "status.json", "hydra_app.log", ".hydra/hydra.yaml", ".hydra/overrides.yaml"}


def assert_one_error(result: subprocess.CompletedProcess[str], needle: str) -> str:
    """Exit 2, no traceback, and one ``error:`` line holding ``needle`` (progress lines may precede it)."""
    errors = [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert len(errors) == 1 and needle in errors[0], errors
    assert error_lines(result.stderr)[-1] == errors[0]
    return errors[0]


def temporaries(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.is_file() and ".tmp" in p.name]


def same_results(run: Path, reference: Path) -> None:
    """``run`` holds the reference run's metrics (less the timing columns) and its files, byte for byte."""
    assert deterministic_rows(run) == deterministic_rows(reference)
    ours, theirs = tree_hashes(run), tree_hashes(reference)
    for name in ("identity.json", *(k for k in theirs if k.startswith(("policies/", "dataset/", "plots/")))):
        assert ours.get(name) == theirs[name], name
    assert RunDir(run).status()["state"] == DONE
    assert not temporaries(run)


def start_train(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "imitcli", "train", *args],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )


# --------------------------------------------------------------------------------------- tmpfs
@contextlib.contextmanager
def tmpfs(path: Path, size: str, read_only: bool = False) -> Iterator[Path]:
    """A real tmpfs of ``size`` mounted at ``path`` (root only: skipped otherwise), unmounted after."""
    path.mkdir(parents=True, exist_ok=True)
    options = f"size={size}" + (",ro" if read_only else "")
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True, text=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs (needs root): {mounted.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def remount(path: Path, options: str) -> None:
    subprocess.run(["mount", "-o", f"remount,{options}", str(path)], check=True)


def fill(folder: Path) -> None:
    """Take every free byte of the file system that holds ``folder``."""
    with open(folder / "filler", "wb") as fh, contextlib.suppress(OSError):
        while True:
            fh.write(b"\0" * (1 << 16))
            fh.flush()
            os.fsync(fh.fileno())


# ------------------------------------------------------------------- the reference, two writers
@pytest.fixture(scope="module")
def cache(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The module's perception cache, holding the session's smoke perception."""
    return smoke_cache(smoke_perception, tmp_path_factory.mktemp("perception_cache"))


@dataclasses.dataclass
class Race:
    out: Path
    results: list[tuple[int, str]]  # (exit status, stderr) of both writers


@pytest.fixture(scope="module")
def race(cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Race:
    """Two `imitcli train` started at the same moment into one new folder; the winner's run is
    the uninterrupted reference the other tests compare with."""
    out = tmp_path_factory.mktemp("runs") / "reference"
    procs = [start_train(*smoke_args(cache, out)) for _ in range(2)]
    results = [(p.wait(timeout=300), p.stderr.read() if p.stderr else "") for p in procs]
    return Race(out, results)


@pytest.fixture(scope="module")
def reference(race: Race) -> Path:
    assert sorted(rc for rc, _ in race.results) == [0, 2], race.results
    return race.out


def test_two_writers_started_at_once_one_runs_and_the_other_is_refused(race: Race) -> None:
    (_, won), (_, lost) = sorted(race.results)
    lines = error_lines(lost)
    assert len(lines) == 1 and "Traceback" not in lost, lines
    assert f"{race.out}: another process is writing this run (pid " in lines[0]
    status = RunDir(race.out).status()
    assert status["state"] == DONE and status["last_completed"] == 4
    assert not (race.out / ".lock").exists() and not temporaries(race.out)


# ------------------------------------------------------------------------------------ kill -9
# Where a temporary of each kind of write appears (``{i}``: the iteration, ``{pid}``: the writer's).
WRITES = {
    "policy": "policies/.pi_{i}.pt.{pid}.tmp",
    "dataset block": "dataset/.iter_{i:03d}.npz.{pid}.tmp",
    "metrics": ".metrics.csv.{pid}.tmp",
    "status": ".status.json.{pid}.tmp",
}


# The file each write of iteration ``i`` follows: once the writer has written it, the write is next.
GATES = {
    "policy": "dataset/iter_{i:03d}.npz",
    "dataset block": "policies/pi_{prev}.pt",
    "metrics": "policies/pi_{i}.pt",
    "status": "policies/pi_{i}.pt",
}


def kill_during(proc: subprocess.Popen[str], out: Path, kind: str, i: int) -> bool:
    """SIGKILL ``proc`` during its write of ``kind`` in iteration ``i``: once the writer has written
    the write's gate (the file before it), it is frozen (SIGSTOP) every 0.2 ms and killed if the
    write's temporary is on disk, else let go. If the write is too quick to be caught, it is killed
    once iteration ``i`` is over. True when it died mid-write."""
    started = time.time()
    target = out / WRITES[kind].format(i=i, pid=proc.pid)
    gate = out / GATES[kind].format(i=i, prev=i - 1)
    done = out / "dataset" / f"iter_{i + 1:03d}.npz"
    deadline = started + 300

    def written_by_it(path: Path) -> bool:  # a file an earlier writer left does not count
        with contextlib.suppress(FileNotFoundError):
            return path.stat().st_mtime >= started
        return False

    while proc.poll() is None and time.time() < deadline:
        time.sleep(0.0002)
        if not written_by_it(gate):
            continue
        os.kill(proc.pid, signal.SIGSTOP)
        os.waitpid(proc.pid, os.WUNTRACED)  # frozen for sure: what is on disk stays as it is
        if target.exists() or done.exists():
            os.kill(proc.pid, signal.SIGKILL)
            break
        os.kill(proc.pid, signal.SIGCONT)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, f"the run ended (rc {proc.returncode}) before it could be killed"
    return bool(temporaries(out))


def test_a_full_disk_then_kill_9_during_seeded_writes_then_resume_is_identical(
    reference: Path, cache: Path, tmp_path: Path
) -> None:
    """One run meets three faults in turn: the disk fills, then kill -9 lands during two writes
    (the second of a kind drawn with a seed). After each, nothing completed is lost and the run reads as failed or
    interrupted, never running; the last resume gives the uninterrupted run, byte for byte."""
    with tmpfs(tmp_path / "disk", "6m") as disk:  # room for pi_0 and pi_1 (2.4 MB each), not pi_2
        out = disk / "run"
        result = run_cli("train", *smoke_args(cache, out))
        line = assert_one_error(result, "no space left on the device (")
        assert line.startswith(f"error: cannot write {out}/policies/pi_2.pt: no space left on the device (")
        assert "B free of 6.3 MB); free some space there or write to another disk" in line
        assert line.endswith(f"iterations 1..1 are kept; resume with imitcli train resume={out}")
        status = RunDir(out).status()
        assert status["state"] == FAILED and status["last_completed"] == 1 and "no space left" in status["error"]
        assert not temporaries(out)
        for name in ("policies/pi_0.pt", "policies/pi_1.pt", "dataset/iter_001.npz"):
            assert tree_hashes(out)[name] == tree_hashes(reference)[name]

        # As the line advises, the run goes on on another disk (a real one, where a write takes the
        # time to sync that a kill can land in): the policy write of iteration 2 (the longest), then
        # a write of iteration 3 of a kind drawn with the seed.
        run = tmp_path / "moved"
        shutil.copytree(out, run)
        kills = [("policy", 2), (random.Random(SEED).choice(sorted(set(WRITES) - {"policy"})), 3)]
        mid_write = []
        for n, (kind, i) in enumerate(kills):
            mid_write.append(kill_during(start_train(f"resume={run}"), run, kind, i))
            status = RunDir(run).status()
            # The dead writer's "running" reads as interrupted: to the run itself, to report and to sweep.
            assert json.loads((run / "status.json").read_text())["state"] == "running"
            assert status["state"] == INTERRUPTED and "stopped without finishing" in status["error"]
            if n == 0:
                report = write_report([run], tmp_path / "report")
                assert [(r.path, r.state) for r in report.unfinished] == [(run, INTERRUPTED)]
                assert outcome(Job(0, (), run)).state == INTERRUPTED
        resumed = run_cli("train", f"resume={run}")
        assert resumed.returncode == 0, resumed.stderr[-2000:]
        assert (
            f"{run}: interrupted (its writer (pid " in resumed.stderr and "; resuming from iteration" in resumed.stderr
        )
        same_results(run, reference)
        # On a tmpfs (no sync) a small write is over in microseconds: only the policy's is certain.
        on_tmpfs = subprocess.run(["stat", "-f", "-c", "%T", str(run)], capture_output=True, text=True).stdout
        assert mid_write[0] and (mid_write[1] or "tmpfs" in on_tmpfs), f"a kill missed its write ({kills}: {mid_write})"

        # The finished run on a disk that is full: refused in one line, not a byte changed.
        remount(disk, "size=40m")
        shutil.rmtree(out)
        shutil.copytree(run, out)
        used = sum(p.stat().st_size for p in disk.rglob("*") if p.is_file())
        remount(disk, f"size={used // 1024 + 512}k")
        before = tree_hashes(out)
        assert_one_line(run_cli("train", *smoke_args(cache, out)), f"cannot write {out}: no space left on the device")
        assert tree_hashes(out) == before


def test_a_full_perception_cache_is_one_line_naming_the_checkpoint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`imitcli pretrain +experiment=smoke` (the preset on another command, too) into a 2 MB cache:
    torch's writer loses the errno (``unexpected pos ...``); the free space left names the cause."""
    with tmpfs(tmp_path / "cache", "2m") as disk:
        out = tmp_path / "pretrain"
        with pytest.raises(SystemExit) as caught:
            hydra_app.run("pretrain", ["+experiment=smoke", f"perception.cache_dir={disk}", f"hydra.run.dir={out}"])
        stderr = capsys.readouterr().err
        assert caught.value.code == 2 and "Traceback" not in stderr
        errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
        assert len(errors) == 1 and errors[0].startswith(f"error: cannot write {disk}/nature_cnn-"), errors
        assert "no space left on the device (" in errors[0] and "free of 2.1 MB" in errors[0]
        assert "note: +experiment=smoke: imitcli pretrain has no dagger.*" in stderr
        assert not list(disk.iterdir())  # no checkpoint, no temporary


def test_every_kind_of_write_on_a_full_disk_is_one_error_and_keeps_the_old_file(
    reference: Path, tmp_path: Path
) -> None:
    """Each writer in turn (text, JSON, arrays, a policy, a plot, metrics, status) meets ENOSPC."""
    from imitcli.learn.policy import Agent
    from imitcli.report.run_plots import plot_aef

    agent = Agent.load(reference / "policies" / "pi_1.pt")
    rows = RunDir(reference).read_metrics()
    writes: dict[str, Any] = {
        "notes.txt": lambda p: write_text(p, "new text"),
        "data.json": lambda p: write_json(p, {"new": 1}),
        "arrays.npz": lambda p: write_npz(p, x=np.arange(10000)),
        "pi_9.pt": agent.save,
        "aef.png": lambda p: plot_aef(rows, p, "full disk"),
        "metrics.csv": lambda p: RunDir(p.parent).write_metrics(rows),
        "status.json": lambda p: RunDir(p.parent).set_status(DONE, last_completed=4),
    }
    with tmpfs(tmp_path / "disk", "1m") as disk:
        for name in writes:
            (disk / name).write_bytes(b'{"state": "old"}')
        fill(disk)
        for name, write in writes.items():
            with pytest.raises(DiskError) as caught:
                write(disk / name)
            message = str(caught.value)
            assert message.startswith(f"cannot write {disk / name}: no space left on the device (0 B free"), message
            assert "\n" not in message
            assert (disk / name).read_bytes() == b'{"state": "old"}', name
        assert sorted(p.name for p in disk.iterdir()) == sorted([*writes, "filler"])


# ------------------------------------------------------------------------ a read-only output
def test_a_read_only_output_is_one_line_before_anything_runs(reference: Path, tmp_path: Path) -> None:
    from benchmarks.run import run_benchmarks

    with tmpfs(tmp_path / "ro", "4m", read_only=True) as ro:
        fresh = run_cli("train", "+experiment=smoke", f"hydra.run.dir={ro / 'run'}")
        assert_one_line(fresh, f"cannot write {ro / 'run'}: the file system is read-only; write to another folder")
        with pytest.raises(DiskError, match=r"read-only; write to another folder \(--out FILE\)"):
            run_benchmarks(quick=True, out=ro / "bench.json")  # refused before measuring
        with pytest.raises(DiskError, match="read-only"):
            write_report([reference], ro / "report")
        with pytest.raises(DiskError, match="read-only"):
            hydra_app.run("drive", ["scene=lane_keep", "drive.frames=3", f"hydra.run.dir={ro / 'drive'}"])
        assert list(ro.iterdir()) == []
    # An interrupted run on a disk that became read-only: refused, not a byte changed.
    with tmpfs(tmp_path / "ro_run", "20m") as disk:
        shutil.copytree(reference, disk / "run")
        RunDir(disk / "run").set_status(INTERRUPTED, last_completed=3)
        remount(disk, "ro")
        before = tree_hashes(disk / "run")
        line = assert_one_line(run_cli("train", f"resume={disk / 'run'}"), "the file system is read-only")
        assert "copy the run to a writable disk and resume it there" in line
        assert tree_hashes(disk / "run") == before


# ---------------------------------------------------------- truncated and garbage run files
def truncated(data: bytes) -> bytes:
    return data[: len(data) // 2]


def garbage(data: bytes) -> bytes:
    return random.Random(len(data)).randbytes(max(len(data), 64))


DAMAGES = {"truncated": truncated, "garbage": garbage}
# What a resume after iteration 3 reads, with what the refusal says about each (None: the file
# is read back, not needed; see the two tests after this one).
NEEDED = {
    "status.json": "status.json is damaged",
    "metrics.csv": "metrics.csv is damaged",
    "eval_episodes.csv": "eval_episodes.csv (iteration ",
    "identity.json": "identity.json is damaged",
    ".hydra/config.yaml": ".hydra/config.yaml is damaged",
    "policies/pi_0.pt": "policies/pi_0.pt (iteration 0) is damaged (unreadable: {err}); no iteration is intact: "
    "resume from there with imitcli train resume={run} resume_from=0",
    "policies/pi_1.pt": "policies/pi_1.pt (iteration 1) is damaged (unreadable: {err}); no iteration is intact",
    "dataset/iter_001.npz": "dataset/iter_001.npz (iteration 1) is damaged (unreadable: {err}); no iteration is intact",
    "policies/pi_2.pt": "policies/pi_2.pt (iteration 2) is damaged (unreadable: {err}); iterations 1..1 are intact",
    "dataset/iter_002.npz": "dataset/iter_002.npz (iteration 2) is damaged (unreadable: {err}); "
    "iterations 1..1 are intact: resume from there with imitcli train resume={run} resume_from=1",
    "policies/pi_3.pt": "policies/pi_3.pt (iteration 3) is damaged (unreadable: {err}); iterations 1..2 are intact",
    "dataset/iter_003.npz": "dataset/iter_003.npz (iteration 3) is damaged (unreadable: {err}); "
    "iterations 1..2 are intact: resume from there with imitcli train resume={run} resume_from=2",
    "eval_paths/iter_001.npz": "eval_paths/iter_001.npz (iteration 1) is damaged (unreadable: {err}); "
    "no iteration is intact",
    "eval_paths/iter_002.npz": "eval_paths/iter_002.npz (iteration 2) is damaged (unreadable: {err}); "
    "iterations 1..1 are intact",
    "eval_paths/iter_003.npz": "eval_paths/iter_003.npz (iteration 3) is damaged (unreadable: {err}); "
    "iterations 1..2 are intact",
}
NOT_NEEDED = (
    "policies/pi_4.pt",
    "dataset/iter_004.npz",
    "eval_paths/iter_004.npz",
    "plots/aef.png",
    "plots/trajectories.png",
    "plots/head_weights.png",
    ".hydra/hydra.yaml",
    ".hydra/overrides.yaml",
    "hydra_app.log",
)


@pytest.fixture(scope="module")
def interrupted(reference: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The reference run as a kill after iteration 3 would have left it."""
    run = tmp_path_factory.mktemp("template") / "run"
    shutil.copytree(reference, run)
    RunDir(run).set_status(INTERRUPTED, last_completed=3)
    return run


def test_the_cases_cover_every_file_a_run_holds(reference: Path) -> None:
    assert set(tree_hashes(reference)) == {*NEEDED, *NOT_NEEDED}


def resume_error(run: Path, *extra: str) -> str:
    with pytest.raises(UserError) as caught:
        hydra_app.train([f"resume={run}", *extra])
    message = str(caught.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize("damage", sorted(DAMAGES))
@pytest.mark.parametrize("name", sorted(NEEDED))
def test_a_damaged_file_a_resume_needs_is_named_in_one_line_and_nothing_is_written(
    interrupted: Path, tmp_path: Path, name: str, damage: str
) -> None:
    run = tmp_path / "run"
    shutil.copytree(interrupted, run)
    path = run / name
    path.write_bytes(DAMAGES[damage](path.read_bytes()))
    before = tree_hashes(run)
    message = resume_error(run)
    assert message.startswith(str(run)), message
    expected = NEEDED[name].format(run=run, err="{err}")
    head, _, tail = expected.partition("{err}")
    if name == "metrics.csv" and "metrics.csv (iteration " in message:
        # a cut that lands on a row boundary leaves a readable table that lacks rows
        assert "the row of iteration" in message and "resume_from=" in message, message
    else:
        assert head in message and tail.split(";")[0] in message, message
    if name.endswith((".pt", ".npz")):
        assert "(unreadable: " in message and "resume_from=" in message
    assert tree_hashes(run) == before


def test_a_damaged_file_through_the_cli_is_one_line_and_exit_2(interrupted: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(interrupted, run)
    path = run / "dataset" / "iter_002.npz"
    path.write_bytes(truncated(path.read_bytes()))
    before = tree_hashes(run)
    result = run_cli("train", f"resume={run}")
    assert_one_line(result, f"{path} (iteration 2) is damaged (unreadable: BadZipFile); iterations 1..1 are intact")
    assert "resume_from=1 (later files are set aside, not deleted)" in result.stderr
    assert tree_hashes(run) == before


def test_files_a_resume_does_not_need_may_be_truncated(interrupted: Path, reference: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(interrupted, run)
    for name in NOT_NEEDED:
        (run / name).write_bytes(truncated((run / name).read_bytes()))
    hydra_app.train([f"resume={run}"])
    same_results(run, reference)  # pi_4, iter_004 and the plots were made again, byte-identical


def test_resume_from_sets_the_later_files_aside_and_goes_on_identically(
    interrupted: Path, reference: Path, tmp_path: Path
) -> None:
    run = tmp_path / "run"
    shutil.copytree(interrupted, run)
    for name in (*NOT_NEEDED, "policies/pi_2.pt"):
        (run / name).write_bytes(garbage((run / name).read_bytes()))
    before = tree_hashes(run)
    assert resume_error(run).endswith(f"resume from there with imitcli train resume={run} resume_from=1 "
                                      "(later files are set aside, not deleted)")  # fmt: skip
    assert "has completed iterations 1..3 only; pick one of 0..3" in resume_error(run, "resume_from=4")
    assert "use resume_from=1" in resume_error(run, "resume_from=3")
    assert "whole number" in resume_error(run, "resume_from=x")
    assert tree_hashes(run) == before
    hydra_app.train([f"resume={run}", "resume_from=1"])
    same_results(run, reference)
    (aside,) = (run / "set_aside").iterdir()
    assert aside.name.startswith("after_iteration_1_")
    moved = tree_hashes(aside)
    # Nothing lost: every later file, as it was before (damaged or not), and the old bookkeeping.
    later = {k for k in before if k.startswith(("policies/", "dataset/", "plots/"))} - {
        "policies/pi_0.pt",
        "policies/pi_1.pt",
        "dataset/iter_001.npz",
    }
    assert {k: moved[k] for k in later} == {k: before[k] for k in later}
    assert moved["metrics.csv"] == before["metrics.csv"] and moved["status.json"] == before["status.json"]


# --------------------------------------------------------------- NaN, inf in every numeric key
def int_fields(schema: type, prefix: str = "") -> Iterator[tuple[str, tuple[type, str]]]:
    """(dotted key, (owning dataclass, field)) of every int or list-of-int field."""
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            yield from int_fields(kind, f"{prefix}{f.name}.")  # type: ignore[arg-type]
        elif kind in (int, int | None, list[int]):
            yield f"{prefix}{f.name}", (schema, f.name)


def _set(data: dict[str, Any], key: str, value: Any) -> None:
    *parents, last = key.split(".")
    for part in parents:
        data = data[part]
    data[last] = [value] if isinstance(data[last], list) else value


def test_nan_and_infinity_in_every_integer_key_are_refused() -> None:
    """Generated from the schemas like test_integrity's float cases, which these complete: each
    int field once, through the first command that has it (a shared section is one dataclass and
    one check), with NaN, inf and -inf, validated as compose validates."""
    wrong, seen = [], set()
    for command, schema in SCHEMAS.items():
        base = _composed(command)
        for key, owner in int_fields(schema):
            if owner in seen:
                continue
            seen.add(owner)
            for text, value in (("nan", math.nan), ("inf", math.inf), ("-inf", -math.inf)):
                data = copy.deepcopy(base)
                _set(data, key, value)
                try:
                    validate(data, schema)
                except ConfigError as exc:
                    message = str(exc)
                    if not message.startswith(f"config error: {key}") or f"'{text}'" not in message or "\n" in message:
                        wrong.append(f"{command} {key}={text}: {message}")
                else:
                    wrong.append(f"{command} {key}={text}: accepted")
    assert not wrong, wrong
    floats = {owner for schema in SCHEMAS.values() for _, _, owner in float_keys(schema)}
    numeric = {
        (schema, f.name)
        for schema in _dataclasses()
        for f in dataclasses.fields(schema)
        if typing.get_type_hints(schema)[f.name] in (int, int | None, float, float | None, list[int], list[float])
    }
    assert seen | floats == numeric and len(seen) > 30, (len(seen), numeric - seen - floats)


def _dataclasses() -> set[type]:
    """Every schema dataclass reachable from a command's schema."""
    found: set[type] = set()
    todo = list(SCHEMAS.values())
    while todo:
        schema = todo.pop()
        if schema in found:
            continue
        found.add(schema)
        hints = typing.get_type_hints(schema)
        todo.extend(hints[f.name] for f in dataclasses.fields(schema) if dataclasses.is_dataclass(hints[f.name]))
    return found


def _composed(command: str) -> dict[str, Any]:
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    from imitcli.paths import conf_dir

    overrides = ["onrobot.dry_run=true"] if command == "deploy_train" else []
    if command == "adapt":
        overrides = ["adapt.scene=lane_keep", "adapt.condition=noon"]
    with initialize_config_dir(config_dir=str(conf_dir()), version_base="1.3", job_name=command):
        cfg = hydra_compose(config_name=command, overrides=overrides)
    data = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(data, dict)
    validate(data, SCHEMAS[command])  # the defaults pass; each case then breaks one key
    return data


# ------------------------------------------------------------------ presets for every command
def test_every_command_takes_the_smoke_preset_or_names_the_keys_it_cannot_use() -> None:
    notes: list[str] = []
    extra = {
        "adapt": ["adapt.scene=lane_keep", "adapt.condition=noon"],
        "deploy_train": ["onrobot.dry_run=true"],
    }
    for command in SCHEMAS:
        args = apply_presets(command, ["+experiment=smoke", *extra.get(command, [])], notes.append)
        cfg = compose(command, args)
        assert cfg.camera.width == 32, command  # the preset's camera=small reached every command
        if hasattr(cfg, "backbone"):
            assert cfg.backbone.input_size == 40, command
        if hasattr(cfg, "dagger"):
            assert cfg.dagger.iterations == 4, command
    assert notes == [
        "note: +experiment=smoke: imitcli drive has no backbone.*, perception.*, dagger.*; "
        "the preset's other keys apply",
        "note: +experiment=smoke: imitcli pretrain has no dagger.*; the preset's other keys apply",
        "note: +experiment=smoke: imitcli describe has no run_name, dagger.*; the preset's other keys apply",
        "note: +experiment=smoke: imitcli adapt has no run_name, backbone.*, perception.*, dagger.*; "
        "the preset's other keys apply",
        "note: +experiment=smoke: imitcli evaluate has no run_name, backbone.*, perception.*, dagger.*; "
        "the preset's other keys apply",
    ]
    # The user's own overrides still win over the preset's, as with Hydra's own presets.
    assert (
        compose("drive", apply_presets("drive", ["+experiment=smoke", "camera=default"], notes.append)).camera.width
        == 128
    )


def test_describe_takes_the_smoke_preset(capsys: pytest.CaptureFixture[str]) -> None:
    description = json.loads(hydra_app.describe(["+experiment=smoke"]))
    assert description["input_size"] == [40, 40]
    assert "note: +experiment=smoke: imitcli describe has no run_name, dagger.*" in capsys.readouterr().err


# ------------------------------------------------------------------------- late config errors
@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("scene.start=99", "starts: start pose 99 does not exist; the scene has 2 (scene.start=0..1)"),
        ("scene.condition=fog", "scene.condition='fog' is not a condition of this scene; pick one of: noon,"),
        ("scene.name=nowhere", "nowhere.yaml: scene file not found; shipped scenes: brake_wall,"),
        ("dagger.conditions=[fog]", "dagger.conditions: scene overtake has no condition 'fog'"),
        ("dagger.eval_conditions=fog", "dagger.eval_conditions: scene overtake has no condition 'fog'"),
        ("perception.scenes=[nowhere]", "nowhere.yaml: scene file not found"),
        ("perception.conditions=[fog]", "perception.conditions: scene lane_keep has no 'fog'"),
    ],
)
def test_late_config_errors_are_refused_before_the_run_folder_is_made(
    tmp_path: Path, override: str, needle: str
) -> None:
    out = tmp_path / "never"
    with pytest.raises((ConfigError, SceneError)) as caught:
        hydra_app.run("train", ["+experiment=smoke", override, f"hydra.run.dir={out}"])
    assert needle in str(caught.value) and "\n" not in str(caught.value)
    assert not out.exists()


def test_late_errors_of_drive_and_of_a_sweep_point_make_nothing(tmp_path: Path) -> None:
    with pytest.raises(SceneError, match="start pose 5 does not exist"):
        hydra_app.run("drive", ["scene=lane_keep", "scene.start=5", f"hydra.run.dir={tmp_path / 'drive'}"])
    root = tmp_path / "sweep"
    with pytest.raises(SceneError, match=r"'fog' is not a condition .*sweep point 2 of 2 .*nothing was launched"):
        plan(["+experiment=smoke", "scene.condition=noon,fog", f"hydra.sweep.dir={root}"])
    assert not (tmp_path / "drive").exists() and not root.exists()


def test_resume_from_needs_resume(tmp_path: Path) -> None:
    with pytest.raises(UserError, match=r"resume_from=<i> goes with resume=DIR"):
        hydra_app.train(["resume_from=2", f"hydra.run.dir={tmp_path / 'x'}"])
    assert not (tmp_path / "x").exists()
