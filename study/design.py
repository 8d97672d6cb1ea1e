"""Counterbalancing, as pure functions (no database): allocation (study/allocation.py) picks a list, these say
what the list shows. Side-by-side: the arrangement of the conditions over the positions per utterance (the
paper's three designs A, B, C and its placement R, R also for 2 and 4 figures); sliders and pairwise: the
balanced lists of condition blocks of study/blocks.py. Also each participant's page order. See docs/study.md
and ../shared/docs/study-design.md.

Conditions are indices into the group's conditions (O, P, M in the paper); an arrangement is the tuple of
condition indices at the page's positions, left to right.
"""

from __future__ import annotations

import functools
import itertools
import math
import random
from dataclasses import dataclass

from study import protocols as P
from study.blocks import BlockError, block_lists

DESIGNS = ("A", "B", "C", "R")
POSITIONS = P.side_by_side_positions(3)  # the paper's page: left, centre, right
BALANCED = "balanced"  # the one design of sliders and pairwise studies (study/blocks.py)
ARRANGEMENTS: tuple[tuple[int, int, int], ...] = tuple(itertools.permutations(range(3)))  # all 6
# L1 = {OPM, PMO, MOP} (cyclic shifts), L2 = {OMP, MPO, POM} (the reversed cycle)
L1: tuple[tuple[int, int, int], ...] = tuple(tuple((r + k) % 3 for k in range(3)) for r in range(3))
L2: tuple[tuple[int, int, int], ...] = tuple(tuple((-r - k) % 3 for k in range(3)) for r in range(3))


class DesignError(ValueError):
    """A design that cannot balance the requested pages, or a list id outside the design."""


@dataclass(frozen=True)
class GroupDesign:
    """What one group's design shows: `n_lists` lists of `n_pages` pages. Side-by-side: every page all
    `n_items` conditions, arranged by `design`. Sliders: `per_page` of the `n_items` rotated conditions per
    page (the group's every-page conditions come on top); pairwise: an ordered pair (left, right)."""

    protocol: str
    design: str
    n_items: int
    per_page: int
    n_pages: int
    n_lists: int

    def blocks(self, list_id: int) -> tuple[tuple[int, ...], ...]:
        """Sliders and pairwise: the condition blocks of list `list_id`, one per page, before shuffling."""
        return block_lists(self.n_items, self.per_page, self.n_pages, self.protocol == P.PAIRWISE)[list_id]


def group_design(protocol: str, design: str, n_items: int, per_page: int, n_pages: int) -> GroupDesign:
    """The design of one group, its lists counted (and, for blocks, built and checked); DesignError when it
    cannot balance them."""
    if protocol == P.SIDE_BY_SIDE:
        n = n_lists(design, n_pages, n_conditions=n_items)
    else:
        try:
            n = len(block_lists(n_items, per_page, n_pages, protocol == P.PAIRWISE))
        except BlockError as exc:
            raise DesignError(str(exc)) from None
    return GroupDesign(protocol, design, n_items, per_page, n_pages, n)


def n_lists(design: str, n_trials: int, *, n_conditions: int = 3) -> int:
    """How many counterbalancing lists a side-by-side design has for `n_trials` trials (one utterance
    each)."""
    if design not in DESIGNS:
        raise DesignError(f"design must be one of {DESIGNS}, got {design!r}")
    k = n_conditions
    if n_trials < k or n_trials % k:
        raise DesignError(f"design {design}: n_trials must be a positive multiple of {k}, got {n_trials}")
    if design == "R":
        return 1  # no lists to fill: each participant's arrangements come from its own seed
    if k != 3:
        raise DesignError(f"design {design} arranges 3 conditions, got {k}: use design R")
    if design == "A":
        return 3
    if design == "B":
        return 6
    if n_trials < 6:
        raise DesignError(
            f"design C shows all 6 arrangements to each participant: needs n_trials >= 6, got {n_trials}"
        )
    return 2 * n_trials


def _design_c_slots(n_trials: int, k: int) -> list[tuple[int, int, int]]:
    """A slot sequence: each L1 arrangement m - k times, each L2 arrangement k times (m = n_trials / 3)."""
    m = n_trials // 3
    slots = [a for a in L1 for _ in range(m - k)] + [a for a in L2 for _ in range(k)]
    return slots


def design_r_arrangements(seed: int, n_trials: int) -> list[tuple[int, int, int]]:
    """The paper's placement for one participant: each condition m = n_trials / 3 times at each position,
    the arrangements assigned to the utterances at random under that constraint, reproducible from `seed`.

    A sequence meets the constraint exactly when it holds each L1 arrangement a times and each L2 arrangement
    m - a times (cell (position, condition) is met by one arrangement of each square, so a_i + b_j = m for
    all i, j). Drawing a with weight n! / (a!^3 (m - a)!^3), the number of distinct sequences it gives, and
    then shuffling makes every sequence that meets the constraint equally likely.
    """
    m = n_trials // 3
    log_counts = [-3 * (math.lgamma(a + 1) + math.lgamma(m - a + 1)) for a in range(m + 1)]
    top = max(log_counts)
    # its own stream, apart from trial_order's random.Random(seed): str seeds hash with sha512 (stable)
    rng = random.Random(f"design-R:{seed}")
    a = rng.choices(range(m + 1), weights=[math.exp(c - top) for c in log_counts])[0]
    sequence = [arr for arr in L1 for _ in range(a)] + [arr for arr in L2 for _ in range(m - a)]
    rng.shuffle(sequence)
    return sequence


@functools.cache
def latin_squares(k: int) -> tuple[tuple[tuple[int, ...], ...], ...]:
    """Every Latin square of order k (2: 2 squares, 3: 12, 4: 576), each as its rows."""
    rows = list(itertools.permutations(range(k)))

    def extend(square: tuple[tuple[int, ...], ...]) -> list[tuple[tuple[int, ...], ...]]:
        if len(square) == k:
            return [square]
        out = []
        for row in rows:
            if all(row[j] != r[j] for r in square for j in range(k)):
                out += extend((*square, row))
        return out

    return tuple(extend(()))


def design_r_general(seed: int, n_trials: int, n_conditions: int) -> list[tuple[int, ...]]:
    """The placement R for 2 or 4 figures: m = n_trials / k Latin squares of order k drawn uniformly from all
    of them, their rows (the arrangements) shuffled over the utterances: each condition m times at each
    position. (For 3 figures, design_r_arrangements draws uniformly from every balanced sequence.)"""
    k = n_conditions
    rng = random.Random(f"design-R{k}:{seed}")
    squares = latin_squares(k)
    sequence = [row for _ in range(n_trials // k) for row in rng.choice(squares)]
    rng.shuffle(sequence)
    return sequence


def arrangements(
    design: str, list_id: int, n_trials: int, *, seed: int | None = None, n_conditions: int = 3
) -> list[tuple[int, ...]]:
    """The arrangement shown with each utterance u = 0..n_trials-1 (manifest order) in list `list_id`.

    A: row (u + p) mod 3 of L1. B: L1 if p < 3 else L2, row (u + p) mod 3. C: lists 0..n-1 rotate the
    utterances through a slot sequence with k = floor(m/2) L2 repeats, lists n..2n-1 through one with k = m -
    floor(m/2), so that after 2n participants every utterance x arrangement cell holds m = n/3. R (one list):
    drawn from the participant's `seed`, which R needs and the others ignore.
    """
    total = n_lists(design, n_trials, n_conditions=n_conditions)
    if not 0 <= list_id < total:
        raise DesignError(f"design {design} with {n_trials} trials has lists 0..{total - 1}, got {list_id}")
    if design == "R":
        if seed is None:
            raise DesignError(
                "design R draws each participant's arrangements from the participant's seed: call "
                "arrangements(design, list_id, n_trials, seed=participant_seed) (study/allocation.py)"
            )
        if n_conditions == 3:
            return design_r_arrangements(seed, n_trials)
        return design_r_general(seed, n_trials, n_conditions)
    if design in ("A", "B"):
        square = L1 if design == "A" or list_id < 3 else L2
        return [square[(u + list_id) % 3] for u in range(n_trials)]
    m = n_trials // 3
    k = m // 2 if list_id < n_trials else m - m // 2
    slots = _design_c_slots(n_trials, k)
    rotation = list_id % n_trials
    return [slots[(u + rotation) % n_trials] for u in range(n_trials)]


def trial_order(seed: int, n_trials: int) -> list[int]:
    """The utterance indices in the order a participant sees them: a shuffle reproducible from `seed`."""
    order = list(range(n_trials))
    random.Random(seed).shuffle(order)
    return order


def page_segments(seed: int, n_utterances: int, n_pages: int) -> list[int]:
    """Sliders and pairwise: the utterances (segments) of a participant's pages in the order shown, drawn
    without replacement from all of the manifest's, reproducible from `seed` (its own stream)."""
    return random.Random(f"segments:{seed}").sample(range(n_utterances), n_pages)
