"""recipes/plot.py comparing agents by env steps: the hierarchy and the flat baselines of a task
in one solve_/ratio_ figure and one comparison table, legacy runs (no env_steps column) drawn
per episode only, and the bootstrap intervals on cases worked out by hand."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from recipe_modules import load_recipe, run_in_a_process

from torchrl_hrl.experiment.episodes import EPISODE_FIELDS


def import_plot():
    return load_recipe("plot")


plot = import_plot()


def write_run(
    run: Path,
    *,
    kind: str = "hrl",
    episodes: int = 120,
    legacy: bool = False,
    **figures,
) -> Path:
    """A finished run of ``kind`` as the trainer writes it: episode i takes 30 steps (optimal
    10) and is solved from episode 11 on; ``legacy``: episodes.csv without env_steps and a
    summary.json from before the flat agents (no config.agent, no env_steps_to_*)."""
    run.mkdir(parents=True)
    fields = EPISODE_FIELDS[:-1] if legacy else EPISODE_FIELDS
    with open(run / "episodes.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        for i in range(1, episodes + 1):
            writer.writerow(
                {
                    "episode": i,
                    "task_reward": 3 * (i > 10),
                    "steps": 30,
                    "optimal_steps": 10,
                    "solved": int(i > 10),
                    "wall_s": round(0.01 * i, 4),
                    "env_steps": 30 * i,
                }
            )
    config = {"env": {"size": 8}}
    if kind == "hrl":
        config["worker"] = {"architecture": figures.pop("architecture", "separate")}
    if not legacy:  # a flat run on an env-step budget, with no worker settings to rely on
        config |= {
            "agent": {"kind": kind},
            "episodes": None,
            "budget": {"env_steps": 30 * episodes},
        }
    summary = {
        "episodes": episodes,
        "env_steps": 30 * episodes,
        "wall_s": 2.0,
        "final100_reward": 3.0,
        "final100_steps": 30.0,
        "final100_steps_ratio": 3.0,
        "final100_solve_rate": 1.0,
        "episodes_to_solve": 30,
        "policy_params": 100,
        "value_params": 50,
        "options": 7 if kind == "hrl" else 0,
        **({} if legacy else {"env_steps_to_solve": 3300, "env_steps_to_ratio": None}),
        **figures,
        "config": config,
    }
    (run / "summary.json").write_text(json.dumps(summary))
    return run


def table_row(results: str, grid: str, agent: str) -> list[str]:
    """The cells of the comparison table's row of ``grid`` and ``agent`` (its first table)."""
    table = results.split("\n\n")[0].splitlines()
    assert table[0].startswith("| grid | agent | seeds | env steps to solve"), table[0]
    (row,) = [line for line in table if line.startswith(f"| {grid} | {agent} |")]
    return [cell.strip() for cell in row.strip("|").split("|")]


# ----------------------------------------------------------------------------- comparison
def test_a_hierarchy_and_a_flat_baseline_of_a_task_are_compared_in_one_figure_and_table(
    tmp_path: Path,
):
    sweep, out = tmp_path / "sweep", tmp_path / "plots"
    write_run(sweep / "hrl-0", env_steps_to_solve=1000, wall_s=10.0)
    write_run(sweep / "hrl-1", env_steps_to_solve=3000, env_steps_to_ratio=4000, wall_s=20.0)
    write_run(sweep / "ppo-0", kind="flat_ppo", episodes=150, final100_solve_rate=0.5)
    write_run(sweep / "ppo-1", kind="flat_ppo", env_steps_to_solve=None, final100_solve_rate=0.5)
    clock = {"launcher": "joblib", "started": "2026-12-16 12:00:00", "wall_s": 21.5}
    (sweep / "sweep.json").write_text(json.dumps(clock))
    result = run_in_a_process("plot.py", sweep, "--out", out)
    assert result.returncode == 0 and result.stderr == "", result.stderr[-2000:]
    assert sorted(p.name for p in out.iterdir()) == [
        "ratio_8x8.png",
        "results.md",
        "reward_8x8.png",
        "solve_8x8.png",
        "steps_8x8.png",
    ]
    results = (out / "results.md").read_text()
    # medians of the seeds that got there; the median of {1000, 3000} resampled is 1000, 2000
    # or 3000 with odds 1/4, 1/2, 1/4: the 95% bounds are 1000 and 3000
    assert table_row(results, "8x8", "separate") == [
        "8x8",
        "separate",
        "2",
        "2000 [1000, 3000] (2/2 reached)",
        "4000 [4000, 4000] (1/2 reached)",
        "1.00 [1.00, 1.00]",
        "3.000 [3.000, 3.000]",
        "15.0 [10.0, 20.0]",
    ]
    flat = table_row(results, "8x8", "flat_ppo")
    assert flat[2:6] == [
        "2",
        "3300 [3300, 3300] (1/2 reached)",
        "never (0/2 reached)",
        "0.50 [0.50, 0.50]",
    ]
    # before the tables there were, with the sweep's wall time: 10 + 20 + 2 + 2 s
    assert results.index("| grid | agent | seeds | env steps") < results.index(
        "| grid | agent | seeds | solve rate"
    )
    assert "wall time of the 4 runs read, summed: 34.0 s" in result.stdout
    assert (
        "sweep sweep (joblib launcher, started 2026-12-16 12:00:00): 21.5 s wall time for 4 runs "
        "read, whose own wall times sum to 34.0 s"
    ) in results
    assert "| 8x8 | flat_ppo | 2 | 0.50 |" in results  # the group table, by label too


def test_the_env_step_figure_draws_one_line_per_agent_with_its_seeds(tmp_path, monkeypatch):
    runs = [
        plot.load_run(write_run(tmp_path / "hrl-0")),
        plot.load_run(write_run(tmp_path / "hrl-1")),
        plot.load_run(write_run(tmp_path / "multihead", architecture="multihead")),
        plot.load_run(write_run(tmp_path / "legacy", legacy=True)),  # separate, per episode only
        plot.load_run(write_run(tmp_path / "sil", kind="flat_sil")),
    ]
    figures = []
    monkeypatch.setattr(plot.plt, "close", figures.append)
    groups = plot.group_runs(runs)
    assert list(groups) == [
        (plot.Task.of({"size": 8}), "multihead"),
        (plot.Task.of({"size": 8}), "separate"),
        (plot.Task.of({"size": 8}), "flat_sil"),
    ]
    path = plot.plot_env_steps(groups, plot.Task.of({"size": 8}), "ratio", tmp_path)
    assert path == tmp_path / "ratio_8x8.png"
    (ax,) = figures[0].axes
    assert ax.get_legend_handles_labels()[1] == [
        "multihead (1 seed)",
        "separate (2 seeds)",
        "flat_sil (1 seed)",
        "target 1.5",
    ]
    assert ax.get_xlabel() == "env steps" and ax.get_yscale() == "log"
    # separate: every episode 30 steps for 10 optimal, the first ending at env step 30
    x, y = ax.get_lines()[1].get_data()
    assert x[0] == 0 and x[-1] == 30 * 120
    assert np.isnan(y[x < 30]).all() and np.allclose(y[x >= 30], 3.0)


@pytest.mark.parametrize(
    ("content", "why"),
    [
        ("{", "not valid JSON"),
        ('{"launcher": "joblib", "started": "now", "wall_s": -1}', "wall_s is not a number >= 0"),
        ('{"started": "now", "wall_s": 3}', "launcher is not text"),
    ],
)
def test_a_broken_sweep_json_is_one_warning_and_the_runs_are_plotted(
    run_recipe, tmp_path: Path, content: str, why: str
):
    sweep, out = tmp_path / "sweep", tmp_path / "plots"
    write_run(sweep / "hrl-0")
    (sweep / "sweep.json").write_text(content)
    result = run_recipe("plot.py", sweep, "--out", out)
    assert result.returncode == 0, result.stderr[-2000:]
    (warning,) = result.stderr.splitlines()
    assert warning.startswith(f"plot.py: skipping {sweep / 'sweep.json'}: {why}")
    assert "wall time for" not in (out / "results.md").read_text()


# ----------------------------------------------------------------------------- legacy runs
def test_legacy_runs_are_plotted_per_episode_and_read_n_a_for_env_steps(run_recipe, tmp_path: Path):
    sweep, out = tmp_path / "sweep", tmp_path / "plots"
    write_run(sweep / "old-0", legacy=True)
    write_run(sweep / "old-1", legacy=True, architecture="multihead")
    write_run(sweep / "ppo", kind="flat_ppo")
    result = run_recipe("plot.py", sweep, "--out", out)
    assert result.returncode == 0 and result.stderr == "", result.stderr[-2000:]
    for figure in ("reward_8x8.png", "steps_8x8.png", "solve_8x8.png", "ratio_8x8.png"):
        assert (out / figure).stat().st_size > 0
    results = (out / "results.md").read_text()
    for agent in ("separate", "multihead"):
        assert table_row(results, "8x8", agent)[3:5] == ["n/a", "n/a"]
    assert table_row(results, "8x8", "flat_ppo")[3] == "3300 [3300, 3300] (1/1 reached)"
    assert "| 8x8 | multihead | 1 | 1.00 |" in results


def test_a_task_of_only_legacy_runs_has_no_env_step_figure(run_recipe, tmp_path: Path):
    write_run(tmp_path / "sweep" / "old", legacy=True)
    result = run_recipe("plot.py", tmp_path / "sweep", "--out", tmp_path / "plots")
    assert result.returncode == 0 and result.stderr == "", result.stderr[-2000:]
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == [
        "results.md",
        "reward_8x8.png",
        "steps_8x8.png",
    ]
    assert "no solve_8x8.png: no run of 8x8 has env steps" in result.stdout


def test_a_run_resumed_across_the_env_steps_column_counts_as_legacy(tmp_path: Path):
    # the trainer rewrites episodes.csv from its log: the rows from before have env_steps blank
    run = write_run(tmp_path / "resumed")
    lines = (run / "episodes.csv").read_text().splitlines(keepends=True)
    lines[1:4] = [line.rsplit(",", 1)[0] + ",\r\n" for line in lines[1:4]]
    (run / "episodes.csv").write_text("".join(lines), newline="")
    assert "env_steps" not in plot.load_run(run)["episodes"]
    lines[5] = lines[5].rsplit(",", 1)[0] + ",\r\n"  # a blank after numbers is a broken row
    (run / "episodes.csv").write_text("".join(lines), newline="")
    with pytest.raises(plot.BadRun, match=r"^episodes.csv line 6: env_steps='' is not a number$"):
        plot.load_run(run)


# ----------------------------------------------------------------------------- broken runs
def test_env_steps_that_decrease_are_refused_in_one_line_naming_it(run_recipe, tmp_path: Path):
    sweep, out = tmp_path / "sweep", tmp_path / "plots"
    write_run(sweep / "good")
    bad = write_run(sweep / "bad")
    lines = (bad / "episodes.csv").read_text().splitlines(keepends=True)
    lines[4] = "4,0,30,10,0,0.04,60\r\n"  # episode 3 ended at env step 90
    (bad / "episodes.csv").write_text("".join(lines), newline="")
    result = run_recipe("plot.py", sweep, "--out", out)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stderr.splitlines() == [
        f"plot.py: skipping run {bad}: episodes.csv line 5: env_steps='60' is below the "
        "previous row's 90 (env steps never decrease)"
    ]
    assert "| good |" in (out / "results.md").read_text()
    assert "| bad |" not in (out / "results.md").read_text()


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        ({"env_steps_to_solve": -1}, "env_steps_to_solve is not a whole number >= 0 or null"),
        ({"env_steps_to_ratio": 1.5}, "env_steps_to_ratio is not a whole number >= 0 or null"),
        ({"env_steps_to_solve": True}, "env_steps_to_solve is not a whole number >= 0 or null"),
        ({"config": {"env": {"size": 8}, "agent": {"kind": 3}}}, "no config.agent.kind"),
        ({"config": {"env": {"size": 8}}}, "no config.worker.architecture"),  # a hierarchy
    ],
)
def test_a_summary_with_bad_agent_figures_is_refused(tmp_path: Path, change: dict, reason: str):
    run = write_run(tmp_path / "run")
    summary = json.loads((run / "summary.json").read_text())
    (run / "summary.json").write_text(json.dumps({**summary, **change}))
    with pytest.raises(plot.BadRun, match=reason):
        plot.load_run(run)


# ----------------------------------------------------------------------------- statistics
def test_bootstrap_interval_golden_values():
    # one value, or all equal: every resample is the same, the interval is a point
    assert plot.bootstrap_interval([7.0], np.mean) == (7.0, 7.0)
    assert plot.bootstrap_interval([2.0, 2.0, 2.0, 2.0], np.median) == (2.0, 2.0)
    # [0, 10]: the mean of a resample is 0, 5 or 10 with odds 1/4, 1/2, 1/4, so the 2.5th and
    # 97.5th percentiles are 0 and 10; the 30th and 70th (level 0.4) both fall on 5
    assert plot.bootstrap_interval([0.0, 10.0], np.mean) == (0.0, 10.0)
    assert plot.bootstrap_interval([0.0, 10.0], np.mean, level=0.4) == (5.0, 5.0)
    # [0, 10, 10]: a resample is all 0s with odds 1/27 (3.7%, between 2.5% and 5%), one 10 with
    # 6/27, all 10s with 8/27: the 95% interval starts at 0, the 90% one at 10/3
    assert plot.bootstrap_interval([0.0, 10.0, 10.0], np.mean) == (0.0, 10.0)
    low, high = plot.bootstrap_interval([0.0, 10.0, 10.0], np.mean, level=0.9)
    assert (low, high) == (pytest.approx(10 / 3), 10.0)


def test_bootstrap_interval_is_seeded_and_per_column_for_curves():
    values = np.array([0.1, 0.4, 0.5, 0.9, 1.0])
    first = plot.bootstrap_interval(values, np.mean, seed=3)
    assert plot.bootstrap_interval(values, np.mean, seed=3) == first
    assert first[0] < values.mean() < first[1]
    # a curve per seed: each column's interval is that of the column alone (same resamples)
    curves = np.stack([values, 2 * values, np.full(5, 0.5)], axis=1)
    low, high = plot.bootstrap_interval(curves, np.mean, seed=3, resamples=3000)
    for column in range(3):
        alone = plot.bootstrap_interval(curves[:, column], np.mean, seed=3, resamples=3000)
        assert (low[column], high[column]) == pytest.approx(alone)
    assert low[2] == high[2] == pytest.approx(0.5)


def test_curves_are_step_functions_of_env_steps_averaged_on_a_common_grid(tmp_path: Path):
    # two episodes ending at env step 20: the grid point 20 takes the later one
    assert np.array_equal(
        plot.on_grid(
            np.array([10, 20, 20, 30]), np.array([1.0, 2, 3, 4]), np.array([0, 10, 15, 20, 35])
        ),
        [np.nan, 1, 1, 3, 4],
        equal_nan=True,
    )
    # seed a solves episodes 1 and 2 (ending at 10, 20), seed b episode 2 only (at 5, 30): on
    # 0..20 (a's end) their solve rates are undefined before 10, then 1 and 0: mean 0.5, and
    # the mean of {1, 0} resampled is 0, 0.5 or 1 (bounds 0 and 1)
    runs = [
        {"episodes": {"env_steps": np.array([10.0, 20]), "solved": np.array([1.0, 1])}},
        {"episodes": {"env_steps": np.array([5.0, 30]), "solved": np.array([0.0, 1])}},
    ]
    grid, mean, low, high = plot.env_step_curve(runs, "solve")
    assert grid[0] == 0 and grid[-1] == 20 and len(grid) == plot.GRID_POINTS
    defined = grid >= 10
    assert np.isnan(mean[~defined]).all() and np.isnan(low[~defined]).all()
    assert np.allclose(mean[defined], 0.5)
    assert np.allclose(low[defined], 0.0) and np.allclose(high[defined], 1.0)
