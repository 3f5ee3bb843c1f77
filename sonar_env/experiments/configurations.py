"""The paper's 59 obstacle configurations (section 3.2, Figure 5), as (row, col) cells.

Row 0 is the row nearest the bar, column 2 the bar's axis (:class:`recon.RoiGrid`).
"""

from __future__ import annotations

Cell = tuple[int, int]

#: The ROI's centre cell, fixed in the two- and three-obstacle sets.
CENTER: Cell = (2, 2)

#: Figure 5c's ten pairs are not in the paper's text. These ten are chosen so that two put
#: all three poles on the bar's axis (the paper's shadow case, in front of and behind the
#: centre), and eight keep every pole off the others' lines of sight: same range, diagonals,
#: corners.
THREE_OBSTACLE_PAIRS: tuple[tuple[Cell, Cell], ...] = (
    ((0, 2), (4, 2)),  # same axis: one in front of the centre, one behind, 5 cm each
    ((1, 2), (3, 2)),  # same axis, touching the centre on both sides
    ((2, 0), (2, 4)),  # same range as the centre, 5 cm left and right
    ((0, 0), (4, 4)),  # diagonal corners
    ((0, 4), (4, 0)),  # anti-diagonal corners
    ((1, 1), (3, 3)),  # near diagonal
    ((1, 3), (3, 1)),  # near anti-diagonal
    ((0, 1), (4, 3)),
    ((1, 0), (3, 4)),
    ((0, 3), (3, 0)),
)


def one_obstacle(rows: int = 5, cols: int = 5) -> list[tuple[Cell, ...]]:
    """Figure 5a: a single pole in every cell (25 configurations)."""
    return [((r, c),) for r in range(rows) for c in range(cols)]


def two_obstacles(rows: int = 5, cols: int = 5) -> list[tuple[Cell, ...]]:
    """Figure 5b: the centre fixed, the second pole in every other cell (24 configurations)."""
    return [(CENTER, (r, c)) for r in range(rows) for c in range(cols) if (r, c) != CENTER]


def three_obstacles() -> list[tuple[Cell, ...]]:
    """Figure 5c: the centre fixed and one of :data:`THREE_OBSTACLE_PAIRS` (10 configurations)."""
    return [(CENTER, a, b) for a, b in THREE_OBSTACLE_PAIRS]


def paper_sets() -> dict[str, list[tuple[Cell, ...]]]:
    """The three sets of the paper, keyed "one", "two", "three"."""
    return {"one": one_obstacle(), "two": two_obstacles(), "three": three_obstacles()}
