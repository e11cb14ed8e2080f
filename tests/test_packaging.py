"""A wheel (not an editable install) carries conf/ and scenes/ and finds them, and registers the gym ids."""

from __future__ import annotations

import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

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


GYM_PROBE = (
    "import gymnasium as gym; env = gym.make({id!r}, condition='dusk', camera='small', max_frames=5);"
    "obs, info = env.reset(seed=0); obs, r, term, trunc, info = env.step(env.unwrapped.expert_action());"
    "import sys; print(gym.__version__, env.unwrapped.world.scene.name, obs.shape, info['frame'],"
    "'imitcli.envs' in sys.modules)"
)


def _pip(python: Path | str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(python), "-m", "pip", "install", "-q", *args], capture_output=True, text=True)


def test_gymnasium_029_makes_the_ids_of_a_pip_installed_wheel_without_importing_imitcli(
    wheel: Path, tmp_path: Path
) -> None:
    # A fresh venv: the wheel and gymnasium 0.29 (the last with entry-point plugins) installed by pip;
    # the heavy dependencies (torch, pybullet, ...) are reached through a .pth to this venv's site-packages.
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    got = _pip(python, "--no-deps", "gymnasium==0.29.1")
    if got.returncode != 0:
        pytest.skip(f"pip cannot fetch gymnasium 0.29.1 from PyPI (offline?): {got.stderr.strip().splitlines()[-1:]}")
    assert _pip(python, "--no-deps", str(wheel)).returncode == 0
    site = Path(
        subprocess.check_output([str(python), "-c", "import site; print(site.getsitepackages()[0])"], text=True).strip()
    )
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run = subprocess.run(
        [str(python), "-c", GYM_PROBE.format(id="imitcli/Overtake-v0")],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    version, scene, *_, frame, imported_by_plugin = run.stdout.split()
    assert (version, scene, frame) == ("0.29.1", "overtake", "0")
    assert imported_by_plugin == "True"  # gymnasium's plugin loader imported it, not the probe


def test_the_wheels_entry_point_and_module_id_register_the_ids_on_this_gymnasium(wheel: Path, tmp_path: Path) -> None:
    # Gymnasium >= 1.0 dropped plugin loading: the entry point is there for 0.29, and the ids are made
    # through the module in the id ("imitcli.envs:imitcli/Overtake-v0").
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    probe = (
        "from importlib.metadata import entry_points; (ep,) = [e for e in entry_points(group='gymnasium.envs')"
        " if e.name == 'imitcli']; print(ep.value);" + GYM_PROBE.format(id="imitcli.envs:imitcli/Overtake-v0")
    )
    run = _probe(probe, site, tmp_path)
    assert run.returncode == 0, run.stderr[-2000:]
    entry, _, scene, *_ = run.stdout.split()
    assert entry == "imitcli.envs:register_envs" and scene == "overtake"

def _probe(code: str, site: Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run ``code`` in a fresh interpreter that sees only the installed wheel (``site``)."""
    env = {"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"}
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)
