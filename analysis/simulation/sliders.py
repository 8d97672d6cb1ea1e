"""A simulated slider (HEMVIP-like, 0-100) study with known condition means, in the export's layout.

One page per segment shows K conditions (all of them, or a random subset of per_page), each in its own
slot in random order; analysis/simulate.py writes it with its data dictionary.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import pandas as pd

from analysis.protocols import DEFAULT_SCALES, SLIDERS, Design, Question
from analysis.simulation.common import (
    SimulationError,
    check_start,
    finish_export,
    participant_ids,
    shuffled_trial_index,
    submitted_times,
)

SCALE = DEFAULT_SCALES[SLIDERS]


@dataclass(frozen=True)
class SliderConfig:
    """One simulated slider study (GENEA 2020's size by default: 125 participants x 10 pages x 8 conditions).

    Latent rating = means[condition] + participant offset (participant_sd) + participant x condition
    (slope_sd) + segment effect (segment_sd) + noise (residual_sd), rounded and clipped to 0..100. Each
    page shows a random subset of per_page conditions (None: all K) in random slot order. n_excluded
    participants (the last) fail the attention checks: marked excluded, they answer uniformly at random.
    """

    n_participants: int = 125
    n_pages: int = 10
    n_segments: int = 40
    conditions: tuple[str, ...] = ("N", "M", "SA", "SB", "SC", "SD", "SE", "SF")
    means: tuple[float, ...] = (70.0, 35.0, 60.0, 55.0, 50.0, 50.0, 45.0, 40.0)
    reference_conditions: tuple[str, ...] = ("N",)
    questions: tuple[str, ...] = ("human-likeness",)
    per_page: int | None = None
    participant_sd: float = 8.0
    slope_sd: float = 5.0
    segment_sd: float = 5.0
    residual_sd: float = 15.0
    n_excluded: int = 0
    seed: int = 0
    start: str = "2026-01-01T09:00:00+00:00"
    page_duration_s: float = 120.0

    def __post_init__(self) -> None:
        k = len(self.conditions)
        if self.n_participants < 1 or self.n_pages < 1 or self.n_segments < 1:
            raise SimulationError(
                f"need at least 1 participant, page and segment, got {self.n_participants}, "
                f"{self.n_pages} and {self.n_segments}"
            )
        if not 2 <= k <= 12 or len(set(self.conditions)) != k:
            raise SimulationError(f"a slider page shows 2 to 12 distinct conditions, got {self.conditions}")
        if len(self.means) != k:
            raise SimulationError(f"means has {len(self.means)} values, there are {k} conditions")
        if self.per_page is not None and not 2 <= self.per_page <= k:
            raise SimulationError(f"per_page {self.per_page} is not in 2..{k}")
        if not set(self.reference_conditions) <= set(self.conditions):
            raise SimulationError(f"reference_conditions {self.reference_conditions} are not all conditions")
        if not self.questions or len(set(self.questions)) != len(self.questions):
            raise SimulationError(f"questions {self.questions} must name at least one question, each once")
        for name in ("participant_sd", "slope_sd", "segment_sd", "residual_sd"):
            if getattr(self, name) < 0:
                raise SimulationError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.n_excluded <= self.n_participants:
            raise SimulationError(f"n_excluded {self.n_excluded} is not in 0..{self.n_participants}")
        check_start(self.start)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> SliderConfig:
        """Inverse of to_dict, also for its JSON form (lists back to tuples)."""
        values = dict(values)
        for key in ("conditions", "reference_conditions", "questions"):
            if key in values:
                values[key] = tuple(values[key])
        if "means" in values:
            values["means"] = tuple(float(v) for v in values["means"])
        return cls(**values)

    def no_effect(self) -> SliderConfig:
        """The same study with every condition at the overall mean."""
        return replace(self, means=tuple(float(np.mean(self.means)) for _ in self.means))

    def design(self) -> Design:
        return Design(
            protocol=SLIDERS,
            scale=SCALE,
            conditions=self.conditions,
            questions=tuple(Question(id=q) for q in self.questions),
            reference_conditions=self.reference_conditions,
            source="simulated slider study",
        )


def simulate_sliders(config: SliderConfig) -> pd.DataFrame:
    """One row per slider answer: page = trial_index, slot1..slotK = position, ratings 0..100."""
    rng = np.random.default_rng(config.seed)
    n_p, n_pg, n_q = config.n_participants, config.n_pages, len(config.questions)
    k_all = len(config.conditions)
    k = config.per_page or k_all
    # (P, pages, k) condition on each slot: a random subset of k conditions in random slot order
    shown = np.argsort(rng.random((n_p, n_pg, k_all)), axis=2)[:, :, :k]
    # (P, pages): participant i sees segments i, i + 1, ..., so every segment is rated by many participants
    segment = (np.arange(n_p)[:, None] + np.arange(n_pg)[None, :]) % config.n_segments
    participant = rng.normal(0, config.participant_sd, (n_p, 1, 1, 1))
    slope = rng.normal(0, config.slope_sd, (n_p, k_all))
    segment_effect = rng.normal(0, config.segment_sd, config.n_segments)
    latent = (
        np.asarray(config.means)[shown][..., None]  # (P, pages, k, 1)
        + participant
        + np.take_along_axis(slope[:, None, :], shown, axis=2)[..., None]
        + segment_effect[segment][:, :, None, None]
        + rng.normal(0, config.residual_sd, (n_p, n_pg, k, n_q))
    )  # (P, pages, k, Q)
    rating = np.clip(np.rint(latent), SCALE.min, SCALE.max).astype(int)
    excluded = np.arange(n_p) >= n_p - config.n_excluded
    rating[excluded] = rng.integers(SCALE.min, SCALE.max + 1, rating[excluded].shape)
    trial_index = shuffled_trial_index(rng, n_p, n_pg)
    response_ms = rng.lognormal(np.log(30000), 0.4, (n_p, n_pg)).astype(int)
    submitted = submitted_times(config.start, config.page_duration_s, trial_index)

    shape = (n_p, n_pg, k, n_q)

    def per(values: np.ndarray) -> np.ndarray:
        return np.broadcast_to(values, shape).ravel()

    slots = np.array([f"slot{s + 1}" for s in range(k)])
    table = pd.DataFrame(
        {
            "participant_id": per(participant_ids(n_p)[:, None, None, None]),
            "list_id": per(np.zeros((1, 1, 1, 1), dtype=int)),
            "trial_index": per(trial_index[:, :, None, None]),
            "utterance_id": per(
                np.array([f"seg{s:02d}" for s in range(config.n_segments)])[segment][..., None, None]
            ),
            "position": per(slots[None, None, :, None]),
            "condition": per(np.array(config.conditions)[shown][..., None]),
            "question": per(np.array(config.questions)[None, None, None, :]),
            "rating": rating.ravel(),
            "response_time_ms": per(response_ms[:, :, None, None]),
            "submitted_at": per(submitted[:, :, None, None]),
            "excluded": per(np.where(excluded, "true", "false")[:, None, None, None]),
        }
    )
    return finish_export(table, other=False)
