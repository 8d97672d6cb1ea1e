"""A participation's steps from the database alone (study/flow.py), with no request: the order of the steps
(the in-trial checks among the trials), the sound check and its attempts, saving answers once and only after
a complete playback, attention checks, exclusion (which ends the participation) and completion.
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
    following_trial_index,
    is_expired,
    load_trial,
    next_step,
    save_attention_check,
    save_trial,
    trial_duration_s,
)
from study.models import Event, Participant, utcnow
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


def _played(study, public_id: str, index: int, at) -> None:
    """This trial's play and end as the server receives them: the clip's length apart."""

    def log(s, p):
        trial = load_trial(s, p, index)
        duration_s = trial_duration_s(study, trial, p.language)
        s.add(Event(trial_pk=trial.id, type="play", t_client_ms=0.0, audio_time_s=0.0, received_at=at))
        end = at + timedelta(seconds=duration_s)
        s.add(Event(trial_pk=trial.id, type="ended", t_client_ms=duration_s * 1000, received_at=end))

    _with_participant(public_id, log)


def _body(value: int, question_ids, response_time_ms: int = 1000) -> dict:
    return {"answers": _answers(value, question_ids), "response_time_ms": response_time_ms}


def _save(study, pid, index, value, now):
    d = study.definition
    return _with_participant(
        pid, lambda s, p: save_trial(s, p, study, index, _body(value, d.question_ids), now)
    )


def test_the_steps_in_order_and_completion(started):
    study, pid = started
    d = study.definition
    assert CONDITIONS == d.conditions
    assert _with_participant(pid, lambda s, p: next_step(s, p, d)) == Step("instructions")
    number = _with_participant(pid, lambda s, p: p.sound_check_number)
    wrong = str((int(number) + 1) % 900 + 100)
    assert _with_participant(pid, lambda s, p: answer_sound_check(p, d, wrong, 0, utcnow())) == "wrong"
    # a wrong answer draws a new number: answer the new one (full-width digits, as a Japanese IME types them)
    number = _with_participant(pid, lambda s, p: p.sound_check_number)
    full_width = "".join(chr(ord("０") + int(c)) for c in number)
    assert (
        _with_participant(pid, lambda s, p: answer_sound_check(p, d, f" {full_width} ", 1, utcnow()))
        == "passed"
    )
    assert _with_participant(pid, lambda s, p: p.sound_check_attempts) == 2
    now = utcnow()
    pages = 0
    while (step := _with_participant(pid, lambda s, p: next_step(s, p, d))).kind != "end":
        now += timedelta(seconds=30)
        if step.kind == "check":
            answer = d.check(step.check_id).answer
            _with_participant(
                pid, lambda s, p, c=step.check_id, a=answer, t=now: save_attention_check(s, p, d, c, a, t)
            )
            continue
        pages += 1
        _played(study, pid, step.trial_index, now - timedelta(seconds=10))
        value = d.check(step.check_id).answer if step.check_id else 4
        assert _save(study, pid, step.trial_index, value, now)[0] == "saved"
    assert pages == d.n_pages == 17
    final = _with_participant(
        pid, lambda s, p: (p.status, p.excluded, p.completed_at, p.failed_attention_checks)
    )
    assert final[:2] == ("completed", False) and final[2] is not None and final[3] == 0


def test_in_trial_checks_come_after_their_trials_in_the_definitions_order(started):
    study, pid = started
    d = study.definition
    tc1, tc2 = d.trial_checks
    assert (d.trial_check_index(tc1.id), d.trial_check_index(tc2.id)) == (15, 16)
    assert following_trial_index(d, Step("trial", trial_index=4)) is None  # AC1, a page, comes next
    assert following_trial_index(d, Step("trial", trial_index=tc1.after_n_trials - 1)) == 15
    assert following_trial_index(d, Step("trial", trial_index=15, check_id=tc1.id)) == tc1.after_n_trials
    assert following_trial_index(d, Step("trial", trial_index=14)) is None  # the end
    # the check's page shows the figures of the trial just before it, with the check's spoken clip
    figures = _with_participant(
        pid,
        lambda s, p: (
            [x.stimulus_pk for x in load_trial(s, p, tc1.after_n_trials - 1).slots],
            [x.stimulus_pk for x in load_trial(s, p, 15).slots],
            load_trial(s, p, 15).check_id,
        ),
    )
    assert figures[0] == figures[1] and figures[2] == tc1.id
    assert trial_duration_s(study, _with_participant(pid, lambda s, p: load_trial(s, p, 15)), "en") == 2.5


def test_saving_is_once_in_order_after_listening_and_never_changes_an_answer(started):
    study, pid = started
    d = study.definition
    _with_participant(pid, lambda s, p: setattr(p, "sound_check_passed_at", utcnow()))
    now = utcnow()
    with pytest.raises(ParticipantError) as unheard:
        _save(study, pid, 0, 3, now)
    assert (unheard.value.status, unheard.value.key) == (409, "listen_first")
    with pytest.raises(ParticipantError) as ahead:
        _save(study, pid, 2, 3, now)
    assert (ahead.value.status, ahead.value.key) == (409, "out_of_order")
    with pytest.raises(ParticipantError) as missing:
        _save(study, pid, d.n_pages, 3, now)
    assert missing.value.status == 404
    _played(study, pid, 0, now - timedelta(seconds=5))
    assert _save(study, pid, 0, 3, now)[0] == "saved"
    # the same answers again (another response time: the page measured anew) change nothing
    again = _with_participant(
        pid, lambda s, p: save_trial(s, p, study, 0, _body(3, d.question_ids, 1500), now)
    )
    assert again == ("already_saved", Step("trial", trial_index=1))
    with pytest.raises(ParticipantError) as changed:
        _save(study, pid, 0, 5, now)
    assert (changed.value.status, changed.value.key) == (409, "answer_changed")


def test_a_failed_attention_check_screens_out_and_expiry_is_by_the_reservation(started):
    study, pid = started
    d = study.definition
    check = d.attention_checks[0]
    assert check.kind == "page"
    now = utcnow()

    def to_the_check(s, p):
        p.sound_check_passed_at = now
        return p.id

    _with_participant(pid, to_the_check)
    for index in range(check.after_n_trials):
        _played(study, pid, index, now - timedelta(seconds=10))
        _save(study, pid, index, 4, now)
    assert _with_participant(pid, lambda s, p: next_step(s, p, d)) == Step("check", check_id=check.id)
    wrong = check.answer % d.scale_max + 1
    after = _with_participant(pid, lambda s, p: save_attention_check(s, p, d, check.id, wrong, now))
    assert after == Step("end")
    excluded = _with_participant(
        pid, lambda s, p: (p.status, p.excluded, p.failed_attention_checks, p.exclusion_reason)
    )
    assert excluded == (
        "screened_out",
        True,
        1,
        f"failed 1 attention check(s), more than {d.max_failed_attention_checks} allowed",
    )
    # the same answer again answers as the first did; another is refused
    assert _with_participant(pid, lambda s, p: save_attention_check(s, p, d, check.id, wrong, now)) == Step(
        "end"
    )
    with pytest.raises(ParticipantError) as changed:
        _with_participant(pid, lambda s, p: save_attention_check(s, p, d, check.id, check.answer, now))
    assert changed.value.key == "answer_changed"
    assert not _with_participant(pid, lambda s, p: is_expired(p, now + timedelta(days=1)))  # it ended
    other = start_participant(study, language="ja")
    later = utcnow() + timedelta(minutes=d.reservation_minutes + 1)
    assert not _with_participant(other, lambda s, p: is_expired(p, utcnow()))
    assert _with_participant(other, lambda s, p: is_expired(p, later))
