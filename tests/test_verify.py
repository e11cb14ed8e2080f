"""`imitcli verify RUN`: every file of a finished run read back, each kind of damage the fault suite
makes (truncated, garbage) in each file named in one line; `train resume=` of a finished run too."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from imitcli.commands.verify import verify_run

from .conftest import copy_run, run_cli
from .test_faults import DAMAGES, NEEDED, NOT_NEEDED, truncated
from .test_integrity import tree_hashes

FILES = sorted({*NEEDED, *NOT_NEEDED} - {"hydra_app.log"})  # the log is free text: nothing to check


@pytest.fixture(scope="module")
def finished(smoke_run: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return copy_run(smoke_run, tmp_path_factory.mktemp("runs") / "finished")


def damaged_copy(finished: Path, tmp_path: Path, name: str, damage: str = "truncated") -> Path:
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    path = run / name
    path.write_bytes(DAMAGES[damage](path.read_bytes()))
    return run


def test_an_intact_run_is_one_line_and_exit_0(finished: Path) -> None:
    result = run_cli("verify", str(finished))
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.splitlines() == [f"{finished}: intact (23 files read; 4 iterations completed)"]
    assert len(FILES) + 1 == len(tree_hashes(finished)) == 24  # every file but the log was read


@pytest.mark.parametrize("damage", sorted(DAMAGES))
@pytest.mark.parametrize("name", FILES)
def test_each_damaged_file_is_named_alone(finished: Path, tmp_path: Path, name: str, damage: str) -> None:
    run = damaged_copy(finished, tmp_path, name, damage)
    before = tree_hashes(run)
    verdict = verify_run(run)
    assert [p.path for p in verdict.problems] == [run / name], [p.line() for p in verdict.problems]
    assert verdict.read == 23
    assert tree_hashes(run) == before  # read-only


def test_a_missing_block_and_a_damaged_policy_are_two_lines_and_the_resume_that_works(
    finished: Path, tmp_path: Path
) -> None:
    run = damaged_copy(finished, tmp_path, "policies/pi_3.pt")
    (run / "dataset" / "iter_002.npz").unlink()
    result = run_cli("verify", str(run))
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert result.stdout.splitlines() == [
        f"{run / 'dataset' / 'iter_002.npz'} (iteration 2): missing",
        f"{run / 'policies' / 'pi_3.pt'} (iteration 3): damaged (unreadable: BadZipFile)",
    ]
    errors = [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]
    assert errors == [
        f"error: {run}: 2 of 22 files are damaged (listed above); iterations 1..1 are intact: "
        f"resume from there with imitcli train resume={run} resume_from=1"
    ]


def test_verify_of_a_folder_without_a_run_is_one_line(tmp_path: Path) -> None:
    result = run_cli("verify", str(tmp_path))
    assert result.returncode == 2 and result.stderr.strip().splitlines()[-1] == (
        f"error: {tmp_path}: no run there (no .hydra/config.yaml, no status.json); pass a run directory"
    )


def test_resume_of_a_finished_run_with_a_truncated_block_is_refused_not_done(finished: Path, tmp_path: Path) -> None:
    run = damaged_copy(finished, tmp_path, "dataset/iter_002.npz")
    path = run / "dataset" / "iter_002.npz"
    path.write_bytes(truncated((finished / "dataset" / "iter_002.npz").read_bytes()))
    before = tree_hashes(run)
    result = run_cli("train", f"resume={run}")
    assert result.returncode == 2, result.stderr[-2000:]
    assert "already done" not in result.stdout and "Traceback" not in result.stderr
    assert f"{path} (iteration 2): damaged (unreadable: BadZipFile)" in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith(f"error: {run}: 1 of 23 files are damaged")
    assert "resume_from=1" in result.stderr
    assert tree_hashes(run) == before
