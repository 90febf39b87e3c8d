"""Key-Door-Treasure maps typed in ASCII: one character per cell, any rectangle.

The legend (:data:`LEGEND`), one character per :class:`~torchrl_hrl.envs.kdt.codes.Cell`:

====  ===========================================================================
char  cell
====  ===========================================================================
``#``  wall; the border of the map must be walls
``.``  floor
``S``  floor an episode may start on (one or more; each episode starts on one of them,
       uniformly, from the env's stream)
``K``  the key (exactly one)
``D``  the locked door (exactly one); the key opens it
``G``  the treasure, the goal (exactly one)
====  ===========================================================================

Rows are ``y`` (the first line is ``y = 0``), columns ``x``, as the env's ``position``.
Trailing spaces and empty lines at the end are ignored. :class:`GridMap` refuses a map whose
text breaks these rules in one line naming its source and the first problem (with its row and
column); the rules of play (the key reachable from every start, the door between the starts and
the goal, the goal behind it) are checked by
:class:`~torchrl_hrl.envs.kdt.dynamics.KeyDoorTreasureConfig`, which knows the interaction.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from torchrl_hrl.envs.kdt.codes import Cell

#: Map characters and the cells they stand for.
LEGEND = {
    "#": Cell.WALL,
    ".": Cell.FLOOR,
    "S": Cell.START,
    "K": Cell.KEY,
    "D": Cell.DOOR,
    "G": Cell.GOAL,
}
#: The character of each cell.
SYMBOLS = {cell: char for char, cell in LEGEND.items()}
LEGEND_TEXT = "# wall, . floor, S start, K key, D door, G treasure"
#: Cells a map holds exactly once.
ONE_EACH = {Cell.KEY: "key", Cell.DOOR: "door", Cell.GOAL: "treasure"}


@dataclass(frozen=True)
class GridMap:
    """One Key-Door-Treasure layout as rows of map characters (see the module docstring).

    Args:
        rows: the map's lines, top first.
        source: what names the map in error messages (its file, or the config key holding it).
    """

    rows: tuple[str, ...]
    source: str = "<map>"

    def __post_init__(self) -> None:
        rows = self.rows
        if not rows:
            self.refuse("the map is empty")
        for y, row in enumerate(rows):
            if len(row) != len(rows[0]):
                self.refuse(
                    f"row {y} has {len(row)} cells, row 0 has {len(rows[0])}: a map is a rectangle"
                )
            for x, char in enumerate(row):
                if char not in LEGEND:
                    self.refuse(f"row {y}, col {x}: unknown character {char!r} ({LEGEND_TEXT})")
        if self.height < 3 or self.width < 3:
            self.refuse(f"the map is {self.width} x {self.height}; it needs at least 3 x 3")
        for y, row in enumerate(rows):
            for x, char in enumerate(row):
                border = x in (0, self.width - 1) or y in (0, self.height - 1)
                if border and LEGEND[char] != Cell.WALL:
                    self.refuse(f"row {y}, col {x}: {char!r} on the border, which must be walls")
        for cell, name in ONE_EACH.items():
            found = self.cells(cell)
            if len(found) != 1:
                where = ", ".join(f"row {y} col {x}" for x, y in found[:4])
                self.refuse(
                    f"the map has {len(found)} {SYMBOLS[cell]!r} ({name}) cells"
                    f"{' (' + where + ')' if found else ''}; it needs exactly one"
                )
        if not self.cells(Cell.START):
            self.refuse("the map has no 'S' (start) cell; it needs at least one")

    def refuse(self, problem: str) -> None:
        """``ValueError`` ``"<source>: <problem>"``."""
        raise ValueError(f"{self.source}: {problem}")

    @classmethod
    def from_text(cls, text: str, source: str = "<map>") -> GridMap:
        """The map of ``text`` (trailing spaces and empty lines at its end dropped)."""
        lines = [line.rstrip() for line in text.splitlines()]
        while lines and not lines[-1]:
            lines.pop()
        return cls(tuple(lines), source)

    @classmethod
    def load(cls, path: str | Path, source: str | None = None) -> GridMap:
        """The map in the file ``path``; ``source`` names it in errors (the path by default)."""
        source = str(path) if source is None else source
        try:
            text = Path(path).read_text()
        except (OSError, UnicodeDecodeError) as error:
            raise ValueError(f"{source}: cannot read the map ({error})") from None
        return cls.from_text(text, source)

    @property
    def width(self) -> int:
        return len(self.rows[0])

    @property
    def height(self) -> int:
        return len(self.rows)

    @property
    def text(self) -> str:
        """The map as a file holds it."""
        return "\n".join(self.rows) + "\n"

    def codes(self) -> torch.Tensor:
        """Long ``[height, width]`` (``[y, x]``): the :class:`Cell` of every cell."""
        return torch.tensor([[LEGEND[char] for char in row] for row in self.rows])

    def cells(self, cell: Cell) -> list[tuple[int, int]]:
        """The ``(x, y)`` of every ``cell`` of the map, row-major."""
        char = SYMBOLS[cell]
        return [(x, y) for y, row in enumerate(self.rows) for x, c in enumerate(row) if c == char]

    def walls_differ(self, other: GridMap) -> str | None:
        """Where ``other``'s walls differ from this map's, as a sentence, or ``None``: another
        shape, or the first cell that is a wall in one and not in the other, unless it is a
        door in either (a door stands in a wall, and tasks may move it along one)."""
        if (other.width, other.height) != (self.width, self.height):
            return f"it is {other.width} x {other.height}, not {self.width} x {self.height}"
        for y, (mine, theirs) in enumerate(zip(self.rows, other.rows, strict=True)):
            for x, (a, b) in enumerate(zip(mine, theirs, strict=True)):
                if "D" in (a, b) or (a == "#") == (b == "#"):
                    continue
                return f"row {y}, col {x} is {b!r} there and {a!r} in {self.source}"
        return None
