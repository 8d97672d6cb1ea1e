"""Counterbalancing verified by counting, not by trusting the construction: the pure design functions, the
lists the app really allocates to 60 simulated participants, and balance under concurrent starts.
"""

from __future__ import annotations

import json
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import pytest
from sqlalchemy import select
from studyflow import Walker

from study import create_app
from study.active import active_study
from study.allocation import start_participant
from study.db import get_session, init_db
from study.definition import DEFAULT_DEFINITION
from study.design import ARRANGEMENTS, DesignError, arrangements, n_lists, trial_order
from study.manifest import load_stimuli
from study.models import Participant, Stimulus, Trial, TrialSlot, Utterance
from study.testing import app_config

N_TRIALS = 15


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


def test_trial_order_is_a_reproducible_permutation():
    assert sorted(trial_order(7, N_TRIALS)) == list(range(N_TRIALS))
    assert trial_order(7, N_TRIALS) == trial_order(7, N_TRIALS)
    assert len({tuple(trial_order(seed, N_TRIALS)) for seed in range(20)}) == 20


def _realised(app) -> dict[str, dict]:
    """Per participant, from the database: list id, and per trial (utterance index, conditions at l/c/r)."""
    with app.app_context():
        s = get_session()
        rows = s.execute(
            select(Participant.public_id, Participant.list_id, Participant.seed, Participant.trial_order,
                   Trial.trial_index, Utterance.manifest_index, TrialSlot.slot, Stimulus.condition)
            .join(Trial, Trial.participant_pk == Participant.id)
            .join(Utterance, Utterance.id == Trial.utterance_pk)
            .join(TrialSlot, TrialSlot.trial_pk == Trial.id)
            .join(Stimulus, Stimulus.id == TrialSlot.stimulus_pk)
        ).all()  # fmt: skip
    out: dict[str, dict] = {}
    for pid, list_id, seed, order, trial_index, u, slot, condition in rows:
        p = out.setdefault(pid, {"list_id": list_id, "seed": seed, "order": order, "trials": {}})
        p["trials"].setdefault(trial_index, [u, [None, None, None]])[1][slot] = condition
    return out


def test_sixty_simulated_participants_are_balanced_by_count(app):
    with app.app_context():
        study = active_study()
        for _ in range(60):
            start_participant(study, language="en")
    people = _realised(app)
    assert len(people) == 60
    assert Counter(p["list_id"] for p in people.values()) == {list_id: 10 for list_id in range(6)}
    for p in people.values():
        trials = p["trials"]
        assert len(trials) == N_TRIALS
        assert Counter((c, s) for _, conds in trials.values() for s, c in enumerate(conds)) == {
            (c, s): 5 for c in ("original", "predicted", "mismatched") for s in range(3)
        }
        # the stored order is the seed's shuffle, and each utterance appears once
        assert [u for _, (u, _) in sorted(trials.items())] == p["order"] == trial_order(p["seed"], N_TRIALS)
    # allocated least-filled first: participants 6k..6k+5 form a block with one of each list, and every block
    # of 6 sees each utterance in each of the 6 arrangements exactly once
    with app.app_context():
        started = get_session().scalars(select(Participant.public_id).order_by(Participant.id)).all()
    for block in range(10):
        members = [people[pid] for pid in started[6 * block : 6 * block + 6]]
        assert sorted(m["list_id"] for m in members) == list(range(6))
        cells = Counter((u, tuple(conds)) for m in members for u, conds in m["trials"].values())
        assert len(cells) == N_TRIALS * 6 and set(cells.values()) == {1}


def test_lists_stay_balanced_under_concurrent_starts(app):
    n = 24

    def start(_: int) -> int:
        w = Walker(app)
        w.start()
        return w.participant().list_id

    with ThreadPoolExecutor(max_workers=8) as pool:
        lists = list(pool.map(start, range(n)))
    assert Counter(lists) == {list_id: n // 6 for list_id in range(6)}
    with app.app_context():
        ids = get_session().scalars(select(Participant.public_id)).all()
    assert len(set(ids)) == n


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
    people = _realised(app)
    assert sorted(p["list_id"] for p in people.values()) == list(range(30))
    cells = Counter((u, tuple(conds)) for p in people.values() for u, conds in p["trials"].values())
    assert len(cells) == N_TRIALS * 6 and set(cells.values()) == {5}
    app.extensions["study_db"].engine.dispose()
