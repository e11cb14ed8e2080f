"""`imitcli evaluate`: the robustness matrix of policies over scenes and conditions.

For every policy, scene and condition (a cell), the pure agent drives ``evaluate.episodes``
episodes of ``evaluate.frames`` frames from fixed start poses (their own seed, the same for every
policy and condition), in world processes, and the autopilot drives from the same starts. A cell
holds the AEF (Eq. 1 and its x1/x2/x3), Eq. 2, the metres driven along the centreline, the
expert's AEF and progress from the same starts, and their ratios. The expert reads the state, not
the frame, so its episodes are driven once per scene and serve every condition.

Outputs (``evaluate.out``, by default ``<run>/evaluation``, ``<sweep>/evaluation`` or
``<policy>_evaluation``): ``evaluation.csv`` (one row a cell), ``evaluation.md`` and
``heatmap.png`` (scenes x conditions, AEF ratio to the expert, one panel per policy, a fixed colour
scale so two heatmaps compare).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import re
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from imitcli.device import describe_device, use_device
from imitcli.errors import UserError
from imitcli.learn.dagger import DaggerSettings, drive, evaluation_episodes, rng_for
from imitcli.learn.parallel import WorldPool
from imitcli.learn.rollout import Rollout
from imitcli.progress import CountedLearner, task
from imitcli.runs import atomic_path, write_text
from imitcli.sim import Autopilot, Pose, SimWorld, load_scene
from imitcli.sim.procedural import expand_scene_names, split_of, write_layout
from imitcli.sim.scene_file import LAYOUT
from imitcli.threads import choose_threads

EXPERT_FLOOR = 0.01  # the ratio's denominator is at least this: an expert at AEF 0 still gives a finite ratio
RATIO_MAX = 5.0  # the heatmap's colour scale is fixed at [0, RATIO_MAX]
COLUMNS = (
    "policy", "scene", "condition", "episodes", "frames", "aef", "aef_collision", "aef_other_lane", "aef_offroad",
    "aef_steer", "progress", "expert_aef", "expert_progress", "ratio", "progress_ratio", "collision_episodes",
    "expert_collision_episodes", "stop_distance", "expert_stop_distance",
)  # fmt: skip
_POLICY = re.compile(r"^pi_(\d+)\.pt$")


@dataclass
class Cell:
    """One policy in one scene under one condition, over the episodes."""

    policy: str
    scene: str
    condition: str
    episodes: int
    frames: int
    aef: float
    aef_collision: float
    aef_other_lane: float
    aef_offroad: float
    aef_steer: float
    progress: float
    expert_aef: float
    expert_progress: float
    ratio: float
    progress_ratio: float
    collision_episodes: int
    expert_collision_episodes: int  # the autopilot's own, from the same starts: a scene may force one
    stop_distance: float = float("nan")  # metres from where the episode ended to the nearest wall's face; nan: no wall
    expert_stop_distance: float = float("nan")


def _collided(episodes: list[Rollout]) -> int:
    return int(sum(bool(e.errors[:, 0].any()) for e in episodes))


def stop_distance(world: SimWorld, episodes: list[Rollout]) -> float:
    """Mean metres from each episode's last pose to the face of the wall nearest it along the road.

    Positive: the robot stands before the wall (``brake_wall``: it stopped in time); nan in a scene
    without walls across the road.
    """
    walls = world.scene.walls
    if not walls or not episodes:
        return float("nan")
    gaps = []
    for e in episodes:
        x, y = e.poses[-1, :2]
        s = world.track.project(float(x), float(y)).s
        gaps.append(min((w.s - w.thickness / 2 - s for w in walls), key=abs))
    return float(np.mean(gaps))


def cell(
    policy: str,
    scene: str,
    condition: str,
    agent: list[Rollout],
    expert: list[Rollout],
    stops: tuple[float, float] = (float("nan"), float("nan")),
) -> Cell:
    """The cell of a policy's episodes beside the expert's from the same starts (``stops``: their stop distances)."""
    x = np.mean([e.aef_components() for e in agent], axis=0)
    aef = float(np.mean([e.aef() for e in agent]))
    expert_aef = float(np.mean([e.aef() for e in expert]))
    progress = float(np.mean([e.progress for e in agent]))
    expert_progress = float(np.mean([e.progress for e in expert]))
    return Cell(
        policy=policy,
        scene=scene,
        condition=condition,
        episodes=len(agent),
        frames=int(agent[0].n) if agent else 0,
        aef=aef,
        aef_collision=float(x[0]),
        aef_other_lane=float(x[1]),
        aef_offroad=float(x[2]),
        aef_steer=float(np.mean([e.aef_steer() for e in agent])),
        progress=progress,
        expert_aef=expert_aef,
        expert_progress=expert_progress,
        ratio=aef / max(expert_aef, EXPERT_FLOOR),
        progress_ratio=progress / expert_progress if expert_progress > 0 else float("nan"),
        collision_episodes=_collided(agent),
        expert_collision_episodes=_collided(expert),
        stop_distance=stops[0],
        expert_stop_distance=stops[1],
    )


# ------------------------------------------------------------------------------------ targets
def _last_policy(run: Path) -> Path:
    found = sorted((int(m.group(1)), p) for p in (run / "policies").glob("pi_*.pt") if (m := _POLICY.match(p.name)))
    if not found:
        raise UserError(f"evaluate: {run} has no policies/pi_<i>.pt; pass a run directory that trained")
    return found[-1][1]


def policies_of(target: Path, every: bool = False) -> list[tuple[str, Path]]:
    """(name, file) of every policy that ``target`` names: a policy file, a run, or a sweep folder.

    A run gives its last ``pi_<i>.pt`` (``every``: all but pi_0, in order); a sweep folder, the
    last policy of each run in it.
    """
    if not target.exists():
        raise UserError(f"evaluate: {target} does not exist; pass a policy file, a run directory or a sweep folder")
    if target.is_file():
        return [(target.stem, target)]
    if (target / "policies").is_dir():
        if not every:
            return [(target.name, _last_policy(target))]
        found = sorted(
            (int(m.group(1)), p) for p in (target / "policies").glob("pi_*.pt") if (m := _POLICY.match(p.name))
        )
        return [(f"{target.name}/pi_{i}", p) for i, p in found if i > 0]
    runs = sorted(d for d in target.iterdir() if (d / "policies").is_dir())
    if not runs:
        raise UserError(f"evaluate: {target} holds no policy, run or sweep; pass a pi_<i>.pt, a run or a sweep folder")
    return [(run.name, _last_policy(run)) for run in runs]


def default_out(target: Path) -> Path:
    """Where the outputs go when ``evaluate.out`` is not set."""
    return target.with_name(f"{target.stem}_evaluation") if target.is_file() else target / "evaluation"


def conditions_of(spec: Any, scene_conditions: list[str], scene: str) -> list[str]:
    """``evaluate.conditions``: ``all`` (the scene's, in file order), one name, or a list of names."""
    if spec == "all":
        return list(scene_conditions)
    names = [spec] if isinstance(spec, str) else list(spec)
    for name in names:
        if name not in scene_conditions:
            raise UserError(
                f"config error: evaluate.conditions: scene {scene} has no condition {name!r}; "
                f"pick from all, {', '.join(scene_conditions)}"
            )
    return names


# ---------------------------------------------------------------------------------- the matrix
def start_poses(world: SimWorld, cfg: Any, scene_index: int) -> list[Pose | None]:
    """The fixed start poses of one scene: their own seed (``evaluate.seed``), road enough ahead."""
    from imitcli.learn.parts import expert_distance

    e = cfg.evaluate
    rng = rng_for(e.seed, 7, scene_index)
    ahead = expert_distance(cfg, e.frames)
    heading = math.radians(e.start_heading_deg)
    return [world.random_pose(rng, e.start_lateral_m, heading, ahead_m=ahead) for _ in range(e.episodes)]


def cell_line(c: Cell) -> str:
    """One cell as a log line (with the distance at stop in a scene with a wall)."""
    wall = (
        f", stops {c.stop_distance:.2f} m before the wall (expert {c.expert_stop_distance:.2f} m)"
        if not math.isnan(c.stop_distance)
        else ""
    )
    return (
        f"{c.policy} {c.scene}/{c.condition}: AEF {c.aef:.3f} (expert {c.expert_aef:.3f}, {c.ratio:.2f}x), "
        f"progress {c.progress_ratio:.2f}x, collisions in {c.collision_episodes} (expert {c.expert_collision_episodes})"
        f"{wall}"
    )


def evaluate_matrix(cfg: Any, policies: list[tuple[str, Path]], log: Any = print) -> list[Cell]:
    """Every cell of ``policies`` x ``evaluate.scenes`` x conditions (see the module docstring)."""
    from imitcli.deploy.policy_file import PolicyLearner, load_policy

    e = cfg.evaluate
    scenes = [load_scene(name) for name in scene_names(e.scenes)]
    plan = [(scene, conditions_of(e.conditions, scene.condition_names, scene.name)) for scene in scenes]
    agents = []
    device = use_device(cfg.device)
    threads = choose_threads(int(cfg.threads), e.episodes if e.world_processes else 0)
    for name, path in policies:
        try:
            agent = load_policy(path, threads, e.runtime, device)  # a .pt, or an exported .onnx run by onnxruntime
        except UserError as exc:
            raise UserError(f"evaluate: {exc}") from None
        shape = agent.manifest.get("frame_shape")
        if shape and list(shape) != [cfg.camera.height, cfg.camera.width]:
            raise UserError(
                f"evaluate: policy {path} was trained on {shape[1]}x{shape[0]} frames, the camera gives "
                f"{cfg.camera.width}x{cfg.camera.height}; pass camera.width={shape[1]} camera.height={shape[0]}"
            )
        agents.append((name, PolicyLearner(agent)))
    if e.runtime == "onnx":
        log("the .pt policies' perception runs as its exported graph in onnxruntime (evaluate.runtime=onnx)")
    if device != "cpu":
        log(f"the policies' CNN runs on {describe_device(device)} (device={cfg.device})")
    settings = DaggerSettings(iterations=1, frames=e.frames, beta0=0.5, eval_episodes=e.episodes, eval_frames=e.frames)
    expert = Autopilot(cfg.expert)
    cells: list[Cell] = []
    frames = len(agents) * sum(len(conditions) for _, conditions in plan) * e.episodes * e.frames
    with task("evaluate", frames, "frames") as bar:
        for index, (scene, conditions) in enumerate(plan):
            world = SimWorld(scene, cfg.camera, condition=conditions[0], seed=e.seed)
            with contextlib.ExitStack() as stack:
                stack.callback(world.close)
                pool = stack.enter_context(WorldPool(world, expert, e.episodes)) if e.world_processes else None
                if cfg.camera.renderer != "tiny":  # asked for another renderer: say which one drew the frames
                    drawn = pool.renderers if pool is not None else [world.camera.renderer_name]
                    log(f"evaluate: {scene.name} rendered by {', '.join(drawn)}")
                starts = start_poses(world, cfg, index)
                bar.update(description=f"evaluate: the expert on {scene.name}")
                expert_runs = drive(world, expert, None, evaluation_episodes(None, starts, settings), pool)
                for name, learner in agents:
                    for condition in conditions:
                        bar.update(description=f"evaluate {name} {scene.name}/{condition}")
                        in_condition = dataclasses.replace(settings, eval_conditions=[condition])
                        counted = CountedLearner(learner, bar)
                        runs = drive(world, expert, counted, evaluation_episodes(learner, starts, in_condition), pool)
                        stops = (stop_distance(world, runs), stop_distance(world, expert_runs))
                        cells.append(cell(name, scene.name, condition, runs, expert_runs, stops))
                        log(cell_line(cells[-1]))
    return cells


# ------------------------------------------------------------------------------------- outputs
def write_csv(cells: list[Cell], path: Path) -> None:
    """``evaluation.csv``: one row per cell."""
    import pandas as pd

    frame = pd.DataFrame([asdict(c) for c in cells], columns=list(COLUMNS))
    with atomic_path(path) as tmp:
        frame.to_csv(tmp, index=False, float_format="%.6g")


def markdown(cells: list[Cell]) -> str:
    """``evaluation.md``: the matrix as a table, one row per cell."""
    lines = [
        "| policy | scene | condition | AEF | expert AEF | ratio | x1 collision | progress (m) | progress ratio "
        "| collision episodes (expert) | stop distance (m) (expert) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for c in cells:
        lines.append(
            f"| {c.policy} | {c.scene} | {c.condition} | {c.aef:.3f} | {c.expert_aef:.3f} | {c.ratio:.2f} | "
            f"{c.aef_collision:.3f} | {c.progress:.2f} | {c.progress_ratio:.2f} | "
            f"{c.collision_episodes}/{c.episodes} ({c.expert_collision_episodes}) | {_stop(c)} |"
        )
    worst = max(cells, key=lambda c: c.ratio)
    lines.append("")
    lines.append(
        f"{len(cells)} cells; worst ratio {worst.ratio:.2f} ({worst.policy}, {worst.scene}/{worst.condition}); "
        f"cells with a collision: {sum(c.aef_collision > 0 for c in cells)}; "
        f"lowest progress ratio {min(c.progress_ratio for c in cells):.2f}"
    )
    return "\n".join(lines) + "\n"


def _stop(c: Cell) -> str:
    """The stop distance column: '-' in a scene without a wall across the road."""
    return "-" if math.isnan(c.stop_distance) else f"{c.stop_distance:.2f} ({c.expert_stop_distance:.2f})"


def plot_heatmap(cells: list[Cell], path: Path) -> None:
    """Scenes x conditions, the ratio to the expert, one panel per policy, colours fixed to [0, RATIO_MAX]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = list(dict.fromkeys(c.policy for c in cells))
    scenes = list(dict.fromkeys(c.scene for c in cells))
    conditions = list(dict.fromkeys(c.condition for c in cells))
    fig, axes = plt.subplots(
        len(policies),
        1,
        figsize=(1.0 + 0.9 * len(conditions), 0.8 + 0.7 * len(scenes) * len(policies) + 0.6),
        squeeze=False,
    )
    image = None
    for ax, policy in zip(axes[:, 0], policies, strict=True):
        grid = np.full((len(scenes), len(conditions)), np.nan)
        for c in cells:
            if c.policy == policy:
                grid[scenes.index(c.scene), conditions.index(c.condition)] = c.ratio
        image = ax.imshow(grid, cmap="RdYlGn_r", vmin=0.0, vmax=RATIO_MAX, aspect="auto")
        for (r, k), value in np.ndenumerate(grid):
            if not np.isnan(value):
                ax.text(k, r, f"{value:.2f}", ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(conditions)), conditions, rotation=40, ha="right", fontsize=8)
        ax.set_yticks(range(len(scenes)), scenes, fontsize=8)
        ax.set_title(f"{policy}: AEF / expert AEF (same starts)", fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=axes[:, 0].tolist(), shrink=0.8, label=f"ratio (scale fixed 0-{RATIO_MAX:g})")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)


def scene_names(names: list[str]) -> list[str]:
    """``evaluate.scenes`` with ``procedural:N`` (N test layouts) spelt out as ``layout:<seed>`` names."""
    try:
        return expand_scene_names(list(names))
    except ValueError as exc:
        raise UserError(f"config error: evaluate.scenes: {exc}") from None


def write_layouts(names: list[str], folder: Path) -> list[str]:
    """Write each procedural layout among ``names`` as a scene file in ``folder``; one line per layout."""
    lines = []
    for name in names:
        match = LAYOUT.match(name)
        if match:
            seed = int(match.group(1))
            path = write_layout(seed, folder / f"layout_{seed}.yaml")
            lines.append(f"layout_{seed}: seed {seed} ({split_of(seed)} layouts), scene file {path}")
    return lines


def run_evaluate(cfg: Any, target: Path, every: bool = False) -> str:
    """`imitcli evaluate TARGET [overrides]`: the matrix, written and returned as markdown."""
    policies = policies_of(target, every)
    names = scene_names(cfg.evaluate.scenes)
    for scene in names:  # bad names fail before anything runs or is written
        conditions_of(cfg.evaluate.conditions, load_scene(scene).condition_names, scene)
    out = Path(cfg.evaluate.out) if cfg.evaluate.out else default_out(target)
    cells = evaluate_matrix(cfg, policies)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"evaluate.out={out}: cannot create it ({exc.strerror}); pass a writable folder") from None
    write_csv(cells, out / "evaluation.csv")
    layouts = write_layouts(names, out / "layouts")
    table = markdown(cells) + "".join(f"\n{line}" for line in layouts) + ("\n" if layouts else "")
    write_text(out / "evaluation.md", table)
    plot_heatmap(cells, out / "heatmap.png")
    return table + f"\nwritten: {out}/evaluation.csv, evaluation.md, heatmap.png"
