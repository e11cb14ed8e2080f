"""`python -m imitcli`."""

from collections.abc import Callable

from imitcli.cli import main


def run_as_module(entry: Callable[[], object]) -> None:
    """Run ``entry`` as the body of ``python -m``, with the exit status it raises kept.

    Under ``python -m``, CPython (3.11 here) marks the interpreter as ended by an unhandled Ctrl-C
    whenever a KeyboardInterrupt leaves a string run by exec or eval (a dataclass being made, a
    type hint read), even when the program then handles it, as a run does (``interrupted``, exit
    130). At exit it then kills itself with SIGINT: status -2, not 130, one run in many, wherever
    the Ctrl-C happened to land. Running any string clears the mark, so an empty one is run on the
    way out. The ``imitcli`` script is not affected: a script's SystemExit exits at once.
    """
    try:
        entry()
    except SystemExit:
        exec("")  # clears the mark; see above
        raise


if __name__ == "__main__":
    run_as_module(main)
