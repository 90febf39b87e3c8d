"""No code branches on an env family's or an agent kind's name outside that family's or kind's
own module (issue 24, item 2): the rest of the package and the recipes call the methods of the
config classes (torchrl_hrl.envs.family, torchrl_hrl.experiment.agents) instead.

A branch on a name is a comparison (``==``, ``!=``, ``in``, ``not in``, ``is``) with the name as
a string literal, or with a tuple, list or set holding it, a ``match`` case on it, or a dict
literal keyed by it (a dispatch table). Naming a family where it is registered (its own module)
or passing a name as a default (``data.get("name", "kdt")``) is no branch.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: Each name and the modules (paths relative to the repository, or folders ending in "/") where
#: code may compare with it.
OWN_MODULES = {
    "kdt": ("torchrl_hrl/envs/kdt/",),
    "minigrid": ("torchrl_hrl/envs/minigrid/",),
    "gym": ("torchrl_hrl/envs/gym/",),
    "hrl": ("torchrl_hrl/experiment/agents/hrl.py",),
    "flat_ppo": ("torchrl_hrl/experiment/agents/flat.py",),
    "flat_sil": ("torchrl_hrl/experiment/agents/flat.py",),
}


def modules() -> list[Path]:
    return sorted([*(ROOT / "torchrl_hrl").rglob("*.py"), *(ROOT / "recipes").glob("*.py")])


def _names_in(node: ast.AST) -> set[str]:
    """The family / agent names a comparison operand or a case pattern holds as literals."""
    if isinstance(node, ast.Constant) and node.value in OWN_MODULES:
        return {node.value}
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return set().union(*(_names_in(item) for item in node.elts)) if node.elts else set()
    if isinstance(node, ast.MatchValue):
        return _names_in(node.value)
    if isinstance(node, ast.MatchOr):
        return set().union(*(_names_in(item) for item in node.patterns))
    return set()


def name_branches(path: Path) -> list[tuple[int, str]]:
    """``(line, name)`` of every branch on a family or agent name in ``path``."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        names: set[str] = set()
        if isinstance(node, ast.Compare):
            for operand in (node.left, *node.comparators):
                names |= _names_in(operand)
        elif isinstance(node, ast.match_case):
            names = _names_in(node.pattern)
        elif isinstance(node, ast.Dict):
            for key in node.keys:
                if key is not None:
                    names |= _names_in(key)
        line = getattr(node, "lineno", None) or getattr(getattr(node, "pattern", None), "lineno", 0)
        found += [(line, name) for name in names]
    return found


def is_own(relative: str, name: str) -> bool:
    return any(
        relative.startswith(own) if own.endswith("/") else relative == own
        for own in OWN_MODULES[name]
    )


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_branches_on_another_familys_or_kinds_name(path: Path):
    relative = str(path.relative_to(ROOT))
    stray = [(line, name) for line, name in name_branches(path) if not is_own(relative, name)]
    assert not stray, f"{relative} branches on " + ", ".join(
        f"{name!r} (line {line})" for line, name in stray
    )


def test_the_check_finds_each_kind_of_branch(tmp_path: Path):
    sample = tmp_path / "sample.py"
    sample.write_text(
        "if env.name == 'kdt': pass\n"
        "if kind in ('flat_ppo', 'flat_sil'): pass\n"
        "TABLE = {'minigrid': 1}\n"
        "match agent:\n    case 'hrl': pass\n"
        "family = data.get('name', 'kdt')\n"  # a default, not a branch
    )
    assert sorted(name_branches(sample)) == [
        (1, "kdt"),
        (2, "flat_ppo"),
        (2, "flat_sil"),
        (3, "minigrid"),
        (5, "hrl"),
    ]
