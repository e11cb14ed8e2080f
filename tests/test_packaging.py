"""A wheel (not an editable install) carries conf/ and scenes/ and finds them, and registers the gym ids."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path
from typing import Any

import gymnasium
import pytest

from .conftest import REPO

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The project built as a wheel, once for the module."""
    dist = tmp_path_factory.mktemp("dist")
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(REPO)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    (built,) = dist.glob("imitcli-*.whl")
    return built


def test_a_wheel_composes_configs_and_loads_scenes_from_its_own_data(wheel: Path, tmp_path: Path) -> None:
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    assert (site / "imitcli/_data/conf/train.yaml").is_file()
    assert (site / "imitcli/_data/scenes/overtake.yaml").is_file()
    probe = (
        "import imitcli.paths as p; from imitcli.config import compose; from imitcli.sim import load_scene;"
        "print(p.conf_dir()); print(compose('train', ['scene=lane_keep']).scene.name);"
        "print(load_scene('overtake').path)"
    )
    run = _probe(probe, site, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    conf, scene, path = run.stdout.split()
    assert conf == str(site / "imitcli/_data/conf")
    assert scene == "lane_keep"
    assert path == str(site / "imitcli/_data/scenes/overtake.yaml")


# A fresh interpreter: which of imitcli, torch, gymnasium and the hook module start-up loaded, then a
# bare gym.make of an id, reset and one expert step; one JSON line.
GYM_PROBE = (
    "import sys; started = [m for m in ('imitcli', 'torch', 'pybullet', 'gymnasium', '_imitcli_gym_hook')"
    " if m in sys.modules];"
    "import gymnasium as gym; env = gym.make({id!r}, condition='dusk', camera='small', max_frames=5);"
    "obs, info = env.reset(seed=0); obs, r, term, trunc, info = env.step(env.unwrapped.expert_action());"
    "import imitcli, json; print(json.dumps(dict(version=gym.__version__, scene=env.unwrapped.world.scene.name,"
    " shape=obs.shape, frame=info['frame'], started=started, imitcli=imitcli.__file__)))"
)
SMALL_OBS = [32, 32, 3]  # camera=small


def _pip(python: Path | str, *args: str) -> subprocess.CompletedProcess[str]:
    # This venv's pip installs into the other (``--python``): the fresh venvs need no pip of their own.
    command = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q", *args]
    return subprocess.run(command, capture_output=True, text=True)


def _venv(folder: Path) -> tuple[Path, Path]:
    """A fresh venv: (its python, its site-packages). The heavy dependencies (torch, pybullet, gymnasium
    1.x, ...) are reached through a path .pth to this venv's site-packages, after the venv's own."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True, timeout=120)
    python = folder / "bin" / "python"
    where = subprocess.check_output([str(python), "-c", "import site; print(site.getsitepackages()[0])"], text=True)
    site = Path(where.strip())
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return python, site


def _make(python: Path, cwd: Path, gym_id: str = "imitcli/Overtake-v0") -> dict[str, Any]:
    """Run GYM_PROBE in ``python`` (no PYTHONPATH, so only what is installed); its JSON line."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run(
        [str(python), "-c", GYM_PROBE.format(id=gym_id)], cwd=cwd, env=env, capture_output=True, text=True, timeout=180
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "Overriding environment" not in run.stderr  # the ids are registered once, whoever comes first
    (line,) = [x for x in run.stdout.splitlines() if x.startswith("{")]
    return dict(json.loads(line))


def test_gymnasium_1x_makes_the_ids_of_a_pip_installed_wheel_without_importing_imitcli(
    wheel: Path, tmp_path: Path
) -> None:
    # gymnasium >= 1.0 has no plugins: the wheel's imitcli_gym.pth runs its hook at start-up, which
    # registers the ids when gymnasium is imported; start-up itself loads nothing of imitcli or torch.
    python, site = _venv(tmp_path / "venv")
    assert _pip(python, "--no-deps", str(wheel)).returncode == 0
    assert (site / "imitcli_gym.pth").read_text().strip() == "import _imitcli_gym_hook"
    got = _make(python, tmp_path)
    assert got["version"] == gymnasium.__version__ and int(got["version"].split(".")[0]) >= 1
    assert (got["scene"], got["shape"], got["frame"]) == ("overtake", SMALL_OBS, 0)
    assert got["started"] == ["_imitcli_gym_hook"]
    assert got["imitcli"] == str(site / "imitcli" / "__init__.py")


def test_gymnasium_029_makes_the_ids_of_a_pip_installed_wheel_without_importing_imitcli(
    wheel: Path, tmp_path: Path
) -> None:
    # gymnasium 0.29 (the last with entry-point plugins) installed by pip into the venv, ahead of 1.x.
    python, site = _venv(tmp_path / "venv")
    got = _pip(python, "--no-deps", "gymnasium==0.29.1")
    if got.returncode != 0:
        pytest.skip(f"pip cannot fetch gymnasium 0.29.1 from PyPI (offline?): {got.stderr.strip().splitlines()[-1:]}")
    assert _pip(python, "--no-deps", str(wheel)).returncode == 0
    both = _make(python, tmp_path)  # the entry point and the hook, each registering once
    (site / "imitcli_gym.pth").unlink()
    entry_point = _make(python, tmp_path)  # the entry point alone
    for got in (both, entry_point):
        assert (got["version"], got["scene"], got["shape"], got["frame"]) == ("0.29.1", "overtake", SMALL_OBS, 0)
    assert entry_point["started"] == []


def test_an_editable_install_makes_the_ids_from_the_checkout(tmp_path: Path) -> None:
    python, site = _venv(tmp_path / "venv")
    got = _pip(python, "--no-deps", "-e", str(REPO))
    assert got.returncode == 0, got.stderr[-2000:]
    assert (site / "_imitcli_gym_hook.py").is_file()  # a copy: a change to imitcli/gym_hook.py needs a reinstall
    made = _make(python, tmp_path)
    assert (made["scene"], made["shape"], made["started"]) == ("overtake", SMALL_OBS, ["_imitcli_gym_hook"])
    assert made["imitcli"] == str(REPO / "imitcli" / "__init__.py")


def _bare(code: str, pythonpath: Path, cwd: Path) -> list[str]:
    """Run ``code`` in ``python -S`` (no site-packages) with the hook's two files in ``cwd/hook`` as a site
    folder, the dependencies after it and ``pythonpath`` first; the printed words."""
    hook = cwd / "hook"
    hook.mkdir(exist_ok=True)
    (hook / "imitcli_gym.pth").write_text((REPO / "imitcli/gym_hook.pth").read_text())
    (hook / "_imitcli_gym_hook.py").write_text((REPO / "imitcli/gym_hook.py").read_text())
    prelude = f"import site, sys; sys.path.insert(0, {str(pythonpath)!r}); DEPS = {sysconfig.get_paths()['purelib']!r};"
    run = subprocess.run(
        [sys.executable, "-S", "-c", prelude + code.format(hook=str(hook))],
        cwd=cwd,
        env={"PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    return run.stdout.split()


def test_a_broken_imitcli_does_not_break_import_gymnasium_and_the_hook_steps_out(tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    (broken / "imitcli").mkdir(parents=True)
    (broken / "imitcli/__init__.py").write_text("raise RuntimeError('half-installed')\n")
    words = _bare(
        "site.addsitedir({hook!r}); sys.path.append(DEPS); import gymnasium, _imitcli_gym_hook as h;"
        "print(type(h.error).__name__, h.error, 'imitcli/Overtake-v0' in gymnasium.registry,"
        " sum(getattr(f, '_imitcli_gym_hook', False) for f in sys.meta_path),"
        " type(gymnasium.__loader__).__name__, gymnasium.__spec__.loader is gymnasium.__loader__)",
        broken,
        tmp_path,
    )
    assert words == ["RuntimeError", "half-installed", "False", "0", "SourceFileLoader", "True"]


def test_the_hook_registers_at_once_when_gymnasium_was_imported_before_it(tmp_path: Path) -> None:
    words = _bare(
        "sys.path.append(DEPS); import gymnasium; before = 'imitcli/Overtake-v0' in gymnasium.registry;"
        "site.addsitedir({hook!r}); import _imitcli_gym_hook as h;"
        "print(before, 'imitcli/Overtake-v0' in gymnasium.registry, h.error)",
        REPO,
        tmp_path,
    )
    assert words == ["False", "True", "None"]


def test_without_gymnasium_its_import_fails_as_it_would_and_the_hook_waits(tmp_path: Path) -> None:
    words = _bare(
        "site.addsitedir({hook!r}); import _imitcli_gym_hook as h\n"
        "try:\n    import gymnasium\nexcept ModuleNotFoundError as e:\n    print(type(e).__name__, e.name)\n"
        "import json; print(h.error, sum(getattr(f, '_imitcli_gym_hook', False) for f in sys.meta_path))",
        tmp_path,
        tmp_path,
    )
    assert words == ["ModuleNotFoundError", "gymnasium", "None", "1"]


def test_the_wheels_entry_point_and_module_id_register_the_ids_on_this_gymnasium(wheel: Path, tmp_path: Path) -> None:
    # The entry point is declared for gymnasium 0.29; on any version an id can name its module
    # ("imitcli.envs:imitcli/Overtake-v0"), which imports it. PYTHONPATH is no site folder: no .pth runs.
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    probe = (
        "from importlib.metadata import entry_points; (ep,) = [e for e in entry_points(group='gymnasium.envs')"
        " if e.name == 'imitcli']; print(ep.value);" + GYM_PROBE.format(id="imitcli.envs:imitcli/Overtake-v0")
    )
    run = _probe(probe, site, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    entry, line = run.stdout.splitlines()[:2]
    got = json.loads(line)
    assert entry == "imitcli.envs:register_envs" and got["scene"] == "overtake"


def _probe(code: str, site: Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter that sees only the installed wheel (``site``)."""
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def test_a_wheel_ships_the_default_perception_and_trains_from_an_empty_folder_without_pretraining(
    wheel: Path, tmp_path: Path
) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    shipped = [n for n in names if n.startswith("imitcli/checkpoints/") and n.endswith(".pt")]
    assert len(shipped) == 1 and shipped[0].replace(".pt", ".json") in names
    python, site = _venv(tmp_path / "venv")
    assert _pip(python, "--no-deps", str(wheel)).returncode == 0
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # the default perception; a tiny DAgger run (dagger settings do not enter the perception's key)
    args = ["train", "threads=1", "dagger.iterations=1", "dagger.frames=20", "dagger.eval_episodes=1",
            "dagger.eval_frames=10", "dagger.world_processes=false", "hydra.run.dir=run"]  # fmt: skip
    run = subprocess.run(
        [str(python.parent / "imitcli"), *args], cwd=empty, env=env, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr[-2000:]
    out = run.stdout + run.stderr
    assert f"perception: shipped checkpoint {site / shipped[0]}" in out
    assert "pretraining" not in out
    assert sorted(p.name for p in (empty / "run" / "policies").iterdir())[-1] == "pi_1.pt"
    assert not (empty / "runs" / "perception_cache").exists()  # nothing was pretrained into a cache
