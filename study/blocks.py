"""Balanced blocks for the slider and pairwise designs (pure functions; study/design.py names them):

- `block_lists`: the lists of condition blocks that allocation hands out, one block per page. Over every full
  cycle of lists each block (each k-subset of the conditions; pairwise: each ordered pair) is shown equally
  often, so every pair of conditions meets on a page equally often (and, pairwise, each pair with each side
  left equally often); within each list every condition is shown equally often within one (pairwise: and on
  each side equally often within one).
- `slot_orders`: a participant's pages put into slot order at random so that each condition takes each slot
  equally often within one (an equitable edge colouring of the pages-conditions graph).

The counts are checked here when a list is built and again by tests/study/test_design.py, by counting.
"""

from __future__ import annotations

import functools
import itertools
import math
import random

import numpy as np


class BlockError(ValueError):
    """Blocks that cannot be balanced as asked."""


def _balanced(counts: np.ndarray) -> bool:
    return int(counts.max() - counts.min()) <= 1


@functools.cache
def block_lists(
    n_items: int, per_page: int, n_pages: int, ordered: bool = False
) -> tuple[tuple[tuple[int, ...], ...], ...]:
    """The lists of `n_pages` blocks of `per_page` of `n_items` conditions (indices); `ordered`: the blocks
    are ordered pairs (pairwise: left, right). All blocks on every page when per_page = n_items (one list).

    The blocks (every k-subset, or every ordered pair) are repeated until they fill whole lists (their
    number and n_pages' least common multiple) and dealt out greedily: each page takes the block that keeps
    the list's counts most even, preferring blocks with more copies left; then blocks are swapped between
    lists while that evens them out. Every list's balance is checked, so a BlockError (never an unbalanced
    list) is what a hard case gives."""
    if not 1 <= per_page <= n_items or (ordered and per_page != 2):
        raise BlockError(
            f"a page shows 1..{n_items} of the {n_items} conditions (pairwise: 2), got {per_page}"
        )
    if n_pages < 1:
        raise BlockError(f"n_pages must be positive, got {n_pages}")
    if not ordered and per_page == n_items:
        return ((tuple(range(n_items)),) * n_pages,)
    blocks = list((itertools.permutations if ordered else itertools.combinations)(range(n_items), per_page))
    total = math.lcm(len(blocks), n_pages)
    n_lists = total // n_pages  # = blocks / gcd(blocks, n_pages): at most 924 (6 of 12 conditions)
    incidence = np.zeros((len(blocks), n_items), dtype=np.int64)
    sides = np.zeros((len(blocks), 2 * n_items), dtype=np.int64)  # (condition, side) of an ordered block
    for b, block in enumerate(blocks):
        incidence[b, list(block)] = 1
        if ordered:
            sides[b, [block[0], n_items + block[1]]] = 1
    left = np.full(len(blocks), total // len(blocks), dtype=np.int64)
    chosen = np.zeros((n_lists, n_pages), dtype=np.int64)  # block index per list and page
    for p in range(n_lists):
        counts = np.zeros(n_items, dtype=np.int64)
        side_counts = np.zeros(2 * n_items, dtype=np.int64)
        # a rotation by p spreads equal choices over the lists
        rotation = (np.arange(len(blocks)) - p * n_pages) % len(blocks)
        for page in range(n_pages):
            score = ((counts + incidence) ** 2).sum(axis=1) + ((side_counts + sides) ** 2).sum(axis=1)
            candidates = np.flatnonzero(left > 0)
            order = np.lexsort((rotation[candidates], -left[candidates], score[candidates]))
            b = int(candidates[order[0]])
            left[b] -= 1
            counts += incidence[b]
            side_counts += sides[b]
            chosen[p, page] = b
    _repair(chosen, np.concatenate([incidence, sides], axis=1) if ordered else incidence, n_items)
    for p in range(n_lists):
        counts, side_counts = incidence[chosen[p]].sum(axis=0), sides[chosen[p]].sum(axis=0)
        if not _balanced(counts) or (ordered and not _sides_balanced(side_counts, n_items)):
            raise BlockError(
                f"{per_page} of {n_items} conditions per page over {n_pages} pages: list {p} of {n_lists} "
                f"cannot show every condition equally often within one (counts {counts.tolist()}); choose "
                "another number of pages"
            )
    return tuple(tuple(blocks[b] for b in row) for row in chosen)


def _repair(chosen: np.ndarray, weights: np.ndarray, n_items: int, max_swaps: int = 20000) -> None:
    """Swap blocks between lists while that makes the lists' counts more even (the sum of squared counts,
    which is smallest exactly when every count is within one of the others). A swap keeps every block's
    number of showings, so the pair balance over all lists stays exact."""
    counts = weights[chosen].sum(axis=1)  # (lists, cells: the conditions, pairwise also their sides)
    for _ in range(max_swaps):
        energy = (counts**2).sum(axis=1)
        unbalanced = np.flatnonzero(energy > _least_energy(counts, n_items))
        if unbalanced.size == 0:
            return
        swapped = False
        for a in unbalanced:
            for ia in range(chosen.shape[1]):
                block_a = chosen[a, ia]
                w_b = weights[chosen]  # (lists, pages, cells)
                new_a = counts[a] - weights[block_a] + w_b
                new_b = counts[:, None, :] - w_b + weights[block_a]
                delta = (new_a**2).sum(-1) + (new_b**2).sum(-1) - energy[a] - energy[:, None]
                delta[a] = 0
                b, ib = np.unravel_index(int(np.argmin(delta)), delta.shape)
                if delta[b, ib] < 0:
                    chosen[a, ia], chosen[b, ib] = chosen[b, ib], block_a
                    counts[a], counts[b] = new_a[b, ib], new_b[b, ib]
                    swapped = True
                    break
            if swapped:
                break
        if not swapped:
            return


def _least_energy(counts: np.ndarray, n_items: int) -> np.ndarray:
    """Per list, its sum of squared counts when balanced: the condition counts within one of each other (for
    their total) and, pairwise, each condition's left and right counts within one (for its current count)."""
    shown = counts[:, :n_items]
    total = shown.sum(axis=1)
    q, r = total // n_items, total % n_items
    least = (n_items - r) * q**2 + r * (q + 1) ** 2
    if counts.shape[1] > n_items:
        half, odd = shown // 2, shown % 2
        least = least + (half**2 + (half + odd) ** 2).sum(axis=1)
    return least


def _sides_balanced(side_counts: np.ndarray, n_items: int) -> bool:
    return bool(np.all(np.abs(side_counts[:n_items] - side_counts[n_items:]) <= 1))


def slot_orders(pages: list[tuple[int, ...]], rng: random.Random) -> list[tuple[int, ...]]:
    """Each page's conditions in slot order (slot 1 first), at random under the rule that every condition
    takes every slot equally often within one over the pages. All pages hold the same number s of conditions.

    Each condition's appearances are dealt into groups of s (the last one smaller); a proper s-edge-colouring
    of the bipartite graph pages x groups (König: one exists, found by swapping colours along alternating
    paths) gives every page s distinct slots and every group each slot at most once, which is the rule."""
    if not pages:
        return []
    s = len(pages[0])
    if any(len(p) != s or len(set(p)) != s for p in pages):
        raise BlockError("every page must hold the same number of distinct conditions")
    appearances: dict[int, list[int]] = {}
    for i, page in enumerate(pages):
        for c in page:
            appearances.setdefault(c, []).append(i)
    edges = []  # (page, group node)
    for c, where in sorted(appearances.items()):
        rng.shuffle(where)
        edges += [(i, (c, j // s)) for j, i in enumerate(where)]
    rng.shuffle(edges)
    at: dict[object, dict[int, int]] = {}  # node -> colour -> edge index
    colour = [-1] * len(edges)

    def free(node: object) -> list[int]:
        used = at.get(node, {})
        return [k for k in range(s) if k not in used]

    for e, (u, v) in enumerate(edges):
        a = rng.choice(free(("page", u)))
        if a not in at.get(v, {}):
            _paint(at, colour, edges, e, a)
            continue
        b = rng.choice(free(v))
        # the path from v whose edges alternate a, b: swapping them frees a at v (it cannot reach page u)
        path, node, want = [], v, a
        while want in at.get(node, {}):
            f = at[node][want]
            path.append(f)
            pu, pv = edges[f]
            node = pv if node == ("page", pu) else ("page", pu)
            want = b if want == a else a
        old = [colour[f] for f in path]
        for f in path:
            _unpaint(at, colour, edges, f)
        for f, k in zip(path, old, strict=True):
            _paint(at, colour, edges, f, b if k == a else a)
        _paint(at, colour, edges, e, a)
    slots = rng.sample(range(s), s)  # which colour is which slot, at random
    out = [[-1] * s for _ in pages]
    for (u, (c, _)), k in zip(edges, colour, strict=True):
        out[u][slots[k]] = c
    return [tuple(page) for page in out]


def _paint(at: dict, colour: list[int], edges: list, e: int, k: int) -> None:
    u, v = edges[e]
    colour[e] = k
    at.setdefault(("page", u), {})[k] = e
    at.setdefault(v, {})[k] = e


def _unpaint(at: dict, colour: list[int], edges: list, e: int) -> None:
    u, v = edges[e]
    k = colour[e]
    del at[("page", u)][k]
    del at[v][k]
    colour[e] = -1
