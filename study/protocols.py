"""The three rating protocols a study definition can name and the fixed facts of each: the positions or slots
their pages show (the export's `position` values), the slider scale and its bands, the pairwise scales.
Constants only: the definition (study/definition.py), the designs, the models' constraints and the export read
them from here, so that each value has one home.
"""

from __future__ import annotations

SIDE_BY_SIDE, SLIDERS, PAIRWISE = "side-by-side", "sliders", "pairwise"
PROTOCOLS = (SIDE_BY_SIDE, SLIDERS, PAIRWISE)
FIGURES = ("humanoid", "sticks")  # how the player draws a motion (static/js/player/stage.js)
DEFAULT_FIGURE = "humanoid"

# side-by-side: every condition of the study on one page, one figure per position, screen order left to right
SIDE_BY_SIDE_POSITIONS: dict[int, tuple[str, ...]] = {
    2: ("left", "right"),
    3: ("left", "centre", "right"),
    4: ("left", "centre-left", "centre-right", "right"),
}
PAIRWISE_POSITIONS = ("left", "right")
MAX_SLIDER_CONDITIONS = 12  # conditions on one slider page (HEMVIP pages of GENEA held up to 9)
MAX_SLOTS = MAX_SLIDER_CONDITIONS + 1  # and one HEMVIP check slot on some pages
SLOTS = tuple(f"slot{k}" for k in range(1, MAX_SLOTS + 1))
# every position any protocol writes, in the export's order (docs/export.md)
POSITIONS = ("left", "centre-left", "centre", "centre-right", "right", *SLOTS)

SLIDER_MIN, SLIDER_MAX = 0, 100
# HEMVIP's five labelled bands of the 0-100 slider: Bad, Poor, Fair, Good, Excellent
SLIDER_BANDS: tuple[tuple[int, int], ...] = ((0, 20), (21, 40), (41, 60), (61, 80), (81, 100))
# pairwise: the preference FOR the figure shown left, +2 clearly ... -2 clearly the other; forced choice
# +1/-1. The choices in screen order, left to right
PAIRWISE_CHOICES = (2, 1, 0, -1, -2)
FORCED_CHOICES = (1, -1)
# side-by-side scales: 2 to 11 labelled points (the paper's 7)
MIN_POINTS, MAX_POINTS = 2, 11
# every scale a stored answer may have (the database's bounds on scale_min / scale_max)
SCALE_LIMIT = 100


def side_by_side_positions(n_conditions: int) -> tuple[str, ...]:
    """The positions of a side-by-side page of `n_conditions` figures (2-4)."""
    return SIDE_BY_SIDE_POSITIONS[n_conditions]


def slots(n: int) -> tuple[str, ...]:
    """slot1 ... slotN, a slider page's slots in screen order."""
    return SLOTS[:n]


def position_order(position: str) -> int:
    """The export's order of a position (left before centre before right; slot2 before slot10)."""
    return POSITIONS.index(position)
