"""Which study is running: the one active row of `studies` with its parsed definition and stimulus folder.
Read by allocation, the participant and researcher pages and the export.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

from flask import current_app
from sqlalchemy import select
from sqlalchemy.orm import Session

from study.db import get_session
from study.definition import StudyDefinition, definition_from_dict
from study.models import Study


@dataclass(frozen=True)
class ActiveStudy:
    pk: int
    study_id: str
    definition: StudyDefinition
    stimuli_dir: Path


@functools.lru_cache(maxsize=16)
def _parsed_definition(study_pk: int, definition_sha256: str, source: str, raw: str) -> StudyDefinition:
    # keyed by the stored hash: a study's definition never changes, so caching it is not mutable process state
    return definition_from_dict(json.loads(raw), source=source)


def active_study(session: Session | None = None) -> ActiveStudy | None:
    """The study that new participants join, or None before `load-stimuli`."""
    session = session or get_session()
    row = session.scalars(select(Study).where(Study.is_active)).one_or_none()
    if row is None:
        return None
    definition = _parsed_definition(
        row.id, row.definition_sha256, f"definition of study {row.study_id}", json.dumps(row.definition)
    )
    folder = current_app.config.get("STIMULI_DIR") or row.stimuli_dir
    return ActiveStudy(pk=row.id, study_id=row.study_id, definition=definition, stimuli_dir=Path(folder))
