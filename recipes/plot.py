"""Figures and tables of finished runs: the thesis's figures 4.2-4.5 and table 4.2.

    python recipes/plot.py runs/kdt8-separate-seed0
    python recipes/plot.py multirun/2026-12-12_14-00-00 --out docs/figures

Each argument is a run directory (holding summary.json and episodes.csv) or a directory of
them (a Hydra sweep). Runs are grouped by grid size and worker architecture; per group the
per-episode task reward and steps are averaged over seeds (shaded: min to max over seeds),
smoothed with a trailing mean, and the optimal steps are drawn for reference. Writes
reward_<N>x<N>.png, steps_<N>x<N>.png and results.md (per-run table, wall-time table).
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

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


def find_runs(paths: list[Path]) -> list[Path]:
    """Run directories under ``paths`` (a run itself, or any directory containing runs)."""
    runs = []
    for path in paths:
        if not path.exists():
            raise SystemExit(f"{path}: no such directory")
        runs += sorted({p.parent for p in path.rglob("summary.json")})
    if not runs:
        raise SystemExit(f"no summary.json under {', '.join(map(str, paths))}")
    return runs


def load_run(run: Path) -> dict:
    summary = json.loads((run / "summary.json").read_text())
    with open(run / "episodes.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    columns = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    return {"dir": run, "summary": summary, "episodes": columns}


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` episodes (shorter at the start)."""
    cumulative = np.cumsum(np.insert(values, 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    return (cumulative[1:] - cumulative[np.arange(len(values)) + 1 - counts]) / counts


def group_runs(runs: list[dict]) -> dict[tuple[int, str], list[dict]]:
    groups = defaultdict(list)
    for run in runs:
        config = run["summary"]["config"]
        groups[(config["env"]["size"], config["worker"]["architecture"])].append(run)
    return dict(sorted(groups.items()))


def plot_metric(groups, size: int, metric: str, label: str, window: int, out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    optimal = []
    for (group_size, architecture), runs in groups.items():
        if group_size != size:
            continue
        length = min(len(r["episodes"][metric]) for r in runs)
        curves = np.stack([smooth(r["episodes"][metric][:length], window) for r in runs])
        x = np.arange(1, length + 1)
        ax.plot(x, curves.mean(0), label=f"{architecture} ({len(runs)} seeds)")
        ax.fill_between(x, curves.min(0), curves.max(0), alpha=0.2)
        optimal += [smooth(r["episodes"]["optimal_steps"][:length], window) for r in runs]
    if metric == "steps" and optimal:
        ax.plot(np.mean(optimal, 0), "k--", linewidth=1, label="optimal steps")
    if metric == "task_reward":
        ax.axhline(3, color="k", linestyle="--", linewidth=1, label="maximum")
    ax.set_xlabel("episode")
    ax.set_ylabel(f"{label} ({window}-episode mean)")
    ax.set_title(f"Key-Door-Treasure {size}x{size}")
    if metric == "steps":
        ax.set_yscale("log")
    ax.legend()
    fig.tight_layout()
    path = out / f"{'reward' if metric == 'task_reward' else 'steps'}_{size}x{size}.png"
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
    for (size, architecture), runs in groups.items():
        s = [run["summary"] for run in runs]
        to_solve = [x["episodes_to_solve"] for x in s]
        solved = [x for x in to_solve if x is not None]
        never = len(to_solve) - len(solved)
        to_solve_text = (f"{np.mean(solved):.0f}, {max(solved)}" if solved else "never") + (
            f" ({never} never)" if solved and never else ""
        )
        ratio = [x["final100_steps_ratio"] for x in s]
        lines.append(
            f"| {size}x{size} | {architecture} | {len(s)} | "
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
    for (size, architecture), runs in groups.items():
        wall = np.array([r["summary"]["wall_s"] for r in runs])
        lines.append(
            f"| {size}x{size} | {architecture} | {len(runs)} | {wall.mean():.1f} | "
            f"{wall.min():.1f} | {wall.max():.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("paths", nargs="+", type=Path, help="run or sweep directories")
    parser.add_argument(
        "--out", type=Path, default=None, help="output directory (default: the first path)"
    )
    parser.add_argument("--window", type=int, default=10, help="smoothing window in episodes")
    args = parser.parse_args()
    out = args.out or args.paths[0]
    out.mkdir(parents=True, exist_ok=True)
    groups = group_runs([load_run(run) for run in find_runs(args.paths)])
    written = []
    for size in sorted({size for size, _ in groups}):
        written.append(
            plot_metric(groups, size, "task_reward", "total task reward", args.window, out)
        )
        written.append(plot_metric(groups, size, "steps", "steps per episode", args.window, out))
    table = markdown_tables(groups)
    (out / "results.md").write_text(table)
    written.append(out / "results.md")
    print(table)
    print("wrote " + ", ".join(str(p) for p in written))


if __name__ == "__main__":
    main()
