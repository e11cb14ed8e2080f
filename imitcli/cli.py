"""The `imitcli` command line. Commands only parse, call a module and print; no logic lives here."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from imitcli import progress, stopping
from imitcli.errors import UserError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="Lightweight direct-policy imitation learning (DAgger) for robot navigation.",
)
weights_app = typer.Typer(no_args_is_help=True, help="Backbone weight files: convert Keras' MobileNet v1 weights.")
app.add_typer(weights_app, name="weights")
HYDRA = {"allow_extra_args": True, "ignore_unknown_options": True}
STARTING = "starting: importing torch, pybullet"  # the bar of train's and pretrain's start-up
OVERRIDES = typer.Argument(None, help="Hydra overrides, e.g. scene=lane_keep camera.width=64")


@app.callback()
def _root(ctx: typer.Context) -> None:
    """imitcli: train, sweep, report, verify, evaluate, drive, pretrain, describe, adapt, deploy, export, weights,
    bench."""
    ctx.call_on_close(stopping.sigterm_as_interrupt())  # SIGTERM stops every command as Ctrl-C does


def _guard(call: Callable[[], Any]) -> Any:
    """Run ``call``; a user mistake becomes one line on stderr and a non-zero exit."""
    try:
        return call()
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise typer.Exit(exc.exit_code) from None
    except stopping.Terminated:  # a run has written its status and said so already
        print("terminated (SIGTERM)", file=sys.stderr)
        raise typer.Exit(stopping.EXIT_TERMINATED) from None


@app.command(context_settings=HYDRA)
def drive(overrides: list[str] = OVERRIDES) -> None:
    """Drive a scene with the autopilot (or policy=RUN/policies/pi_N.pt) and write video, CSV, plot."""
    from imitcli.commands import hydra_app

    _guard(lambda: hydra_app.run("drive", overrides or []))


@app.command(context_settings=HYDRA)
def train(overrides: list[str] = OVERRIDES) -> None:
    """Run DAgger (Algorithm 1) and log AEF per iteration; `train resume=RUN_DIR` continues a run."""
    with progress.starting(STARTING):  # a bar, on a terminal, until the run's first step
        from imitcli.commands import hydra_app

        _guard(lambda: hydra_app.train(overrides or []))


@app.command(context_settings=HYDRA)
def pretrain(overrides: list[str] = OVERRIDES) -> None:
    """Transfer-learn the perception on scene-state targets (cached by content key); print held-out R^2."""
    with progress.starting(STARTING):
        from imitcli.commands import hydra_app

        _guard(lambda: hydra_app.run("pretrain", overrides or []))


@app.command(context_settings=HYDRA)
def evaluate(
    target: Path = typer.Argument(..., help="a policy file (pi_N.pt), a run directory or a sweep folder"),
    overrides: list[str] = OVERRIDES,
    every: bool = typer.Option(False, "--all", help="with a run directory: every pi_i, not only the last"),
) -> None:
    """The robustness matrix: AEF, progress and the expert's floor for every scene x condition."""
    from imitcli.commands import hydra_app

    print(_guard(lambda: hydra_app.evaluate(target, overrides or [], every)))


@app.command(context_settings=HYDRA)
def describe(overrides: list[str] = OVERRIDES) -> None:
    """Print the composed model as JSON: backbone, parameter counts, hypervector, head, checkpoint."""
    from imitcli.commands import hydra_app

    print(_guard(lambda: hydra_app.describe(overrides or [])))


@app.command(context_settings=HYDRA)
def adapt(
    source_model: str = typer.Argument(..., help="a policy (runs/<run>/policies/pi_N.pt) or a perception checkpoint"),
    overrides: list[str] = typer.Argument(
        None, help="one frame source: adapt.video=FILE, adapt.folder=DIR or adapt.scene=S adapt.condition=C"
    ),
) -> None:
    """AdaBN: re-estimate the perception's BatchNorm statistics on unlabelled frames of a new look."""
    from imitcli.commands import hydra_app

    _guard(lambda: hydra_app.adapt(source_model, overrides or []))


@app.command(context_settings=HYDRA)
def sweep(
    overrides: list[str] = OVERRIDES,
    resume: Path | None = typer.Option(None, help="re-run a sweep folder in place: done runs skipped"),
    chunk: str | None = typer.Option(
        None, "--chunk", help="K/N: run only the K-th of N consecutive parts of the grid, into the same sweep folder"
    ),
) -> None:
    """Hydra multirun of train over a grid (seed=0,1,2 +experiment=fig9_beta0), each point checked first."""
    from imitcli.commands import sweep as sweeps

    _guard(lambda: sweeps.run_sweep(overrides or [], resume, chunk))


@app.command()
def report(
    paths: list[Path] = typer.Argument(..., help="a sweep directory, or run directories"),
    out: Path | None = typer.Option(None, help="where to write (default: <sweep dir>/report)"),
    power: float | None = typer.Option(
        None, "--power", help="a difference in AEF: how many seeds and episodes would detect it (power.md)"
    ),
    margin: float | None = typer.Option(
        None, "--margin", help="a difference in final AEF too small to matter: intervals within it are 'equivalent'"
    ),
    records: Path | None = typer.Option(
        None,
        "--records",
        help="first copy each finished run's small files (configs, status, metrics, episodes) into this folder, "
        "to commit; then report from it (into DIR/report unless --out)",
    ),
) -> None:
    """AEF curves with 95% bands over seeds, paired verdicts, a summary table and the unfinished runs."""
    from imitcli.report.summary import run_report

    print(_guard(lambda: run_report(paths, out, power, margin, records)))


@app.command()
def verify(run: Path = typer.Argument(..., help="a run directory")) -> None:
    """Read back every file of a run (config, status, metrics, policies, dataset, plots); one line per damaged file."""
    from imitcli.commands.verify import run_verify

    print(_guard(lambda: run_verify(run)))


@app.command()
def bench(
    quick: bool = typer.Option(False, "--quick", help="tiny sizes: checks every benchmark runs (CI)"),
    only: list[str] = typer.Option([], help="run only this benchmark (repeatable)"),
    out: Path | None = typer.Option(None, help="JSON file (default benchmarks/results/<date>.json)"),
) -> None:
    """Speed and memory benchmarks: a table and benchmarks/results/<date>.json."""
    from imitcli.commands.bench import run_bench

    _guard(lambda: run_bench(quick, only, out))


@app.command(context_settings=HYDRA)
def deploy(
    overrides: list[str] = typer.Argument(None, help="with --train: config overrides, e.g. dagger.frames=200"),
    policy: Path = typer.Option(
        None, "--policy", help="a saved policy: pi_N.pt, or pi_N.onnx (onnxruntime, no torch); --train: pi_1's heads"
    ),
    camera: str = typer.Option(None, "--camera", help="camera index, video file, or GStreamer pipeline (default 0)"),
    port: str = typer.Option(None, "--port", help="serial port of the board, e.g. /dev/ttyACM0"),
    rate: float = typer.Option(None, "--rate", help="loop rate in Hz (default 10; 0: as fast as possible)"),
    max_throttle: float = typer.Option(None, "--max-throttle", help="cap on the throttle sent, in [0, 1] (default 1)"),
    dry_run: bool = typer.Option(False, "--dry-run", help="run the loop without a board"),
    record: Path = typer.Option(None, "--record", help="save frames and commands into this folder"),
    frames: int = typer.Option(0, "--frames", help="stop after this many frames (0: until the video ends)"),
    arm: bool = typer.Option(False, "--arm", help="clear a board latched in ESTOP before driving"),
    boot_wait: float = typer.Option(
        None, "--boot-wait", help="seconds a board needs after the port opens (default 1.5; 0: pty)"
    ),
    train: bool = typer.Option(False, "--train", help="on-robot DAgger: a person on a gamepad is the expert"),
    reference_policy: Path = typer.Option(
        None, "--reference-policy", help="with --train: AEF Eq. 2 against this policy"
    ),
    sim: bool = typer.Option(False, "--sim", help="with --train: the simulator instead of the robot (rehearsal)"),
    scripted: bool = typer.Option(False, "--scripted", help="with --sim: a scripted person drives the virtual gamepad"),
    resume: Path = typer.Option(None, "--resume", help="with --train: continue this run directory"),
    adapt_frames: int = typer.Option(
        0, "--adapt-frames", help="with --train: first adapt the perception (AdaBN) on N frames of the camera"
    ),
    device: str = typer.Option(
        "auto", "--device", help="where the policy's CNN runs: auto (a CUDA GPU where there is one), cpu, cuda"
    ),
) -> None:
    """Drive the robot: camera -> policy -> DRIVE over serial; ESTOP at the end. --train: DAgger on the robot."""
    from imitcli.deploy.command import DeployArgs, run

    args = DeployArgs(
        policy, camera, port, rate, max_throttle, dry_run, record, frames, arm, boot_wait,
        train, reference_policy, sim, scripted, resume, list(overrides or []), adapt_frames, device,
    )  # fmt: skip
    line = _guard(lambda: run(args))
    if line:
        print(line)


@app.command()
def export(
    policy: Path = typer.Argument(
        ..., help="a saved policy (runs/<run>/policies/pi_N.pt) or a perception checkpoint (runs/perception_cache/)"
    ),
    fmt: str = typer.Option("onnx", "--format", help="onnx (for deploy without torch) or torchscript"),
    out: Path | None = typer.Option(None, "--out", help="the file to write (default: POLICY with .onnx / .ts)"),
    quantize: str | None = typer.Option(
        None, "--quantize", help="int8: onnxruntime static quantisation, calibrated on simulator frames"
    ),
    frame_shape: str | None = typer.Option(
        None, "--frame-shape", help="perception checkpoint only: the camera's HEIGHTxWIDTH (default: camera config)"
    ),
    calibration_frames: int = typer.Option(64, "--calibration-frames", help="--quantize: scene frames to calibrate on"),
) -> None:
    """Export a policy as one graph (uint8 frames in; steer, throttle, hypervector out), or a perception."""
    from imitcli.commands.export import run_export

    print(_guard(lambda: run_export(policy, fmt, out, quantize, frame_shape, calibration_frames)))


@weights_app.command("convert")
def weights_convert(
    src: Path = typer.Argument(..., help="Keras' mobilenet_1_0_224_tf_no_top.h5 (legacy Keras 2 HDF5 layout)"),
    out: Path | None = typer.Option(None, "--out", help="the torch file to write (default: SRC with .pt)"),
) -> None:
    """Convert Keras' MobileNet v1 weights to a file for backbone=mobilenet backbone.weights=FILE."""
    from imitcli.commands import weights

    print(_guard(lambda: weights.convert(src, out)))


def main() -> None:
    """Entry point for `python -m imitcli`."""
    app()
