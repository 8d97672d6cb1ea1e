"""The designs of the slider and pairwise protocols (and side-by-side with 2 or 4 figures) verified by
counting: the balanced block lists and slot orders as pure functions over many parameters and seeds, and what
the app really allocates to simulated participants, started concurrently, on SQLite and PostgreSQL.
"""

from __future__ import annotations

import itertools
import random
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import pytest
from protocolflow import activate, definition_file
from sqlalchemy import select
from studyflow import Walker

from study.blocks import BlockError, block_lists, slot_orders
from study.db import get_session
from study.design import design_r_general, latin_squares
from study.models import Participant, Stimulus, Trial, TrialSlot, Utterance
from study.plan import plan_pages

# (conditions, per page, pages): complete pages, GENEA's leave-one-out, pairs, and harder incomplete blocks
BLOCKS = [(4, 4, 10), (7, 6, 10), (3, 2, 10), (8, 4, 10), (5, 3, 6), (10, 5, 8), (9, 4, 10), (6, 3, 10)]
PAIRS = [(2, 10), (4, 12), (5, 10), (8, 10), (12, 10)]


def _within_one(counts) -> bool:
    values = list(counts)
    return max(values) - min(values) <= 1


@pytest.mark.parametrize("n_items, per_page, n_pages", BLOCKS)
def test_block_lists_balance_conditions_per_list_and_pairs_over_the_lists(n_items, per_page, n_pages):
    lists = block_lists(n_items, per_page, n_pages)
    pairs = Counter()
    for blocks in lists:
        assert len(blocks) == n_pages and all(len(set(b)) == per_page for b in blocks)
        shown = Counter(c for b in blocks for c in b)
        assert _within_one([shown[c] for c in range(n_items)]), blocks
        for b in blocks:
            pairs.update(itertools.combinations(sorted(b), 2))
    every_pair = list(itertools.combinations(range(n_items), 2))
    assert set(pairs) == set(every_pair) and len(set(pairs.values())) == 1  # each pair equally often


@pytest.mark.parametrize("n_items, n_pages", PAIRS)
def test_pair_lists_show_every_ordered_pair_equally_often_with_sides_balanced(n_items, n_pages):
    lists = block_lists(n_items, 2, n_pages, ordered=True)
    ordered = Counter()
    for pairs in lists:
        shown = Counter(c for p in pairs for c in p)
        assert _within_one([shown[c] for c in range(n_items)])
        left, right = Counter(a for a, _ in pairs), Counter(b for _, b in pairs)
        assert all(abs(left[c] - right[c]) <= 1 for c in range(n_items)), pairs
        ordered.update(pairs)
    assert set(ordered) == set(itertools.permutations(range(n_items), 2)) and len(set(ordered.values())) == 1


def test_block_lists_refuse_what_is_no_page():
    with pytest.raises(BlockError, match="a page shows 1..4 of the 4 conditions"):
        block_lists(4, 5, 10)
    with pytest.raises(BlockError, match=r"\(pairwise: 2\), got 3"):
        block_lists(4, 3, 10, ordered=True)


@pytest.mark.parametrize("seed", range(40))
def test_slot_orders_put_each_condition_in_each_slot_equally_often_within_one(seed):
    rng = random.Random(seed)
    n_items, per_page, n_pages = rng.choice([(5, 5, 10), (8, 4, 10), (7, 6, 10), (10, 5, 8), (4, 3, 7)])
    lists = block_lists(n_items, per_page, n_pages)
    pages = list(lists[rng.randrange(len(lists))])
    ordered = slot_orders(pages, random.Random(seed))
    assert [sorted(p) for p in ordered] == [sorted(p) for p in pages]
    at = Counter((c, slot) for page in ordered for slot, c in enumerate(page))
    for c in range(n_items):
        assert _within_one([at[c, slot] for slot in range(per_page)]), (c, at)
    # and the order is drawn: other seeds give other orders
    assert len({tuple(slot_orders(pages, random.Random(s))) for s in range(10)}) > 1


def test_side_by_side_r_with_two_and_four_figures_balances_every_position():
    assert [len(latin_squares(k)) for k in (2, 3, 4)] == [2, 12, 576]
    for k, n in ((2, 12), (4, 12), (4, 16)):
        layouts = set()
        for seed in range(200):
            layout = design_r_general(seed, n, k)
            cells = Counter((c, p) for arrangement in layout for p, c in enumerate(arrangement))
            assert cells == {(c, p): n // k for c in range(k) for p in range(k)}
            layouts.add(tuple(layout))
        assert len(layouts) > 150  # drawn per participant, reproducible from its seed
        assert design_r_general(7, n, k) == design_r_general(7, n, k)


# ---------------------------------------------------------------- through the app


def _incomplete_blocks(d: dict) -> None:
    """genea-sliders.json with GENEA's pages: the reference (and anchor) on every page, 2 of the 3 systems."""
    for group in d["groups"]:
        group["every_page"] = ["original"] + (["mismatched"] if "mismatched" in group["conditions"] else [])
        group["per_page"] = 2


def _realised(app) -> dict[str, dict]:
    """Per participant: group, list, seed, and per page (utterance index, [(slot, condition, check id)])."""
    with app.app_context():
        rows = get_session().execute(
            select(Participant.public_id, Participant.group_id, Participant.list_id, Participant.seed,
                   Trial.trial_index, Utterance.manifest_index, TrialSlot.slot, Stimulus.condition,
                   TrialSlot.check_id)
            .join(Trial, Trial.participant_pk == Participant.id)
            .join(Utterance, Utterance.id == Trial.utterance_pk)
            .join(TrialSlot, TrialSlot.trial_pk == Trial.id)
            .join(Stimulus, Stimulus.id == TrialSlot.stimulus_pk)
        ).all()  # fmt: skip
    out: dict[str, dict] = {}
    for pid, group, list_id, seed, index, u, slot, condition, check in rows:
        p = out.setdefault(pid, {"group": group, "list_id": list_id, "seed": seed, "pages": {}})
        page = p["pages"].setdefault(index, [u, []])
        page[1].append((slot, condition, check))
    for p in out.values():
        for page in p["pages"].values():
            page[1].sort()
    return out


def _start_concurrently(app, n: int) -> None:
    def start(_: int) -> None:
        Walker(app).start()

    with ThreadPoolExecutor(max_workers=8) as pool:
        list(pool.map(start, range(n)))


def test_slider_participants_started_concurrently_are_balanced_by_count(app, systems_dir, tmp_path):
    study = activate(
        app, systems_dir / "manifest.json", definition_file(tmp_path, "genea-sliders", _incomplete_blocks)
    )
    d = study.definition
    lists = d.group_lists()
    assert [(g.id, n) for g, _, n in lists] == [("human-likeness", 3), ("appropriateness", 3)]
    _start_concurrently(app, 2 * d.n_lists)  # two full cycles of every list
    people = _realised(app)
    assert Counter(p["list_id"] for p in people.values()) == {k: 2 for k in range(d.n_lists)}
    pairs: dict[str, Counter] = {g.id: Counter() for g in d.groups}
    for p in people.values():
        group = d.group(p["group"])
        _, first, _ = next(x for x in lists if x[0].id == group.id)
        pages = p["pages"]
        assert len(pages) == d.n_trials and len({u for u, _ in pages.values()}) == d.n_trials
        # the stored pages are what the design deals from the stored seed (reproducible)
        planned = plan_pages(d, group, p["list_id"] - first, p["seed"], 15)
        assert [
            (page.utterance, [(k, s.condition, s.check_id) for k, s in enumerate(page.slots)])
            for page in planned
        ] == [(u, slots) for _, (u, slots) in sorted(pages.items())]
        shown, ranks = Counter(), Counter()
        for index, (_, slots) in pages.items():
            conditions = [c for _, c, check in slots if check is None]
            assert set(group.every_page) <= set(conditions) and len(conditions) == group.page_size
            checks = [check for _, _, check in slots if check is not None]
            expected = [c.id for c in d.slot_checks if c.on_page == index + 1]
            assert checks == expected
            shown.update(conditions)
            ranks.update((c, rank) for rank, c in enumerate(conditions))  # the order around a check slot
            pairs[group.id].update(itertools.combinations(sorted(set(conditions) - set(group.every_page)), 2))
        assert _within_one([shown[c] for c in group.rotated])
        for c in group.conditions:
            assert _within_one([ranks[c, rank] for rank in range(group.page_size)]), (c, ranks)
    for g in d.groups:
        assert set(pairs[g.id]) == set(itertools.combinations(sorted(g.rotated), 2))
        assert len(set(pairs[g.id].values())) == 1, pairs[g.id]


def _five_pairs(d: dict) -> None:
    conditions = ["original", "predicted", "mismatched", "rnn", "untrained"]
    d.update(conditions=conditions, n_trials=10)
    d["groups"][0]["conditions"] = conditions


def test_pairwise_participants_started_concurrently_see_every_ordered_pair_equally_often(
    app, systems_dir, tmp_path
):
    study = activate(app, systems_dir / "manifest.json", definition_file(tmp_path, "pairwise", _five_pairs))
    d = study.definition
    assert d.n_lists == 2  # 20 ordered pairs over lists of 10 pages
    _start_concurrently(app, 8)
    people = _realised(app)
    assert Counter(p["list_id"] for p in people.values()) == {0: 4, 1: 4}
    ordered = Counter()
    for p in people.values():
        pairs = [tuple(c for _, c, _ in slots) for _, (_, slots) in sorted(p["pages"].items())]
        shown = Counter(c for pair in pairs for c in pair)
        assert _within_one([shown[c] for c in d.conditions]) and sum(shown.values()) == 20
        left, right = Counter(a for a, _ in pairs), Counter(b for _, b in pairs)
        assert all(abs(left[c] - right[c]) <= 1 for c in d.conditions)
        ordered.update(pairs)
    assert ordered == {pair: 4 for pair in itertools.permutations(d.conditions, 2)}
