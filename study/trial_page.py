"""The trial page, shared by the participant's trials and the researcher's preview: its JSON config
(<script id="trial-config">, docs/study.md; read by static/js) and the rendered template.
"""

from __future__ import annotations

from flask import g, render_template, url_for
from flask_wtf.csrf import generate_csrf

from study.active import ActiveStudy
from study.design import POSITIONS
from study.i18n import TRIAL_TEXT_KEYS, t
from study.models import Trial
from study.payload import limits


def page_config(
    *,
    trial_index: int,
    n_trials: int,
    audio_url: str,
    motion_urls: list[str],
    prefetch: dict | None,
    submit_url: str,
    events_url: str,
) -> dict:
    """The config every trial page gets: its URLs, the CSRF token, the language and texts, and the limits the
    server enforces on what the page sends (event types, events per batch)."""
    return {
        "trial_index": trial_index,
        "n_trials": n_trials,
        "audio_url": audio_url,
        "motion_urls": motion_urls,
        "prefetch": prefetch,
        "submit_url": submit_url,
        "events_url": events_url,
        "csrf_token": generate_csrf(),
        "lang": g.lang,
        "text": {key: t(key) for key in TRIAL_TEXT_KEYS},
        "limits": limits(),
    }


def _trial_urls(trial: Trial) -> tuple[str, list[str]]:
    audio = url_for("participant.media", token=trial.audio_token)
    motions = [url_for("participant.media", token=s.media_token) for s in trial.slots]
    return audio, motions


def trial_config(study: ActiveStudy, trial: Trial, next_trial: Trial | None) -> dict:
    """A participant's trial: opaque token URLs, no condition named; `next_trial`'s files to prefetch."""
    audio_url, motion_urls = _trial_urls(trial)
    prefetch = None
    if next_trial is not None:
        next_audio, next_motions = _trial_urls(next_trial)
        prefetch = {"audio_url": next_audio, "motion_urls": next_motions}
    return page_config(
        trial_index=trial.trial_index,
        n_trials=study.definition.n_trials,
        audio_url=audio_url,
        motion_urls=motion_urls,
        prefetch=prefetch,
        submit_url=url_for("participant.trial_submit", trial_index=trial.trial_index),
        events_url=url_for("participant.trial_events", trial_index=trial.trial_index),
    )


def render_trial(
    study: ActiveStudy, config: dict, *, heading: str, conditions: list[str] | None = None
) -> str:
    """The trial page; `conditions` (left, centre, right) is shown only on the researcher's preview."""
    d = study.definition
    return render_template(
        "trial.html",
        config=config,
        heading=heading,
        positions=POSITIONS,
        position_labels={p: t(f"position_{p}") for p in POSITIONS},
        questions=[(q.id, q.text[g.lang]) for q in d.questions],
        scale=list(enumerate(d.scale[g.lang], start=d.scale_min)),
        play_label=d.buttons["play"][g.lang],
        submit_label=d.buttons["submit"][g.lang],
        conditions=conditions,
        min_width=d.min_screen_width_px,
        min_height=d.min_screen_height_px,
    )
