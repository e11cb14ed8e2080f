"""A fresh "robot" process: `imitcli ARGS` with torch, torchvision, pybullet, shapely and gymnasium
made unimportable, as on a robot that never installed them.

A ``sys.meta_path`` finder raises ``ModuleNotFoundError`` for the five packages (what a missing
package raises), so any import of them on the run's path fails the run instead of passing silently.
After the run the process writes what ``sys.modules`` holds: the top-level modules and the
installed distributions whose files those modules were loaded from (by each distribution's RECORD).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, requires
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from .conftest import REPO

HEAVY = ("torch", "torchvision", "pybullet", "shapely", "gymnasium")
# Installed in this venv and imported when present, but not needed on the robot: setuptools' site
# hook (_distutils_hack), omegaconf's optional attrs support, and the sweep launchers Hydra discovers.
PRESENT_HERE = {"setuptools", "attrs", "hydra-joblib-launcher", "hydra-submitit-launcher"}


def robot_extra() -> list[str]:
    """The distributions of pyproject.toml's ``robot`` extra: what the robot installs by hand."""
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    return [Requirement(r).name for r in project["optional-dependencies"]["robot"]]


def with_dependencies(names: list[str]) -> set[str]:
    """``names`` and everything they require (installed metadata, no extras), canonical names."""
    seen: set[str] = set()
    todo = [canonicalize_name(n) for n in names]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            needs = requires(name) or []
        except PackageNotFoundError:
            continue
        for spec in map(Requirement, needs):
            if spec.marker is None or spec.marker.evaluate({"extra": ""}):
                todo.append(canonicalize_name(spec.name))
    return seen


_SCRIPT = """
import json, sys
HEAVY = {heavy!r}

class NotOnTheRobot:
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in HEAVY:
            raise ModuleNotFoundError(f"No module named {{name!r}} (not on the robot)", name=name)
        return None

sys.meta_path.insert(0, NotOnTheRobot())

def run():
    from imitcli.cli import app
    try:
        app({argv!r})
    except SystemExit as exc:
        if exc.code:
            raise

pad = {pad!r}
if pad is None:
    run()
else:
    from imitcli.deploy.virtual_pad import VirtualGamepad
    with VirtualGamepad(axes=len(pad), buttons=4) as hand:
        for axis, value in enumerate(pad):
            hand.set_axis(axis, value)
        run()

import os
from importlib.metadata import distributions
owner = {{}}
for dist in distributions():
    dist_name = dist.metadata["Name"]
    for file in dist.files or []:
        if file.suffix in (".py", ".so", ".pyd"):
            owner[os.path.normpath(str(dist.locate_file(file)))] = dist_name
loaded = {{}}
for name, module in list(sys.modules.items()):
    where = getattr(module, "__file__", None)
    if where and os.path.normpath(where) in owner:
        loaded.setdefault(owner[os.path.normpath(where)], name)
tops = sorted({{name.partition(".")[0] for name in sys.modules}})
with open({report!r}, "w") as fh:
    json.dump({{"modules": tops, "distributions": loaded}}, fh)
"""


@dataclass
class RobotRun:
    """A finished robot process: its output and what it imported."""

    stdout: str
    stderr: str
    modules: set[str]  # top-level names in sys.modules
    distributions: dict[str, str]  # installed distribution -> the first module loaded from it


def run_on_robot(argv: list[str], tmp: Path, pad: list[float] | None = None, timeout: float = 600) -> RobotRun:
    """Run ``imitcli ARGV`` in a fresh process without the five heavy packages.

    ``pad``: a virtual SDL joystick (``imitcli.deploy.virtual_pad``) is plugged in inside that
    process first, its axes held at these values (a person holding the sticks).
    """
    report = tmp / "robot_modules.json"
    script = _SCRIPT.format(heavy=HEAVY, argv=argv, pad=pad, report=str(report))
    result = subprocess.run([sys.executable, "-c", script], cwd=REPO, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, result.stderr[-3000:]
    seen = json.loads(report.read_text())
    return RobotRun(result.stdout, result.stderr, set(seen["modules"]), seen["distributions"])


def check_robot_imports(robot: RobotRun) -> None:
    """Nothing heavy in sys.modules, and every distribution imported is the robot extra's (or its deps')."""
    print("the robot process imported:", ", ".join(f"{d} ({m})" for d, m in sorted(robot.distributions.items())))
    assert not robot.modules & set(HEAVY)
    loaded = {canonicalize_name(d) for d in robot.distributions}
    # imitcli itself: its wheel's start-up hook for gymnasium (_imitcli_gym_hook) is imitcli's file
    allowed = with_dependencies(robot_extra()) | PRESENT_HERE | {"imitcli"}
    assert loaded <= allowed, sorted(loaded - allowed)
    assert {"numpy", "onnxruntime", "onnx", "pyserial", "opencv-python-headless", "typer", "cobs", "crc"} <= loaded
