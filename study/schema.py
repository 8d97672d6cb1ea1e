"""The study database's schema as one piece: the tables of study/models.py and the `ratings_export` view that
the export and `analysis/report.py --db` read (docs/export.md). `flask init-db` creates it.
"""

from __future__ import annotations

from sqlalchemy import Connection, text

from contracts import EXPORT_COLUMNS
from study.models import Base
from study.protocols import PAIRWISE, POSITIONS

EXPORT_VIEW = "ratings_export"
# Portable SQL (SQLite and PostgreSQL): the active study's answers, one row per rating, the columns of
# contracts/export.schema.json. A participant who has not completed the study is excluded by rule 2 of
# docs/study.md; rule 1 (attention checks) is stored on the row. The answers of an in-trial attention check's
# page (t.check_id set) are not ratings and never exported (nor is a check slot's value, which is stored in
# attention_responses). A pairwise row names the condition on the other side (`other_condition`).
_EXPORT_SELECT = {
    "participant_id": "p.public_id",
    "list_id": "p.list_id",
    "trial_index": "t.trial_index",
    "utterance_id": "u.utterance_id",
    "position": "r.position",
    "condition": "s.condition",
    "question": "r.question",
    "rating": "r.rating",
    "response_time_ms": "t.response_time_ms",
    "submitted_at": "t.submitted_at",
    "excluded": "CASE WHEN p.excluded OR p.status <> 'completed' THEN 'true' ELSE 'false' END",
    "other_condition": "COALESCE(so.condition, '')",
}
RATINGS_EXPORT_VIEW = (
    f"CREATE VIEW {EXPORT_VIEW} AS\nSELECT "
    + ",\n       ".join(f"{_EXPORT_SELECT[c]} AS {c}" for c in EXPORT_COLUMNS)
    + f"""
FROM ratings r
JOIN trials t ON t.id = r.trial_pk
JOIN participants p ON p.id = t.participant_pk
JOIN studies st ON st.id = p.study_pk
JOIN utterances u ON u.id = t.utterance_pk
JOIN trial_slots ts ON ts.trial_pk = t.id AND ts.position = r.position
JOIN stimuli s ON s.id = ts.stimulus_pk
LEFT JOIN trial_slots tso ON tso.trial_pk = t.id AND st.protocol = '{PAIRWISE}' AND tso.position <> r.position
LEFT JOIN stimuli so ON so.id = tso.stimulus_pk
WHERE st.is_active AND t.check_id IS NULL
"""
)
# the order of docs/export.md: participant, trial, position (left ... right, slot1 ... slot10), question
EXPORT_ORDER_BY = (
    " ORDER BY participant_id, trial_index, CASE position "
    + " ".join(f"WHEN '{p}' THEN {i}" for i, p in enumerate(POSITIONS))
    + f" ELSE {len(POSITIONS)} END, question"
)


def create_schema(conn: Connection, *, drop: bool = False) -> None:
    """Every table and the export view (idempotent); `drop=True` first removes them all."""
    conn.execute(text(f"DROP VIEW IF EXISTS {EXPORT_VIEW}"))
    if drop:
        Base.metadata.drop_all(conn)
    Base.metadata.create_all(conn)
    conn.execute(text(RATINGS_EXPORT_VIEW))
