"""A participation's steps from the database alone (study/flow.py), with no request: the order of the steps,
the sound check, saving answers once, attention checks, exclusion and completion.
"""

from __future__ import annotations

from datetime import timedelta

import pytest
from sqlalchemy import select

from study.active import active_study
from study.allocation import start_participant
from study.db import write_transaction
from study.errors import ParticipantError
from study.flow import (
    Step,
    answer_sound_check,
    is_expired,
    next_step,
    save_attention_check,
    save_trial,
)
from study.models import Participant, utcnow
from study.testing import CONDITIONS


def _answers(value: int, question_ids) -> dict[str, dict[str, int]]:
    return {p: {q: value for q in question_ids} for p in ("left", "centre", "right")}


@pytest.fixture
def started(app):
    """(the active study, the public id) of a participant just started, in an app context (no request)."""
    with app.app_context():
        study = active_study()
        yield study, start_participant(study, language="en")


def _with_participant(public_id: str, action):
    with write_transaction() as session:
        participant = session.scalars(select(Participant).where(Participant.public_id == public_id)).one()
        return action(session, participant)


def test_the_steps_in_order_and_completion(started):
    study, pid = started
    d = study.definition
    assert CONDITIONS == d.conditions
    assert _with_participant(pid, lambda s, p: next_step(s, p, d)) == Step("instructions")
    beeps = _with_participant(pid, lambda s, p: p.sound_check_beeps)
    assert _with_participant(pid, lambda s, p: answer_sound_check(p, str(beeps + 1), utcnow())) is False
    # a wrong count draws a new clip: find the new count and answer it
    beeps = _with_participant(pid, lambda s, p: p.sound_check_beeps)
    assert _with_participant(pid, lambda s, p: answer_sound_check(p, f" {beeps} ", utcnow())) is True
    assert _with_participant(pid, lambda s, p: p.sound_check_attempts) == 2
    checks = {c.after_n_trials: c for c in d.attention_checks}
    for index in range(d.n_trials):
        assert _with_participant(pid, lambda s, p: next_step(s, p, d)) == Step("trial", trial_index=index)

        def save(s, p, index=index):
            return save_trial(s, p, d, index, _answers(4, d.question_ids), 1000, utcnow())

        status, step = _with_participant(pid, save)
        assert status == "saved"
        if index + 1 in checks:
            check = checks[index + 1]
            assert step == Step("check", check_id=check.id)
            after = _with_participant(
                pid, lambda s, p, c=check: save_attention_check(s, p, d, c.id, c.answer, utcnow())
            )
            expected = Step("end") if index + 1 == d.n_trials else Step("trial", trial_index=index + 1)
            assert after == expected
    final = _with_participant(pid, lambda s, p: (next_step(s, p, d), p.status, p.excluded, p.completed_at))
    assert final[:3] == (Step("end"), "completed", False) and final[3] is not None


def test_saving_is_once_in_order_and_never_changes_an_answer(started):
    study, pid = started
    d = study.definition
    _with_participant(pid, lambda s, p: setattr(p, "sound_check_passed_at", utcnow()))
    answers = _answers(3, d.question_ids)
    with pytest.raises(ParticipantError) as ahead:
        _with_participant(pid, lambda s, p: save_trial(s, p, d, 2, answers, 10, utcnow()))
    assert (ahead.value.status, ahead.value.key) == (409, "out_of_order")
    with pytest.raises(ParticipantError) as missing:
        _with_participant(pid, lambda s, p: save_trial(s, p, d, d.n_trials, answers, 10, utcnow()))
    assert missing.value.status == 404
    assert _with_participant(pid, lambda s, p: save_trial(s, p, d, 0, answers, 10, utcnow()))[0] == "saved"
    again = _with_participant(pid, lambda s, p: save_trial(s, p, d, 0, answers, 99, utcnow()))
    assert again == ("already_saved", Step("trial", trial_index=1))
    with pytest.raises(ParticipantError) as changed:
        _with_participant(pid, lambda s, p: save_trial(s, p, d, 0, _answers(5, d.question_ids), 10, utcnow()))
    assert (changed.value.status, changed.value.key) == (409, "conflict")


def test_a_failed_attention_check_excludes_and_expiry_is_by_the_reservation(started):
    study, pid = started
    d = study.definition
    check = d.attention_checks[0]

    def to_the_check(s, p):
        p.sound_check_passed_at = utcnow()
        for index in range(check.after_n_trials):
            save_trial(s, p, d, index, _answers(4, d.question_ids), 10, utcnow())
        return next_step(s, p, d)

    assert _with_participant(pid, to_the_check) == Step("check", check_id=check.id)
    wrong = check.answer % d.scale_max + 1
    _with_participant(pid, lambda s, p: save_attention_check(s, p, d, check.id, wrong, utcnow()))
    excluded = _with_participant(
        pid, lambda s, p: (p.excluded, p.failed_attention_checks, p.exclusion_reason)
    )
    assert excluded == (
        True,
        1,
        f"failed 1 attention check(s), more than {d.max_failed_attention_checks} allowed",
    )
    with pytest.raises(ParticipantError) as twice:
        _with_participant(pid, lambda s, p: save_attention_check(s, p, d, check.id, check.answer, utcnow()))
    assert twice.value.key == "out_of_order"
    reserved_until = _with_participant(pid, lambda s, p: p.reserved_until)
    now = utcnow()
    assert not _with_participant(pid, lambda s, p: is_expired(p, now))
    later = now + timedelta(minutes=d.reservation_minutes + 1)
    assert _with_participant(pid, lambda s, p: is_expired(p, later)), reserved_until
