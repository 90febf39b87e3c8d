"""A move of code changes no result: short runs of the recipes (both architectures, 8x8 and
16x16, multisync, MiniGrid, the flat baselines, the graph compression, transfer) give the
recorded episodes bit for bit (``episodes.csv`` less ``wall_s``; tests/golden_runs.py)."""

import pytest
from golden_runs import RUNS, recorded, run


@pytest.mark.parametrize("name", sorted(RUNS))
def test_episodes_are_the_recorded_ones(name: str, tmp_path):
    episodes = run(name, tmp_path)
    expected = recorded(name)
    assert expected, f"no recorded episodes for {name}"
    assert episodes.keys() == expected.keys()
    for file, text in expected.items():
        assert episodes[file] == text, f"{name}/{file} moved"
