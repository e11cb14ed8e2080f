"""Registers imitcli's gymnasium ids when gymnasium is imported, with no import of imitcli by the user.

Gymnasium 0.29 loads the wheel's ``gymnasium.envs`` entry point at ``import gymnasium``; gymnasium
>= 1.0 dropped that plugin loading and has no other hook (``gymnasium/envs/registration.py`` only
imports the module named in a ``"module:id"`` id). So the wheel also ships, at its root
(site-packages), ``imitcli_gym.pth``, whose one line ``import _imitcli_gym_hook`` runs this file
(copied there under that name) at interpreter start. It puts a one-shot finder at the front of
``sys.meta_path``: when ``gymnasium`` is imported, the finder lets the usual finders load it and,
once its ``__init__`` has run, calls :func:`imitcli.envs.register_envs` (idempotent: ids already
registered, e.g. by the 0.29 entry point, are left as they are), then steps out of ``sys.meta_path``.

Rules this file keeps, because it runs in every interpreter of the environment:

- at start it imports nothing (``sys`` is loaded already) and imports no part of imitcli: a checkout
  on ``sys.path`` later (``python -m pytest`` in a clone) is the imitcli that registers, not the
  installed one, and torch or pybullet load only when an env is made;
- nothing it does can break start-up or ``import gymnasium``: every exception of its own is
  swallowed (the last is kept in :data:`error` for a look); an error of gymnasium's own import
  propagates unchanged.
"""

import sys

# Neither typing nor __future__ is imported at start-up (typing costs milliseconds): annotations are strings.
TYPE_CHECKING = False
if TYPE_CHECKING:
    from typing import Any

TARGET = "gymnasium"
MARK = "_imitcli_gym_hook"  # an attribute of the finder: one finder per interpreter, under either name

error: BaseException | None = None  # the last exception swallowed here, None when all went well


def register() -> None:
    """Register imitcli's ids in gymnasium's registry; never raises."""
    global error
    try:
        import importlib

        importlib.import_module("imitcli.envs").register_envs()
    except Exception as exc:  # a broken or partial imitcli must not break `import gymnasium`
        error = exc


class _RegisterAfter:
    """Wraps gymnasium's own loader: runs it, then registers the ids."""

    def __init__(self, loader: "Any") -> None:
        self.loader = loader

    def create_module(self, spec: "Any") -> "Any":
        return self.loader.create_module(spec)

    def exec_module(self, module: "Any") -> None:
        # gymnasium's code sees its own loader (importlib.resources, inspect, linecache use it).
        try:
            module.__loader__ = self.loader
            module.__spec__.loader = self.loader
        except Exception:
            pass
        self.loader.exec_module(module)
        register()

    def __getattr__(self, name: str) -> "Any":
        return getattr(self.loader, name)


class GymnasiumFinder:
    """A ``sys.meta_path`` finder that answers only for ``gymnasium``, once."""

    _imitcli_gym_hook = True

    def find_spec(self, fullname: str, path: "Any" = None, target: "Any" = None) -> "Any":
        if fullname != TARGET:
            return None
        global error
        try:
            for finder in list(sys.meta_path):
                find = None if finder is self else getattr(finder, "find_spec", None)
                spec = find(fullname, path, target) if find is not None else None
                if spec is not None:
                    if spec.loader is not None and hasattr(spec.loader, "exec_module"):
                        spec.loader = _RegisterAfter(spec.loader)
                    # Stepping out only with a spec to return: the import system walks sys.meta_path
                    # as a live list, and would skip the next finder if this one left before answering None.
                    self.remove()
                    return spec
        except Exception as exc:
            error = exc
        return None  # the import goes on without the hook (no gymnasium: it fails as it would have)

    def remove(self) -> None:
        """Step out of ``sys.meta_path``."""
        while self in sys.meta_path:
            sys.meta_path.remove(self)


def install() -> None:
    """Put the finder on ``sys.meta_path`` (or register now if gymnasium is imported already); never raises."""
    global error
    try:
        if TARGET in sys.modules:
            register()
        elif not any(getattr(finder, MARK, False) for finder in sys.meta_path):
            sys.meta_path.insert(0, GymnasiumFinder())
    except Exception as exc:
        error = exc


if __name__ == MARK:  # run by imitcli_gym.pth at start-up; importing imitcli.gym_hook installs nothing
    install()
