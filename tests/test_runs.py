"""The run lifecycle of `runs.supervise`: resume point, done, interrupted, failed, stale temporaries."""

from __future__ import annotations

from pathlib import Path

import pytest

from imitcli.errors import UserError
from imitcli.runs import RunDir, supervise, write_text


def test_a_run_starts_after_its_last_completed_iteration_and_ends_done(tmp_path: Path) -> None:
    run = RunDir(tmp_path)
    run.set_status("interrupted", last_completed=3, wall_seconds=10.0)
    firsts: list[int] = []
    assert supervise(run, firsts.append, "resume") is True
    assert firsts == [4]
    status = run.status()
    assert status["state"] == "done" and status["error"] is None and status["wall_seconds"] >= 10.0
    # A finished run is skipped: the body does not run again.
    assert supervise(run, firsts.append, "resume") is False
    assert firsts == [4]


def test_ctrl_c_marks_the_run_interrupted_and_exits_130(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = RunDir(tmp_path)

    def body(first: int) -> None:
        run.set_status("running", last_completed=2)
        raise KeyboardInterrupt

    with pytest.raises(SystemExit) as stop:
        supervise(run, body, "imitcli train resume=X")
    assert stop.value.code == 130
    assert run.status()["state"] == "interrupted" and run.last_completed() == 2
    assert "resume with: imitcli train resume=X" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("error", "message"), [(UserError("scene.x: bad"), "scene.x: bad"), (ValueError("boom"), "ValueError: boom")]
)
def test_an_error_marks_the_run_failed_with_its_message(tmp_path: Path, error: Exception, message: str) -> None:
    run = RunDir(tmp_path)

    def body(first: int) -> None:
        raise error

    with pytest.raises(type(error)):
        supervise(run, body, "resume")
    assert run.status()["state"] == "failed" and run.status()["error"] == message


def test_temporaries_a_killed_writer_left_are_removed_on_resume(tmp_path: Path) -> None:
    run = RunDir(tmp_path)
    write_text(run.metrics_path, "iteration\n1\n")
    stale = [tmp_path / ".status.json.4242.tmp", tmp_path / "policies" / ".pi_2.pt.4242.tmp"]
    for path in stale:
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(b"half")
    supervise(run, lambda first: None, "resume")
    assert [p.exists() for p in stale] == [False, False]
    assert run.metrics_path.read_text() == "iteration\n1\n"
