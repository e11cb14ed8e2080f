"""Nothing lost, nothing silent: non-finite numbers, physical bounds, deploy options, the run lock,
run identity and damaged run files. Every refusal is one line, and a refused attempt leaves a
finished run's files byte-identical (checked with file hashes)."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import typing
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from imitcli.commands.sweep import outcome, plan
from imitcli.config import SCHEMAS, compose, composed, validate
from imitcli.errors import ConfigError, RunBusy, RunDamaged, RunMismatch, SceneError
from imitcli.paths import scenes_dir
from imitcli.report.summary import write_report
from imitcli.runs import DONE, LOCK_FILE, RunDir, locked, run_identity, store_identity
from imitcli.sim import load_scene

from .conftest import REPO, run_cli, smoke_cache
from .test_train_run import smoke_args, start_smoke_run, stop_after

NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def tree_hashes(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (dot-files and .hydra/ included), by relative path."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in root.rglob("*") if p.is_file()
    }


def error_lines(stderr: str) -> list[str]:
    return [ln for ln in stderr.splitlines() if ln.strip() and "pybullet build time" not in ln]


def assert_one_line(result: subprocess.CompletedProcess[str], needle: str) -> str:
    lines = error_lines(result.stderr)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    assert len(lines) == 1 and needle in lines[0], lines
    return lines[0]


# ------------------------------------------------------------------------------- config: NaN, inf
def float_keys(schema: type, prefix: str = "") -> Iterator[tuple[str, Any, tuple[type, str]]]:
    """(dotted key, default value, (owning dataclass, field)) of every float or list-of-float field."""
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            yield from float_keys(kind, f"{prefix}{f.name}.")  # type: ignore[arg-type]
        elif kind in (float, float | None, list[float]):
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            yield f"{prefix}{f.name}", default, (schema, f.name)


def _cases() -> list[tuple[str, str, str, str]]:
    """(command, override, key the error must name, value text): NaN, inf and -inf for every float
    field of every schema. A section shared between commands (camera, expert, ...) is the same
    dataclass and the same check, so each field is composed once, through the first command that
    has it, and every command once more with NaN in its first float key."""
    cases, seen = [], set()
    for command, schema in SCHEMAS.items():
        for n, (key, default, owner) in enumerate(float_keys(schema)):
            values = ["nan"] if n == 0 and owner in seen else [] if owner in seen else ["nan", "inf", "-inf"]
            seen.add(owner)
            for text in values:
                if isinstance(default, list):
                    items = [text, *(str(v) for v in default[1:])]
                    cases.append((command, f"{key}=[{','.join(items)}]", f"{key}[0]", text))
                else:
                    cases.append((command, f"{key}={text}", key, text))
    return cases


CASES = _cases()


def test_the_generated_cases_cover_the_known_float_fields() -> None:
    overrides = {(c, o) for c, o, _, _ in CASES}
    assert {
        ("drive", "camera.fov_deg=nan"),
        ("train", "camera.fov_deg=nan"),
        ("drive", "camera.fov_deg=-inf"),
        ("train", "dagger.beta0=inf"),
        ("describe", "head.l2=inf"),
        ("pretrain", "backbone.mean=[nan,0.5,0.5]"),
        ("deploy_train", "onrobot.rate=-inf"),
        ("pretrain", "perception.ridge=nan"),
    } <= overrides
    fields = {owner for schema in SCHEMAS.values() for _, _, owner in float_keys(schema)}
    assert len({(c, o) for c, o, _, t in CASES if t == "-inf"}) == len(fields) > 40
    assert {c for c, *_ in CASES} == set(SCHEMAS)


def _with_override(base: Any, override: str) -> Any:
    """``base`` with one command-line override applied as Hydra applies it: its value parsed by
    Hydra's own override grammar, then set at its key."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from omegaconf import OmegaConf

    parsed = OverridesParser.create().parse_override(override)
    cfg = copy.deepcopy(base)
    OmegaConf.update(cfg, parsed.key_or_group, parsed.value(), merge=False)
    return cfg


@pytest.mark.parametrize("command", sorted(SCHEMAS))
def test_every_float_field_refuses_nan_and_infinities(command: str) -> None:
    """Every case through the validation of a composed config, and the command's first case through
    the whole compose (Hydra composing the defaults with the override), which must give the same
    line: a Hydra compose costs about 0.3 s, and the cases are 167."""
    base, wrong = composed(command, []), []
    cases = [c for c in CASES if c[0] == command]
    for n, (_, override, key, text) in enumerate(cases):
        try:
            validate(_with_override(base, override), SCHEMAS[command])
        except ConfigError as exc:
            message = str(exc)
            if f"config error: {key}={text} is not a finite number" not in message or "\n" in message:
                wrong.append(f"{override}: {message}")
            if n == 0:
                with pytest.raises(ConfigError) as whole:
                    compose(command, [override])
                assert str(whole.value) == message
        else:
            wrong.append(f"{override}: accepted")
    assert not wrong, wrong


def test_finite_values_still_pass_and_ranges_still_apply() -> None:
    assert compose("train", ["camera.fov_deg=60.5", "backbone.mean=[0.4,0.5,0.6]"]).camera.fov_deg == 60.5
    with pytest.raises(ConfigError, match=r"dagger.beta0=1.5 is out of range"):
        compose("train", ["dagger.beta0=1.5"])


def test_nan_on_the_command_line_is_one_line_and_writes_nothing(tmp_path: Path) -> None:
    out = tmp_path / "never"
    result = run_cli("train", "camera.fov_deg=nan", f"hydra.run.dir={out}")
    assert_one_line(result, "config error: camera.fov_deg=nan is not a finite number")
    assert not out.exists()


# ------------------------------------------------------------------------------ scenes: NaN, inf
def number_paths(node: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """The path of every number (not bool) in a parsed YAML tree."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from number_paths(value, (*path, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            yield from number_paths(value, (*path, i))
    elif isinstance(node, int | float) and not isinstance(node, bool):
        yield path


def scene_key(path: tuple[Any, ...]) -> str:
    """The key a scene error names: ``track.segments[1].radius``; a triple's element names the triple."""
    text = ""
    for n, part in enumerate(path):
        if isinstance(part, int):
            if n == len(path) - 1:
                break
            text += f"[{part}]"
        else:
            text += f".{part}" if text else str(part)
    return text


def _replace(data: Any, path: tuple[Any, ...], value: Any) -> Any:
    data = copy.deepcopy(data)
    node = data
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    return data


# brake_wall: every number (walls, objects, twelve conditions) with NaN and inf; obstacle: every
# number outside its conditions (which brake_wall's cover) with NaN, inf and -inf.
@pytest.mark.parametrize(
    ("scene", "values", "conditions"),
    [("brake_wall", ("nan", "inf"), True), ("obstacle", ("nan", "inf", "-inf"), False)],
)
def test_every_number_of_a_shipped_scene_refuses_nan_and_infinities(
    tmp_path: Path, scene: str, values: tuple[str, ...], conditions: bool
) -> None:
    data = yaml.safe_load((scenes_dir() / f"{scene}.yaml").read_text())
    paths = [p for p in number_paths(data) if conditions or p[0] != "conditions"]
    assert len(paths) > (150 if conditions else 30)
    path = tmp_path / f"{scene}_bad.yaml"
    wrong = []
    for where in paths:
        for text in values:
            path.write_text(yaml.safe_dump(_replace(data, where, NON_FINITE[text]), sort_keys=False))
            try:
                load_scene(path)
            except SceneError as exc:
                message = str(exc)
                if not message.startswith(f"{path}: {scene_key(where)}") or "\n" in message:
                    wrong.append(f"{where}={text}: {message}")
            else:
                wrong.append(f"{where}={text}: accepted")
    assert not wrong, wrong[:10]
    assert ".nan" in yaml.safe_dump(math.nan)


@pytest.fixture
def no_mesh(monkeypatch: pytest.MonkeyPatch) -> None:
    """Fail the test if the scene reader gets as far as sampling the track."""

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("the track was built before the bounds were checked")

    monkeypatch.setattr("imitcli.sim.scene_file.Track", refuse)


def _open_road(data: dict[str, Any], segments: list[dict[str, Any]]) -> None:
    data["track"]["closed"] = False
    data["track"]["segments"] = segments


GEOMETRY = [
    ("a 1e9 m straight", lambda d: _open_road(d, [{"type": "straight", "length": 1e9}]),
     "track.segments[0].length: must be <= 100"),
    ("a 2500 m straight", lambda d: _open_road(d, [{"type": "straight", "length": 2500}]),
     "track.segments[0].length: must be <= 100"),
    ("six 99 m straights", lambda d: _open_road(d, [{"type": "straight", "length": 99}] * 6),
     "track.segments: the track is 594 m long; at most 500 m"),
    ("a 150 m radius", lambda d: _open_road(d, [{"type": "arc", "radius": 150, "angle_deg": 10}]),
     "track.segments[0].radius: must be <= 100"),
    ("a 400 degree arc", lambda d: _open_road(d, [{"type": "arc", "radius": 2, "angle_deg": 400}]),
     "track.segments[0].angle_deg: must be within +-360"),
    ("a -400 degree arc", lambda d: _open_road(d, [{"type": "arc", "radius": 2, "angle_deg": -400}]),
     "track.segments[0].angle_deg: must be within +-360"),
]  # fmt: skip


@pytest.mark.parametrize(("what", "edit", "needle"), GEOMETRY, ids=[g[0] for g in GEOMETRY])
def test_geometry_out_of_bounds_is_refused_before_any_mesh(
    tmp_path: Path, no_mesh: None, what: str, edit: Any, needle: str
) -> None:
    data = yaml.safe_load((scenes_dir() / "brake_wall.yaml").read_text())
    edit(data)
    path = tmp_path / "huge.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    started = time.perf_counter()
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert time.perf_counter() - started < 1.0
    assert str(info.value).startswith(f"{path}: ") and needle in str(info.value)


SIZES = [
    ("obstacle 6 m long", "obstacle", ("obstacles", 0, "size", 0), 6.0, "obstacles[0].size: each of length, width"),
    ("obstacle 0 m high", "obstacle", ("obstacles", 0, "size", 2), 0.0, "obstacles[0].size: each of length, width"),
    ("object 5.5 m high", "obstacle", ("objects", 0, "size", 2), 5.5, "objects[0].size: each of length, width"),
    ("object beyond the end", "obstacle", ("objects", 0, "s"), 50.0, "objects[0].s: 50.0 is beyond the end"),
    ("object before the start", "obstacle", ("objects", 0, "s"), -1.0, "objects[0].s: must be >= 0"),
    ("wall beyond the end", "brake_wall", ("walls", 0, "s"), 7.0, "walls[0].s: 7.0 is beyond the end"),
    ("light from nowhere", "obstacle", ("conditions", "noon", "light_direction"), [0, 0, 0],
     "conditions.noon.light_direction: must not be the zero vector"),
]  # fmt: skip


@pytest.mark.parametrize(("what", "scene", "where", "value", "needle"), SIZES, ids=[s[0] for s in SIZES])
def test_sizes_positions_and_light_are_checked(
    tmp_path: Path, what: str, scene: str, where: tuple[Any, ...], value: Any, needle: str
) -> None:
    data = _replace(yaml.safe_load((scenes_dir() / f"{scene}.yaml").read_text()), where, value)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value).startswith(f"{path}: ") and needle in str(info.value)


# -------------------------------------------------------------------------------- deploy options
@pytest.mark.parametrize(
    ("option", "needle"),
    [
        (["--frames", "-3"], "--frames -3: must be >= 0"),
        (["--rate", "nan"], "--rate nan: must be a finite number >= 0"),
        (["--rate", "-1"], "--rate -1.0: must be a finite number >= 0"),
        (["--max-throttle", "1.5"], "--max-throttle 1.5: must be a finite number [0, 1]"),
        (["--max-throttle", "inf"], "--max-throttle inf: must be a finite number [0, 1]"),
        (["--boot-wait", "nan"], "--boot-wait nan: must be a finite number >= 0"),
        (["--boot-wait", "-0.5"], "--boot-wait -0.5: must be a finite number >= 0"),
        (["--train", "--sim", "--rate", "inf"], "--rate inf: must be a finite number >= 0"),
    ],
)
def test_deploy_options_are_checked(tmp_path: Path, option: list[str], needle: str) -> None:
    result = run_cli("deploy", "--dry-run", "--policy", str(tmp_path / "pi.pt"), *option, cwd=tmp_path)
    assert_one_line(result, needle)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------- the lock
def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_the_lock_records_its_holder_and_is_removed_after(tmp_path: Path) -> None:
    with locked(tmp_path):
        holder = json.loads((tmp_path / LOCK_FILE).read_text())
        assert holder["pid"] == os.getpid() and holder["host"] == socket.gethostname()
        with locked(tmp_path):  # re-entrant: the preflight and supervise share it
            pass
        assert (tmp_path / LOCK_FILE).exists()
    assert not (tmp_path / LOCK_FILE).exists()


def test_a_second_process_is_refused_naming_the_holder(tmp_path: Path) -> None:
    code = (
        "import sys; from pathlib import Path; from imitcli.runs import locked; from imitcli.errors import RunBusy\n"
        "try:\n    with locked(Path(sys.argv[1])): print('took it')\n"
        "except RunBusy as exc:\n    print(exc); sys.exit(2)\n"
    )
    with locked(tmp_path):
        other = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, cwd=REPO)
    assert other.returncode == 2, other.stderr
    assert f"another process is writing this run (pid {os.getpid()} on {socket.gethostname()}" in other.stdout
    again = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, cwd=REPO)
    assert again.stdout.strip() == "took it"


def test_a_stale_lock_of_a_dead_process_is_taken_over(tmp_path: Path) -> None:
    import fcntl

    stale = {"pid": _dead_pid(), "host": socket.gethostname(), "since": "yesterday"}
    (tmp_path / LOCK_FILE).write_text(json.dumps(stale))
    with locked(tmp_path):  # left by kill -9: nobody holds the flock
        assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == os.getpid()
    # Still flocked (an orphaned child of the dead writer keeps the descriptor), but its pid is dead.
    (tmp_path / LOCK_FILE).write_text(json.dumps(stale))
    fd = os.open(tmp_path / LOCK_FILE, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        with locked(tmp_path):
            assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == os.getpid()
        # A live holder on another host is never taken over.
        (tmp_path / LOCK_FILE).write_text(json.dumps({**stale, "host": "elsewhere"}))
        os.close(fd)
        fd = os.open(tmp_path / LOCK_FILE, os.O_RDWR)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(RunBusy, match=f"pid {stale['pid']} on elsewhere"), locked(tmp_path):
            pass
    finally:
        os.close(fd)


# ------------------------------------------------------ two real processes, then run identity
@pytest.fixture(scope="module")
def cache(smoke_perception: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The module's perception cache, holding the session's smoke perception."""
    return smoke_cache(smoke_perception, tmp_path_factory.mktemp("perception_cache"))


@dataclasses.dataclass
class TwoWriters:
    out: Path
    first_pid: int
    first_rc: int
    lock_while_frozen: dict[str, Any]
    second: subprocess.CompletedProcess[str]
    changed_by_second: list[str]


@pytest.fixture(scope="module")
def two_writers(cache: Path, tmp_path_factory: pytest.TempPathFactory) -> TwoWriters:
    """A smoke run frozen with SIGSTOP after iteration 1, a second one into the same folder, then
    SIGCONT and the first runs to the end."""
    out = tmp_path_factory.mktemp("runs") / "shared"
    first = start_smoke_run(cache, out, stderr=subprocess.DEVNULL)
    try:
        stop_after(first, out, 1)
        holder = json.loads((out / LOCK_FILE).read_text())
        before = tree_hashes(out)
        second = run_cli("train", *smoke_args(cache, out), timeout=120)
        after = tree_hashes(out)
    finally:
        os.kill(first.pid, signal.SIGCONT)
    first_rc = first.wait(timeout=300)
    changed = sorted(k for k in {*before, *after} if before.get(k) != after.get(k))
    return TwoWriters(out, first.pid, first_rc, holder, second, changed)


def test_a_second_writer_is_refused_in_one_line_and_the_first_finishes(two_writers: TwoWriters) -> None:
    w = two_writers
    assert w.lock_while_frozen["pid"] == w.first_pid
    line = assert_one_line(w.second, f"another process is writing this run (pid {w.first_pid} on ")
    assert str(w.out) in line
    assert w.changed_by_second == []  # not a byte of the running run changed, .hydra/ included
    assert w.first_rc == 0
    assert RunDir(w.out).status()["state"] == DONE and RunDir(w.out).last_completed() == 4
    assert not (w.out / LOCK_FILE).exists()
    identity = json.loads((w.out / "identity.json").read_text())
    assert identity["keys"]["seed"] == 0 and "threads" not in identity["keys"]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["seed=5", "dagger.beta0=0.3"], "this run was started with seed=0 dagger.beta0=0.7; "
         "the command asks for seed=5 dagger.beta0=0.3; use another hydra.run.dir"),
        (["dagger.iterations=6"], "started with dagger.iterations=4; the command asks for dagger.iterations=6"),
    ],
)  # fmt: skip
def test_another_identity_into_the_same_folder_is_refused(
    two_writers: TwoWriters, cache: Path, args: list[str], needle: str
) -> None:
    before = tree_hashes(two_writers.out)
    result = run_cli("train", *smoke_args(cache, two_writers.out), *args)
    assert_one_line(result, needle)
    assert tree_hashes(two_writers.out) == before


def test_resume_with_another_identity_is_refused_and_free_keys_are_not(two_writers: TwoWriters, tmp_path: Path) -> None:
    out = two_writers.out
    before = tree_hashes(out)
    refused = run_cli("train", f"resume={out}", "dagger.beta0=0.3")
    assert_one_line(refused, "started with dagger.beta0=0.7; the command asks for dagger.beta0=0.3; resume it")
    group = run_cli("train", f"resume={out}", "backbone=vgg19")
    assert_one_line(group, "backbone=vgg19 cannot be applied")
    free = run_cli("train", f"resume={out}", "threads=2")
    assert free.returncode == 0 and "already done, skipped" in free.stdout, free.stderr[-1000:]
    # threads and perception.cache_dir cannot change results: the same run, already done
    same = run_cli("train", *smoke_args(tmp_path / "another_cache", out)[:-1], "threads=2")
    assert same.returncode == 0 and "already done, skipped" in same.stdout, same.stderr[-1000:]
    assert tree_hashes(out) == before


def test_an_old_run_without_identity_json_is_compared_by_its_saved_config(
    two_writers: TwoWriters, tmp_path: Path
) -> None:
    old = tmp_path / "old"
    shutil.copytree(two_writers.out, old)
    (old / "identity.json").unlink()
    result = run_cli("train", f"resume={old}", "seed=3")
    assert_one_line(result, "this run was started with seed=0; the command asks for seed=3")


# --------------------------------------------------------------------------------- damaged files
@pytest.mark.parametrize(
    ("name", "garbage", "needle"),
    [
        ("status.json", b'{"state": "runn', "status.json is damaged (not JSON"),
        ("status.json", b"\xff\xfe\x00garbage", "status.json is damaged (not JSON: undecodable bytes)"),
        ("status.json", b"[1, 2]", "status.json is damaged (a JSON list"),
        ("metrics.csv", b"iteration,beta\n1,1.0\n3,0.5,7\n", "metrics.csv is damaged (row 2 has more fields"),
        ("metrics.csv", b"\x00\x01\x02 binary", "metrics.csv is damaged"),
        ("identity.json", b'{"keys": [', "identity.json is damaged (not JSON"),
        (".hydra/config.yaml", b"seed: [0\n", ".hydra/config.yaml is damaged"),
    ],
)
def test_resume_of_a_damaged_run_is_one_line_and_writes_nothing(
    two_writers: TwoWriters, tmp_path: Path, name: str, garbage: bytes, needle: str
) -> None:
    run = tmp_path / "damaged"
    shutil.copytree(two_writers.out, run)
    RunDir(run).set_status("interrupted", last_completed=2)
    (run / name).write_bytes(garbage)
    before = tree_hashes(run)
    assert_one_line(run_cli("train", f"resume={run}"), needle)
    if name == "status.json":
        with pytest.raises(RunDamaged):
            RunDir(run).status()
    if name == "metrics.csv":
        with pytest.raises(RunDamaged):
            RunDir(run).read_metrics()
    assert tree_hashes(run) == before


def test_report_lists_damaged_runs_beside_the_failed_and_goes_on(two_writers: TwoWriters, tmp_path: Path) -> None:
    sweep = tmp_path / "sweep"
    good, bad_status, bad_metrics, failed = (sweep / f"{i}_seed={i}" for i in range(4))
    for path in (good, bad_status, bad_metrics, failed):
        shutil.copytree(two_writers.out, path)
    (bad_status / "status.json").write_text("{not json")
    (bad_metrics / "metrics.csv").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    RunDir(failed).set_status("failed", error="ValueError: boom")
    report = write_report([sweep])
    assert len(report.summary) == 1 and report.summary["runs"][0] == 1
    states = {r.path.name: r.state for r in report.unfinished}
    assert states == {bad_status.name: "damaged", bad_metrics.name: "damaged", failed.name: "failed"}
    text = (sweep / "report" / "summary.md").read_text()
    assert f"`{bad_status.name}`: damaged: {bad_status}/status.json is damaged" in text
    assert f"`{bad_metrics.name}`: damaged: " in text and "metrics.csv is damaged" in text
    cli = run_cli("report", str(sweep))
    assert cli.returncode == 0 and "Traceback" not in cli.stderr
    assert f"{bad_status} [damaged]" in cli.stdout


# ------------------------------------------------------------------------------------- sweeps
TRIM = ["dagger.iterations=2", "dagger.frames=10", "dagger.eval_episodes=1", "dagger.eval_frames=10", "threads=1"]


def test_sweep_refuses_another_identity_up_front_and_lists_damaged_jobs(
    two_writers: TwoWriters, tmp_path: Path, cache: Path
) -> None:
    root = tmp_path / "sweep"
    args = ["+experiment=smoke", *TRIM, "seed=0,1", f"perception.cache_dir={cache}", f"hydra.sweep.dir={root}"]
    first, second = plan(args).jobs
    # job 0's folder holds a run of another seed: the whole sweep is refused before anything starts
    first.run_dir.mkdir(parents=True)
    store_identity(RunDir(first.run_dir), dataclasses.replace(first.config, seed=7))
    with pytest.raises(RunMismatch, match=r"started with seed=7; the command asks for seed=0; .*sweep point 1 of 2"):
        plan(args)
    assert not second.run_dir.exists()
    # a damaged run (a real one, its status.json overwritten) is left to its job; the sweep goes on
    shutil.rmtree(first.run_dir)
    shutil.copytree(two_writers.out, first.run_dir)
    (first.run_dir / "status.json").write_text("garbage")
    hashes = tree_hashes(first.run_dir)
    from typer.testing import CliRunner

    from imitcli.cli import app

    result = CliRunner().invoke(app, ["sweep", *args])
    assert result.exit_code == 1, result.output
    assert "1 of 2 runs done" in result.output
    assert f"job 0 [damaged] {first.run_dir}: {first.run_dir}/status.json is damaged" in result.output
    assert RunDir(second.run_dir).status()["state"] == DONE
    assert outcome(first).state == "damaged"
    assert tree_hashes(first.run_dir) == hashes


def test_a_job_folder_another_process_writes_refuses_the_sweep(tmp_path: Path) -> None:
    root = tmp_path / "sweep"
    args = ["+experiment=smoke", "seed=0,1", f"hydra.sweep.dir={root}"]
    job = plan(args).jobs[1]
    stale = {"pid": 1, "host": "elsewhere"}  # a holder on another host cannot be checked: busy
    job.run_dir.mkdir(parents=True)
    (job.run_dir / LOCK_FILE).write_text(json.dumps(stale))
    import fcntl

    fd = os.open(job.run_dir / LOCK_FILE, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    try:
        with pytest.raises(RunBusy, match=r"pid 1 on elsewhere.*sweep point 2 of 2"):
            plan(args)
    finally:
        os.close(fd)
    assert run_identity(job.config)["seed"] == 1
