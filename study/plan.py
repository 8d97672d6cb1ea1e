"""A participant's pages as the design deals them (pure functions, no database): which utterance each page
shows and which condition at which position or slot, from the definition, the participant's group and list,
and its stored seed; allocation (study/allocation.py) stores the result, so the realised pages are in the
database whatever this code later becomes.

Side-by-side: every utterance once, in a shuffled order, arranged by the design (the paper's). Sliders: the
list's blocks (study/blocks.py) shuffled over a random sample of utterances, the group's every-page
conditions added, slots ordered so that each condition takes each slot equally often (within one); a page
with a HEMVIP check gets one more slot at a random place. Pairwise: the list's ordered pairs, shuffled.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from study import protocols as P
from study.blocks import slot_orders
from study.definition import Group, StudyDefinition
from study.design import arrangements, page_segments, trial_order


@dataclass(frozen=True)
class SlotPlan:
    position: str  # left / centre / right ..., or slot1 ...
    condition: str  # whose motion (or video) the slot shows
    check_id: str | None = None  # a HEMVIP check slot: its audio is that check's clip


@dataclass(frozen=True)
class PagePlan:
    trial_index: int
    utterance: int  # index into the manifest's utterances
    slots: tuple[SlotPlan, ...]
    check_id: str | None = None  # a side-by-side in-trial check's page


def plan_pages(
    definition: StudyDefinition, group: Group, list_index: int, seed: int, n_utterances: int
) -> list[PagePlan]:
    """Every page of one participant: the rating pages 0..n_trials-1 in the order shown, then a page per
    in-trial check (side-by-side)."""
    if definition.protocol == P.SIDE_BY_SIDE:
        return _side_by_side(definition, group, list_index, seed)
    design = definition.design_of(group)
    blocks = list(design.blocks(list_index))
    random.Random(f"page-order:{seed}").shuffle(blocks)
    segments = page_segments(seed, n_utterances, definition.n_trials)
    if definition.protocol == P.PAIRWISE:
        return [
            PagePlan(
                i,
                u,
                tuple(
                    SlotPlan(pos, group.conditions[c])
                    for pos, c in zip(P.PAIRWISE_POSITIONS, pair, strict=True)
                ),
            )
            for i, (u, pair) in enumerate(zip(segments, blocks, strict=True))
        ]
    rotated = group.rotated
    pages = [(*group.every_page, *(rotated[c] for c in block)) for block in blocks]
    ordered = slot_orders(pages, random.Random(f"slots:{seed}"))
    checks = {c.on_page - 1: c for c in definition.slot_checks}
    rng = random.Random(f"check-slots:{seed}")
    out = []
    for i, (u, conditions) in enumerate(zip(segments, ordered, strict=True)):
        items = [(c, None) for c in conditions]
        if i in checks:
            # the check slot shows the motion of one of the page's conditions, with the check's spoken clip
            items.insert(rng.randrange(len(items) + 1), (rng.choice(conditions), checks[i].id))
        slots = tuple(
            SlotPlan(slot, c, check) for slot, (c, check) in zip(P.slots(len(items)), items, strict=True)
        )
        out.append(PagePlan(i, u, slots))
    return out


def _side_by_side(definition: StudyDefinition, group: Group, list_index: int, seed: int) -> list[PagePlan]:
    n = definition.n_trials
    positions = definition.positions
    order = trial_order(seed, n)
    layout = arrangements(definition.design, list_index, n, seed=seed, n_conditions=len(group.conditions))

    def slots(u: int) -> tuple[SlotPlan, ...]:
        return tuple(SlotPlan(p, group.conditions[c]) for p, c in zip(positions, layout[u], strict=True))

    pages = [PagePlan(i, u, slots(u)) for i, u in enumerate(order)]
    # an in-trial check shows the figures of the rating trial just before it, with its spoken instruction
    for k, check in enumerate(definition.trial_checks):
        u = order[check.after_n_trials - 1]
        pages.append(PagePlan(n + k, u, slots(u), check_id=check.id))
    return pages


def utterance_order(pages: list[PagePlan]) -> list[int]:
    """The utterances of the rating pages in page order (participants.trial_order)."""
    return [p.utterance for p in pages if p.check_id is None]
