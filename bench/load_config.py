"""The configuration of one load run of the study (bench/load.py): participants, databases, gunicorn's
processes, think times and the behaviours simulated, with their bounds checked.
"""

from __future__ import annotations

from dataclasses import dataclass

from bench.server import DATABASES, DEFAULT_WORKERS, databases_problem
from study.testing import PG_ADMIN_URL


class LoadError(ValueError):
    """A load run that cannot start or a participant that met an answer the flow does not allow."""


@dataclass(frozen=True)
class LoadConfig:
    """One load run. Think times are seconds at think_scale 1, a participant who hears every clip, replays
    some and rates the nine questions in 12-30 s (about half the 72 s a trial the welcome page announces).
    Listening is never scaled: the server measures it (study/listening.py), so each play lasts the clip."""

    participants: int = 200
    databases: tuple[str, ...] = DATABASES
    workers: int = DEFAULT_WORKERS
    threads: int = 4
    think_scale: float = 1.0
    ramp_s: float = 60.0  # arrivals spread uniformly over this many seconds (not scaled)
    consent_think_s: float = 10.0
    instructions_think_s: float = 15.0
    replay_p: float = 0.3  # per trial: the clip played a second time before rating
    rating_think_s: tuple[float, float] = (12.0, 30.0)  # after the clip ended, before submitting
    # the server refuses response times under 100 ms (study/payload.py): the least a simulated rating takes
    min_rating_s: float = 0.15
    check_think_s: float = 5.0
    abandon_fraction: float = 0.1  # participants who close the tab at a random trial
    duplicate_p: float = 0.15  # per trial: the same answers submitted again after the confirmation
    double_click_p: float = 0.1  # per trial: two identical submissions in flight at once
    reload_p: float = 0.1  # per trial: the page reloaded (through /p/) before answering
    second_tab_p: float = 0.1  # per participant: the entry link opened again in a fresh browser, mid-study
    max_retries: int = 8
    request_timeout_s: float = 30.0
    max_duration_s: float = 1200.0
    seed: int = 0
    submit_p99_target_ms: float = 200.0
    pg_admin_url: str = PG_ADMIN_URL
    # the server's STUDY_COMPLETION_CODE, which the end page of a completed participant must show
    completion_code: str = "BENCH-LOAD-COMPLETE"

    def __post_init__(self) -> None:
        if self.participants < 1:
            raise LoadError(f"participants: must be at least 1, got {self.participants}")
        if (problem := databases_problem(self.databases)) is not None:
            raise LoadError(problem)
        if self.workers < 1 or self.threads < 1:
            raise LoadError(f"workers and threads: must be at least 1, got {self.workers} and {self.threads}")
        if self.think_scale < 0 or self.ramp_s < 0:
            raise LoadError(f"think_scale and ramp_s: must be >= 0, got {self.think_scale} and {self.ramp_s}")
        lo, hi = self.rating_think_s
        if not 0 <= lo <= hi:
            raise LoadError(f"rating_think_s: expected 0 <= low <= high, got {self.rating_think_s}")
        if self.min_rating_s < 0.1:
            raise LoadError(f"min_rating_s: the server needs at least 0.1 s, got {self.min_rating_s}")
        if not self.completion_code:
            raise LoadError("completion_code: the bench's server needs one, got an empty string")
        for name in (
            "abandon_fraction",
            "replay_p",
            "duplicate_p",
            "double_click_p",
            "reload_p",
            "second_tab_p",
        ):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise LoadError(f"{name}: must be a probability in 0..1, got {value}")
        if self.max_retries < 0 or self.request_timeout_s <= 0 or self.max_duration_s <= 0:
            raise LoadError("max_retries >= 0, request_timeout_s > 0 and max_duration_s > 0 are required")
