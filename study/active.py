"""Which study is running: the one active row of `studies` with its parsed definition, spoken-check clips and
stimulus folder. Read by allocation, the participant and researcher pages and the export.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

from flask import current_app
from sqlalchemy import select
from sqlalchemy.orm import Session

from study.checks import CheckClips, clips_from_json
from study.db import get_session
from study.definition import StudyDefinition, definition_from_dict
from study.models import Study


@dataclass(frozen=True)
class ActiveStudy:
    pk: int
    study_id: str
    definition: StudyDefinition
    stimuli_dir: Path
    checks: CheckClips


@functools.lru_cache(maxsize=16)
def _parsed_definition(study_pk: int, definition_sha256: str, source: str, raw: str) -> StudyDefinition:
    # keyed by the stored hash: a study's definition never changes, so caching it is not mutable process state
    return definition_from_dict(json.loads(raw), source=source)


@functools.lru_cache(maxsize=16)
def _parsed_checks(study_pk: int, checks_sha256: str, raw: str) -> CheckClips:
    return clips_from_json(json.loads(raw))


def active_study(session: Session | None = None) -> ActiveStudy | None:
    """The study that new participants join, or None before `load-stimuli`."""
    session = session or get_session()
    row = session.scalars(select(Study).where(Study.is_active)).one_or_none()
    if row is None:
        return None
    definition = _parsed_definition(
        row.id, row.definition_sha256, f"definition of study {row.study_id}", json.dumps(row.definition)
    )
    checks = _parsed_checks(row.id, row.checks_sha256 or "", json.dumps(row.checks or {"clips": []}))
    folder = current_app.config.get("STIMULI_DIR") or row.stimuli_dir
    return ActiveStudy(
        pk=row.id, study_id=row.study_id, definition=definition, stimuli_dir=Path(folder), checks=checks
    )
