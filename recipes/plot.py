"""Figures and tables of finished runs: the thesis's figures 4.2-4.5 and table 4.2.

    python recipes/plot.py runs/kdt8-separate-seed0
    python recipes/plot.py multirun/2026-12-12_14-00-00 --out docs/figures

Each argument is a run directory (holding summary.json and episodes.csv) or a directory of
them (a Hydra sweep). Runs are grouped by task (the Key-Door-Treasure grid size, or the
MiniGrid env id) and worker architecture; per group the per-episode task reward and steps are
averaged over seeds (shaded: min to max over seeds), smoothed with a trailing mean, and the
optimal steps are drawn for reference. Writes reward_<task>.png, steps_<task>.png (<task>:
<N>x<N>, or the MiniGrid id and the size of an action subset) and results.md (per-run table,
wall-time table).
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

sys.path.insert(0, str(Path(__file__).parent))
from arguments import OneLineParser, positive_int  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

# The columns of episodes.csv: torchrl_hrl.trainers.episodes.EPISODE_FIELDS, written out here so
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
RUN_FILES = ("summary.json", "episodes.csv")


class Task(tuple):
    """``(is_minigrid, size, id, actions)`` of a run's env: sorts Key-Door-Treasure grids by
    size, then MiniGrid ids; a MiniGrid action subset (``env.actions``) is a task of its own."""

    @classmethod
    def of(cls, env: dict) -> Task:
        if env.get("name", "kdt") == "minigrid":
            return cls((True, 0, env["id"], len(env.get("actions") or [])))
        return cls((False, env["size"], f"{env['size']}x{env['size']}", 0))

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
    """A run directory that cannot be plotted; the message says why, in one line."""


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
    env, worker = config.get("env"), config.get("worker")
    if not isinstance(env, dict) or not isinstance(env.get("size"), int):
        raise BadRun("summary.json has no integer config.env.size")
    if env.get("name", "kdt") == "minigrid" and not isinstance(env.get("id"), str):
        raise BadRun("summary.json has no config.env.id for its MiniGrid env")
    if not isinstance(worker, dict) or not isinstance(worker.get("architecture"), str):
        raise BadRun("summary.json has no config.worker.architecture")
    for column in ("episodes", *SUMMARY_COLUMNS):
        value = summary.get(column)
        if column == "episodes_to_solve" and value is None:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise BadRun(f"summary.json: {column} is not a number (found {value!r})")
    return summary


def load_episodes(path: Path) -> dict[str, np.ndarray]:
    """The columns of episodes.csv; every row must have the six fields, as numbers, episodes
    numbered 1, 2, 3, ... (a glued, cut or repeated row is refused, not plotted)."""
    if not path.is_file():
        raise BadRun("no episodes.csv")
    reader = csv.reader(io.StringIO(read_text(path), newline=""))
    header = next(reader, None)
    if header is None:
        raise BadRun("episodes.csv is empty (no header)")
    if tuple(header) != EPISODE_COLUMNS:
        raise BadRun(
            f"episodes.csv header is {','.join(header)!r}, expected {','.join(EPISODE_COLUMNS)!r}"
        )
    rows = []
    for row in reader:
        where = f"episodes.csv line {reader.line_num}"
        if len(row) != len(EPISODE_COLUMNS):
            raise BadRun(f"{where}: {len(row)} fields, expected {len(EPISODE_COLUMNS)}")
        values = []
        for column, text in zip(EPISODE_COLUMNS, row):
            try:
                value = float(text)
            except ValueError:
                value = math.nan
            if not math.isfinite(value):
                raise BadRun(f"{where}: {column}={text!r} is not a number")
            if column in INTEGER_COLUMNS and (value < 0 or not value.is_integer()):
                raise BadRun(f"{where}: {column}={text!r} is not a whole number >= 0")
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
    return {column: table[:, i] for i, column in enumerate(EPISODE_COLUMNS)}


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
    return {"dir": run, "summary": summary, "episodes": episodes}


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` episodes (shorter at the start)."""
    cumulative = np.cumsum(np.insert(values, 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    return (cumulative[1:] - cumulative[np.arange(len(values)) + 1 - counts]) / counts


def group_runs(runs: list[dict]) -> dict[tuple[Task, str], list[dict]]:
    groups = defaultdict(list)
    for run in runs:
        config = run["summary"]["config"]
        groups[(Task.of(config["env"]), config["worker"]["architecture"])].append(run)
    return dict(sorted(groups.items()))


def plot_metric(groups, task: Task, metric: str, label: str, window: int, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    optimal = []
    for (group_task, architecture), runs in groups.items():
        if group_task != task:
            continue
        length = min(len(r["episodes"][metric]) for r in runs)
        curves = np.stack([smooth(r["episodes"][metric][:length], window) for r in runs])
        x = np.arange(1, length + 1)
        ax.plot(x, curves.mean(0), label=f"{architecture} ({len(runs)} seeds)")
        ax.fill_between(x, curves.min(0), curves.max(0), alpha=0.2)
        optimal += [smooth(r["episodes"]["optimal_steps"][:length], window) for r in runs]
    if metric == "steps" and optimal:
        ax.plot(np.mean(optimal, 0), "k--", linewidth=1, label="optimal steps")
    if metric == "task_reward" and not task[0]:  # Key-Door-Treasure's maximum
        ax.axhline(3, color="k", linestyle="--", linewidth=1, label="maximum")
    ax.set_xlabel("episode")
    ax.set_ylabel(f"{label} ({window}-episode mean)")
    ax.set_title(task.title)
    if metric == "steps":
        ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    path = out / f"{'reward' if metric == 'task_reward' else 'steps'}_{task.stem}.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def group_table(groups) -> list[str]:
    """Per grid and architecture, over seeds: what the targets of docs/RESULTS.md are about."""
    lines = [
        "| grid | architecture | seeds | solve rate (min) | steps ratio (mean, max) | steps (mean)"
        " | episodes to solve (mean, max) | wall s (mean) | policy params (mean) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (task, architecture), runs in groups.items():
        s = [run["summary"] for run in runs]
        to_solve = [x["episodes_to_solve"] for x in s]
        solved = [x for x in to_solve if x is not None]
        never = len(to_solve) - len(solved)
        to_solve_text = (f"{np.mean(solved):.0f}, {max(solved)}" if solved else "never") + (
            f" ({never} never)" if solved and never else ""
        )
        ratio = [x["final100_steps_ratio"] for x in s]
        lines.append(
            f"| {task.name} | {architecture} | {len(s)} | "
            f"{min(x['final100_solve_rate'] for x in s):.2f} | "
            f"{np.mean(ratio):.3f}, {max(ratio):.3f} | "
            f"{np.mean([x['final100_steps'] for x in s]):.1f} | {to_solve_text} | "
            f"{np.mean([x['wall_s'] for x in s]):.1f} | "
            f"{np.mean([x['policy_params'] for x in s]):.0f} |"
        )
    return lines


def markdown_tables(groups) -> str:
    lines = [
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
        "| grid | architecture | seeds | wall time per run (s), mean | min | max |",
        "|---|---|---|---|---|---|",
    ]
    for (task, architecture), runs in groups.items():
        wall = np.array([r["summary"]["wall_s"] for r in runs])
        lines.append(
            f"| {task.name} | {architecture} | {len(runs)} | {wall.mean():.1f} | "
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
        "--window", type=positive_int, default=10, help="smoothing window in episodes (1 or more)"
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
    table = markdown_tables(groups)
    (out / "results.md").write_text(table)
    written.append(out / "results.md")
    print(table)
    print("wrote " + ", ".join(str(p) for p in written))


if __name__ == "__main__":
    main()
