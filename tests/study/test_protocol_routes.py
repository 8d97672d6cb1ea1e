"""The slider and pairwise protocols (and side-by-side pages of 2 and 4 figures) through their routes, on
SQLite and PostgreSQL: whole sessions end to end, every slot listened to before its slider or the page counts,
per-slider saving that a reload shows again, HEMVIP check slots scored apart from the ratings, and each bad
input a clear 4xx with nothing stored.
"""

from __future__ import annotations

import base64
import json
import re

import pytest
from protocolflow import ProtocolWalker, activate, definition_file
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from studyflow import row_counts
from video_files import make_video

from study.db import get_session, write_transaction
from study.export import export_rows
from study.files import sha256_file
from study.models import AttentionResponse, Participant, Rating, SliderValue, Stimulus, Trial
from study.testing import RESEARCHER, SYSTEMS_CONDITIONS, trial_config_from, write_stimulus_folder


def _counts(app) -> dict[str, int]:
    with app.app_context():
        drafts = get_session().scalar(select(func.count()).select_from(SliderValue))
    return row_counts(app) | {"drafts": drafts}


@pytest.fixture
def sliders(app, systems_dir, tmp_path):
    """The app running genea-sliders.json (human-likeness and appropriateness groups) on the systems set."""
    return activate(app, systems_dir / "manifest.json", definition_file(tmp_path, "genea-sliders"))


@pytest.fixture
def pairwise(app, systems_dir, tmp_path):
    return activate(app, systems_dir / "manifest.json", definition_file(tmp_path, "pairwise"))


def _at_first_page(app) -> tuple[ProtocolWalker, dict]:
    w = ProtocolWalker(app)
    assert w.start() == "/p/"
    assert w.pass_sound_check(listen=False) == "/p/trial/0"
    return w, w.page(0)


# ---------------------------------------------------------------- sliders


def test_two_slider_sessions_fill_both_groups_and_every_answer_is_exported(app, sliders):
    walkers = [ProtocolWalker(app), ProtocolWalker(app)]
    for k, w in enumerate(walkers):
        assert w.complete(value_for=lambda config, slot, k=k: 10 * k + int(slot[4:])) == "/p/end"
    d = sliders.definition
    with app.app_context():
        s = get_session()
        people = {p.public_id: p for p in s.scalars(select(Participant))}
        checks = s.scalars(select(AttentionResponse)).all()
        rows = list(export_rows())
    assert sorted(p.group_id for p in people.values()) == ["appropriateness", "human-likeness"]
    assert all(p.status == "completed" and not p.excluded for p in people.values())
    # 3 HEMVIP check slots each, scored apart: passed, on the slider's scale, never a rating
    assert sorted((c.check_id, c.kind, c.passed, c.answer) for c in checks) == sorted(
        (c.id, "slot", True, c.answer) for c in d.slot_checks for _ in walkers
    )
    for pid, p in people.items():
        group = d.group(p.group_id)
        mine = [r for r in rows if r["participant_id"] == pid]
        # every page shows every condition of the group once (complete pages), the check slot not exported
        assert len(mine) == d.n_trials * len(group.conditions)
        assert {r["question"] for r in mine} == {group.questions[0].id}
        for page in range(d.n_trials):
            shown = sorted(r["condition"] for r in mine if r["trial_index"] == page)
            assert shown == sorted(group.conditions)
        assert all(r["position"].startswith("slot") and r["other_condition"] == "" for r in mine)
        assert all(r["excluded"] == "false" and 0 <= r["rating"] <= 100 for r in mine)
    with app.app_context():
        assert get_session().scalar(select(func.count()).select_from(SliderValue)) == 0  # drafts dropped


def test_a_slider_unlocks_only_after_its_own_slot_played_to_the_end(app, sliders):
    w, config = _at_first_page(app)
    first, second = config["slots"][:2]
    assert config["protocol"] == "sliders" and not config["audio"] and config["figure"] == "humanoid"
    assert [s["slot"] for s in config["slots"]] == config["limits"]["slots"]
    assert not any(s["listened"] for s in config["slots"]) and all(
        s["value"] is None for s in config["slots"]
    )
    before = _counts(app)
    refused = w.set_slider(config, first["slot"], 50)
    assert refused.status_code == 409 and refused.json["code"] == "listen_first"
    # the refusal names the slot (the page outlines it and focuses its play button)
    assert first["slot"] in refused.json["detail"] and refused.json["slot"] == first["slot"]
    # a playback that stopped short of the end unlocks nothing
    w.play(config, first, played_s=0.5)
    assert w.set_slider(config, first["slot"], 50).json["code"] == "listen_first"
    w.play(config, first)
    assert w.set_slider(config, first["slot"], 50).json == {"status": "stored"}
    # the other slot is still locked: listening is per slot
    locked = w.set_slider(config, second["slot"], 50).json
    assert locked["code"] == "listen_first" and locked["slot"] == second["slot"]
    after = _counts(app)
    assert after["drafts"] == before["drafts"] + 1 and after["ratings"] == before["ratings"]


BAD_VALUES = {"101": 101, "-1": -1, "50.5": 50.5, "'50'": "50", "true": True, "null": None}


@pytest.mark.parametrize("value", BAD_VALUES.values(), ids=BAD_VALUES.keys())
def test_a_slider_value_off_the_scale_is_refused_and_nothing_stored(app, sliders, value):
    w, config = _at_first_page(app)
    slot = config["slots"][0]
    w.play(config, slot)
    before = _counts(app)
    r = w.set_slider(config, slot["slot"], value)
    assert r.status_code == 400 and r.json["code"] == "bad_request"
    assert "must be an integer 0..100" in r.json["detail"]
    answers = {s["slot"]: 50 for s in config["slots"]} | {slot["slot"]: value}
    r = w.submit_page(config, answers)
    assert r.status_code == 400 and slot["slot"] in r.json["detail"]
    assert _counts(app) == before


def test_slots_of_another_page_forged_pages_and_incomplete_pages_are_refused(app, sliders):
    w, config = _at_first_page(app)
    n = len(config["slots"])
    for slot in config["slots"]:
        w.play(config, slot)
    before = _counts(app)
    foreign = f"slot{n + 2}"  # a slot no page of this participant has at this place
    r = w.set_slider(config, foreign, 50)
    assert r.status_code == 400 and foreign in r.json["detail"] and "this page's slots" in r.json["detail"]
    r = w.events(config, {"type": "play", "t_client_ms": 1.0, "slot": foreign})
    assert r == 400
    assert w.events(config, {"type": "play", "t_client_ms": 1.0}) == 400  # a slider page's events name a slot
    # a later page (not the current one), and a page that does not exist
    later = w.client.post(
        "/p/trial/5/value", json={"slot": "slot1", "value": 50}, headers={"X-CSRFToken": config["csrf_token"]}
    )
    assert later.status_code == 409 and later.json["code"] == "out_of_order"
    missing = w.client.post(
        "/p/trial/99/value",
        json={"slot": "slot1", "value": 50},
        headers={"X-CSRFToken": config["csrf_token"]},
    )
    assert missing.status_code == 404
    # the answers must name exactly the page's slots
    slots = {s["slot"]: 50 for s in config["slots"]}
    for body in ({**slots, foreign: 50}, dict(list(slots.items())[1:]), {"slot1": {"x": 50}}):
        r = w.submit_page(config, body)
        assert r.status_code == 400 and r.json["code"] == "bad_request", body
    no_csrf = w.client.post(config["value_url"], json={"slot": "slot1", "value": 50})
    assert no_csrf.status_code == 400 and no_csrf.json["code"] == "csrf"
    assert _counts(app) == before


def test_a_page_with_an_unplayed_slot_is_refused_naming_the_slot(app, sliders):
    w, config = _at_first_page(app)
    *played, last = config["slots"]
    for slot in played:
        w.play(config, slot)
    before = _counts(app)
    r = w.submit_page(config, {s["slot"]: 60 for s in config["slots"]})
    assert r.status_code == 409 and r.json["code"] == "listen_first" and last["slot"] in r.json["detail"]
    assert r.json["slot"] == last["slot"]  # the page outlines this slot and focuses its play button
    assert _counts(app) == before
    w.play(config, last)
    saved = w.submit_page(config, {s["slot"]: 60 for s in config["slots"]})
    assert saved.status_code == 200 and saved.json == {"status": "saved", "next_url": "/p/trial/1"}


def test_slider_values_survive_a_reload_and_a_submitted_page_never_changes(app, sliders):
    w, config = _at_first_page(app)
    a, b = config["slots"][:2]
    w.play(config, a)
    assert w.set_slider(config, a["slot"], 30).status_code == 200
    assert w.set_slider(config, a["slot"], 35).status_code == 200  # moved again: the draft follows it
    reloaded = w.page(0)
    state = {s["slot"]: (s["listened"], s["value"]) for s in reloaded["slots"]}
    assert state[a["slot"]] == (True, 35) and state[b["slot"]] == (False, None)
    for slot in reloaded["slots"]:
        if not slot["listened"]:
            w.play(reloaded, slot)
    answers = {s["slot"]: 35 if s["slot"] == a["slot"] else 70 for s in reloaded["slots"]}
    assert w.submit_page(reloaded, answers).json["status"] == "saved"
    before = _counts(app)
    assert w.submit_page(reloaded, answers).json["status"] == "already_saved"
    changed = w.submit_page(reloaded, answers | {a["slot"]: 36})
    assert changed.status_code == 409 and changed.json["code"] == "answer_changed"
    assert w.set_slider(reloaded, a["slot"], 35).json == {"status": "already_saved"}
    moved = w.set_slider(reloaded, a["slot"], 90)
    assert moved.status_code == 409 and moved.json["code"] == "answer_changed"
    assert _counts(app) == before
    with app.app_context():
        stored = get_session().scalars(select(Rating.rating).join(Trial).where(Trial.trial_index == 0)).all()
    assert sorted(stored) == sorted(v for v in answers.values())


def test_a_check_slot_answered_off_its_tolerance_screens_out(app, sliders):
    d = sliders.definition
    check = d.slot_checks[0]
    w = ProtocolWalker(app)
    assert w.complete(checks={check.id: check.answer + check.tolerance + 1}) == "/p/end"
    p = w.participant()
    assert (p.status, p.excluded, p.failed_attention_checks) == ("screened_out", True, 1)
    with app.app_context():
        response = get_session().scalars(select(AttentionResponse)).one()
        done = get_session().scalar(
            select(func.count()).select_from(Trial).where(Trial.submitted_at.is_not(None))
        )
    assert (response.check_id, response.kind, response.passed) == (check.id, "slot", False)
    assert response.max_deviation == check.tolerance + 1 and response.position.startswith("slot")
    assert done == check.on_page  # the participation ended on the check's page
    end = w.client.get("/p/end")
    assert end.status_code == 200 and "TEST-SCREENED" in end.text


def test_the_check_slot_plays_its_clip_behind_an_opaque_token(app, sliders):
    d = sliders.definition
    check = d.slot_checks[0]
    w = ProtocolWalker(app)
    w.start()
    w.pass_sound_check(listen=False)
    for index in range(check.on_page - 1):
        config = w.page(index)
        for slot in config["slots"]:
            w.play(config, slot)
        assert w.submit_page(config, {s["slot"]: 50 for s in config["slots"]}).status_code == 200
    config = w.page(check.on_page - 1)
    (position,) = w.check_slots(check.on_page - 1)
    slot = next(s for s in config["slots"] if s["slot"] == position)
    group = d.group(w.participant().group_id)
    assert len(config["slots"]) == len(group.conditions) + 1  # one slot more than the conditions
    audio = w.client.get(slot["audio_url"])
    assert audio.status_code == 200 and audio.mimetype == "audio/wav"
    assert check.clip not in str(config) and "rate-" not in str(config)


# ---------------------------------------------------------------- pairwise


def test_a_pairwise_session_exports_each_pair_with_the_other_condition(app, pairwise):
    w = ProtocolWalker(app)
    assert w.complete(value_for=lambda config, q: -2) == "/p/end"
    d = pairwise.definition
    with app.app_context():
        rows = [r for r in export_rows() if r["participant_id"] == w.public_id()]
        check = get_session().scalars(select(AttentionResponse)).one()
    assert (check.check_id, check.answer, check.passed) == ("AC1", -1, True)
    assert len(rows) == d.n_trials and all(r["position"] == "left" and r["rating"] == -2 for r in rows)
    pairs = {(r["condition"], r["other_condition"]) for r in rows}
    group = d.groups[0]
    assert pairs == {(a, b) for a in group.conditions for b in group.conditions if a != b}


PAIRWISE_BAD = {"3": 3, "-3": -3, "2.5": 2.5, "'1'": "1", "true": True}


@pytest.mark.parametrize("value", PAIRWISE_BAD.values(), ids=PAIRWISE_BAD.keys())
def test_a_preference_off_the_scale_is_refused(app, pairwise, value):
    w, config = _at_first_page(app)
    w.play(config)
    before = _counts(app)
    r = w.submit_page(config, {"preference": value})
    assert r.status_code == 400 and "answers.preference: must be an integer -2..2" in r.json["detail"]
    assert _counts(app) == before


def test_a_pair_needs_its_playback_and_is_answered_once(app, pairwise):
    w, config = _at_first_page(app)
    assert config["positions"] == ["left", "right"] and len(config["motion_urls"]) == 2
    assert [c["value"] for c in config["scale"]["choices"]] == [2, 1, 0, -1, -2]
    before = _counts(app)
    unplayed = w.submit_page(config, {"preference": 1})
    assert unplayed.status_code == 409 and unplayed.json["code"] == "listen_first"
    assert "slot" not in unplayed.json  # one playback: no slot to name
    for body in ({}, {"preference": 1, "other": 1}, {"left": {"preference": 1}}):
        assert w.submit_page(config, body).status_code == 400
    assert w.events(config, {"type": "play", "t_client_ms": 1.0, "slot": "slot1"}) == 400
    assert _counts(app) == before
    w.play(config)
    assert w.submit_page(config, {"preference": 1}).json["status"] == "saved"
    after = _counts(app)
    assert w.submit_page(config, {"preference": 1}).json["status"] == "already_saved"
    twice = w.submit_page(config, {"preference": -1})
    assert twice.status_code == 409 and twice.json["code"] == "answer_changed"
    assert _counts(app) == after


def test_a_forced_choice_refuses_no_preference(app, systems_dir, tmp_path):
    def forced(d):
        d["scale"] = {"forced_choice": True, "labels": {"en": ["Left", "Right"], "ja": ["左", "右"]}}
        d["attention_checks"][0]["answer"] = 1

    study = activate(app, systems_dir / "manifest.json", definition_file(tmp_path, "pairwise", forced))
    assert (study.definition.scale_min, study.definition.scale_max) == (-1, 1)
    w, config = _at_first_page(app)
    assert [c["value"] for c in config["scale"]["choices"]] == [1, -1] and config["scale"]["forced_choice"]
    w.play(config)
    for value in (0, 2):
        r = w.submit_page(config, {"preference": value})
        assert r.status_code == 400 and "-1 or 1 (a forced choice)" in r.json["detail"]
    assert w.submit_page(config, {"preference": -1}).json["status"] == "saved"


# ---------------------------------------------------------------- side-by-side with 2 and 4 figures


@pytest.mark.parametrize(
    "conditions", [("original", "predicted"), ("original", "predicted", "rnn", "untrained")]
)
def test_side_by_side_pages_of_two_and_four_figures(app, tmp_path, conditions):
    manifest = write_stimulus_folder(
        tmp_path / "set", study_id=f"k{len(conditions)}", n_utterances=12, conditions=SYSTEMS_CONDITIONS
    )

    def k_figures(d):
        d.update(conditions=list(conditions), n_trials=12)

    study = activate(app, manifest, definition_file(tmp_path, "paper", k_figures))
    positions = study.definition.positions
    assert len(positions) == len(conditions)
    w = ProtocolWalker(app)
    assert w.complete() == "/p/end"
    with app.app_context():
        rows = [r for r in export_rows() if r["participant_id"] == w.public_id()]
    cells = {}
    for r in rows:
        cells[r["condition"], r["position"]] = cells.get((r["condition"], r["position"]), 0) + 1
    # each condition 12 / k times at each position, on each of the 3 questions
    assert cells == {(c, p): 3 * 12 // len(conditions) for c in conditions for p in positions}


# ---------------------------------------------------------------- the modules each protocol's pages load

STATIC_LINK_RE = r'<link rel="{rel}" href="/static/[^/"]+/([^"]+)"'
# each protocol's page module and its answer panel (the modules the other protocols' page does not load)
OWN_MODULES = {
    "paper": {"js/trial.js", "js/player/rating.js"},
    "pairwise": {"js/trial.js", "js/player/rating.js"},
    "genea-sliders": {"js/sliders.js", "js/player/slider.js"},
}


@pytest.mark.parametrize("name", OWN_MODULES)
def test_each_protocols_pages_preload_and_prefetch_its_own_modules(app, systems_dir, tmp_path, name):
    activate(app, systems_dir / "manifest.json", definition_file(tmp_path, name))
    w = ProtocolWalker(app)
    welcome = w.client.get("/")
    prefetched = set(re.findall(STATIC_LINK_RE.format(rel="prefetch"), welcome.text))
    w.start()
    instructions = w.client.get("/p/instructions")
    assert set(re.findall(STATIC_LINK_RE.format(rel="prefetch"), instructions.text)) == prefetched
    w.pass_sound_check(listen=False)
    page = w.client.get("/p/trial/0")
    preloaded = re.findall(STATIC_LINK_RE.format(rel="modulepreload"), page.text)
    scripts = set(re.findall(r'<script type="module"[^>]* src="/static/[^/"]+/([^"]+)"', page.text))
    # the page's own scripts and its panel, the player's shared modules, and nothing of another protocol
    own, other = OWN_MODULES[name], set().union(*OWN_MODULES.values()) - OWN_MODULES[name]
    assert scripts <= set(preloaded) and own <= set(preloaded) and not other & set(preloaded)
    assert {"js/trial-files.js", "js/player/stage.js", "js/player/submit.js"} <= set(preloaded)
    assert len(preloaded) == len(set(preloaded))
    # the pages before the first trial fetch exactly what the trial page will load
    assert prefetched == set(preloaded)
    for module in preloaded:
        assert w.client.get(f"/static/{app.config['STATIC_VERSION']}/{module}").status_code == 200, module


# ---------------------------------------------------------------- the researcher's preview


def test_the_preview_shows_any_slider_or_pairwise_page_and_stores_nothing(app, sliders):
    client = app.test_client()
    auth = {"Authorization": "Basic " + base64.b64encode(":".join(RESEARCHER).encode()).decode()}
    url = "/researcher/preview?utterance=utt_0003&conditions=untrained,original,rnn"
    url += "&group=human-likeness&check=HC2"
    page = client.get(url, headers=auth)
    assert page.status_code == 200
    config = trial_config_from(page.text)
    assert config["preview"] and [s["slot"] for s in config["slots"]] == ["slot1", "slot2", "slot3", "slot4"]
    assert all(s["listened"] for s in config["slots"]) and config["slots"][3]["audio_url"]
    assert all(s["audio_url"] is None for s in config["slots"][:3])  # human-likeness: without speech
    assert "untrained" in page.text and "HC2" in page.text  # the preview names what it shows
    before = _counts(app)
    headers = auth | {"X-CSRFToken": config["csrf_token"]}
    bad = client.post(config["value_url"], json={"slot": "slot1", "value": 101}, headers=headers)
    assert bad.status_code == 400
    ok = client.post(config["submit_url"], json={"answers": dict.fromkeys(config["limits"]["slots"], 50),
                                                "response_time_ms": 1000}, headers=headers)  # fmt: skip
    assert ok.status_code == 200 and ok.json["status"] == "preview_not_stored"
    assert client.get(config["slots"][0]["motion_url"], headers=auth).text.startswith("HIERARCHY")
    assert _counts(app) == before
    for wrong in ("conditions=original", "conditions=original,mismatched&group=human-likeness", "check=AC9"):
        assert client.get(f"/researcher/preview?utterance=utt_0003&{wrong}", headers=auth).status_code == 404


# ---------------------------------------------------------------- video stimuli on a slider page


def _video_set(root) -> object:
    """Four utterances x (original, predicted, rnn) with `rnn` as WebM videos of the utterance's speech
    (ffmpeg, at test time): the manifest's kind video, listed by hash like the rest."""
    manifest = write_stimulus_folder(
        root, study_id="videos", n_utterances=4, conditions=("original", "predicted", "rnn")
    )
    data = json.loads(manifest.read_text())
    for stim in data["stimuli"]:
        if stim["condition"] != "rnn":
            continue
        n_frames = round(stim["duration_s"] * 30)
        audio = root / f"audio/{stim['utterance']}.wav"
        path = f"video/{stim['utterance']}/rnn.webm"
        make_video(root / path, audio, n_frames=n_frames, fps=30.0, container="webm")
        (root / stim["path"]).unlink()
        stim.update(kind="video", path=path, sha256=sha256_file(root / path), fps=30.0, n_frames=n_frames,
                    duration_s=n_frames / 30, container="webm", video_codec="vp9", audio_codec="opus",
                    width=160, height=120)  # fmt: skip
    manifest.write_text(json.dumps(data))
    return manifest


@pytest.mark.parametrize("audio", [True, False])
def test_a_video_slot_plays_its_own_sound_is_served_in_ranges_and_counts_its_playback(app, tmp_path, audio):
    manifest = _video_set(tmp_path / "videos")

    def three_pages(d):
        d.update(conditions=["original", "predicted", "rnn"], n_trials=3, attention_checks=[])
        d["groups"] = [dict(d["groups"][0], conditions=["original", "predicted", "rnn"], audio=audio)]

    activate(app, manifest, definition_file(tmp_path, "genea-sliders", three_pages))
    w, config = _at_first_page(app)
    video = next(s for s in config["slots"] if s["kind"] == "video")
    motions = [s for s in config["slots"] if s["kind"] == "motion"]
    assert video["video_url"] and video["motion_url"] is None and video["audio_url"] is None
    assert video["muted"] is (not audio)  # its own sound is the speech: muted when the group rates without it
    assert all((s["audio_url"] is not None) is audio for s in motions)
    whole = w.client.get(video["video_url"])
    assert whole.status_code == 200 and whole.mimetype == "video/webm" and whole.data[:4] == b"\x1aE\xdf\xa3"
    part = w.client.get(video["video_url"], headers={"Range": "bytes=0-99"})
    assert part.status_code == 206 and len(part.data) == 100 and part.headers["Accept-Ranges"] == "bytes"
    assert "ETag" not in part.headers and "Last-Modified" not in part.headers
    # the video's length is its own (n_frames / fps), which the server measures its playback against
    with app.app_context():
        stored = get_session().scalars(select(Stimulus).where(Stimulus.kind == "video")).first()
    w.play(config, motions[0])
    w.play(config, motions[1])
    short = {"type": "play", "t_client_ms": 1.0, "audio_time_s": 0.0, "slot": video["slot"]}
    assert w.events(config, short) == 204
    w.clock.advance(stored.duration_s - 1.0)
    assert w.events(config, dict(short, type="ended")) == 204
    assert w.set_slider(config, video["slot"], 40).json["code"] == "listen_first"
    assert w.events(config, dict(short, type="replay")) == 204
    w.clock.advance(stored.duration_s + 0.05)
    assert w.events(config, dict(short, type="ended")) == 204
    assert w.set_slider(config, video["slot"], 40).json["status"] == "stored"
    saved = w.submit_page(config, {s["slot"]: 40 for s in config["slots"]})
    assert saved.status_code == 200 and saved.json["status"] == "saved"


# ---------------------------------------------------------------- the database's own guard


def test_the_database_refuses_an_answer_off_its_stored_scale(app, sliders):
    """Whatever code path writes an answer, the row's CHECK keeps it on the scale it carries: 0..100 for a
    slider, no 0 in a forced choice, a scale within the protocols' bounds; nothing is stored."""
    _at_first_page(app)  # a participant and their pages
    with app.app_context():
        trial_pk = get_session().scalars(select(Trial.id).where(Trial.trial_index == 0)).first()
    rows = {
        "a slider at 101": Rating(trial_pk=trial_pk, position="slot1", question="q", rating=101,
                                  scale_min=0, scale_max=100),
        "a 1-7 item at 0": Rating(trial_pk=trial_pk, position="left", question="q", rating=0,
                                  scale_min=1, scale_max=7),
        "no preference in a forced choice": Rating(trial_pk=trial_pk, position="left", question="q", rating=0,
                                                   scale_min=-1, scale_max=1, forced_choice=True),
        "a scale beyond the bounds": Rating(trial_pk=trial_pk, position="slot1", question="q", rating=150,
                                            scale_min=0, scale_max=200),
        "an upside-down scale": Rating(trial_pk=trial_pk, position="slot1", question="q", rating=5,
                                       scale_min=7, scale_max=1),
        "a draft at -1": SliderValue(trial_pk=trial_pk, position="slot1", value=-1, scale_min=0,
                                     scale_max=100),
        "a position no protocol has": Rating(trial_pk=trial_pk, position="top", question="q", rating=5,
                                             scale_min=1, scale_max=7),
    }  # fmt: skip
    before = _counts(app)
    for name, row in rows.items():
        with app.app_context(), pytest.raises(IntegrityError):
            with write_transaction() as session:
                session.add(row)
        assert _counts(app) == before, name
    with app.app_context(), write_transaction() as session:  # the same rows on their scales are stored
        session.add(Rating(trial_pk=trial_pk, position="slot1", question="q", rating=100, scale_min=0,
                           scale_max=100))  # fmt: skip
    assert _counts(app)["ratings"] == before["ratings"] + 1
