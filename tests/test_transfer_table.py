"""recipes/transfer_table.py: medians of transfer and scratch over worlds, and refusals."""

from __future__ import annotations

import json
from pathlib import Path

from recipe_modules import load_recipe, run_in_a_process

KDT8 = {"name": "kdt", "size": 8, "id": "MiniGrid-DoorKey-8x8-v0", "num_envs": 16}


def write_world(
    path: Path,
    seed: int,
    transfer: int | None,
    scratch: int | None,
    env: dict = KDT8,
    manager: dict | None = None,
    switches: dict | None = None,
    floor: int | None = None,
) -> None:
    figures = {"env_steps_to_solve": None, "env_steps_to_reward90": None}

    def run(steps: int | None) -> dict:
        episodes = None if steps is None else steps // 100
        return {**figures, "env_steps_to_solve": steps, "episodes_to_solve": episodes}

    data = {
        "config": {
            "env": env,
            "worker": {"architecture": "separate"},
            "manager": {} if manager is None else manager,  # {}: from before manager.exploration
            "seed": seed,
        },
        # {}: a run from before every switch existed; None: today's defaults
        "switches": {"keep_navigation": True} if switches is None else switches,
        "tasks": {
            "0": {"transfer": run(100), "scratch": run(100)},
            "1": {"transfer": {**run(transfer), "env_steps_floor": floor}, "scratch": run(scratch)},
        },
    }
    path.mkdir(parents=True)
    (path / "transfer.json").write_text(json.dumps(data))


def table_rows(path: Path, figure: str = "env_steps_to_solve") -> list[list[str]]:
    """The cells of the table's rows of ``figure`` for the runs under ``path``, made in this
    process (the command line is run in the tests below)."""
    recipe = load_recipe("transfer_table")
    text = recipe.table(recipe.load([path]), (figure,))
    rows = [line for line in text.splitlines() if f"| {figure} |" in line]
    return [[c.strip() for c in row.strip("|").split("|")] for row in rows]


def test_the_table_gives_medians_over_worlds_and_the_per_world_speed_up(run_recipe, tmp_path: Path):
    write_world(tmp_path / "w0", 0, transfer=1000, scratch=3000)
    write_world(tmp_path / "w1", 1, transfer=2000, scratch=2000)
    write_world(tmp_path / "w2", 2, transfer=None, scratch=4000)
    result = run_in_a_process("transfer_table.py", tmp_path)
    assert result.returncode == 0, result.stderr
    (row,) = [line for line in result.stdout.splitlines() if "env_steps_to_solve" in line]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[:7] == ["8x8", "separate", "epsilon", "16", "default", "1", "env_steps_to_solve"]
    assert cells[7].startswith("1,500 [") and cells[7].endswith("(2/3)")
    assert cells[8].startswith("3,000 [") and cells[8].endswith("(3/3)")
    # speed-ups 3.0 and 1.0; the world transfer never solved is left out
    assert cells[9] == "2.00 (worst 1.00, 2 worlds)"
    episodes = run_recipe("transfer_table.py", tmp_path, "--figures", "episodes_to_solve")
    assert episodes.returncode == 0, episodes.stderr
    rows = [line for line in episodes.stdout.splitlines() if line.startswith("| 8x8")]
    (row,) = rows
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[6] == "episodes_to_solve" and cells[7].startswith("15 [")
    assert cells[9] == "2.00 (worst 1.00, 2 worlds)"


def test_explorations_and_batch_sizes_are_groups_of_their_own(tmp_path: Path):
    write_world(tmp_path / "eps", 0, transfer=1000, scratch=3000)
    write_world(tmp_path / "count", 0, transfer=500, scratch=3000, manager={"exploration": "count"})
    write_world(tmp_path / "four", 0, transfer=900, scratch=900, env={**KDT8, "num_envs": 4})
    groups = table_rows(tmp_path)
    assert [(g[2], g[3], g[9]) for g in groups] == [
        ("count", "16", "6.00 (worst 6.00, 1 worlds)"),
        ("epsilon", "4", "1.00 (worst 1.00, 1 worlds)"),
        ("epsilon", "16", "3.00 (worst 3.00, 1 worlds)"),
    ]


def test_switches_off_their_defaults_are_groups_of_their_own(tmp_path: Path):
    write_world(tmp_path / "default", 0, transfer=1000, scratch=3000)
    write_world(tmp_path / "before", 0, transfer=3000, scratch=3000, switches={})
    ablation = {"keep_navigation": True, "keep_buffer": False, "env_ids": ["a", "b"]}
    write_world(tmp_path / "ablation", 0, transfer=1500, scratch=3000, switches=ablation)
    groups = table_rows(tmp_path)
    # a run from before keep_navigation existed made every option dormant: it is named so;
    # the task lists (env_ids, maps) name tasks, not switches
    assert [(g[4], g[9]) for g in groups] == [
        ("default", "3.00 (worst 3.00, 1 worlds)"),
        ("keep_buffer=false", "2.00 (worst 2.00, 1 worlds)"),
        ("keep_navigation=false", "1.00 (worst 1.00, 1 worlds)"),
    ]


def test_a_minigrid_world_is_its_own_group_named_by_its_id(tmp_path: Path):
    write_world(tmp_path / "kdt", 0, transfer=1000, scratch=3000)
    four_rooms = {"name": "minigrid", "size": 8, "id": "MiniGrid-FourRooms-v0", "num_envs": 8}
    write_world(tmp_path / "four_rooms", 0, transfer=500, scratch=500, env=four_rooms)
    rows = table_rows(tmp_path)
    assert [row[0] for row in rows] == ["8x8", "MiniGrid-FourRooms-v0"]
    assert rows[1][9] == "1.00 (worst 1.00, 1 worlds)"


def test_the_last_column_bounds_the_speed_up_by_the_transfer_runs_floor(tmp_path: Path):
    # scratch 3,000 and 2,000 env steps against transfer floors of 600 and 1,000: at most 5x
    # and 2x; a transfer run without a floor (short of 100 episodes) is left out
    write_world(tmp_path / "w0", 0, transfer=1000, scratch=3000, floor=600)
    write_world(tmp_path / "w1", 1, transfer=2000, scratch=2000, floor=1000)
    write_world(tmp_path / "w2", 2, transfer=None, scratch=4000)
    (row,) = table_rows(tmp_path)
    assert row[9] == "2.00 (worst 1.00, 2 worlds)"
    assert row[10] == "3.50 (worst 2.00, 2 worlds)"
    # an episode figure's floor is the window: scratch's 30, 20 and 40 episodes over 100
    (row,) = table_rows(tmp_path, "episodes_to_solve")
    assert row[10] == "0.30 (worst 0.20, 3 worlds)"
    write_world(tmp_path / "none" / "w0", 0, transfer=1000, scratch=3000)
    assert table_rows(tmp_path / "none")[0][10] == "n/a"


def test_a_directory_without_transfer_runs_or_a_foreign_file_is_refused(run_recipe, tmp_path: Path):
    empty = run_recipe("transfer_table.py", tmp_path)
    assert empty.returncode == 2 and "no transfer.json under" in empty.stderr
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "transfer.json").write_text("{}")
    bad = run_recipe("transfer_table.py", tmp_path)
    assert bad.returncode == 2 and "not a transfer.json of recipes/transfer.py" in bad.stderr
