"""The server enforces listening (study/listening.py), on SQLite and PostgreSQL: a trial's answers are stored
only once the server has this trial's play and the end of its audio, at least the clip's length (minus the
stated tolerance) of server time apart; otherwise 409 with the page's message and nothing stored. Response
times of 0, below the minimum or longer than the page was open by the server's clock are refused, and a late
`ended` refuses nothing. The app's clock is advanced, never slept.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from types import SimpleNamespace

import pytest
from sqlalchemy import select
from studyflow import LISTEN_MARGIN_S, Walker, answers, row_counts

from study.db import get_session
from study.i18n import MESSAGES
from study.listening import LISTEN_TOLERANCE_S, RESPONSE_TIME_SLACK_S, playback
from study.models import Participant, Trial
from study.payload import MIN_RESPONSE_TIME_MS
from study.testing import wav_duration_s

BODY = {"answers": answers(4), "response_time_ms": 1500}


def _at_trial_0(app) -> tuple[Walker, dict]:
    """A participant at trial 0, its page open but not played; (walker, the page's config)."""
    w = Walker(app)
    w.start()
    w.pass_sound_check(listen=False)
    return w, w.open_trial(0, listen=False)


def _event(config: dict, w: Walker, kind: str, t_ms: float = 0.0) -> None:
    r = w.client.post(
        config["events_url"],
        json={"events": [{"type": kind, "t_client_ms": t_ms, "audio_time_s": 0.0}]},
        headers={"X-CSRFToken": config["csrf_token"]},
    )
    assert r.status_code == 204


def _post(w: Walker, config: dict, body: dict = BODY):
    return w.client.post(config["submit_url"], json=body, headers={"X-CSRFToken": config["csrf_token"]})


def _duration_s(w: Walker, config: dict) -> float:
    return wav_duration_s(w.client.get(config["audio_url"]).data)


def _refused(app, w: Walker, config: dict, before: dict, *, detail: str):
    r = _post(w, config)
    assert r.status_code == 409, r.text
    assert r.json["code"] == "listen_first" and r.json["error"] in {
        m["listen_first"] for m in MESSAGES.values()
    }
    assert detail in r.json["detail"], r.json["detail"]
    assert "slot" not in r.json  # a side-by-side page has one playback: no slot to name
    after = row_counts(app)
    assert (after["ratings"], after["submitted"]) == (before["ratings"], before["submitted"])


def test_answers_without_any_play_event_are_refused_and_nothing_stored(app):
    w, config = _at_trial_0(app)
    _refused(app, w, config, row_counts(app), detail="trial 0: the server has no play event of this trial")


def test_answers_after_a_play_without_its_end_are_refused(app):
    w, config = _at_trial_0(app)
    _event(config, w, "play")
    w.clock.advance(60)
    _refused(app, w, config, row_counts(app), detail="a play but no end of the audio")


def test_too_short_a_listening_time_is_refused_and_the_full_one_accepted(app):
    w, config = _at_trial_0(app)
    duration_s = _duration_s(w, config)
    # the page's ended arrived sooner after its play than the clip lasts, beyond the tolerance
    w.listen(config, played_s=duration_s - LISTEN_TOLERANCE_S - 0.2)
    _refused(app, w, config, row_counts(app), detail=f"the clip lasts {duration_s:.2f} s, but the server saw")
    # played again to the end (a replay): now the answers are taken
    _event(config, w, "replay", 9000.0)
    w.clock.advance(duration_s)
    _event(config, w, "ended", 9000.0 + 1000 * duration_s)
    r = _post(w, config)
    assert r.status_code == 200 and r.json["status"] == "saved"
    assert row_counts(app)["submitted"] == 1


def test_the_tolerance_is_the_stated_one(app):
    w, config = _at_trial_0(app)
    duration_s = _duration_s(w, config)
    w.listen(config, played_s=duration_s - LISTEN_TOLERANCE_S + 0.01)  # just within it
    assert _post(w, config).status_code == 200


def test_a_pause_does_not_end_a_playback_and_a_reload_plays_again(app):
    w, config = _at_trial_0(app)
    duration_s = _duration_s(w, config)
    _event(config, w, "play", 0.0)
    w.clock.advance(duration_s / 2)
    _event(config, w, "visibility_hidden", 1000 * duration_s / 2)
    _event(config, w, "pause", 1000 * duration_s / 2)
    w.clock.advance(5)
    _event(config, w, "play", 1000 * duration_s / 2 + 5000)  # resumed: the same playback goes on
    w.clock.advance(duration_s / 2)
    _event(config, w, "ended", 1000 * duration_s + 5000)
    # a reload shows the page again, unanswered; the server still has the playback of the first view
    again = w.open_trial(0, listen=False)
    assert again["submit_url"] == config["submit_url"]
    assert _post(w, again).status_code == 200


@pytest.mark.parametrize(
    "response_time_ms, status",
    [(0, 400), (-1, 400), (MIN_RESPONSE_TIME_MS - 1, 400), (MIN_RESPONSE_TIME_MS, 200)],
)
def test_response_times_below_the_minimum_are_refused(app, response_time_ms, status):
    w, config = _at_trial_0(app)
    w.listen(config)
    before = row_counts(app)
    r = _post(w, config, {"answers": answers(4), "response_time_ms": response_time_ms})
    assert r.status_code == status, r.text
    if status == 400:
        assert r.json["detail"].startswith("response_time_ms: must be a number of milliseconds in 100..")
        assert row_counts(app) == before


def _stored_response_time_ms(app, w: Walker, index: int) -> int | None:
    with app.app_context():
        return (
            get_session()
            .scalars(
                select(Trial.response_time_ms)
                .join(Participant)
                .where(Participant.public_id == w.public_id(), Trial.trial_index == index)
            )
            .one()
        )


def test_a_response_time_longer_than_the_page_was_open_is_refused(app):
    """The bound runs from the save of the step before the page (here trial 0's), not from the start."""
    w, config = _at_trial_0(app)
    w.listen(config)
    assert _post(w, config).status_code == 200
    config = w.open_trial(1)  # opened and played to the end on the app's clock
    w.clock.advance(10)
    open_s = _duration_s(w, config) + LISTEN_MARGIN_S + 10
    before = row_counts(app)
    # longer than trial 1 was open by far more than the test's own running time, shorter than the whole visit
    too_long = round((open_s + RESPONSE_TIME_SLACK_S + 30) * 1000)
    r = _post(w, config, {"answers": answers(4), "response_time_ms": too_long})
    assert r.status_code == 400, r.text
    assert f"response_time_ms: {too_long} ms is longer than the " in r.json["detail"]
    assert "since this page became the participant's next step (+ 5 s)" in r.json["detail"]
    assert row_counts(app) == before
    fits = round((open_s + RESPONSE_TIME_SLACK_S - 1) * 1000)
    assert _post(w, config, {"answers": answers(4), "response_time_ms": fits}).status_code == 200
    assert _stored_response_time_ms(app, w, 1) == fits


def test_an_end_event_that_reaches_the_server_late_does_not_refuse_the_answers(app):
    """The load bench's case: the page's `ended` reached the server long after the audio ended (a restart,
    the page's retry backoff); the page counts its response time from its own end. Every submission of that
    page, retries too, was once refused; now it is saved with the page's time."""
    w, config = _at_trial_0(app)
    duration_s = _duration_s(w, config)
    late_s, answering_s = 3 * RESPONSE_TIME_SLACK_S, 2.0
    _event(config, w, "play", 10.0)
    w.clock.advance(duration_s + late_s)  # the audio ended after duration_s; its event arrives late_s later
    _event(config, w, "ended", 10.0 + 1000 * duration_s)
    w.clock.advance(answering_s)
    response_time_ms = round(1000 * (late_s + answering_s))  # the page's time since its own end
    body = {"answers": answers(4), "response_time_ms": response_time_ms}
    r = _post(w, config, body)
    assert r.status_code == 200 and r.json["status"] == "saved", r.text
    assert _stored_response_time_ms(app, w, 0) == response_time_ms
    assert _post(w, config, body).json["status"] == "already_saved"


def test_an_in_trial_check_must_be_listened_to_as_well(app):
    w = Walker(app)
    w.start()
    w.pass_sound_check()
    loc = "/p/trial/0"
    for index in range(8):  # TC1 comes after 8 trials (paper.json)
        w.open_trial(index)
        r = w.submit(index, {"answers": answers(4), "response_time_ms": 1500}, listen=False)
        loc = r.json["next_url"]
        if loc.startswith("/p/check/"):
            loc = w.answer_check(loc.rsplit("/", 1)[1], 2)
    assert loc == "/p/trial/15" and w.check_of(15) == "TC1"
    config = w.open_trial(15, listen=False)
    check_answers = {"answers": answers(6), "response_time_ms": 1500}
    r = _post(w, config, check_answers)
    assert r.status_code == 409 and r.json["code"] == "listen_first"
    w.listen(config)
    assert _post(w, config, check_answers).json["status"] == "saved"


# ---------------------------------------------------------------- the replay of events, without a database


def _events(*rows: tuple[str, float, float]) -> list[SimpleNamespace]:
    """(type, server seconds, client ms) -> event rows as the table holds them."""
    t0 = datetime(2026, 1, 1, tzinfo=UTC)
    return [
        SimpleNamespace(type=k, received_at=t0 + timedelta(seconds=s), t_client_ms=ms) for k, s, ms in rows
    ]


def test_playback_summary_counts_runs_pauses_and_listening_time():
    seen = playback(
        _events(
            ("play", 0, 0), ("pause", 1, 1000), ("visibility_hidden", 1, 1000), ("play", 4, 1200),
            ("ended", 6, 3200), ("replay", 7, 4000), ("ended", 9, 6000), ("load_error", 9, 6000),
        ),
        duration_s=3.0,
    )  # fmt: skip
    assert (seen.n_plays, seen.n_pauses, seen.n_hidden, seen.n_load_errors) == (2, 1, 1, 1)
    assert seen.complete_play_s == 6.0 and seen.first_end_at == datetime(2026, 1, 1, 0, 0, 6, tzinfo=UTC)
    assert seen.first_play_at == datetime(2026, 1, 1, tzinfo=UTC)
    assert seen.listened_s == 1.0 + 2.0 + 2.0  # the page's clock, not the server's, and never the pause


def test_playback_summary_without_a_complete_run():
    seen = playback(_events(("play", 0, 0), ("ended", 1, 1000)), duration_s=3.0)
    assert seen.first_end_at is None and seen.complete_play_s is None and seen.longest_play_s == 1.0
    assert playback([], duration_s=3.0).n_plays == 0


def test_events_of_a_later_trial_are_refused_and_those_of_an_answered_one_kept(app):
    w, config = _at_trial_0(app)
    ahead = dict(config, events_url="/p/trial/3/events")
    play = {"events": [{"type": "play", "t_client_ms": 0.0, "audio_time_s": 0.0}]}
    before = row_counts(app)
    r = w.client.post(ahead["events_url"], json=play, headers={"X-CSRFToken": config["csrf_token"]})
    assert r.status_code == 409 and r.json["code"] == "out_of_order"
    assert row_counts(app) == before
    w.listen(config)
    assert _post(w, config).status_code == 200
    # the page's beacon as it is left, after the save: still logged
    _event(config, w, "visibility_hidden", 99999.0)
    assert row_counts(app)["events"] == before["events"] + 3
