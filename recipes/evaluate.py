"""Greedy evaluation of a trained run, and a picture of one rollout with the regions drawn.

    python recipes/evaluate.py runs/kdt8-separate-seed0 --episodes 20 --gif rollout.gif
    python recipes/evaluate.py runs/kdt16-graph-seed0 --regions regions.png

Prints the greedy episodes (no epsilon, no exploration option, the most likely action; the env
still slips), then replays one greedy episode as ASCII frames and saves it as an animated GIF
(--gif) or a PNG strip (--png) with region borders and the running option drawn (the thesis's
figure 4.1). --regions saves a picture of the grid's regions, one colour and number each, for
a run whose compression was fitted (env.compression=kmeans|graph, Key-Door-Treasure or
MiniGrid).

A checkpoint's config is not trusted to name code: a run whose env.id or env.compression names
a module ("module:name", a gymnasium run's) is evaluated only when the command line names the
same with --env-id or --compression; otherwise, or on a mismatch, it is refused in one line.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from torchrl_hrl.experiment.cli.arguments import OneLineParser, positive_int  # noqa: E402
from torchrl_hrl.experiment.cli.process_exit import leave_after  # noqa: E402

if TYPE_CHECKING:
    import numpy as np

# torch, torchrl and matplotlib are imported only once the arguments are checked, so a bad
# argument is refused at once, before anything is loaded or written.

TILE = 16


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def record_rollout(
    run_dir: Path, checkpoint: dict, allowed_code: dict[str, str]
) -> tuple[list[np.ndarray], list[str], list[str], np.ndarray]:
    """One greedy episode of the run's ``checkpoint``: RGB frames, ASCII frames, a caption per
    frame, and the region of every cell (-1 on walls)."""
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_hrl.envs.kdt import TaskEvent
    from torchrl_hrl.envs.kdt.rendering import render_ascii, render_rgb
    from torchrl_hrl.experiment.evaluation import load_agent
    from torchrl_hrl.options import OptionKind

    config, agent, env = load_agent(
        run_dir, num_envs=1, checkpoint=checkpoint, allowed_code=allowed_code
    )
    dynamics = env.base_env.dynamics
    env.reset()  # the connected tiling reads the layout's walls at reset
    size = config.env.size
    ys, xs = torch.meshgrid(torch.arange(size), torch.arange(size), indexing="ij")
    region, _ = env.transform[0].compress(torch.stack((xs, ys), -1))
    table = torch.where(dynamics.wall_grid()[0], -1, region).numpy()
    frames, texts, captions = (
        [render_rgb(dynamics, 0, TILE)],
        [render_ascii(dynamics, 0)],
        ["start"],
    )
    registry = agent.registry
    events = {
        TaskEvent.KEY: "pick up the key",
        TaskEvent.DOOR: "open the door",
        TaskEvent.GOAL: "reach the goal",
    }

    def describe(option: int) -> str:
        kind, region = int(registry.kind[option]), int(registry.start_region[option])
        target = int(registry.target[option])
        if kind == OptionKind.NAVIGATION:
            return f"option {option}: region {region} -> {target}"
        if kind == OptionKind.TASK:
            return f"option {option}: {events[TaskEvent(target)]} in region {region}"
        return f"option {option}: explore region {region}"

    def capture(env, td) -> None:
        frames.append(render_rgb(dynamics, 0, TILE))
        texts.append(render_ascii(dynamics, 0))
        captions.append(f"step {int(td['elapsed_steps'][0])}, {describe(int(td['option'][0]))}")

    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        rollout = env.rollout(config.env.max_steps, agent.policy, callback=capture)
    # the rollout stops at the episode's last step before calling back: draw it too
    last = rollout[0, -1]
    frames.append(render_rgb(dynamics, 0, TILE))
    texts.append(render_ascii(dynamics, 0))
    outcome = "goal reached" if bool(last["next", "terminated"]) else "time limit"
    captions.append(f"step {int(last['next', 'elapsed_steps'])}, {outcome}")
    return frames, texts, captions, table


def draw_regions(ax, table: np.ndarray, tile: int = TILE) -> None:
    """Region borders: a line between two neighbouring cells of different regions (walls,
    -1, have none)."""
    height, width = table.shape
    for y in range(height):
        for x in range(width):
            here = table[y, x]
            if here < 0:
                continue
            if x + 1 < width and table[y, x + 1] >= 0 and table[y, x + 1] != here:
                edge = (x + 1) * tile - 0.5
                ax.plot([edge, edge], [y * tile - 0.5, (y + 1) * tile - 0.5], color="cyan", lw=1)
            if y + 1 < height and table[y + 1, x] >= 0 and table[y + 1, x] != here:
                edge = (y + 1) * tile - 0.5
                ax.plot([x * tile - 0.5, (x + 1) * tile - 0.5], [edge, edge], color="cyan", lw=1)


def fitted_table(checkpoint: dict) -> np.ndarray:
    """The fitted partition of a run's config, ``[height, width]`` (-1 on walls)."""
    import numpy as np

    from torchrl_hrl.experiment import TrainConfig
    from torchrl_hrl.experiment.build import grid_size

    config = TrainConfig.from_dict(checkpoint["config"])
    width, height = grid_size(config)
    return np.array(config.env.regions).reshape(height, width)


def save_regions(table: np.ndarray, title: str, path: Path) -> None:
    """The regions of ``table``, one colour and number each, walls black."""
    import numpy as np

    plt = pyplot()
    height, width = table.shape
    colours = plt.get_cmap("tab20")(np.arange(table.max() + 1) % 20)[:, :3]
    image = np.where((table >= 0)[..., None], colours[table.clip(min=0)], 0.1)
    image = image.repeat(TILE, axis=0).repeat(TILE, axis=1)
    fig, ax = plt.subplots(figsize=(0.3 * width + 1, 0.3 * height + 1))
    ax.imshow(image)
    draw_regions(ax, table)
    for region in range(table.max() + 1):
        ys, xs = np.nonzero(table == region)
        centre = np.argmin((xs - xs.mean()) ** 2 + (ys - ys.mean()) ** 2)  # a cell of its own
        ax.text(
            xs[centre] * TILE + TILE / 2 - 0.5,
            ys[centre] * TILE + TILE / 2 - 0.5,
            str(region),
            ha="center",
            va="center",
            fontsize=6,
        )
    ax.set_title(title, fontsize=8)
    ax.set_axis_off()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def save_gif(frames, captions, table: np.ndarray, path: Path) -> None:
    plt = pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(4, 4.4))
    image = ax.imshow(frames[0])
    draw_regions(ax, table)
    ax.set_axis_off()

    def update(i):
        image.set_data(frames[i])
        ax.set_title(captions[i], fontsize=7)
        return (image,)

    FuncAnimation(fig, update, frames=len(frames)).save(path, writer=PillowWriter(fps=4))
    plt.close(fig)


def save_strip(frames, captions, table: np.ndarray, path: Path, columns: int = 8) -> None:
    plt = pyplot()
    rows = -(-len(frames) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(2 * columns, 2.2 * rows), squeeze=False)
    for i, ax in enumerate(axes.flat):
        ax.set_axis_off()
        if i < len(frames):
            ax.imshow(frames[i])
            draw_regions(ax, table)
            ax.set_title(captions[i], fontsize=5)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def output_problem(option: str, path: Path, suffix: str) -> str | None:
    """Why ``path`` cannot be written by ``option`` (its directory is never created)."""
    if path.suffix.lower() != suffix:
        return f"{option} {path}: the file name must end in {suffix}"
    if path.is_dir():
        return f"{option} {path}: is a directory (allowed: a file in an existing directory)"
    directory = path.parent
    if not directory.is_dir():
        return (
            f"{option} {path}: directory {directory} does not exist "
            "(allowed: a file in an existing directory; none is created)"
        )
    if not os.access(directory, os.W_OK):
        return f"{option} {path}: directory {directory} is not writable"
    return None


def main() -> None:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("run_dir", type=Path, help="a run directory holding checkpoint.pt")
    parser.add_argument(
        "--episodes", type=positive_int, default=10, help="greedy episodes to run (1 or more)"
    )
    parser.add_argument("--gif", type=Path, default=None, help="save one rollout as a GIF")
    parser.add_argument("--png", type=Path, default=None, help="save one rollout as a PNG strip")
    parser.add_argument(
        "--regions", type=Path, default=None, help="save a picture of a fitted partition (PNG)"
    )
    parser.add_argument("--quiet", action="store_true", help="no ASCII replay")
    parser.add_argument(
        "--env-id", default=None, help="the run's env.id, if it names a module (module:Id)"
    )
    parser.add_argument(
        "--compression",
        default=None,
        help="the run's env.compression, if it names a module (module:function)",
    )
    args = parser.parse_args()
    given = {"env.id": args.env_id, "env.compression": args.compression}
    allowed_code = {key: value for key, value in given.items() if value is not None}
    if not args.run_dir.is_dir():
        what = "not a directory" if args.run_dir.exists() else "no such directory"
        parser.error(f"run_dir {args.run_dir}: {what} (allowed: a run directory)")
    outputs = (("--gif", args.gif, ".gif"), ("--png", args.png, ".png"))
    for option, path, suffix in (*outputs, ("--regions", args.regions, ".png")):
        if path is not None and (problem := output_problem(option, path, suffix)):
            parser.error(problem)

    import numpy as np
    import torch

    from torchrl_hrl.experiment import CheckpointError, TrainConfig
    from torchrl_hrl.experiment.checkpoint import CHECKPOINT_NAME
    from torchrl_hrl.experiment.evaluation import check_named_code, evaluate, read_checkpoint

    torch.set_num_threads(1)
    try:  # read once: the evaluation and the replay use the same checkpoint
        checkpoint = read_checkpoint(args.run_dir)
        # before anything reads the config: it may name a module (fitted_table builds a grid)
        check_named_code(args.run_dir / CHECKPOINT_NAME, checkpoint.get("config"), allowed_code)
        try:  # the saved config as this version's classes hold it (an older one too)
            config = TrainConfig.from_dict(checkpoint["config"])
        except (TypeError, ValueError) as error:
            raise CheckpointError(f"{args.run_dir}: its config does not load ({error})") from None
        kind = config.agent.kind
        if not config.agent.uses_options:
            print(
                f"evaluate.py: error: {args.run_dir} is a flat baseline (agent.kind={kind}); "
                "evaluate.py replays the hierarchy's options (its episodes.csv and summary.json "
                "hold the flat agent's figures)",
                file=sys.stderr,
            )
            sys.exit(2)
        env_config = config.env
        if args.regions and not getattr(env_config, "regions", None):
            print(
                f"evaluate.py: error: --regions draws a fitted partition; this run's "
                f"env.compression={env_config.compression} has none (allowed: a run with "
                "env.compression=kmeans or graph)",
                file=sys.stderr,
            )
            sys.exit(2)
        drawn = env_config.renders
        if not drawn and (args.gif or args.png):
            print(
                "evaluate.py: error: --gif and --png draw Key-Door-Treasure runs only; this "
                f"run is env.name={env_config.name}",
                file=sys.stderr,
            )
            sys.exit(2)
        rows = evaluate(
            args.run_dir, episodes=args.episodes, checkpoint=checkpoint, allowed_code=allowed_code
        )
        frames, texts, captions, table = (
            record_rollout(args.run_dir, checkpoint, allowed_code) if drawn else ([], [], [], None)
        )
    except (TypeError, ValueError) as error:  # a saved config this version does not load
        print(
            f"checkpoint error: {args.run_dir}: its config does not load ({error})", file=sys.stderr
        )
        sys.exit(2)
    except CheckpointError as error:  # missing, corrupt, or not an agent of this version
        print(f"checkpoint error: {error}", file=sys.stderr)
        sys.exit(2)
    solved = sum(r["solved"] for r in rows)
    ratio = np.mean([r["steps"] / max(r["optimal_steps"], 1) for r in rows])
    print(
        f"greedy: {solved}/{len(rows)} solved, mean task reward "
        f"{np.mean([r['task_reward'] for r in rows]):.2f}, mean steps "
        f"{np.mean([r['steps'] for r in rows]):.1f}, steps / optimal {ratio:.2f}"
    )
    if not args.quiet:
        for text, caption in zip(texts, captions):
            print(f"{caption}\n{text}\n")
    if args.gif:
        save_gif(frames, captions, table, args.gif)
        print(f"wrote {args.gif}")
    if args.png:
        save_strip(frames, captions, table, args.png)
        print(f"wrote {args.png}")
    if args.regions:
        name = env_config.table_key()[1]
        title = f"{name} seed {config.seed}: env.compression={env_config.compression}"
        save_regions(fitted_table(checkpoint), title, args.regions)
        print(f"wrote {args.regions}")


if __name__ == "__main__":
    leave_after(main)  # without the interpreter's second of clean-up
