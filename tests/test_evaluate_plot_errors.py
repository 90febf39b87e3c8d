"""Bad input to recipes/evaluate.py and recipes/plot.py: one line on stderr naming the file or
argument, exit code 2, nothing written; a sweep's broken runs are skipped one warning each."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from recipe_modules import Finished, load_recipe, run_in_a_process

from torchrl_hrl.experiment.episodes import EPISODE_FIELDS
from torchrl_hrl.experiment.summary import TARGET_RATIO


def tree(root: Path) -> set[Path]:
    return set(root.rglob("*"))


def one_line_error(result: Finished, *names: object) -> str:
    """The single stderr line of a refused command, which must name every one of ``names``."""
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr[-2000:]
    for name in names:
        assert str(name) in lines[0]
    return lines[0]


@pytest.mark.parametrize("script", ["evaluate.py", "plot.py"])
def test_a_refusal_exits_2_from_a_fresh_interpreter(tmp_path: Path, script: str):
    missing = tmp_path / "missing"
    line = one_line_error(run_in_a_process(script, missing), missing)
    assert "no such directory" in line
    assert tree(tmp_path) == set()


# ----------------------------------------------------------------------------- evaluate.py
@pytest.mark.parametrize("content", [None, b"\x00 truncated"], ids=["missing", "corrupt"])
def test_evaluate_refuses_a_missing_or_corrupt_checkpoint(
    run_recipe, tmp_path: Path, content: bytes | None
):
    run = tmp_path / "run"
    run.mkdir()
    if content is not None:
        (run / "checkpoint.pt").write_bytes(content)
    before = tree(tmp_path)
    result = run_recipe("evaluate.py", run, "--gif", tmp_path / "rollout.gif")
    line = one_line_error(result, run / "checkpoint.pt")
    assert line.startswith("checkpoint error: ")
    assert tree(tmp_path) == before


@pytest.mark.parametrize("episodes", ["0", "-3", "two"])
def test_evaluate_refuses_fewer_than_one_episode(run_recipe, tmp_path: Path, episodes: str):
    (tmp_path / "checkpoint.pt").write_bytes(b"never read")
    before = tree(tmp_path)
    result = run_recipe("evaluate.py", tmp_path, "--episodes", episodes)
    line = one_line_error(result, "--episodes", episodes)
    assert "1 or more" in line
    assert tree(tmp_path) == before


@pytest.mark.parametrize(
    ("option", "name", "reason"),
    [
        ("--gif", "missing/rollout.gif", "does not exist"),
        ("--png", "missing/deeper/strip.png", "does not exist"),
        ("--gif", "rollout.png", "must end in .gif"),
        ("--png", ".", "must end in .png"),
    ],
)
def test_evaluate_refuses_an_output_it_cannot_write(
    run_recipe, tmp_path: Path, option: str, name: str, reason: str
):
    (tmp_path / "checkpoint.pt").write_bytes(b"never read")
    before = tree(tmp_path)
    target = tmp_path / name
    line = one_line_error(run_recipe("evaluate.py", tmp_path, option, target), option, target)
    assert reason in line
    assert tree(tmp_path) == before  # no directory made for it


# ----------------------------------------------------------------------------- plot.py
def test_plot_reads_the_columns_the_trainer_writes():
    plot = load_recipe("plot")
    assert plot.EPISODE_COLUMNS == EPISODE_FIELDS
    # the reference lines of the env-step figures are the summary's targets
    assert plot.TARGET_RATIO == TARGET_RATIO


def episode_rows(count: int) -> list[dict]:
    """Episode i takes 40 - i steps, one grid: it ends at env step 40 + 39 + ... + (40 - i)."""
    return [
        {
            "episode": i,
            "task_reward": i % 4,
            "steps": 40 - i,
            "optimal_steps": 12,
            "solved": int(i % 4 == 3),
            "wall_s": round(0.1 * i, 4),
            "env_steps": sum(40 - j for j in range(1, i + 1)),
        }
        for i in range(1, count + 1)
    ]


def write_run(
    run: Path,
    count: int = 12,
    *,
    summary: bool = True,
    episodes: bool = True,
    env: dict | None = None,
) -> Path:
    """summary.json and episodes.csv as a finished training run writes them."""
    run.mkdir(parents=True)
    if episodes:
        with open(run / "episodes.csv", "w", newline="") as handle:
            writer = csv.DictWriter(handle, fieldnames=EPISODE_FIELDS)
            writer.writeheader()
            writer.writerows(episode_rows(count))
    if summary:
        figures = {
            "episodes": count,
            "env_steps": 30 * count,
            "wall_s": 1.5,
            "final100_reward": 1.5,
            "final100_steps": 33.5,
            "final100_steps_ratio": 2.8,
            "final100_solve_rate": 0.25,
            "episodes_to_solve": None,
            "policy_params": 100,
            "value_params": 50,
            "options": 7,
        }
        config = {"env": env or {"size": 8}, "worker": {"architecture": "separate"}}
        (run / "summary.json").write_text(json.dumps({**figures, "config": config}))
    return run


def rewrite_csv(run: Path, edit) -> None:
    path = run / "episodes.csv"
    path.write_bytes(edit(path.read_bytes()))


def replace_line(number: int, new: bytes):
    def edit(data: bytes) -> bytes:
        lines = data.split(b"\r\n")
        lines[number - 1] = new
        return b"\r\n".join(lines)

    return edit


# each kind of broken run: how to break a good one, and the reason the warning gives
BROKEN = {
    "unfinished": (lambda run: (run / "summary.json").unlink(), "no summary.json"),
    "no-episodes": (lambda run: (run / "episodes.csv").unlink(), "no episodes.csv"),
    "header-only": (
        lambda run: rewrite_csv(run, lambda data: data.split(b"\r\n")[0] + b"\r\n"),
        "only the header",
    ),
    "empty-csv": (lambda run: rewrite_csv(run, lambda data: b""), "episodes.csv is empty"),
    "nul-bytes": (
        lambda run: rewrite_csv(run, lambda data: data[:60] + b"\x00" * 40 + data[60:]),
        "NUL bytes",
    ),
    "glued-rows": (
        lambda run: rewrite_csv(run, replace_line(4, b"3,3,37,12,1,0.3,1144,0,36,12,0,0.4,150")),
        "line 4: 13 fields",
    ),
    "short-row": (lambda run: rewrite_csv(run, replace_line(5, b"4,0,36")), "line 5: 3 fields"),
    "non-numeric": (
        lambda run: rewrite_csv(run, replace_line(3, b"2,2,x38,12,0,0.2,77")),
        "line 3: steps='x38' is not a number",
    ),
    "repeated-episode": (
        lambda run: rewrite_csv(run, replace_line(3, b"1,2,38,12,0,0.2,77")),
        "line 3: episode 1, expected 2",
    ),
    "fractional-env-steps": (
        lambda run: rewrite_csv(run, replace_line(3, b"2,2,38,12,0,0.2,77.5")),
        "line 3: env_steps='77.5' is not a whole number >= 0",
    ),
    "decreasing-env-steps": (
        lambda run: rewrite_csv(run, replace_line(4, b"3,3,37,12,1,0.3,70")),
        "line 4: env_steps='70' is below the previous row's 77",
    ),
    "other-header": (
        lambda run: rewrite_csv(run, replace_line(1, b"episode,reward,steps,optimal,solved,wall")),
        "episodes.csv header",
    ),
    "cut-summary": (
        lambda run: (run / "summary.json").write_text('{"episodes": 12, "conf'),
        "summary.json is not valid JSON",
    ),
    "other-run-summary": (
        lambda run: rewrite_csv(run, lambda data: data.rsplit(b"\r\n", 3)[0] + b"\r\n"),
        "summary.json counts 12 episodes but episodes.csv has 10",
    ),
}


def test_plot_skips_each_broken_run_of_a_sweep_and_plots_the_rest(run_recipe, tmp_path: Path):
    sweep, out = tmp_path / "sweep", tmp_path / "plots"
    write_run(sweep / "good")
    for name, (breaking, _) in BROKEN.items():
        breaking(write_run(sweep / name))
    result = run_recipe("plot.py", sweep, "--out", out)
    assert result.returncode == 0, result.stderr[-2000:]
    warnings = result.stderr.strip().splitlines()
    assert len(warnings) == len(BROKEN), result.stderr
    for name, (_, reason) in BROKEN.items():
        line = next(w for w in warnings if f"{sweep / name}:" in w)
        assert line.startswith("plot.py: skipping run ") and reason in line, line
    for figure in ("reward_8x8.png", "steps_8x8.png", "results.md"):
        assert (out / figure).stat().st_size > 0
    results = (out / "results.md").read_text()
    assert "| 8x8 | separate | 1 |" in results and "| good |" in results


def test_plot_groups_runs_by_task_minigrid_ids_and_action_subsets_apart(run_recipe, tmp_path: Path):
    sweep, out = tmp_path / "sweep", tmp_path / "plots"
    doorkey = {"name": "minigrid", "id": "MiniGrid-DoorKey-8x8-v0", "size": 8}
    write_run(sweep / "kdt")
    write_run(sweep / "all-actions", env=doorkey)
    actions = ["left", "right", "forward", "pickup", "toggle"]
    write_run(sweep / "five-actions", env={**doorkey, "actions": actions})
    result = run_recipe("plot.py", sweep, "--out", out)
    assert result.returncode == 0, result.stderr[-2000:]
    for stem in ("8x8", "MiniGrid-DoorKey-8x8-v0", "MiniGrid-DoorKey-8x8-v0-5actions"):
        assert (out / f"steps_{stem}.png").stat().st_size > 0
    groups = [line.split(" | ")[0] for line in (out / "results.md").read_text().splitlines()]
    assert groups[2:5] == [
        "| 8x8",
        "| MiniGrid-DoorKey-8x8-v0",
        "| MiniGrid-DoorKey-8x8-v0 (5 actions)",
    ]


def test_plot_does_not_take_a_runs_logger_files_for_runs(run_recipe, tmp_path: Path):
    run = write_run(tmp_path / "sweep" / "run")
    (run / "logs" / "scalars").mkdir(parents=True)
    (run / "logs" / "scalars" / "episodes.csv").write_text("step,episodes\n1,1\n")
    result = run_recipe("plot.py", tmp_path / "sweep", "--out", tmp_path / "plots")
    assert result.returncode == 0 and result.stderr == "", result.stderr


def test_plot_of_only_broken_runs_stops_without_writing(run_recipe, tmp_path: Path):
    sweep, out = tmp_path / "sweep", tmp_path / "plots"
    BROKEN["header-only"][0](write_run(sweep / "killed"))
    before = tree(tmp_path)
    result = run_recipe("plot.py", sweep, "--out", out)
    assert result.returncode == 2
    warning, error = result.stderr.strip().splitlines()
    assert str(sweep / "killed") in warning and "only the header" in warning
    assert error.startswith("plot.py: error: no complete run") and str(sweep) in error
    assert tree(tmp_path) == before


def test_plot_refuses_a_missing_path_and_creates_nothing(run_recipe, tmp_path: Path):
    write_run(tmp_path / "good")
    missing = tmp_path / "no-sweep"
    result = run_recipe("plot.py", tmp_path / "good", missing, "--out", tmp_path / "plots")
    assert "no such directory" in one_line_error(result, missing)
    assert not missing.exists() and not (tmp_path / "plots").exists()
    one_line_error(run_recipe("plot.py", missing), missing)
    assert not missing.exists()


@pytest.mark.parametrize("window", ["0", "-1"])
def test_plot_refuses_a_window_below_one(run_recipe, tmp_path: Path, window: str):
    write_run(tmp_path / "good")
    result = run_recipe("plot.py", tmp_path, "--window", window, "--out", tmp_path / "plots")
    assert "1 or more" in one_line_error(result, "--window", window)
    assert not (tmp_path / "plots").exists()
