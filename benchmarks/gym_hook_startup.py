"""What the wheel's gymnasium hook (imitcli/gym_hook.py) costs an interpreter, measured side by side.

Usage: python -m benchmarks.gym_hook_startup [--rounds 20]

The wheel puts ``imitcli_gym.pth`` and ``_imitcli_gym_hook.py`` in site-packages (pyproject's
force-include). Here the same two files go in a fresh venv's site-packages (compiled, as pip does;
gymnasium and the other dependencies are reached through a path .pth to this interpreter's
site-packages), and in alternating rounds, best round reported (wall times on a busy machine are
noisy; the ``-X importtime`` figures are the steady ones):

- ``start``: wall time of ``python -c pass`` with the hook's .pth and with it switched off;
- ``site``: what ``-X importtime`` gives ``site`` (all of start-up's .pth files and sitecustomize),
  the same two ways;
- ``hook module``: what ``-X importtime`` gives the hook module itself (cumulative);
- ``per import``: the hook's finder answering for another module (every import until gymnasium's);
- ``import gymnasium``: with the hook it also registers imitcli's ids (imports ``imitcli.envs``);
  ``registering alone`` times that ``import imitcli.envs`` after a hook-less ``import gymnasium``.
"""

from __future__ import annotations

import argparse
import py_compile
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
import timeit
import tomllib
from pathlib import Path

from benchmarks.common import ROOT
from imitcli.gym_hook import GymnasiumFinder

# import gymnasium, then import imitcli.envs (registering the ids; already done when hooked): ms each.
GYM_PROBE = (
    "import time; t0 = time.perf_counter(); import gymnasium; t1 = time.perf_counter();"
    "assert ('imitcli/Overtake-v0' in gymnasium.registry) == {hooked!r};"
    "import imitcli.envs; t2 = time.perf_counter(); print((t1 - t0) * 1e3, (t2 - t1) * 1e3)"
)


def hook_files() -> dict[Path, str]:
    """The hook's source files and their names at the wheel root, as pyproject.toml maps them."""
    table = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["hatch"]["build"]["targets"]["wheel"]
    return {ROOT / src: dst for src, dst in table["force-include"].items() if src.startswith("imitcli/gym_hook")}


def make_venv(folder: Path) -> tuple[Path, Path]:
    """A venv (no pip) with the hook files in its site-packages: (python, the hook's .pth)."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True)
    python = folder / "bin" / "python"
    where = subprocess.check_output([str(python), "-c", "import site; print(site.getsitepackages()[0])"], text=True)
    site = Path(where.strip())
    (site / "deps.pth").write_text(f"{ROOT}\n{sysconfig.get_paths()['purelib']}\n")
    for src, dst in hook_files().items():
        shutil.copyfile(src, site / dst)
        if dst.endswith(".py"):
            py_compile.compile(str(site / dst), doraise=True)  # as pip does at install
    (pth,) = site.glob("imitcli_gym.pth")
    return python, pth


def switch(pth: Path, on: bool) -> None:
    """Switch the hook's .pth on (``imitcli_gym.pth``) or off (renamed ``imitcli_gym.off``)."""
    off = pth.with_suffix(".off")
    if on and off.exists():
        off.rename(pth)
    elif not on and pth.exists():
        pth.rename(off)


def wall_ms(python: Path, code: str) -> float:
    t0 = time.perf_counter()
    subprocess.run([str(python), "-c", code], check=True, capture_output=True)
    return (time.perf_counter() - t0) * 1e3


def import_ms(python: Path) -> dict[str, float]:
    """Module -> cumulative import time (ms) at the start of ``python -c pass``, from ``-X importtime``."""
    run = subprocess.run([str(python), "-X", "importtime", "-c", "pass"], check=True, capture_output=True, text=True)
    rows = [line.split("|") for line in run.stderr.splitlines() if line.startswith("import time:")][1:]
    return {name.strip(): int(cumulative) / 1e3 for _, cumulative, name in rows}


def gym_ms(python: Path, hooked: bool) -> tuple[float, float]:
    """(import gymnasium, then import imitcli.envs) in ms, in one fresh interpreter."""
    code = GYM_PROBE.format(hooked=hooked)
    out = subprocess.run([str(python), "-c", code], check=True, capture_output=True, text=True).stdout
    gym, envs = (float(x) for x in out.split())
    return gym, envs


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=20)
    args = parser.parse_args(argv)
    finder = GymnasiumFinder()
    per_import = min(timeit.repeat(lambda: finder.find_spec("json"), number=100_000, repeat=5)) / 100_000 * 1e6
    best: dict[tuple[str, bool], float] = {}

    def keep(name: str, hooked: bool, ms: float) -> None:
        best[name, hooked] = min(best.get((name, hooked), float("inf")), ms)

    with tempfile.TemporaryDirectory() as tmp:
        python, pth = make_venv(Path(tmp, "venv"))
        for _ in range(args.rounds):
            for hooked in (True, False):
                switch(pth, hooked)
                keep("start (python -c pass)", hooked, min(wall_ms(python, "pass") for _ in range(5)))
                times = import_ms(python)
                keep("site (-X importtime)", hooked, times["site"])
                if hooked:
                    keep("hook module (-X importtime)", hooked, times["_imitcli_gym_hook"])
                gym, envs = gym_ms(python, hooked)
                keep("import gymnasium (+ registering)", hooked, gym)
                if not hooked:
                    keep("registering alone (import imitcli.envs)", True, envs)
        switch(pth, True)
    print(f"best of {args.rounds} rounds (ms)                  with hook    without   difference")
    for name in dict.fromkeys(name for name, _ in best):
        on, off = best[name, True], best.get((name, False))
        rest = f"{off:9.2f} {on - off:+10.2f}" if off is not None else ""
        print(f"  {name:<40} {on:9.2f} {rest}")
    print(f"  {'the finder, per other import':<40} {per_import:9.3f} us")


if __name__ == "__main__":
    main()
