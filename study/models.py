"""The study database: SQLAlchemy 2.0 typed models, the rules that keep answers sound written as constraints.

Loaded stimuli (studies with their protocol and spoken checks, utterances, stimuli), participants with their
group, list and realised pages (rating pages and in-trial attention checks) with their slots, the answers (a
slider page's drafts apart), attention-check results, playback events, and the researcher's credential. The
export view over them is in study/schema.py; the bounds of the constraints come from their one definition
(the positions and protocols of study/protocols.py, the event types of study/payload.py). Every answer row
carries the scale it was given on, and a CHECK keeps the value on that scale.
"""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from study.payload import EVENT_TYPES
from study.protocols import POSITIONS, PROTOCOLS, SCALE_LIMIT, SLOTS


def _one_of(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(v) for v in values)})"


POSITION_CHECK = _one_of("position", POSITIONS)
# active: taking part; completed: every page answered; expired: the reservation ran out; screened_out: ended
# early by the sound check or an exclusion rule (shown the screened-out code, never the completion code)
PARTICIPANT_STATUSES = ("active", "completed", "expired", "screened_out")
CHECK_KINDS = ("page", "trial", "slot")
STIMULUS_KINDS = ("motion", "video")
# the stored scale of an answer row: any integers within +-SCALE_LIMIT, min below max
SCALE_BOUNDS = f"scale_min < scale_max AND scale_min >= -{SCALE_LIMIT} AND scale_max <= {SCALE_LIMIT}"


def _on_scale(column: str) -> str:
    return f"{column} BETWEEN scale_min AND scale_max"


def utcnow() -> datetime:
    return datetime.now(UTC)


def as_utc(dt: datetime) -> datetime:
    """A stored time as an aware UTC datetime: SQLite hands back naive ones, everything stored is UTC."""
    return dt if dt.tzinfo is not None else dt.replace(tzinfo=UTC)


class Base(DeclarativeBase):
    type_annotation_map = {datetime: DateTime(timezone=True)}


class Study(Base):
    """One loaded stimulus set with the definition it runs under; exactly one is active at a time."""

    __tablename__ = "studies"
    __table_args__ = (CheckConstraint(_one_of("protocol", PROTOCOLS), name="study_protocol"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    study_id: Mapped[str] = mapped_column(String(200), unique=True)  # manifest study_id
    manifest_sha256: Mapped[str] = mapped_column(String(64))
    manifest: Mapped[dict] = mapped_column(JSON)
    definition: Mapped[dict] = mapped_column(JSON)
    definition_sha256: Mapped[str] = mapped_column(String(64))
    stimuli_dir: Mapped[str] = mapped_column(Text)
    fps: Mapped[float] = mapped_column(Float)
    checks: Mapped[dict | None] = mapped_column(JSON)  # checks.json of the folder, when it has one
    checks_sha256: Mapped[str | None] = mapped_column(String(64))
    protocol: Mapped[str] = mapped_column(String(16))  # the definition's, for the export view
    is_active: Mapped[bool] = mapped_column(Boolean, default=True)
    loaded_at: Mapped[datetime] = mapped_column(default=utcnow)

    utterances: Mapped[list[Utterance]] = relationship(
        back_populates="study", order_by="Utterance.manifest_index"
    )


class Utterance(Base):
    __tablename__ = "utterances"
    __table_args__ = (
        UniqueConstraint("study_pk", "utterance_id"),
        UniqueConstraint("study_pk", "manifest_index"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    study_pk: Mapped[int] = mapped_column(ForeignKey("studies.id"))
    manifest_index: Mapped[int]  # u of study/design.py: the manifest order
    utterance_id: Mapped[str] = mapped_column(String(200))
    audio_path: Mapped[str] = mapped_column(Text)
    audio_sha256: Mapped[str] = mapped_column(String(64))
    sr: Mapped[int]
    n_samples: Mapped[int]
    duration_s: Mapped[float]

    study: Mapped[Study] = relationship(back_populates="utterances")
    stimuli: Mapped[list[Stimulus]] = relationship(back_populates="utterance")


class Stimulus(Base):
    __tablename__ = "stimuli"
    __table_args__ = (
        UniqueConstraint("utterance_pk", "condition"),
        CheckConstraint(_one_of("kind", STIMULUS_KINDS), name="stimulus_kind"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    utterance_pk: Mapped[int] = mapped_column(ForeignKey("utterances.id"))
    stimulus_id: Mapped[str] = mapped_column(String(300))
    condition: Mapped[str] = mapped_column(String(50))
    path: Mapped[str] = mapped_column(Text)
    sha256: Mapped[str] = mapped_column(String(64))
    duration_s: Mapped[float]
    fps: Mapped[float]
    n_frames: Mapped[int]
    donor: Mapped[str | None] = mapped_column(String(200))
    kind: Mapped[str] = mapped_column(String(8), default="motion")  # motion: BVH; video: MP4 or WebM
    container: Mapped[str | None] = mapped_column(String(8))  # a video's: mp4 or webm

    utterance: Mapped[Utterance] = relationship(back_populates="stimuli")


class Participant(Base):
    """A participation: list reservation, seed and state. `public_id` is the exported participant_id."""

    __tablename__ = "participants"
    __table_args__ = (
        UniqueConstraint("study_pk", "recruitment_id"),
        CheckConstraint(_one_of("status", PARTICIPANT_STATUSES), name="participant_status"),
        CheckConstraint("list_id >= 0", name="participant_list"),
        Index("ix_participants_alloc", "study_pk", "list_id", "status"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    study_pk: Mapped[int] = mapped_column(ForeignKey("studies.id"))
    public_id: Mapped[str] = mapped_column(String(64), unique=True)
    recruitment_id: Mapped[str | None] = mapped_column(String(200))  # PROLIFIC_PID; never exported
    recruitment_study_id: Mapped[str | None] = mapped_column(String(200))
    recruitment_session_id: Mapped[str | None] = mapped_column(String(200))
    group_id: Mapped[str] = mapped_column(String(32))  # the definition's group of the participant's list
    list_id: Mapped[int]
    seed: Mapped[int]
    trial_order: Mapped[list] = mapped_column(JSON)  # utterance indices of the rating pages in page order
    language: Mapped[str] = mapped_column(String(8))
    status: Mapped[str] = mapped_column(String(16), default="active")
    started_at: Mapped[datetime] = mapped_column(default=utcnow)
    reserved_until: Mapped[datetime]
    completed_at: Mapped[datetime | None]
    screened_out_at: Mapped[datetime | None]
    screen_width_px: Mapped[int | None]
    screen_height_px: Mapped[int | None]
    user_agent: Mapped[str | None] = mapped_column(Text)
    # the spoken number the sound check asks for: drawn on the server, sent to the page only as audio
    sound_check_number: Mapped[str] = mapped_column(String(16))
    sound_check_passed_at: Mapped[datetime | None]
    sound_check_attempts: Mapped[int] = mapped_column(default=0)
    # [{"answer": "407", "correct": false}, ...]: each attempt, so a repeated form answers as the first did
    sound_check_log: Mapped[list] = mapped_column(JSON, default=list)
    # the entry page's one-time form id: a repeated consent resumes the participant it started
    consent_nonce: Mapped[str | None] = mapped_column(String(64), unique=True)
    failed_attention_checks: Mapped[int] = mapped_column(default=0)
    excluded: Mapped[bool] = mapped_column(default=False)
    exclusion_reason: Mapped[str | None] = mapped_column(Text)

    trials: Mapped[list[Trial]] = relationship(back_populates="participant", order_by="Trial.trial_index")


class Trial(Base):
    """One page of the realised order: an utterance and its slots; answered when `submitted_at` is set.

    A rating page has `check_id` NULL and trial_index 0..n_trials-1; a side-by-side in-trial attention check
    (its audio the check's spoken instruction, its answers scored, never exported as ratings) has the check's
    id and trial_index n_trials + k. (A slider page's HEMVIP check is a slot of a rating page.)"""

    __tablename__ = "trials"
    __table_args__ = (
        UniqueConstraint("participant_pk", "trial_index"),
        CheckConstraint("response_time_ms IS NULL OR response_time_ms >= 0", name="trial_response_time"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    participant_pk: Mapped[int] = mapped_column(ForeignKey("participants.id"))
    trial_index: Mapped[int]
    utterance_pk: Mapped[int] = mapped_column(ForeignKey("utterances.id"))
    audio_token: Mapped[str] = mapped_column(String(64), unique=True)
    submitted_at: Mapped[datetime | None]
    response_time_ms: Mapped[int | None]
    check_id: Mapped[str | None] = mapped_column(String(32))

    participant: Mapped[Participant] = relationship(back_populates="trials")
    utterance: Mapped[Utterance] = relationship()
    slots: Mapped[list[TrialSlot]] = relationship(back_populates="trial", order_by="TrialSlot.slot")
    ratings: Mapped[list[Rating]] = relationship(back_populates="trial")


class TrialSlot(Base):
    """Which stimulus is shown at a position (or slider slot) of a page, behind opaque media tokens: the
    motion or video, and the slot's own audio (a slider slot played with the segment's speech, or a HEMVIP
    check slot's spoken instruction, `check_id`)."""

    __tablename__ = "trial_slots"
    __table_args__ = (
        UniqueConstraint("trial_pk", "position"),
        UniqueConstraint("trial_pk", "slot"),
        CheckConstraint(POSITION_CHECK, name="slot_position"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_pk: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    slot: Mapped[int]  # 0-based screen order: left, centre, right or slot1, slot2, ...
    position: Mapped[str] = mapped_column(String(16))
    stimulus_pk: Mapped[int] = mapped_column(ForeignKey("stimuli.id"))
    media_token: Mapped[str] = mapped_column(String(64), unique=True)
    audio_token: Mapped[str | None] = mapped_column(String(64), unique=True)
    check_id: Mapped[str | None] = mapped_column(String(32))

    trial: Mapped[Trial] = relationship(back_populates="slots")
    stimulus: Mapped[Stimulus] = relationship()


class Rating(Base):
    """One answer of a saved page: the rating of the figure at `position` on question `question`, on the scale
    stored with it (the definition's: 1..7, 0..100, -2..2 or a forced choice -1/1, which refuses 0)."""

    __tablename__ = "ratings"
    __table_args__ = (
        UniqueConstraint("trial_pk", "position", "question"),
        CheckConstraint(SCALE_BOUNDS, name="rating_scale"),
        CheckConstraint(_on_scale("rating"), name="rating_range"),
        CheckConstraint("NOT forced_choice OR rating <> 0", name="rating_forced_choice"),
        CheckConstraint(POSITION_CHECK, name="rating_position"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_pk: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    position: Mapped[str] = mapped_column(String(16))
    question: Mapped[str] = mapped_column(String(32))
    rating: Mapped[int]
    scale_min: Mapped[int]
    scale_max: Mapped[int]
    forced_choice: Mapped[bool] = mapped_column(default=False)

    trial: Mapped[Trial] = relationship(back_populates="ratings")


class SliderValue(Base):
    """A slider set on a page not yet submitted (kept so that a reload shows it again); the submission copies
    the page's values into `ratings` (or a check slot's into `attention_responses`)."""

    __tablename__ = "slider_values"
    __table_args__ = (
        UniqueConstraint("trial_pk", "position"),
        CheckConstraint(SCALE_BOUNDS, name="slider_scale"),
        CheckConstraint(_on_scale("value"), name="slider_range"),
        CheckConstraint(_one_of("position", SLOTS), name="slider_position"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_pk: Mapped[int] = mapped_column(ForeignKey("trials.id"))
    position: Mapped[str] = mapped_column(String(16))
    value: Mapped[int]
    scale_min: Mapped[int]
    scale_max: Mapped[int]
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)


class AttentionResponse(Base):
    """An attention check's result; kept apart so the ratings export holds only ratings. A page check stores
    its one `answer`; an in-trial check links its trial (whose answers are that trial's ratings rows, never
    exported) and the largest distance of those answers from the expected one; a HEMVIP check slot its
    slider's value (`answer`), its trial and slot (`position`) and the distance."""

    __tablename__ = "attention_responses"
    __table_args__ = (
        UniqueConstraint("participant_pk", "check_id"),
        CheckConstraint(SCALE_BOUNDS, name="attention_scale"),
        CheckConstraint(f"answer IS NULL OR {_on_scale('answer')}", name="attention_answer_range"),
        CheckConstraint(_on_scale("expected"), name="attention_expected_range"),
        CheckConstraint(_one_of("kind", CHECK_KINDS), name="attention_kind"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    participant_pk: Mapped[int] = mapped_column(ForeignKey("participants.id"))
    check_id: Mapped[str] = mapped_column(String(32))
    kind: Mapped[str] = mapped_column(String(8), default="page")
    answer: Mapped[int | None]
    trial_pk: Mapped[int | None] = mapped_column(ForeignKey("trials.id"))
    position: Mapped[str | None] = mapped_column(String(16))
    max_deviation: Mapped[int | None]
    expected: Mapped[int]
    scale_min: Mapped[int]
    scale_max: Mapped[int]
    passed: Mapped[bool]
    submitted_at: Mapped[datetime] = mapped_column(default=utcnow)


class Event(Base):
    """A playback event reported by the trial page, with the client's and the server's clocks; on a slider
    page, the slot whose stimulus it is about."""

    __tablename__ = "events"
    __table_args__ = (
        CheckConstraint(_one_of("type", EVENT_TYPES), name="event_type"),
        CheckConstraint(f"slot IS NULL OR {_one_of('slot', SLOTS)}", name="event_slot"),
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    trial_pk: Mapped[int] = mapped_column(ForeignKey("trials.id"), index=True)
    type: Mapped[str] = mapped_column(String(32))
    t_client_ms: Mapped[float]
    audio_time_s: Mapped[float | None]
    slot: Mapped[str | None] = mapped_column(String(8))
    received_at: Mapped[datetime] = mapped_column(default=utcnow)


class Researcher(Base):
    __tablename__ = "researchers"

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(100), unique=True)
    password_hash: Mapped[str] = mapped_column(Text)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow)
