"""Figures and tables of finished runs: the thesis's figures 4.2-4.5 and table 4.2, and the
comparison of the hierarchy with the flat baselines by the env steps they needed.

    python recipes/plot.py runs/kdt8-separate-seed0
    python recipes/plot.py multirun/2026-12-12_14-00-00 --out docs/figures

Each argument is a run directory (holding summary.json and episodes.csv) or a directory of
them (a Hydra sweep). Runs are grouped by task (the Key-Door-Treasure grid size, or the
MiniGrid env id) and agent label: the worker architecture of a hierarchy (``separate``,
``multihead``), the agent kind of a flat baseline (``flat_ppo``, ``flat_sil``). Per task
(<task>: <N>x<N>, or the MiniGrid id and the size of an action subset) it writes

* reward_<task>.png, steps_<task>.png: per episode, the task reward and the steps averaged over
  seeds (shaded: min to max over seeds), smoothed with a trailing mean of --window episodes,
  the optimal steps drawn for reference;
* solve_<task>.png, ratio_<task>.png: against env steps, the trailing-100 solve rate and mean
  steps ratio (steps / optimal steps) of each seed, averaged over seeds (shaded: a 95%
  bootstrap interval of that mean), with the targets 1.0 and 1.5 drawn. Runs whose
  episodes.csv predates its env_steps column are on the per-episode figures only;

and results.md (also printed): a comparison table (env steps to solve and to a steps ratio of
1.5, from summary.json: median and bootstrap interval over the seeds that got there; final-100
solve rate, steps ratio and wall time per run: mean and bootstrap interval over seeds), the wall
time of each sweep read (its sweep.json, which recipes/train.py -m writes once every job is done:
from the start of the first job to the end of the last, against the runs' own wall times
summed), a per-group table, a per-run table and a wall-time table.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import matplotlib

from torchrl_hrl.experiment.cli.arguments import OneLineParser, positive_int  # noqa: E402
from torchrl_hrl.experiment.cli.process_exit import leave_after  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from torchrl_hrl.envs.family import env_config_from_dict  # noqa: E402
from torchrl_hrl.experiment.agents import agent_kind, agent_kinds  # noqa: E402
from torchrl_hrl.experiment.bootstrap import bootstrap_interval  # noqa: E402

# The columns of episodes.csv: torchrl_hrl.experiment.episodes.EPISODE_FIELDS, written out here so
# that plotting does not import torch (tests/test_evaluate_plot_errors.py checks they agree).
EPISODE_COLUMNS = (
    "episode",
    "task_reward",
    "steps",
    "optimal_steps",
    "solved",
    "wall_s",
    "env_steps",
)
# episodes.csv of runs written before the env_steps column: plotted per episode only
LEGACY_EPISODE_COLUMNS = EPISODE_COLUMNS[:-1]
INTEGER_COLUMNS = ("episode", "task_reward", "steps", "optimal_steps", "solved", "env_steps")
SUMMARY_COLUMNS = (
    "final100_reward",
    "final100_steps",
    "final100_steps_ratio",
    "final100_solve_rate",
    "episodes_to_solve",
    "wall_s",
    "env_steps",
    "policy_params",
    "value_params",
    "options",
)
# summary.json's env steps at which the trailing 100 episodes were first all solved (and also
# at most TARGET_RATIO times the optimal steps); int, null (never) or absent (older runs)
ENV_STEP_TARGETS = {"solve": "env_steps_to_solve", "ratio": "env_steps_to_ratio"}
TRAILING = 100  # the window of the env-step figures, as of summary.json's final100_* figures
TARGET_RATIO = 1.5  # torchrl_hrl.experiment.summary.TARGET_RATIO
GRID_POINTS = 200  # env steps at which the seeds of a group are averaged
RUN_FILES = ("summary.json", "episodes.csv")
SWEEP_JSON = "sweep.json"  # torchrl_hrl/experiment/cli/sweep_jobs.py, SWEEP_JSON


class Task(tuple):
    """``(by_id, order, name, actions)`` of a run's env, from its family's ``table_key``
    (torchrl_hrl.envs.family.EnvConfig): sorts Key-Door-Treasure grids by size, then the envs
    named by their ids (``by_id``: the order is ``sys.maxsize``); a MiniGrid action subset
    (``env.actions``) is a task of its own."""

    @classmethod
    def of(cls, env: dict) -> Task:
        """The task of a saved ``config.env`` (any version's; :class:`BadRun` if it does not
        load)."""
        try:
            config = env_config_from_dict(env)
        except (TypeError, ValueError) as error:
            raise BadRun(f"summary.json's config.env does not load ({error})") from None
        order, name = config.table_key()
        actions = len(getattr(config, "actions", None) or [])
        return cls((order == sys.maxsize, order, name, actions))

    @property
    def name(self) -> str:
        """The grid column of the tables."""
        return self[2] + (f" ({self[3]} actions)" if self[3] else "")

    @property
    def stem(self) -> str:
        """The file stem of the figures."""
        return self[2] + (f"-{self[3]}actions" if self[3] else "")

    @property
    def title(self) -> str:
        return self.name if self[0] else f"Key-Door-Treasure {self.name}"


class BadRun(Exception):
    """A run directory (or a sweep's sweep.json) that cannot be read; the message says why, in
    one line."""


def fail(message: str):
    print(f"plot.py: error: {message}", file=sys.stderr)
    sys.exit(2)


def find_runs(paths: list[Path]) -> list[Path]:
    """Run directories under ``paths`` (a run itself, or any directory containing runs): every
    directory holding summary.json or episodes.csv, finished or not, each once, except those
    inside another run (its logger's ``logs/scalars/episodes.csv`` is not a run)."""
    runs = {}
    for path in paths:
        if not path.is_dir():
            what = "not a directory" if path.exists() else "no such directory"
            fail(f"{path}: {what} (allowed: a run directory or a directory of runs)")
        for name in RUN_FILES:
            for found in path.rglob(name):
                runs.setdefault(found.parent.resolve(), found.parent)
    runs = {key: run for key, run in runs.items() if not any(p in runs for p in key.parents)}
    if not runs:
        fail(f"no run (summary.json or episodes.csv) under {', '.join(map(str, paths))}")
    return sorted(runs.values())


def read_text(path: Path) -> str:
    data = path.read_bytes()
    if b"\x00" in data:
        line = data[: data.index(b"\x00")].count(b"\n") + 1
        raise BadRun(f"{path.name} has NUL bytes (line {line})")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as error:
        raise BadRun(f"{path.name} is not UTF-8 text (byte {error.start})") from None


def agent_label(config: dict) -> str:
    """The group of a run besides its task: the worker architecture of a hierarchy, the agent
    kind of a flat baseline (a summary without ``config.agent`` predates them: a hierarchy)."""
    agent = config.get("agent", {"kind": "hrl"})
    if not isinstance(agent, dict) or not isinstance(agent.get("kind"), str):
        raise BadRun("summary.json has no config.agent.kind")
    try:
        kind = agent_kind(agent["kind"])
    except ValueError as error:
        raise BadRun(f"summary.json's {error}") from None
    if not kind.uses_options:  # a flat baseline: its kind
        return agent["kind"]
    worker = config.get("worker")
    if not isinstance(worker, dict) or not isinstance(worker.get("architecture"), str):
        raise BadRun("summary.json has no config.worker.architecture")
    return worker["architecture"]


def load_summary(path: Path) -> dict:
    if not path.is_file():
        raise BadRun("no summary.json (the run has not finished)")
    try:
        summary = json.loads(read_text(path))
    except json.JSONDecodeError as error:
        raise BadRun(f"summary.json is not valid JSON ({error.msg}, line {error.lineno})") from None
    if not isinstance(summary, dict):
        raise BadRun("summary.json is not a JSON object")
    config = summary.get("config")
    config = config if isinstance(config, dict) else {}
    env = config.get("env")
    if not isinstance(env, dict):
        raise BadRun("summary.json has no config.env")
    Task.of(env)
    agent_label(config)
    for column in ("episodes", *SUMMARY_COLUMNS):
        value = summary.get(column)
        if column == "episodes_to_solve" and value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise BadRun(f"summary.json: {column} is not a number (found {value!r})")
    for column in ENV_STEP_TARGETS.values():
        value = summary.get(column)
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or value < 0
        ):
            raise BadRun(f"summary.json: {column} is not a whole number >= 0 or null ({value!r})")
    return summary


def load_episodes(path: Path) -> dict[str, np.ndarray]:
    """The columns of episodes.csv; every row must have the fields of its header (the current
    one, or the legacy one without env_steps), as numbers, episodes numbered 1, 2, 3, ...,
    env_steps never decreasing (a glued, cut or repeated row is refused, not plotted).

    A run without env steps has no ``env_steps`` entry: a legacy file, or one of a run resumed
    across the column's introduction, whose first rows have it blank."""
    if not path.is_file():
        raise BadRun("no episodes.csv")
    reader = csv.reader(io.StringIO(read_text(path), newline=""))
    header = next(reader, None)
    if header is None:
        raise BadRun("episodes.csv is empty (no header)")
    columns = tuple(header)
    if columns not in (EPISODE_COLUMNS, LEGACY_EPISODE_COLUMNS):
        raise BadRun(
            f"episodes.csv header is {','.join(header)!r}, expected {','.join(EPISODE_COLUMNS)!r} "
            f"(or the legacy {','.join(LEGACY_EPISODE_COLUMNS)!r})"
        )
    rows = []
    last_env_steps = None  # of the last row that has them
    for row in reader:
        where = f"episodes.csv line {reader.line_num}"
        if len(row) != len(columns):
            raise BadRun(f"{where}: {len(row)} fields, expected {len(columns)}")
        values = []
        for column, text in zip(columns, row):
            if column == "env_steps" and text == "" and last_env_steps is None:
                values.append(math.nan)  # a row from before the column, in a resumed run
                continue
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise BadRun(f"{where}: {column}={text!r} is not a number")
            if column in INTEGER_COLUMNS and (value < 0 or not value.is_integer()):
                raise BadRun(f"{where}: {column}={text!r} is not a whole number >= 0")
            if column == "env_steps":
                if last_env_steps is not None and value < last_env_steps:
                    raise BadRun(
                        f"{where}: env_steps={text!r} is below the previous row's "
                        f"{last_env_steps:.0f} (env steps never decrease)"
                    )
                last_env_steps = value
            values.append(value)
        if values[0] != len(rows) + 1:
            raise BadRun(
                f"{where}: episode {int(values[0])}, expected {len(rows) + 1} "
                "(episodes are numbered 1, 2, 3, ... without gaps or repeats)"
            )
        rows.append(values)
    if not rows:
        raise BadRun("episodes.csv has only the header (no finished episode)")
    table = np.array(rows)
    episodes = {column: table[:, i] for i, column in enumerate(columns)}
    if "env_steps" in episodes and np.isnan(episodes["env_steps"]).any():
        del episodes["env_steps"]
    return episodes


def load_run(run: Path) -> dict:
    """summary.json and episodes.csv of a finished run; :class:`BadRun` says what is wrong."""
    summary = load_summary(run / "summary.json")
    episodes = load_episodes(run / "episodes.csv")
    rows = len(episodes["episode"])
    if summary["episodes"] != rows:
        raise BadRun(
            f"summary.json counts {summary['episodes']} episodes but episodes.csv has {rows} "
            "(files of different runs, or a run resumed and stopped)"
        )
    return {
        "dir": run,
        "summary": summary,
        "episodes": episodes,
        "label": agent_label(summary["config"]),
    }


def save_figure(fig, ax, path: Path) -> Path:
    """The legend, the layout, the PNG written; the figure closed."""
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` episodes (shorter at the start)."""
    cumulative = np.cumsum(np.insert(values, 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    return (cumulative[1:] - cumulative[np.arange(len(values)) + 1 - counts]) / counts


def group_runs(runs: list[dict]) -> dict[tuple[Task, str], list[dict]]:
    """Runs by task and agent label: per task the hierarchies first, then the flat baselines."""
    groups = defaultdict(list)
    for run in runs:
        groups[(Task.of(run["summary"]["config"]["env"]), run["label"])].append(run)
    return dict(sorted(groups.items(), key=lambda item: (item[0][0], *label_order(item[0][1]))))


def label_order(label: str) -> tuple:
    kinds = agent_kinds()
    return (label in kinds and not kinds[label].uses_options, label)


def colours(groups) -> dict[str, str]:
    """One colour per agent label, the same in every figure."""
    labels = sorted({label for _, label in groups}, key=label_order)
    return {label: f"C{i}" for i, label in enumerate(labels)}


def seeds_label(agent: str, runs: list) -> str:
    return f"{agent} ({len(runs)} seed{'s' * (len(runs) != 1)})"


def plot_metric(groups, task: Task, metric: str, label: str, window: int, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    colour = colours(groups)
    optimal = []
    for (group_task, agent), runs in groups.items():
        if group_task != task:
            continue
        length = min(len(r["episodes"][metric]) for r in runs)
        curves = np.stack([smooth(r["episodes"][metric][:length], window) for r in runs])
        x = np.arange(1, length + 1)
        ax.plot(x, curves.mean(0), color=colour[agent], label=seeds_label(agent, runs))
        ax.fill_between(x, curves.min(0), curves.max(0), color=colour[agent], alpha=0.2)
        optimal += [smooth(r["episodes"]["optimal_steps"][:length], window) for r in runs]
    if metric == "steps" and optimal:  # per episode, over the runs that got that far
        padded = np.full((len(optimal), max(map(len, optimal))), np.nan)
        for row, curve in zip(padded, optimal):
            row[: len(curve)] = curve
        x = np.arange(1, padded.shape[1] + 1)
        ax.plot(x, np.nanmean(padded, 0), "k--", linewidth=1, label="optimal steps")
    if metric == "task_reward" and not task[0]:  # Key-Door-Treasure's maximum
        ax.axhline(3, color="k", linestyle="--", linewidth=1, label="maximum")
    ax.set_xlabel("episode")
    ax.set_ylabel(f"{label} ({window}-episode mean)")
    ax.set_title(task.title)
    if metric == "steps":
        ax.set_yscale("log")
    return save_figure(
        fig, ax, out / f"{'reward' if metric == 'task_reward' else 'steps'}_{task.stem}.png"
    )


def trailing(run: dict, metric: str) -> np.ndarray:
    """Per episode, the run's trailing-100 solve rate or mean steps ratio (optimal >= 1)."""
    episodes = run["episodes"]
    if metric == "solve":
        return smooth(episodes["solved"], TRAILING)
    return smooth(episodes["steps"] / np.maximum(episodes["optimal_steps"], 1), TRAILING)


def on_grid(env_steps: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The step function ``values`` (one per episode, set when it ended at ``env_steps``) at
    each point of ``grid``: the value of the last episode ended at or before it (NaN before the
    first)."""
    index = np.searchsorted(env_steps, grid, side="right") - 1
    return np.where(index >= 0, values[np.maximum(index, 0)], np.nan)


def env_step_curve(runs: list[dict], metric: str):
    """``(grid, mean, low, high)`` over the seeds of a group that have env steps: the mean of
    their curves on a common grid of env steps (0 to the shortest run's last episode) and its
    bootstrap interval; NaN where some seed has not finished an episode yet."""
    end = min(r["episodes"]["env_steps"][-1] for r in runs)
    grid = np.linspace(0, end, GRID_POINTS)
    curves = np.stack(
        [on_grid(r["episodes"]["env_steps"], trailing(r, metric), grid) for r in runs]
    )
    mean, low, high = (np.full(GRID_POINTS, np.nan) for _ in range(3))
    defined = np.isfinite(curves).all(0)
    if defined.any():
        mean[defined] = curves[:, defined].mean(0)
        low[defined], high[defined] = bootstrap_interval(curves[:, defined], np.mean)
    return grid, mean, low, high


def plot_env_steps(groups, task: Task, metric: str, out: Path) -> Path | None:
    """solve_<task>.png or ratio_<task>.png; None if no run of the task has env steps."""
    colour = colours(groups)
    drawn = {
        agent: with_steps
        for (group_task, agent), runs in groups.items()
        if group_task == task and (with_steps := [r for r in runs if "env_steps" in r["episodes"]])
    }
    if not drawn:
        return None
    fig, ax = plt.subplots(figsize=(7, 4))
    for agent, runs in drawn.items():
        grid, mean, low, high = env_step_curve(runs, metric)
        ax.plot(grid, mean, color=colour[agent], label=seeds_label(agent, runs))
        ax.fill_between(grid, low, high, color=colour[agent], alpha=0.2)
    target = 1.0 if metric == "solve" else TARGET_RATIO
    ax.axhline(target, color="k", linestyle="--", linewidth=1, label=f"target {target}")
    ax.set_xlabel("env steps")
    what = "solve rate" if metric == "solve" else "steps ratio (steps / optimal)"
    ax.set_ylabel(f"{what} ({TRAILING}-episode mean)")
    ax.set_title(f"{task.title}: mean over seeds, 95% bootstrap interval")
    if metric == "ratio":
        ax.set_yscale("log")
    return save_figure(fig, ax, out / f"{metric}_{task.stem}.png")


def env_steps_to(runs: list[dict], target: str) -> str:
    """A comparison cell: the median over the seeds that reached ``target`` of summary.json's
    env steps to it, its bootstrap interval, and how many seeds reached it; runs without the
    figure (older summaries, or no env steps in episodes.csv) are counted apart as n/a."""
    known = [
        r["summary"][ENV_STEP_TARGETS[target]]
        for r in runs
        if ENV_STEP_TARGETS[target] in r["summary"] and "env_steps" in r["episodes"]
    ]
    if not known:
        return "n/a"
    reached = [x for x in known if x is not None]
    unknown = f", {len(runs) - len(known)} n/a" if len(known) < len(runs) else ""
    count = f"({len(reached)}/{len(known)} reached{unknown})"
    if not reached:
        return f"never {count}"
    low, high = bootstrap_interval(reached, np.median)
    return f"{np.median(reached):.0f} [{low:.0f}, {high:.0f}] {count}"


def mean_interval(values: list[float], digits: int) -> str:
    low, high = bootstrap_interval(values, np.mean)
    return f"{np.mean(values):.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def comparison_table(groups) -> list[str]:
    """Per task and agent, over seeds: the env steps each agent needed, and where it ended."""
    lines = [
        "| grid | agent | seeds | env steps to solve: median [95% CI] | env steps to ratio "
        f"{TARGET_RATIO}: median [95% CI] | final-100 solve rate: mean [95% CI] | final-100 "
        "steps ratio: mean [95% CI] | wall s per run: mean [95% CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (task, agent), runs in groups.items():
        s = [run["summary"] for run in runs]
        lines.append(
            f"| {task.name} | {agent} | {len(s)} | {env_steps_to(runs, 'solve')} | "
            f"{env_steps_to(runs, 'ratio')} | "
            f"{mean_interval([x['final100_solve_rate'] for x in s], 2)} | "
            f"{mean_interval([x['final100_steps_ratio'] for x in s], 3)} | "
            f"{mean_interval([x['wall_s'] for x in s], 1)} |"
        )
    return lines


def total_wall(groups) -> str:
    """The runs' wall times summed; a batched group's runs share their group's wall time
    (``summary.json``'s ``seed_group``), which counts once per group."""
    runs = [run for runs in groups.values() for run in runs]
    alone = [run["summary"] for run in runs if not run["summary"].get("seed_group")]
    batched = {
        str(run["dir"].parent): run["summary"]["seed_group"]["group_wall_s"]
        for run in runs
        if run["summary"].get("seed_group")
    }
    wall = sum(summary["wall_s"] for summary in alone) + sum(batched.values())
    shared = f", {len(batched)} batched groups counted once each" if batched else ""
    return (
        f"wall time of the {len(runs)} runs read, summed{shared}: {wall:.1f} s "
        f"({wall / 3600:.2f} h)"
    )


def load_sweep(path: Path) -> dict:
    """A sweep.json: ``launcher`` and ``started`` (text), ``wall_s`` (a number >= 0)."""
    try:
        sweep = json.loads(read_text(path))
    except json.JSONDecodeError as error:
        raise BadRun(f"not valid JSON ({error.msg}, line {error.lineno})") from None
    if not isinstance(sweep, dict):
        raise BadRun("not a JSON object")
    for key in ("launcher", "started"):
        if not isinstance(sweep.get(key), str):
            raise BadRun(f"{key} is not text (found {sweep.get(key)!r})")
    wall = sweep.get("wall_s")
    if isinstance(wall, bool) or not isinstance(wall, (int, float)) or wall < 0:
        raise BadRun(f"wall_s is not a number >= 0 (found {wall!r})")
    return sweep


def sweep_walls(paths: list[Path], runs: list[dict]) -> list[str]:
    """A line per sweep.json under ``paths``: the sweep's wall time, against the summed wall
    times of its runs that were read (a broken sweep.json: one warning, no line)."""
    lines = []
    for path in sorted({found.resolve(): found for p in paths for found in p.rglob(SWEEP_JSON)}):
        try:
            sweep = load_sweep(path)
        except BadRun as error:
            print(f"plot.py: skipping {path}: {error}", file=sys.stderr)
            continue
        inside = [r for r in runs if path.parent in r["dir"].resolve().parents]
        summed = sum(r["summary"]["wall_s"] for r in inside)
        lines.append(
            f"sweep {path.parent.name} ({sweep['launcher']} launcher, started "
            f"{sweep['started']}): {sweep['wall_s']:.1f} s wall time for {len(inside)} runs "
            f"read, whose own wall times sum to {summed:.1f} s"
        )
    return lines


def group_table(groups) -> list[str]:
    """Per grid and agent, over seeds: what the targets of docs/RESULTS.md are about."""
    lines = [
        "| grid | agent | seeds | solve rate (min) | steps ratio (mean, max) | steps (mean)"
        " | episodes to solve (mean, max) | wall s (mean) | policy params (mean) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (task, agent), runs in groups.items():
        s = [run["summary"] for run in runs]
        to_solve = [x["episodes_to_solve"] for x in s]
        solved = [x for x in to_solve if x is not None]
        never = len(to_solve) - len(solved)
        to_solve_text = (f"{np.mean(solved):.0f}, {max(solved)}" if solved else "never") + (
            f" ({never} never)" if solved and never else ""
        )
        ratio = [x["final100_steps_ratio"] for x in s]
        lines.append(
            f"| {task.name} | {agent} | {len(s)} | "
            f"{min(x['final100_solve_rate'] for x in s):.2f} | "
            f"{np.mean(ratio):.3f}, {max(ratio):.3f} | "
            f"{np.mean([x['final100_steps'] for x in s]):.1f} | {to_solve_text} | "
            f"{np.mean([x['wall_s'] for x in s]):.1f} | "
            f"{np.mean([x['policy_params'] for x in s]):.0f} |"
        )
    return lines


def markdown_tables(groups, sweeps: list[str]) -> str:
    lines = [
        *comparison_table(groups),
        "",
        total_wall(groups),
        *(line for sweep in sweeps for line in ("", sweep)),
        "",
        *group_table(groups),
        "",
        "| run | " + " | ".join(SUMMARY_COLUMNS) + " |",
        "|---|" + "---|" * len(SUMMARY_COLUMNS),
    ]
    for runs in groups.values():
        for run in runs:
            s = run["summary"]
            lines.append(
                f"| {run['dir'].name} | " + " | ".join(str(s[c]) for c in SUMMARY_COLUMNS) + " |"
            )
    lines += [
        "",
        "| grid | agent | seeds | wall time per run (s), mean | min | max |",
        "|---|---|---|---|---|---|",
    ]
    for (task, agent), runs in groups.items():
        wall = np.array([r["summary"]["wall_s"] for r in runs])
        lines.append(
            f"| {task.name} | {agent} | {len(runs)} | {wall.mean():.1f} | "
            f"{wall.min():.1f} | {wall.max():.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = OneLineParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("paths", nargs="+", type=Path, help="run or sweep directories")
    parser.add_argument(
        "--out", type=Path, default=None, help="output directory (default: the first path)"
    )
    parser.add_argument(
        "--window",
        type=positive_int,
        default=10,
        help="smoothing window in episodes of the per-episode figures (1 or more)",
    )
    args = parser.parse_args()
    candidates = find_runs(args.paths)
    out = args.out or args.paths[0]
    if out.exists() and not out.is_dir():
        parser.error(f"--out {out}: not a directory")
    runs = []
    for run in candidates:
        try:
            runs.append(load_run(run))
        except BadRun as error:
            print(f"plot.py: skipping run {run}: {error}", file=sys.stderr)
    if not runs:
        fail(
            f"no complete run to plot under {', '.join(map(str, args.paths))} "
            f"({len(candidates)} skipped)"
        )
    out.mkdir(parents=True, exist_ok=True)  # the inputs are good: the output directory asked for
    groups = group_runs(runs)
    written = []
    for task in sorted({task for task, _ in groups}):
        written.append(
            plot_metric(groups, task, "task_reward", "total task reward", args.window, out)
        )
        written.append(plot_metric(groups, task, "steps", "steps per episode", args.window, out))
        for metric in ("solve", "ratio"):
            path = plot_env_steps(groups, task, metric, out)
            if path is None:
                print(f"no {metric}_{task.stem}.png: no run of {task.name} has env steps")
            else:
                written.append(path)
    table = markdown_tables(groups, sweep_walls(args.paths, runs))
    (out / "results.md").write_text(table)
    written.append(out / "results.md")
    print(table)
    print("wrote " + ", ".join(str(p) for p in written))


if __name__ == "__main__":
    leave_after(main)  # without the interpreter's second of clean-up
