"""The house's import rules: the method's rooms import nothing of the application, the
compressions import no env family, and no file edits the interpreter's import path."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import torch

from torchrl_hrl import ConnectedRegionCompression

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "torchrl_hrl"
#: the method: what it may not import (the application; for the compressions, the env families)
RULES = {
    "options": ("torchrl_hrl.experiment", "torchrl_hrl.baselines"),
    "objectives": ("torchrl_hrl.experiment", "torchrl_hrl.baselines"),
    "data": ("torchrl_hrl.experiment", "torchrl_hrl.baselines"),
    "compression": ("torchrl_hrl.experiment", "torchrl_hrl.baselines", "torchrl_hrl.envs"),
    "learner.py": ("torchrl_hrl.experiment",),
    "runs": ("torchrl_hrl.experiment", "torchrl_hrl.baselines", "torchrl_hrl.envs"),
    "keys.py": ("torchrl_hrl.",),
}


def imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth (annotation-only imports included)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("room", sorted(RULES))
def test_the_method_imports_nothing_of_the_application(room: str):
    target = PACKAGE / room
    files = [target] if target.is_file() else sorted(target.rglob("*.py"))
    assert files
    for path in files:
        for module in imported_modules(path):
            assert not module.startswith(RULES[room]), f"{path.relative_to(ROOT)} imports {module}"


def test_no_file_edits_the_import_path():
    offenders = [
        str(path.relative_to(ROOT))
        for folder in ("recipes", "tests", "benchmarks", "examples", "torchrl_hrl")
        for path in (ROOT / folder).rglob("*.py")
        if "sys" + ".path" in path.read_text()
    ]
    assert offenders == []


def test_the_connected_compression_takes_its_walls_from_a_provider():
    # an inner wall at column 2 with its door at row 5: the top-left block (rows 1-3) holds two
    # parts, one each side of the wall; the bottom-left one (rows 4-6) is joined by the door
    walls = torch.zeros(1, 8, 8, dtype=torch.bool)
    walls[:, 0, :] = walls[:, -1, :] = walls[:, :, 0] = walls[:, :, -1] = True
    walls[:, :, 2] = True
    walls[0, 5, 2] = False
    compression = ConnectedRegionCompression(size=8, region_size=4, passable=lambda: ~walls)
    region, _ = compression.compress(torch.tensor([[1, 2], [3, 2], [1, 5], [3, 5]]))
    top_left, top_right, bottom_left, bottom_right = region.tolist()
    assert top_left != top_right
    assert bottom_left == bottom_right
