"""The side-by-side (the paper's) simulated study: known effects on 7-point items, in the export's layout.

Feeds the tests and bench/analysis.py through analysis/simulate.py; see docs/analysis.md.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np
import pandas as pd

from analysis.protocols import DEFAULT_SCALES, SIDE_BY_SIDE, Design, Question
from analysis.protocols import SIDE_BY_SIDE_LAYOUTS as LAYOUTS
from analysis.simulation.common import (
    SimulationError,
    check_start,
    finish_export,
    participant_ids,
    shuffled_trial_index,
    submitted_times,
)
from analysis.stats.core import DEFAULT_CONDITION_ORDER

SCALE = DEFAULT_SCALES[SIDE_BY_SIDE]


@dataclass(frozen=True)
class SimulationConfig:
    """One simulated study: every participant rates every condition on every question in every trial.

    Latent rating = baseline + effects[question][condition] + participant intercept (sd participant_sd)
    + participant x condition slope (sd slope_sd) + utterance effect (sd utterance_sd) + noise (sd
    residual_sd); the answer is the latent rating rounded and clipped to 1..7. `effects` maps a question
    to one shift per condition (same order as `conditions`); all zero is the no-effect study. The last
    n_excluded participants are marked excluded and answer uniformly at random, like inattentive raters.
    """

    n_participants: int = 20
    n_trials: int = 15
    conditions: tuple[str, ...] = DEFAULT_CONDITION_ORDER
    effects: tuple[tuple[str, tuple[float, ...]], ...] = (
        ("Q1", (0.0, -1.0, -0.5)),
        ("Q2", (0.0, -1.0, -0.5)),
        ("Q3", (0.0, -1.0, -0.5)),
    )
    baseline: float = 4.5
    participant_sd: float = 0.8
    slope_sd: float = 0.3
    utterance_sd: float = 0.3
    residual_sd: float = 1.2
    n_excluded: int = 0
    seed: int = 0
    n_lists: int = 6
    start: str = "2026-01-01T09:00:00+00:00"
    trial_duration_s: float = 25.0

    def __post_init__(self) -> None:
        if self.n_participants < 1 or self.n_trials < 1:
            raise SimulationError(
                f"need at least 1 participant and 1 trial, got {self.n_participants} and {self.n_trials}"
            )
        if len(self.conditions) not in LAYOUTS:
            raise SimulationError(
                f"a trial shows its conditions side by side in {min(LAYOUTS)} to {max(LAYOUTS)} positions, "
                f"so {min(LAYOUTS)} to {max(LAYOUTS)} conditions can be simulated, got {len(self.conditions)}"
            )
        if len(set(self.conditions)) != len(self.conditions):
            raise SimulationError(f"conditions {self.conditions} name a condition twice")
        if not self.effects:
            raise SimulationError("effects names no question")
        for question, shifts in self.effects:
            if len(shifts) != len(self.conditions):
                raise SimulationError(
                    f"effects for {question} have {len(shifts)} values, there are {len(self.conditions)} "
                    f"conditions ({', '.join(self.conditions)})"
                )
        if len({q for q, _ in self.effects}) != len(self.effects):
            raise SimulationError("effects name a question twice")
        for name in ("participant_sd", "slope_sd", "utterance_sd", "residual_sd"):
            if getattr(self, name) < 0:
                raise SimulationError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.n_excluded <= self.n_participants:
            raise SimulationError(f"n_excluded {self.n_excluded} is not in 0..{self.n_participants}")
        if self.n_lists < 1 or self.trial_duration_s <= 0:
            raise SimulationError(
                f"n_lists {self.n_lists} and trial_duration_s {self.trial_duration_s} must be > 0"
            )
        check_start(self.start)

    @property
    def questions(self) -> tuple[str, ...]:
        return tuple(q for q, _ in self.effects)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> SimulationConfig:
        """Inverse of to_dict, also for its JSON form (lists back to tuples)."""
        values = dict(values)
        if "conditions" in values:
            values["conditions"] = tuple(values["conditions"])
        if "effects" in values:
            values["effects"] = tuple(
                (str(q), tuple(float(v) for v in shifts)) for q, shifts in values["effects"]
            )
        return cls(**values)


def no_effect(config: SimulationConfig | None = None) -> SimulationConfig:
    """The same study (by default SimulationConfig()) with every condition effect set to zero."""
    config = config if config is not None else SimulationConfig()
    return replace(config, effects=tuple((q, tuple(0.0 for _ in shifts)) for q, shifts in config.effects))


def simulate_study(config: SimulationConfig) -> pd.DataFrame:
    """One row per answer, the export's columns in order, values as the CSV export writes them.

    Trial t of participant p shows utterance (t + p) mod n_trials; condition c sits at position
    (c + t + p) mod n_conditions of left, centre, right (left, right with 2 conditions; left,
    centre-left, centre-right, right with 4), as the study writes them. Trials are in a
    per-participant shuffled order. excluded is the text "true" / "false" as in the CSV.
    """
    rng = np.random.default_rng(config.seed)
    n_p, n_t, k = config.n_participants, config.n_trials, len(config.conditions)
    questions = config.questions
    n_q = len(questions)
    positions = LAYOUTS[k]
    effects = np.array([shifts for _, shifts in config.effects])  # (Q, k)

    participant = rng.normal(0, config.participant_sd, (n_p, 1, 1, 1))
    slope = rng.normal(0, config.slope_sd, (n_p, 1, k, 1))
    utterance_effect = rng.normal(0, config.utterance_sd, n_t)
    p_idx = np.arange(n_p)[:, None, None, None]
    t_idx = np.arange(n_t)[None, :, None, None]
    c_idx = np.arange(k)[None, None, :, None]
    q_idx = np.arange(n_q)[None, None, None, :]
    utterance = (t_idx + p_idx) % n_t  # (P, T, 1, 1)
    latent = (
        config.baseline
        + effects.T[None, None, :, :]  # (1, 1, k, Q)
        + participant
        + slope
        + utterance_effect[utterance]
        + rng.normal(0, config.residual_sd, (n_p, n_t, k, n_q))
    )  # (P, T, k, Q)
    rating = np.clip(np.rint(latent), SCALE.min, SCALE.max).astype(int)
    excluded = np.arange(n_p) >= n_p - config.n_excluded
    rating[excluded] = rng.integers(SCALE.min, SCALE.max + 1, rating[excluded].shape)

    shape = (n_p, n_t, k, n_q)
    trial_index = shuffled_trial_index(rng, n_p, n_t)  # realised trial order per participant
    response_ms = rng.lognormal(np.log(4000), 0.4, (n_p, n_t)).astype(int)
    submitted = submitted_times(config.start, config.trial_duration_s, trial_index)
    pid = participant_ids(n_p)
    table = pd.DataFrame(
        {
            "participant_id": np.broadcast_to(pid[:, None, None, None], shape).ravel(),
            "list_id": np.broadcast_to(p_idx % config.n_lists, shape).ravel(),
            "trial_index": np.broadcast_to(trial_index[:, :, None, None], shape).ravel(),
            "utterance_id": np.broadcast_to(
                np.array([f"utt{u:02d}" for u in range(n_t)])[utterance], shape
            ).ravel(),
            "position": np.array(positions)[np.broadcast_to((c_idx + t_idx + p_idx) % k, shape)].ravel(),
            "condition": np.array(config.conditions)[np.broadcast_to(c_idx, shape)].ravel(),
            "question": np.array(questions)[np.broadcast_to(q_idx, shape)].ravel(),
            "rating": rating.ravel(),
            "response_time_ms": np.broadcast_to(response_ms[:, :, None, None], shape).ravel(),
            "submitted_at": np.broadcast_to(submitted[:, :, None, None], shape).ravel(),
            "excluded": np.where(
                np.broadcast_to(excluded[:, None, None, None], shape), "true", "false"
            ).ravel(),
        }
    )
    return finish_export(table, other=False)


def side_by_side_design(config: SimulationConfig) -> Design:
    """The data dictionary of a simulated side-by-side study."""
    return Design(
        protocol=SIDE_BY_SIDE,
        scale=SCALE,
        conditions=config.conditions,
        questions=tuple(Question(id=q) for q in config.questions),
        source="simulated side-by-side study",
    )
