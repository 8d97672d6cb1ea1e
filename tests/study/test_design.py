"""Counterbalancing verified by counting, not by trusting the construction: the pure design functions (A, B, C
and the paper's placement R), the lists the app really allocates to 60 simulated participants, R's draws
through the app, and balance under concurrent starts.
"""

from __future__ import annotations

import itertools
import json
import math
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from sqlalchemy import select
from studyflow import Walker

from study import create_app
from study.active import active_study
from study.allocation import start_participant
from study.db import get_session, init_db
from study.definition import DEFAULT_DEFINITION, load_definition
from study.design import (
    ARRANGEMENTS,
    L1,
    L2,
    DesignError,
    arrangements,
    design_r_arrangements,
    n_lists,
    trial_order,
)
from study.manifest import load_stimuli
from study.models import Participant, Stimulus, Trial, TrialSlot, Utterance
from study.testing import app_config, write_stimulus_folder

N_TRIALS = 15
CONDITIONS = ("original", "predicted", "mismatched")


def _position_counts(layout: list[tuple[int, int, int]]) -> Counter:
    return Counter((condition, slot) for arrangement in layout for slot, condition in enumerate(arrangement))


@pytest.mark.parametrize("design", ["A", "B", "C"])
def test_every_list_shows_each_condition_five_times_at_each_position(design):
    for list_id in range(n_lists(design, N_TRIALS)):
        counts = _position_counts(arrangements(design, list_id, N_TRIALS))
        assert counts == {(c, s): 5 for c in range(3) for s in range(3)}, (design, list_id)


def test_design_b_block_of_six_sees_each_utterance_in_every_arrangement_once():
    cells = Counter((u, a) for p in range(6) for u, a in enumerate(arrangements("B", p, N_TRIALS)))
    assert cells == {(u, a): 1 for u in range(N_TRIALS) for a in ARRANGEMENTS}


def _is_balanced(layout: list[tuple[int, int, int]], per_cell: int) -> bool:
    return _position_counts(layout) == {(c, s): per_cell for c in range(3) for s in range(3)}


def test_design_r_shows_each_condition_five_times_at_each_position_for_every_seed():
    for seed in range(3000):
        layout = arrangements("R", 0, N_TRIALS, seed=seed)
        assert len(layout) == N_TRIALS and _is_balanced(layout, 5), seed
    for n_trials in (3, 6, 9, 30):
        assert all(_is_balanced(design_r_arrangements(seed, n_trials), n_trials // 3) for seed in range(200))


def test_design_r_is_reproduced_by_its_seed_and_differs_between_participants():
    assert design_r_arrangements(12345, N_TRIALS) == design_r_arrangements(12345, N_TRIALS)
    layouts = {tuple(design_r_arrangements(seed, N_TRIALS)) for seed in range(500)}
    assert len(layouts) == 500
    assert n_lists("R", N_TRIALS) == 1  # one list: nothing to fill, every participant draws their own


def test_design_r_draws_every_balanced_assignment_equally_often():
    """For 6 trials the balanced assignments can be listed: 900 of the 6^6 sequences; each is drawn with the
    same probability (counts within 6 standard deviations of the mean over 90,000 seeds)."""
    n_trials, draws = 6, 90_000
    balanced = {seq for seq in itertools.product(ARRANGEMENTS, repeat=n_trials) if _is_balanced(list(seq), 2)}
    assert len(balanced) == 900
    counts = Counter(tuple(design_r_arrangements(seed, n_trials)) for seed in range(draws))
    assert set(counts) == balanced
    mean = draws / len(balanced)
    assert max(abs(c - mean) for c in counts.values()) < 6 * math.sqrt(mean)
    # for 15 trials: the number of L1 arrangements follows its count of sequences, and every utterance meets
    # every arrangement equally often
    weights = {a: 1 / (math.factorial(a) * math.factorial(5 - a)) ** 3 for a in range(6)}
    n = 6000
    layouts = [design_r_arrangements(seed, N_TRIALS) for seed in range(n)]
    by_l1 = Counter(sum(arr in L1 for arr in layout) // 3 for layout in layouts)
    for a, w in weights.items():
        p = w / sum(weights.values())
        assert abs(by_l1[a] - n * p) <= 6 * math.sqrt(n * p * (1 - p)) + 1, (a, by_l1[a], n * p)
    cells = Counter((u, arr) for layout in layouts for u, arr in enumerate(layout))
    p = 1 / 6
    assert all(
        abs(cells[(u, arr)] - n * p) <= 6 * math.sqrt(n * p * (1 - p))
        for u in range(15)
        for arr in ARRANGEMENTS
    )
    assert all(arr in L1 or arr in L2 for layout in layouts[:50] for arr in layout)


def test_the_paper_definition_uses_the_papers_placement():
    """Section 5.2: counts distributed equally (each condition 5 times left, centre, right), then positions at
    random: design R, in study/definitions/paper.json."""
    definition, raw = load_definition(DEFAULT_DEFINITION)
    assert raw["design"] == "R" and definition.n_lists == 1 and definition.n_trials == N_TRIALS


def test_design_a_uses_one_latin_square_and_c_fills_every_cell_five_times():
    a_arrangements = {a for p in range(3) for a in arrangements("A", p, N_TRIALS)}
    assert len(a_arrangements) == 3
    c_cells = Counter((u, a) for p in range(30) for u, a in enumerate(arrangements("C", p, N_TRIALS)))
    assert c_cells == {(u, a): 5 for u in range(N_TRIALS) for a in ARRANGEMENTS}
    for p in range(30):  # within each participant all six arrangements appear
        assert set(arrangements("C", p, N_TRIALS)) == set(ARRANGEMENTS)


def test_designs_refuse_what_they_cannot_balance():
    with pytest.raises(DesignError, match="multiple of 3, got 14"):
        n_lists("B", 14)
    with pytest.raises(DesignError, match="lists 0..5, got 6"):
        arrangements("B", 6, N_TRIALS)
    with pytest.raises(DesignError, match="one of"):
        n_lists("D", 15)
    with pytest.raises(DesignError, match="design R draws each participant's arrangements from the"):
        arrangements("R", 0, N_TRIALS)
    with pytest.raises(DesignError, match="lists 0..0, got 1"):
        arrangements("R", 1, N_TRIALS, seed=3)


def test_trial_order_is_a_reproducible_permutation():
    assert sorted(trial_order(7, N_TRIALS)) == list(range(N_TRIALS))
    assert trial_order(7, N_TRIALS) == trial_order(7, N_TRIALS)
    assert len({tuple(trial_order(seed, N_TRIALS)) for seed in range(20)}) == 20


def _realised(app, study_pk: int) -> dict[str, dict]:
    """Per participant of the study, from the database: list id, seed, order, and per rating trial (utterance
    index, conditions at l/c/r); the pages of in-trial checks after the rating trials are left out."""
    with app.app_context():
        s = get_session()
        rows = s.execute(
            select(Participant.public_id, Participant.id, Participant.list_id, Participant.seed,
                   Participant.trial_order, Trial.trial_index, Utterance.manifest_index, TrialSlot.slot,
                   Stimulus.condition)
            .join(Trial, Trial.participant_pk == Participant.id)
            .join(Utterance, Utterance.id == Trial.utterance_pk)
            .join(TrialSlot, TrialSlot.trial_pk == Trial.id)
            .join(Stimulus, Stimulus.id == TrialSlot.stimulus_pk)
            .where(Participant.study_pk == study_pk, Trial.trial_index < N_TRIALS)
        ).all()  # fmt: skip
    out: dict[str, dict] = {}
    for pid, pk, list_id, seed, order, trial_index, u, slot, condition in rows:
        p = out.setdefault(pid, {"pk": pk, "list_id": list_id, "seed": seed, "order": order, "trials": {}})
        p["trials"].setdefault(trial_index, [u, [None, None, None]])[1][slot] = condition
    return out


def _run_design(app, tmp_path: Path, design: str):
    """Make a study of `design` the active one in `app`'s database (SQLite or PostgreSQL); its ActiveStudy."""
    definition = json.loads(DEFAULT_DEFINITION.read_text(encoding="utf-8"))
    definition["design"] = design
    path = tmp_path / f"design-{design}.json"
    path.write_text(json.dumps(definition), encoding="utf-8")
    manifest = write_stimulus_folder(tmp_path / f"stimuli-{design}", study_id=f"design-{design}")
    with app.app_context():
        load_stimuli(manifest, definition_path=path, replace=True)
        study = active_study()
    assert study.definition.design == design
    return study


def test_sixty_simulated_participants_are_balanced_by_count(app, tmp_path):
    study = _run_design(app, tmp_path, "B")
    with app.app_context():
        for _ in range(60):
            start_participant(study, language="en")
    people = _realised(app, study.pk)
    assert len(people) == 60
    assert Counter(p["list_id"] for p in people.values()) == {list_id: 10 for list_id in range(6)}
    for p in people.values():
        trials = p["trials"]
        assert len(trials) == N_TRIALS
        assert Counter((c, s) for _, conds in trials.values() for s, c in enumerate(conds)) == {
            (c, s): 5 for c in CONDITIONS for s in range(3)
        }
        # the stored order is the seed's shuffle, and each utterance appears once
        assert [u for _, (u, _) in sorted(trials.items())] == p["order"] == trial_order(p["seed"], N_TRIALS)
    # allocated least-filled first: participants 6k..6k+5 form a block with one of each list, and every block
    # of 6 sees each utterance in each of the 6 arrangements exactly once
    started = sorted(people, key=lambda pid: people[pid]["pk"])
    for block in range(10):
        members = [people[pid] for pid in started[6 * block : 6 * block + 6]]
        assert sorted(m["list_id"] for m in members) == list(range(6))
        cells = Counter((u, tuple(conds)) for m in members for u, conds in m["trials"].values())
        assert len(cells) == N_TRIALS * 6 and set(cells.values()) == {1}


def _start_concurrently(app, n: int) -> list[int]:
    def start(_: int) -> int:
        w = Walker(app)
        w.start()
        return w.participant().list_id

    with ThreadPoolExecutor(max_workers=8) as pool:
        return list(pool.map(start, range(n)))


def test_lists_stay_balanced_under_concurrent_starts(app, tmp_path):
    study = _run_design(app, tmp_path, "B")
    n = 24
    lists = _start_concurrently(app, n)
    assert Counter(lists) == {list_id: n // 6 for list_id in range(6)}
    assert len(_realised(app, study.pk)) == n


def _realised_layout(person: dict) -> list[tuple[int, int, int]]:
    """Per utterance (manifest order), the arrangement a participant saw, as condition indices."""
    by_utterance = {u: conds for u, conds in person["trials"].values()}
    return [tuple(CONDITIONS.index(c) for c in by_utterance[u]) for u in range(N_TRIALS)]


def test_design_r_through_the_app_draws_each_participants_balanced_placement_from_its_seed(app, tmp_path):
    """The paper's placement as allocated, also under concurrent starts: every participant sees each condition
    5 times at each position, in the assignment its stored seed reproduces, different between participants."""
    study = _run_design(app, tmp_path, "R")
    assert study.definition.n_lists == 1
    with app.app_context():
        for _ in range(20):
            start_participant(study, language="en")
    assert Counter(_start_concurrently(app, 16)) == {0: 16}
    people = _realised(app, study.pk)
    assert len(people) == 36
    layouts = []
    for p in people.values():
        assert len(p["trials"]) == N_TRIALS
        layout = _realised_layout(p)
        assert _is_balanced(layout, 5)
        assert layout == design_r_arrangements(p["seed"], N_TRIALS)  # stored seed -> the same placement
        assert (
            [u for _, (u, _) in sorted(p["trials"].items())] == p["order"] == trial_order(p["seed"], N_TRIALS)
        )
        layouts.append(tuple(layout))
    assert len(set(layouts)) == len(layouts)


def test_design_c_through_the_app_fills_every_cell_five_times(tmp_path, stimuli_dir):
    definition = json.loads(DEFAULT_DEFINITION.read_text(encoding="utf-8"))
    definition["design"] = "C"
    path = tmp_path / "design-c.json"
    path.write_text(json.dumps(definition), encoding="utf-8")
    app = create_app(app_config(f"sqlite:///{tmp_path / 'c.db'}"))
    with app.app_context():
        init_db()
        load_stimuli(stimuli_dir / "manifest.json", definition_path=path)
        study = active_study()
        assert study.definition.n_lists == 30
        for _ in range(30):
            start_participant(study, language="en")
    people = _realised(app, study.pk)
    assert sorted(p["list_id"] for p in people.values()) == list(range(30))
    cells = Counter((u, tuple(conds)) for p in people.values() for u, conds in p["trials"].values())
    assert len(cells) == N_TRIALS * 6 and set(cells.values()) == {5}
    app.extensions["study_db"].engine.dispose()
