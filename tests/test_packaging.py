"""A wheel (not an editable install) carries conf/ and scenes/ and finds them."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from .conftest import REPO

pytestmark = pytest.mark.slow


def test_a_wheel_composes_configs_and_loads_scenes_from_its_own_data(tmp_path: Path) -> None:
    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp_path / "dist"), str(REPO)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stderr[-2000:]
    (wheel,) = (tmp_path / "dist").glob("imitcli-*.whl")
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    assert (site / "imitcli/_data/conf/train.yaml").is_file()
    assert (site / "imitcli/_data/scenes/overtake.yaml").is_file()
    probe = (
        "import imitcli.paths as p; from imitcli.config import compose; from imitcli.sim import load_scene;"
        "print(p.conf_dir()); print(compose('train', ['scene=lane_keep']).scene.name);"
        "print(load_scene('overtake').path)"
    )
    run = subprocess.run(
        [sys.executable, "-c", probe],
        cwd=tmp_path,
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    conf, scene, path = run.stdout.split()
    assert conf == str(site / "imitcli/_data/conf")
    assert scene == "lane_keep"
    assert path == str(site / "imitcli/_data/scenes/overtake.yaml")
