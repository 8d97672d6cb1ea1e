"""Counterbalancing of the conditions over the left, centre and right positions; per-participant trial order.

Pure functions (no database): allocation (study/allocation.py) picks a list, these say what the list shows.
Conditions are indices 0, 1, 2 into the definition's conditions (O, P, M in the paper); an arrangement is the
tuple of condition indices at (left, centre, right). A, B and C are fixed lists; R is the paper's placement,
drawn per participant from its seed. See docs/study.md and ../shared/docs/study-design.md.
"""

from __future__ import annotations

import itertools
import math
import random

DESIGNS = ("A", "B", "C", "R")
POSITIONS = ("left", "centre", "right")
ARRANGEMENTS: tuple[tuple[int, int, int], ...] = tuple(itertools.permutations(range(3)))  # all 6
# L1 = {OPM, PMO, MOP} (cyclic shifts), L2 = {OMP, MPO, POM} (the reversed cycle)
L1: tuple[tuple[int, int, int], ...] = tuple(tuple((r + k) % 3 for k in range(3)) for r in range(3))
L2: tuple[tuple[int, int, int], ...] = tuple(tuple((-r - k) % 3 for k in range(3)) for r in range(3))


class DesignError(ValueError):
    """A design that cannot balance the requested number of trials, or a list id outside the design."""


def n_lists(design: str, n_trials: int) -> int:
    """How many counterbalancing lists the design has for `n_trials` trials (one utterance per trial)."""
    if design not in DESIGNS:
        raise DesignError(f"design must be one of {DESIGNS}, got {design!r}")
    if n_trials < 3 or n_trials % 3:
        raise DesignError(f"design {design}: n_trials must be a positive multiple of 3, got {n_trials}")
    if design == "A":
        return 3
    if design == "B":
        return 6
    if design == "R":
        return 1  # no lists to fill: each participant's arrangements come from its own seed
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


def arrangements(
    design: str, list_id: int, n_trials: int, *, seed: int | None = None
) -> list[tuple[int, int, int]]:
    """The arrangement shown with each utterance u = 0..n_trials-1 (manifest order) in list `list_id`.

    A: row (u + p) mod 3 of L1. B: L1 if p < 3 else L2, row (u + p) mod 3. C: lists 0..n-1 rotate the
    utterances through a slot sequence with k = floor(m/2) L2 repeats, lists n..2n-1 through one with k = m -
    floor(m/2), so that after 2n participants every utterance x arrangement cell holds m = n/3. R (one list):
    design_r_arrangements of the participant's `seed`, which R needs and the others ignore.
    """
    total = n_lists(design, n_trials)
    if not 0 <= list_id < total:
        raise DesignError(f"design {design} with {n_trials} trials has lists 0..{total - 1}, got {list_id}")
    if design == "R":
        if seed is None:
            raise DesignError(
                "design R draws each participant's arrangements from the participant's seed: call "
                "arrangements(design, list_id, n_trials, seed=participant_seed) (study/allocation.py)"
            )
        return design_r_arrangements(seed, n_trials)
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
