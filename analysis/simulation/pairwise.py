"""A simulated pairwise preference study with known condition strengths, in the export's layout.

Every participant judges every pair of conditions `repeats` times, sides balanced, one answer per trial:
-2..2 for the condition shown left (`condition`) over the one shown right (`other_condition`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from itertools import combinations

import numpy as np
import pandas as pd

from analysis.protocols import OTHER_CONDITION, PAIRWISE, Design, Question, Scale
from analysis.simulation.common import (
    SimulationError,
    check_start,
    finish_export,
    participant_ids,
    shuffled_trial_index,
    submitted_times,
)


@dataclass(frozen=True)
class PairwiseConfig:
    """One simulated pairwise study.

    The judged difference is strengths[left] - strengths[right] + per-participant condition offsets
    (participant_sd, fixed for the study) + noise (residual_sd). Five levels: |d| < slight is 0 (no
    preference), up to clear is 1 (slight), beyond it 2 (clear), signed; forced_choice answers the sign
    (+1/-1, a random side at d = 0). Pair j of participant i puts its first condition left on repeats
    r with (i + j + r) even, so each side shows each pair equally often. The last n_excluded participants
    fail the attention checks: marked excluded, they answer at random.
    """

    n_participants: int = 40
    conditions: tuple[str, ...] = ("N", "SA", "SB", "SC", "SD")
    strengths: tuple[float, ...] = (1.0, 0.5, 0.0, 0.0, -0.5)
    reference_conditions: tuple[str, ...] = ("N",)
    questions: tuple[str, ...] = ("preference",)
    repeats: int = 2
    n_segments: int = 20
    participant_sd: float = 0.3
    residual_sd: float = 1.0
    slight: float = 0.5
    clear: float = 1.5
    forced_choice: bool = False
    n_excluded: int = 0
    seed: int = 0
    start: str = "2026-01-01T09:00:00+00:00"
    trial_duration_s: float = 30.0

    def __post_init__(self) -> None:
        k = len(self.conditions)
        if self.n_participants < 1 or self.repeats < 1 or self.n_segments < 1:
            raise SimulationError(
                f"need at least 1 participant, repeat and segment, got {self.n_participants}, "
                f"{self.repeats} and {self.n_segments}"
            )
        if k < 2 or len(set(self.conditions)) != k:
            raise SimulationError(
                f"a pairwise study compares 2 or more distinct conditions, got {self.conditions}"
            )
        if len(self.strengths) != k:
            raise SimulationError(f"strengths has {len(self.strengths)} values, there are {k} conditions")
        if not 0 < self.slight < self.clear:
            raise SimulationError(f"need 0 < slight < clear, got {self.slight} and {self.clear}")
        if not set(self.reference_conditions) <= set(self.conditions):
            raise SimulationError(f"reference_conditions {self.reference_conditions} are not all conditions")
        if not self.questions or len(set(self.questions)) != len(self.questions):
            raise SimulationError(f"questions {self.questions} must name at least one question, each once")
        if self.participant_sd < 0 or self.residual_sd < 0:
            raise SimulationError("participant_sd and residual_sd must be >= 0")
        if not 0 <= self.n_excluded <= self.n_participants:
            raise SimulationError(f"n_excluded {self.n_excluded} is not in 0..{self.n_participants}")
        check_start(self.start)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> PairwiseConfig:
        """Inverse of to_dict, also for its JSON form (lists back to tuples)."""
        values = dict(values)
        for key in ("conditions", "reference_conditions", "questions"):
            if key in values:
                values[key] = tuple(values[key])
        if "strengths" in values:
            values["strengths"] = tuple(float(v) for v in values["strengths"])
        return cls(**values)

    def no_effect(self) -> PairwiseConfig:
        return replace(self, strengths=tuple(0.0 for _ in self.strengths))

    @property
    def scale(self) -> Scale:
        return Scale(-1, 1, forced_choice=True) if self.forced_choice else Scale(-2, 2)

    def design(self) -> Design:
        return Design(
            protocol=PAIRWISE,
            scale=self.scale,
            conditions=self.conditions,
            questions=tuple(Question(id=q) for q in self.questions),
            reference_conditions=self.reference_conditions,
            source="simulated pairwise study",
        )


def simulate_pairwise(config: PairwiseConfig) -> pd.DataFrame:
    """One row per answer: the left condition, the right one as other_condition, the preference for left."""
    rng = np.random.default_rng(config.seed)
    n_p, k, n_q = config.n_participants, len(config.conditions), len(config.questions)
    pairs = np.array(list(combinations(range(k), 2)))  # (pairs, 2)
    n_t = len(pairs) * config.repeats
    pair = np.tile(np.arange(len(pairs)), config.repeats)  # (trials,)
    repeat = np.repeat(np.arange(config.repeats), len(pairs))
    flip = (np.arange(n_p)[:, None] + pair[None, :] + repeat[None, :]) % 2 == 1  # (P, trials)
    left = np.where(flip, pairs[pair, 1][None, :], pairs[pair, 0][None, :])
    right = np.where(flip, pairs[pair, 0][None, :], pairs[pair, 1][None, :])
    utility = np.asarray(config.strengths)[None, :] + rng.normal(0, config.participant_sd, (n_p, k))
    rows = np.arange(n_p)[:, None]
    d = (utility[rows, left] - utility[rows, right])[..., None] + rng.normal(
        0, config.residual_sd, (n_p, n_t, n_q)
    )  # (P, trials, Q)
    if config.forced_choice:
        rating = np.where(d > 0, 1, np.where(d < 0, -1, rng.choice([-1, 1], d.shape)))
    else:
        rating = np.sign(d).astype(int) * (
            (np.abs(d) >= config.slight).astype(int) + (np.abs(d) >= config.clear)
        )
    excluded = np.arange(n_p) >= n_p - config.n_excluded
    low, high = config.scale.min, config.scale.max
    noise = rng.integers(low, high + 1, rating[excluded].shape)
    if config.forced_choice:
        noise = np.where(noise == 0, 1, noise)
    rating[excluded] = noise
    trial_index = shuffled_trial_index(rng, n_p, n_t)
    submitted = submitted_times(config.start, config.trial_duration_s, trial_index)
    response_ms = rng.lognormal(np.log(6000), 0.4, (n_p, n_t)).astype(int)
    segment = (np.arange(n_p)[:, None] + np.arange(n_t)[None, :]) % config.n_segments
    shape = (n_p, n_t, n_q)

    def per(values: np.ndarray) -> np.ndarray:
        return np.broadcast_to(values, shape).ravel()

    names = np.array(config.conditions)
    table = pd.DataFrame(
        {
            "participant_id": per(participant_ids(n_p)[:, None, None]),
            "list_id": per((np.arange(n_p) % 2)[:, None, None]),
            "trial_index": per(trial_index[..., None]),
            "utterance_id": per(
                np.array([f"seg{s:02d}" for s in range(config.n_segments)])[segment][..., None]
            ),
            "position": per(np.array("left")),
            "condition": per(names[left][..., None]),
            "question": per(np.array(config.questions)[None, None, :]),
            "rating": rating.ravel(),
            "response_time_ms": per(response_ms[..., None]),
            "submitted_at": per(submitted[..., None]),
            "excluded": per(np.where(excluded, "true", "false")[:, None, None]),
            OTHER_CONDITION: per(names[right][..., None]),
        }
    )
    return finish_export(table, other=True)
