"""What a load run measured and whether it lost anything: latency per route from the client's samples and
gunicorn's access log, the server's logged errors, and the check from the database that every confirmed
answer is stored exactly once, the attention checks sit where the flow puts them, the lists stay balanced.
"""

from __future__ import annotations

import re
from collections import Counter, defaultdict
from datetime import timedelta
from pathlib import Path

import numpy as np
from sqlalchemy import func, select, text
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session

from bench.load_participant import Outcome, route_of
from study.allocation import list_fill
from study.definition import StudyDefinition
from study.design import POSITIONS
from study.models import (
    AttentionResponse,
    Participant,
    Rating,
    Stimulus,
    Study,
    Trial,
    TrialSlot,
    utcnow,
)
from study.schema import EXPORT_VIEW

ACCESS_RE = re.compile(r'"(?P<method>[A-Z]+) (?P<path>\S+) HTTP/[\d.]+" (?P<status>\d{3}) \S+ (?P<ms>\d+)ms')


def latency_table(samples: list[tuple[str, int, float]]) -> dict[str, dict[str, float]]:
    """Per route: answered requests (status < 500), failed attempts by status (0: no answer), percentiles of
    the answered ones."""
    by_route: dict[str, list[float]] = defaultdict(list)
    failed: Counter[str] = Counter()
    failed_statuses: dict[str, Counter[int]] = defaultdict(Counter)
    for route, status, ms in samples:
        if 0 < status < 500:
            by_route[route].append(ms)
        else:
            failed[route] += 1
            failed_statuses[route][status] += 1
    table = {}
    for route in sorted(set(by_route) | set(failed)):
        ms = np.asarray(by_route.get(route, [np.nan]))
        p50, p95, p99 = np.percentile(ms, [50, 95, 99])
        table[route] = {
            "n": len(by_route.get(route, [])),
            "failed_attempts": failed[route],
            "failed_statuses": {str(k): v for k, v in sorted(failed_statuses[route].items())},
            "p50_ms": round(float(p50), 1),
            "p95_ms": round(float(p95), 1),
            "p99_ms": round(float(p99), 1),
            "max_ms": round(float(np.max(ms)), 1),
        }
    return table


def server_errors(log_path: Path, limit: int = 20) -> list[str]:
    """The first error lines of the server's log (tracebacks and logged errors), for the report."""
    lines = log_path.read_text(errors="replace").splitlines() if log_path.exists() else []
    return [line for line in lines if "ERROR" in line or "Error" in line][:limit]


def server_samples(access_log: Path) -> list[tuple[str, int, float]]:
    """(route, status, ms) from gunicorn's access log: the time spent in the server, without the client's."""
    out = []
    for line in access_log.read_text(errors="replace").splitlines() if access_log.exists() else []:
        m = ACCESS_RE.search(line)
        if m:
            out.append((route_of(m["method"], m["path"]), int(m["status"]), float(m["ms"])))
    return out


def _checks_in_place(definition: StudyDefinition, n_done: int, answered: set[str]) -> bool:
    """The attention checks a participant with `n_done` rating trials answered has behind it: every check
    due before the last of them, none due after the next (the ones due right now may be open)."""
    return all(
        (c.id in answered) if c.after_n_trials < n_done else (c.id not in answered)
        for c in definition.attention_checks
        if c.after_n_trials != n_done
    )


def verify(engine: Engine, outcomes: list[Outcome], definition: StudyDefinition) -> dict:
    """From the database: each confirmed answer (rating trials and in-trial checks) stored exactly once,
    answered rating trials a prefix with the attention checks in their places and passed, balanced lists, no
    participation stuck (everything answered but not completed), every reservation released once it expires.
    Rating trials are those with `Trial.check_id IS NULL`; only they are exported."""
    n_questions = len(definition.question_ids)
    all_check_ids = {c.id for c in definition.attention_checks}
    with Session(engine) as conn:
        study_pk = conn.scalar(select(Study.id).where(Study.is_active))
        rows = conn.execute(
            select(
                Participant.recruitment_id,
                Trial.trial_index,
                Rating.position,
                Rating.question,
                Rating.rating,
                Trial.check_id,
            )
            .join(Trial, Rating.trial_pk == Trial.id)
            .join(Participant, Trial.participant_pk == Participant.id)
            .where(Participant.study_pk == study_pk)
        ).all()
        duplicated = conn.execute(
            select(Rating.trial_pk, Rating.position, Rating.question)
            .group_by(Rating.trial_pk, Rating.position, Rating.question)
            .having(func.count() > 1)
        ).all()
        participants = conn.scalars(select(Participant).where(Participant.study_pk == study_pk)).all()
        per_trial = conn.execute(
            select(
                Trial.participant_pk,
                Trial.trial_index,
                Trial.check_id,
                Trial.submitted_at,
                func.count(Rating.id),
            )
            .outerjoin(Rating, Rating.trial_pk == Trial.id)
            .join(Participant, Trial.participant_pk == Participant.id)
            .where(Participant.study_pk == study_pk)
            .group_by(Trial.id, Trial.participant_pk, Trial.trial_index, Trial.check_id, Trial.submitted_at)
        ).all()
        attention = conn.execute(
            select(AttentionResponse.participant_pk, AttentionResponse.check_id, AttentionResponse.passed)
            .join(Participant, AttentionResponse.participant_pk == Participant.id)
            .where(Participant.study_pk == study_pk)
        ).all()
        export_rows = conn.execute(text(f"SELECT count(*) FROM {EXPORT_VIEW}")).scalar_one()
        balance_rows = conn.execute(
            select(Participant.id, Trial.id, TrialSlot.position, Stimulus.condition)
            .join(Trial, Trial.participant_pk == Participant.id)
            .join(TrialSlot, TrialSlot.trial_pk == Trial.id)
            .join(Stimulus, TrialSlot.stimulus_pk == Stimulus.id)
            .where(
                Participant.study_pk == study_pk,
                Participant.status == "completed",
                Trial.check_id.is_(None),
            )
        ).all()
        now = utcnow()
        live = list_fill(conn, study_pk, definition.n_lists, now)
        after_expiry = list_fill(
            conn,
            study_pk,
            definition.n_lists,
            now + timedelta(minutes=definition.reservation_minutes, seconds=1),
        )
    stored = {(r[0], r[1], r[2], r[3]): r[4] for r in rows}
    n_stored_ratings = sum(1 for r in rows if r[5] is None)
    confirmed = {
        (o.pid, t, p, q): v
        for o in outcomes
        for t, answers in o.confirmed.items()
        for p, group in answers.items()
        for q, v in group.items()
    }
    lost = [k for k, v in confirmed.items() if stored.get(k) != v]
    unconfirmed = [k for k in stored if k not in confirmed]

    by_pk = {p.id: p for p in participants}
    answered_checks: dict[int, set[str]] = defaultdict(set)
    failed_checks = []
    for participant_pk, check_id, passed in attention:
        answered_checks[participant_pk].add(check_id)
        if not passed:
            failed_checks.append((by_pk[participant_pk].recruitment_id, check_id))
    trials: dict[int, list[tuple[int, bool, int]]] = defaultdict(list)
    partial_trials = []
    for participant_pk, trial_index, check_id, submitted_at, n in per_trial:
        if n != (n_questions * len(POSITIONS) if submitted_at is not None else 0):
            partial_trials.append((by_pk[participant_pk].recruitment_id, trial_index))
        if check_id is None:
            trials[participant_pk].append((trial_index, submitted_at is not None))
    not_prefix, checks_misplaced, stuck, bad_completed = [], [], [], []
    for pk, rows_ in trials.items():
        rows_.sort()
        answered = [s for _, s in rows_]
        n_answered = sum(answered)
        pid = by_pk[pk].recruitment_id
        if answered != [True] * n_answered + [False] * (len(answered) - n_answered):
            not_prefix.append(pid)
        if not _checks_in_place(definition, n_answered, answered_checks[pk]):
            checks_misplaced.append(pid)
        everything = n_answered == definition.n_trials and answered_checks[pk] == all_check_ids
        if by_pk[pk].status == "active" and everything:
            stuck.append(pid)
        if by_pk[pk].status == "completed" and (not everything or by_pk[pk].completed_at is None):
            bad_completed.append(pid)

    slot_counts: dict[int, Counter] = defaultdict(Counter)
    for participant_pk, _, position, condition in balance_rows:
        slot_counts[participant_pk][(position, condition)] += 1
    per_cell = definition.n_trials // len(definition.conditions)
    unbalanced_orders = [
        by_pk[pk].recruitment_id
        for pk, c in slot_counts.items()
        if sorted(c.values()) != [per_cell] * (len(POSITIONS) * len(definition.conditions))
    ]

    completed_per_list = [0] * definition.n_lists
    for p in by_pk.values():
        if p.status == "completed":
            completed_per_list[p.list_id] += 1
    screened_out = [p.recruitment_id for p in by_pk.values() if p.status == "screened_out" or p.excluded]
    simulated = {o.pid for o in outcomes}
    in_db = {p.recruitment_id for p in by_pk.values()}
    checks = {
        "every_confirmed_answer_stored_once": not lost and not duplicated,
        "no_partial_trials": not partial_trials,
        "answered_trials_are_a_prefix": not not_prefix,
        "attention_checks_in_place": not checks_misplaced,
        "every_attention_check_passed": not failed_checks,
        "nobody_screened_out_or_excluded": not screened_out,
        "completed_means_everything_answered": not bad_completed,
        "no_participation_stuck": not stuck,
        "one_participation_per_recruitment_id": in_db <= simulated and len(by_pk) == len(in_db),
        "lists_balanced_within_one": max(live) - min(live) <= 1,
        "reservations_released_on_expiry": after_expiry == completed_per_list,
        "export_view_has_every_rating": export_rows == n_stored_ratings,
        "each_condition_equally_often_per_position": not unbalanced_orders,
    }
    return {
        "passed": all(checks.values()),
        "checks": checks,
        "confirmed_answers": len(confirmed),
        "stored_answers": len(stored),
        "stored_ratings": n_stored_ratings,
        "export_rows": export_rows,
        "lost": len(lost),
        "duplicated": len(duplicated),
        "stored_unconfirmed": len(unconfirmed),
        "participants_in_db": len(by_pk),
        "attention_responses": len(attention),
        "live_per_list": live,
        "completed_per_list": completed_per_list,
        "after_expiry_per_list": after_expiry,
        "examples": {
            "lost": [list(k) for k in lost[:5]],
            "partial_trials": [list(k) for k in partial_trials[:5]],
            "not_prefix": not_prefix[:5],
            "checks_misplaced": checks_misplaced[:5],
            "failed_checks": [list(k) for k in failed_checks[:5]],
            "screened_out": screened_out[:5],
            "stuck": stuck[:5],
            "unbalanced_orders": unbalanced_orders[:5],
        },
    }
