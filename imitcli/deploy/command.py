"""`imitcli deploy`: the plain control loop, or with ``--train`` the on-robot DAgger run.

The Typer command hands its options here unchanged. Without ``--train`` they make the
:class:`~imitcli.deploy.loop.DeployOptions` of the control loop; with ``--train`` the options
that were given become overrides of the ``deploy_train`` config (``onrobot.*``), so the run
directory's ``.hydra/config.yaml`` records them, and ``--resume DIR`` re-applies only the
hardware ones (port, camera, boot wait, arm) to the saved config.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from imitcli.config import SCHEMAS, DeployTrainApp, validate
from imitcli.errors import UserError
from imitcli.runs import DONE, RunDir, check_identity, locked, saved_config
from imitcli.storage import check_writable


@dataclass
class DeployArgs:
    """The options of `imitcli deploy` as typed (None: not given)."""

    policy: Path | None = None
    camera: str | None = None
    port: str | None = None
    rate: float | None = None
    max_throttle: float | None = None
    dry_run: bool = False
    record: Path | None = None
    frames: int = 0
    arm: bool = False
    boot_wait: float | None = None
    train: bool = False
    reference_policy: Path | None = None
    sim: bool = False
    scripted: bool = False
    resume: Path | None = None
    overrides: list[str] = field(default_factory=list)
    adapt_frames: int = 0
    device: str = "auto"


def _quote(value: str) -> str:
    # Hydra's override grammar: quote anything that is not a plain word (paths, pipelines).
    return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"


def train_overrides(a: DeployArgs, hardware_only: bool = False) -> list[str]:
    """The ``onrobot.*`` overrides of the options that were given."""
    out: list[str] = []
    if a.port is not None:
        out.append(f"onrobot.port={_quote(a.port)}")
    if a.camera is not None:
        out.append(f"onrobot.camera={_quote(a.camera)}")
    if a.boot_wait is not None:
        out.append(f"onrobot.boot_wait={a.boot_wait}")
    if a.arm:
        out.append("onrobot.arm=true")
    if a.dry_run:
        out.append("onrobot.dry_run=true")
    if hardware_only:
        return out
    if a.rate is not None:
        out.append(f"onrobot.rate={a.rate}")
    if a.max_throttle is not None:
        out.append(f"onrobot.max_throttle={a.max_throttle}")
    if a.reference_policy is not None:
        out.append(f"onrobot.reference_policy={_quote(str(a.reference_policy))}")
    if a.policy is not None:
        out.append(f"onrobot.start_policy={_quote(str(a.policy))}")
    if a.sim:
        out.append("onrobot.world=sim")
    if a.scripted:
        out.append("onrobot.person=scripted")
    if a.adapt_frames:
        out.append(f"onrobot.adapt_frames={a.adapt_frames}")
    return out


def check_options(a: DeployArgs) -> None:
    """Refuse option values the loop cannot use (NaN, infinities, negative counts) in one line each."""
    import math

    def number(flag: str, value: float | None, low: float, high: float | None = None) -> None:
        if value is None:
            return
        allowed = f"[{low:g}, {high:g}]" if high is not None else f">= {low:g}"
        if not math.isfinite(value) or value < low or (high is not None and value > high):
            raise UserError(f"{flag} {value}: must be a finite number {allowed}")

    for flag, count in (("--frames", a.frames), ("--adapt-frames", a.adapt_frames)):
        if count < 0:
            raise UserError(f"{flag} {count}: must be >= 0")
    number("--rate", a.rate, 0.0)
    number("--max-throttle", a.max_throttle, 0.0, 1.0)
    number("--boot-wait", a.boot_wait, 0.0)


def run(a: DeployArgs) -> str:
    """Run what the options ask for; return the line to print (the loop's summary, or '')."""
    check_options(a)
    if a.train:
        return _train(a)
    for flag, given in (("--reference-policy", a.reference_policy), ("--resume", a.resume)):
        if given is not None:
            raise UserError(f"{flag} belongs to on-robot training; add --train")
    if a.sim or a.scripted or a.overrides:
        raise UserError("--sim, --scripted and config overrides belong to on-robot training; add --train")
    if a.device != "auto" and a.train:
        raise UserError("--device belongs to the plain loop; on-robot training runs its networks on the CPU")
    if a.adapt_frames:
        raise UserError(
            "--adapt-frames belongs to on-robot training (add --train); "
            "adapt a policy for the plain loop with `imitcli adapt POLICY adapt.video=FILE`"
        )
    if a.policy is None:
        raise UserError("deploy needs --policy FILE (a saved policy, e.g. runs/<run>/policies/pi_15.pt)")
    from imitcli.deploy.loop import DeployOptions, run_deploy

    opts = DeployOptions(
        a.policy,
        a.camera if a.camera is not None else "0",
        a.port,
        a.rate if a.rate is not None else 10.0,
        a.max_throttle if a.max_throttle is not None else 1.0,
        a.dry_run,
        a.record,
        a.frames,
        a.arm,
        boot_wait=a.boot_wait if a.boot_wait is not None else 1.5,
        device=a.device,
    )
    return " ".join(f"{k}={v}" for k, v in run_deploy(opts).summary().items())


def _train(a: DeployArgs) -> str:
    if a.record is not None or a.frames:
        raise UserError("--record and --frames are for the plain loop; a training run's frames go to its dataset")
    from imitcli.commands import hydra_app

    if a.resume is not None:
        cfg = resume_config(a.resume, train_overrides(a, hardware_only=True))
        check_writable(a.resume, "copy the run to a writable disk and resume it there")
        with locked(a.resume):  # from the checks to the end of the run (supervise re-enters it)
            _prepare_resume(RunDir(a.resume), cfg, [o for o in a.overrides if o.startswith("resume_from=")])
            from imitcli.deploy.onrobot import train_onrobot  # after the checks: it imports torch and pybullet

            train_onrobot(cfg, a.resume)
        return ""
    hydra_app.run("deploy_train", [*train_overrides(a), *a.overrides])
    return ""


def _prepare_resume(run: RunDir, cfg: DeployTrainApp, resume_from: list[str]) -> None:
    """``resume_from=<i>`` rewinds the run; otherwise a damaged file of a completed iteration is refused.
    The caller holds the run's lock."""
    from imitcli.commands.resume import check_resumable, parse_resume_from, rewind

    if resume_from:
        check_identity(run, cfg, "resume it without the overrides that differ")
        rewind(run, parse_resume_from(resume_from[0].split("=", 1)[1]))
    if run.status().get("state") != DONE:
        check_resumable(run, f"imitcli deploy --train --resume {run.root}")


def resume_config(run_dir: Path, overrides: list[str]) -> DeployTrainApp:
    """The saved config of an on-robot run, with hardware overrides (a new port, camera) applied."""
    merged = OmegaConf.merge(saved_config(run_dir, "--resume "), OmegaConf.from_dotlist(overrides))
    assert isinstance(merged, DictConfig)
    cfg = validate(merged, SCHEMAS["deploy_train"])
    assert isinstance(cfg, DeployTrainApp)
    return cfg
